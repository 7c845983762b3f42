//! The crate's one error type.

use std::fmt;

use thiserror::Error;

/// One of the ten numbers of a [`Pose`](crate::Pose), for error messages.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoseField {
    /// Horizontal image coordinate (or world x for a world pose).
    U,
    /// Vertical image coordinate (or world y).
    V,
    /// Camera-frame depth (or world z).
    Z,
    /// Component `0..6` of the 6D rotation.
    Rot6d(usize),
    /// The whole 6D rotation (when no single component is to blame).
    Rotation,
    /// Gripper opening in `[0, 1]`.
    Grip,
}

impl fmt::Display for PoseField {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PoseField::U => f.write_str("u"),
            PoseField::V => f.write_str("v"),
            PoseField::Z => f.write_str("z"),
            PoseField::Rot6d(i) => write!(f, "rot6d[{i}]"),
            PoseField::Rotation => f.write_str("rotation"),
            PoseField::Grip => f.write_str("grip"),
        }
    }
}

/// What is wrong with one field of one pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PoseProblem {
    /// The value is NaN or infinite.
    NotFinite(f64),
    /// The grip is outside `[0, 1]`.
    GripOutOfRange(f64),
    /// The 6D rotation has no well-defined rotation (a zero or collinear row).
    DegenerateRotation,
    /// The pose lies on or behind the camera plane (camera-frame z <= 0).
    BehindCamera(f64),
}

impl fmt::Display for PoseProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PoseProblem::NotFinite(v) => write!(f, "value {v} is not finite"),
            PoseProblem::GripOutOfRange(v) => write!(f, "value {v} is outside [0, 1]"),
            PoseProblem::DegenerateRotation => {
                f.write_str("the 6D rotation is degenerate (a zero or collinear row)")
            }
            PoseProblem::BehindCamera(z) => write!(f, "depth {z} is not in front of the camera"),
        }
    }
}

/// Errors of `read-motion`. Every error about a motion names the pose and the field.
#[derive(Clone, Debug, Error, PartialEq)]
pub enum MotionError {
    /// One field of one pose is invalid.
    #[error("pose {index}, field {field}: {problem}")]
    InvalidPose {
        /// Index of the pose in its motion (0 for a lone pose).
        index: usize,
        /// The field at fault.
        field: PoseField,
        /// What is wrong with it.
        problem: PoseProblem,
    },
    /// A 6D rotation has a (near) zero first row, or a second row (near) parallel to it.
    #[error(
        "degenerate 6D rotation: |a1| = {first_norm:e}, |a2 - (b1.a2) b1| = {second_norm:e} (both must exceed {min:e})"
    )]
    DegenerateRotation {
        /// Norm of the first row.
        first_norm: f64,
        /// Norm of the second row's part orthogonal to the first.
        second_norm: f64,
        /// The smallest accepted norm.
        min: f64,
    },
    /// A flat array does not hold `horizon` poses of 10 numbers.
    #[error("flat motion has {len} values, expected {horizon} poses x 10 = {expected}")]
    FlatLength {
        /// Length of the array given.
        len: usize,
        /// Number of poses asked for.
        horizon: usize,
        /// `horizon * 10`.
        expected: usize,
    },
    /// Too few poses for the operation.
    #[error("{what} needs at least {min} poses, got {got}")]
    TooFewPoses {
        /// The operation.
        what: &'static str,
        /// Poses given.
        got: usize,
        /// Poses needed.
        min: usize,
    },
    /// Time stamps are not finite and strictly increasing.
    #[error("time stamp {index} ({time}) is not finite and greater than the previous one")]
    NonIncreasingTime {
        /// Index of the offending time stamp.
        index: usize,
        /// Its value.
        time: f64,
    },
    /// Time stamps and poses differ in number.
    #[error("{times} time stamps for {poses} poses")]
    TimeCount {
        /// Number of time stamps.
        times: usize,
        /// Number of poses.
        poses: usize,
    },
    /// A world point is on or behind the camera plane and cannot be projected.
    #[error("point ({x:.4}, {y:.4}, {z:.4}) in camera frame is not in front of the camera")]
    BehindCamera {
        /// Camera-frame x.
        x: f64,
        /// Camera-frame y.
        y: f64,
        /// Camera-frame z (<= 0 or not finite).
        z: f64,
    },
    /// Two motions that should have the same number of poses do not.
    #[error("motions have {left} and {right} poses")]
    HorizonMismatch {
        /// Poses of the first motion.
        left: usize,
        /// Poses of the second motion.
        right: usize,
    },
    /// Camera parameters that describe no pinhole camera.
    #[error("invalid camera: {0}")]
    InvalidCamera(String),
}

impl MotionError {
    pub(crate) fn pose(index: usize, field: PoseField, problem: PoseProblem) -> Self {
        MotionError::InvalidPose { index, field, problem }
    }
}
