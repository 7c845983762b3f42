//! Checks of one episode's values, shared by the writer (nothing invalid goes in) and the
//! reader's validation (nothing invalid comes out unnoticed).

use std::path::Path;

use ndarray::ArrayView2;
use read_motion::{Camera, Motion, MotionError, Pose, PoseField, WorldMotion};

use crate::DatasetError;
use crate::shard::{DEPTH, MOTION, MOTION_WORLD};

/// Largest accepted difference between a stored `u` or `v` and the one projected from
/// `motion_world` (normalised units: 1e-3 is an eighth of a pixel at 256 pixels).
pub const FRAME_TOLERANCE_UV: f64 = 1e-3;

/// Largest accepted difference between a stored camera-frame `z` and the projected one,
/// metres.
pub const FRAME_TOLERANCE_Z: f64 = 1e-3;

/// Largest accepted difference between a stored camera-frame 6D component and the one
/// computed from `motion_world`.
pub const FRAME_TOLERANCE_ROT6D: f64 = 1e-3;

/// Largest accepted difference between the two motions' grips (they are the same number).
pub const FRAME_TOLERANCE_GRIP: f64 = 1e-6;

/// Appends to `problems` at most one problem per tensor of the episode: the first
/// non-finite or negative depth, the first invalid camera-frame pose, the first invalid
/// world pose, and (when both motions are valid) the first pose where `motion` is not
/// `motion_world` seen through `camera`.
pub(crate) fn check_episode_values(
    camera: &Camera,
    file: &Path,
    episode: usize,
    depth: ArrayView2<'_, f32>,
    motion: ArrayView2<'_, f32>,
    motion_world: ArrayView2<'_, f32>,
    problems: &mut Vec<DatasetError>,
) {
    if let Some(problem) = first_depth_problem(depth) {
        problems.push(DatasetError::InvalidValue {
            file: file.to_path_buf(),
            tensor: DEPTH,
            episode,
            problem,
        });
    }
    let motion_error = |tensor, source| DatasetError::InvalidMotion {
        file: file.to_path_buf(),
        tensor,
        episode,
        source,
    };
    let poses = camera_motion(motion);
    if let Err(e) = &poses {
        problems.push(motion_error(MOTION, e.clone()));
    }
    let world = world_motion(motion_world);
    if let Err(e) = &world {
        problems.push(motion_error(MOTION_WORLD, e.clone()));
    }
    let (Ok(poses), Ok(world)) = (poses, world) else { return };
    let projected = match world.to_camera(camera) {
        Ok(projected) => projected,
        Err(source) => {
            problems.push(motion_error(MOTION_WORLD, source));
            return;
        }
    };
    let mut pairs = poses.poses().iter().zip(projected.poses()).enumerate();
    if let Some((pose, (field, stored, expected))) =
        pairs.find_map(|(i, (s, p))| first_frame_difference(s, p).map(|d| (i, d)))
    {
        problems.push(DatasetError::FrameMismatch {
            file: file.to_path_buf(),
            episode,
            pose,
            field,
            stored,
            expected,
        });
    }
}

fn first_depth_problem(depth: ArrayView2<'_, f32>) -> Option<crate::ValueProblem> {
    use crate::ValueProblem::{DepthNegative, DepthNotFinite};
    // The fast path scans the plain slice; the slow path finds the pixel to report.
    let clean = |d: f32| d.is_finite() && d >= 0.0;
    if let Some(flat) = depth.as_slice()
        && flat.iter().all(|&d| clean(d))
    {
        return None;
    }
    depth.indexed_iter().find(|&(_, &d)| !clean(d)).map(|((row, col), &value)| {
        if value.is_finite() {
            DepthNegative { row, col, value }
        } else {
            DepthNotFinite { row, col, value }
        }
    })
}

/// The validated camera-frame motion of a `[S, 10]` array.
pub(crate) fn camera_motion(motion: ArrayView2<'_, f32>) -> Result<Motion, MotionError> {
    let flat = motion.as_standard_layout();
    Motion::from_flat(flat.as_slice().expect("standard layout"), motion.nrows())
}

/// The validated world-frame motion of a `[S, 10]` array.
pub(crate) fn world_motion(motion_world: ArrayView2<'_, f32>) -> Result<WorldMotion, MotionError> {
    let flat = motion_world.as_standard_layout();
    WorldMotion::from_flat(flat.as_slice().expect("standard layout"), motion_world.nrows())
}

fn first_frame_difference(stored: &Pose, projected: &Pose) -> Option<(PoseField, f64, f64)> {
    let scalar = [
        (PoseField::U, stored.u, projected.u, FRAME_TOLERANCE_UV),
        (PoseField::V, stored.v, projected.v, FRAME_TOLERANCE_UV),
        (PoseField::Z, stored.z, projected.z, FRAME_TOLERANCE_Z),
    ];
    let rotation = (0..6)
        .map(|i| (PoseField::Rot6d(i), stored.rot6d[i], projected.rot6d[i], FRAME_TOLERANCE_ROT6D));
    let grip = [(PoseField::Grip, stored.grip, projected.grip, FRAME_TOLERANCE_GRIP)];
    scalar
        .into_iter()
        .chain(rotation)
        .chain(grip)
        .find(|&(_, s, p, tolerance)| (s - p).abs() > tolerance)
        .map(|(field, s, p, _)| (field, s, p))
}

#[cfg(test)]
mod tests {
    use ndarray::Array2;

    use super::*;
    use crate::ValueProblem;

    #[test]
    fn first_bad_depth_pixel_is_named() {
        let mut depth = Array2::<f32>::ones((3, 4));
        assert_eq!(first_depth_problem(depth.view()), None);
        depth[[2, 1]] = -0.5;
        depth[[2, 3]] = f32::NAN;
        assert_eq!(
            first_depth_problem(depth.view()),
            Some(ValueProblem::DepthNegative { row: 2, col: 1, value: -0.5 })
        );
        depth[[1, 0]] = f32::INFINITY;
        assert!(matches!(
            first_depth_problem(depth.view()),
            Some(ValueProblem::DepthNotFinite { row: 1, col: 0, .. })
        ));
        // Zero marks a missing reading and is accepted.
        assert_eq!(first_depth_problem(Array2::<f32>::zeros((2, 2)).view()), None);
    }

    #[test]
    fn frame_difference_reports_the_first_field_past_tolerance() {
        let p = Pose { u: 0.1, v: 0.2, z: 1.0, rot6d: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0], grip: 1.0 };
        assert_eq!(first_frame_difference(&p, &p), None);
        let mut q = p;
        q.u += 0.5 * FRAME_TOLERANCE_UV;
        assert_eq!(first_frame_difference(&p, &q), None);
        q.rot6d[4] = 0.9;
        q.grip = 0.0;
        assert_eq!(first_frame_difference(&p, &q), Some((PoseField::Rot6d(4), 1.0, 0.9)));
    }
}
