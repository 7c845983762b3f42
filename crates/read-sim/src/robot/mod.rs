//! The Franka Emika Panda: modified-DH kinematics, limits, damped-least-squares IK and the
//! collision geometry of its links and gripper.
//!
//! Frames follow Craig's modified Denavit-Hartenberg convention as published by Franka
//! Emika: `T_i = RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(q_i) TransZ(d_i)`. The flange is
//! 0.107 m along joint 7's axis; the hand is rotated -45 deg about that axis and the tool
//! centre point (TCP, between the fingertips) is 0.1034 m past the flange.
//!
//! The private module `kinematics` holds the forward kinematics and the Jacobian, `ik` the
//! inverse kinematics, `geometry` the collision shapes of the links, hand and fingers.

mod geometry;
mod ik;
mod kinematics;

use nalgebra::{Isometry3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use crate::error::SimError;

pub use geometry::*;
pub use ik::{IkConfig, IkSolution};

type Matrix6x7 = nalgebra::SMatrix<f64, 6, DOF>;
type Vector7 = nalgebra::SVector<f64, DOF>;

/// Number of arm joints.
pub const DOF: usize = 7;

/// A joint configuration in radians.
pub type Joints = [f64; DOF];

/// Modified-DH `a_{i-1}` (metres) of joints 1..7.
pub const DH_A: Joints = [0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088];
/// Modified-DH `d_i` (metres) of joints 1..7.
pub const DH_D: Joints = [0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0];
/// Modified-DH `alpha_{i-1}` (radians) of joints 1..7.
pub const DH_ALPHA: Joints =
    [0.0, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, FRAC_PI_2];
/// Distance from joint 7's frame to the flange along its z axis (metres).
pub const FLANGE_D: f64 = 0.107;
/// Distance from the flange to the TCP along the hand's z axis (metres).
pub const TCP_OFFSET: f64 = 0.1034;
/// The hand's rotation about the flange's z axis (radians).
pub const HAND_YAW: f64 = -FRAC_PI_4;

/// Franka's published lower joint position limits (radians).
pub const Q_MIN: Joints = [-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973];
/// Franka's published upper joint position limits (radians).
pub const Q_MAX: Joints = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];
/// Franka's published joint velocity limits (rad/s).
pub const QD_MAX: Joints = [2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100];

/// The "ready" posture every episode starts from: the hand points straight down in front of
/// the robot.
pub const READY: Joints = [0.0, -FRAC_PI_4, 0.0, -3.0 * FRAC_PI_4, 0.0, FRAC_PI_2, FRAC_PI_4];

/// Largest gripper opening: distance between the fingers' inner faces (metres).
pub const GRIPPER_MAX_OPENING: f64 = 0.08;

/// The link frames of one configuration, as computed by [`Panda::forward`].
#[derive(Debug, Clone)]
pub struct LinkFrames {
    /// World-from-frame-i for i = 1..7 (index 0 is joint 1's frame).
    pub joints: [Isometry3<f64>; DOF],
    /// World-from-flange.
    pub flange: Isometry3<f64>,
    /// World-from-hand (flange rotated by [`HAND_YAW`]).
    pub hand: Isometry3<f64>,
    /// World-from-TCP (hand translated by [`TCP_OFFSET`]).
    pub tcp: Isometry3<f64>,
}

/// The Panda arm: kinematics, limits and IK.
#[derive(Debug, Clone, Copy, Default)]
pub struct Panda;

/// Checks length-free joint values for finiteness.
pub fn check_joints(q: &Joints) -> Result<(), SimError> {
    for (i, v) in q.iter().enumerate() {
        if !v.is_finite() {
            return Err(SimError::InvalidJoints(format!("joint {} is {v}", i + 1)));
        }
    }
    Ok(())
}

/// Clamps a configuration into the position limits.
pub fn clamp_to_limits(q: &mut Joints) {
    for i in 0..DOF {
        q[i] = q[i].clamp(Q_MIN[i], Q_MAX[i]);
    }
}

/// Wraps an angle into (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let mut x = (a + PI).rem_euclid(2.0 * PI) - PI;
    if x <= -PI {
        x += 2.0 * PI;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn wrap_angle_is_in_range() {
        for a in [-7.0, -PI, 0.0, PI, 3.5, 10.0] {
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI);
            assert_relative_eq!(w.sin(), a.sin(), epsilon = 1e-12);
        }
    }
}
