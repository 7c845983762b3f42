//! Motions: fixed-length sequences of poses, and their flat `[S, 10]` array form.

use serde::{Deserialize, Serialize};

use crate::{Camera, MotionError, POSE_DIM, Pose, PoseField, PoseProblem, WorldPose};

/// A camera-frame motion: `S` poses at uniform times `i / (S - 1)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Motion {
    poses: Vec<Pose>,
}

impl Motion {
    /// A motion from poses, each validated ([`Pose::validate`]).
    pub fn new(poses: Vec<Pose>) -> Result<Self, MotionError> {
        let motion = Motion::new_unchecked(poses);
        motion.validate()?;
        Ok(motion)
    }

    /// A motion from poses without validating them (network outputs mid-refinement, say).
    pub fn new_unchecked(poses: Vec<Pose>) -> Self {
        Motion { poses }
    }

    /// A validated motion of `horizon` poses from a flat `[horizon, 10]` array.
    pub fn from_flat(flat: &[f32], horizon: usize) -> Result<Self, MotionError> {
        let motion = Motion::from_flat_unchecked(flat, horizon)?;
        motion.validate()?;
        Ok(motion)
    }

    /// A motion from a flat array, checking only its length.
    pub fn from_flat_unchecked(flat: &[f32], horizon: usize) -> Result<Self, MotionError> {
        Ok(Motion {
            poses: poses_from_flat(flat, horizon)?.map(|a| Pose::from_array(&a)).collect(),
        })
    }

    /// The flat `[S, 10]` array: `u, v, z, r6, g` per pose.
    pub fn to_flat(&self) -> Vec<f32> {
        flatten(self.poses.iter().map(Pose::to_array))
    }

    /// The poses.
    pub fn poses(&self) -> &[Pose] {
        &self.poses
    }

    /// Number of poses `S`.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether the motion has no poses.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Checks every pose; the error names the first bad pose and field.
    pub fn validate(&self) -> Result<(), MotionError> {
        self.poses.iter().enumerate().try_for_each(|(i, p)| p.validate(i))
    }

    /// The world-frame motion seen by `camera`.
    pub fn to_world(&self, camera: &Camera) -> Result<WorldMotion, MotionError> {
        let poses = self
            .poses
            .iter()
            .enumerate()
            .map(|(i, p)| {
                camera.world_from_pose(p).map_err(|_| {
                    MotionError::pose(i, PoseField::Rotation, PoseProblem::DegenerateRotation)
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(WorldMotion { poses })
    }
}

/// A world-frame motion: `S` world poses at uniform times.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldMotion {
    poses: Vec<WorldPose>,
}

impl WorldMotion {
    /// A world motion from poses.
    pub fn new(poses: Vec<WorldPose>) -> Self {
        WorldMotion { poses }
    }

    /// A world motion from a flat `[S, 10]` array (position, world 6D rotation, grip),
    /// every pose checked.
    pub fn from_flat(flat: &[f32], horizon: usize) -> Result<Self, MotionError> {
        let poses = poses_from_flat(flat, horizon)?
            .enumerate()
            .map(|(i, a)| WorldPose::from_array(&a, i))
            .collect::<Result<_, _>>()?;
        Ok(WorldMotion { poses })
    }

    /// The flat `[S, 10]` array: world position, world 6D rotation, grip per pose.
    pub fn to_flat(&self) -> Vec<f32> {
        flatten(self.poses.iter().map(WorldPose::to_array))
    }

    /// The poses.
    pub fn poses(&self) -> &[WorldPose] {
        &self.poses
    }

    /// Number of poses `S`.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether the motion has no poses.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// The camera-frame motion seen by `camera`; the error names the first pose that is
    /// not in front of the camera.
    pub fn to_camera(&self, camera: &Camera) -> Result<Motion, MotionError> {
        let poses = self
            .poses
            .iter()
            .enumerate()
            .map(|(i, w)| {
                camera.pose_from_world(w).map_err(|e| match e {
                    MotionError::BehindCamera { z, .. } => {
                        MotionError::pose(i, PoseField::Z, PoseProblem::BehindCamera(z))
                    }
                    other => other,
                })
            })
            .collect::<Result<_, _>>()?;
        Ok(Motion { poses })
    }
}

fn poses_from_flat(
    flat: &[f32],
    horizon: usize,
) -> Result<impl Iterator<Item = [f64; POSE_DIM]> + '_, MotionError> {
    let expected = horizon * POSE_DIM;
    if flat.len() != expected || horizon == 0 {
        return Err(MotionError::FlatLength { len: flat.len(), horizon, expected });
    }
    Ok(flat.chunks_exact(POSE_DIM).map(|c| std::array::from_fn(|k| f64::from(c[k]))))
}

fn flatten(poses: impl Iterator<Item = [f64; POSE_DIM]>) -> Vec<f32> {
    // f32 is the storage precision of datasets and networks; the narrowing is intended.
    poses.flat_map(|a| a.map(|x| x as f32)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_length_is_checked() {
        assert_eq!(
            Motion::from_flat(&[0.0; 25], 3),
            Err(MotionError::FlatLength { len: 25, horizon: 3, expected: 30 })
        );
        assert!(Motion::from_flat(&[], 0).is_err());
    }

    #[test]
    fn from_flat_validates_and_names_the_pose() {
        let mut flat = Vec::new();
        for i in 0..4 {
            flat.extend_from_slice(&[0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0]);
            if i == 2 {
                flat[i * 10 + 9] = f32::NAN;
            }
        }
        let err = Motion::from_flat(&flat, 4).unwrap_err();
        assert!(
            matches!(err, MotionError::InvalidPose { index: 2, field: crate::PoseField::Grip, .. }),
            "{err}"
        );
        let unchecked = Motion::from_flat_unchecked(&flat, 4).unwrap();
        assert_eq!(unchecked.len(), 4);
        assert!(unchecked.poses()[2].grip.is_nan());
    }
}
