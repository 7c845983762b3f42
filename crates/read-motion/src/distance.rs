//! The motion distance READ's training uses to find each motion's nearest neighbours.
//!
//! Following the authors' code, a motion's feature vector is the camera-frame xyz of every
//! pose followed by `0.1 x` the 6D rotation of every pose; the distance is the L2 distance
//! between feature vectors. The grip does not count.

use crate::{Camera, Motion, MotionError};

/// Weight of the 6D rotation relative to metres of position.
pub const ROTATION_WEIGHT: f64 = 0.1;

/// Numbers per pose in a feature vector: xyz and the weighted 6D rotation.
pub const FEATURES_PER_POSE: usize = 9;

/// The feature vector of `motion`: `[x, y, z]` of every pose (camera frame, metres), then
/// `ROTATION_WEIGHT * r6` of every pose. Its length is `9 S`.
pub fn motion_features(motion: &Motion, camera: &Camera) -> Vec<f32> {
    let s = motion.len();
    let mut out = vec![0.0f32; s * FEATURES_PER_POSE];
    let (positions, rotations) = out.split_at_mut(3 * s);
    for (i, pose) in motion.poses().iter().enumerate() {
        let p = camera.unproject_to_camera_frame(pose.u, pose.v, pose.z);
        for axis in 0..3 {
            positions[3 * i + axis] = p[axis] as f32;
        }
        for k in 0..6 {
            rotations[6 * i + k] = (ROTATION_WEIGHT * pose.rot6d[k]) as f32;
        }
    }
    out
}

/// The motion distance between two motions of the same length, seen by the same camera.
pub fn motion_distance(a: &Motion, b: &Motion, camera: &Camera) -> Result<f64, MotionError> {
    if a.len() != b.len() {
        return Err(MotionError::HorizonMismatch { left: a.len(), right: b.len() });
    }
    let (fa, fb) = (motion_features(a, camera), motion_features(b, camera));
    Ok(fa.iter().zip(&fb).map(|(x, y)| f64::from(x - y).powi(2)).sum::<f64>().sqrt())
}
