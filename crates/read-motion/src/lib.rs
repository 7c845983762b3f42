//! Robot end-effector motions as READ sees them.
//!
//! READ plans a motion from one RGB-D image. A motion is `S` poses (101 by default, at
//! times `i / 100`) of the robot's end effector, each pose ten numbers in the camera's
//! image frame: the normalised image coordinates `u, v` of the tool centre point, its
//! camera-frame depth `z`, its orientation as a 6D rotation and the grip. Describing the
//! motion where the image is lets a network read image features exactly along the
//! motion's path (READ's spatially-aligned temporal encoding).
//!
//! This crate holds that representation and the geometry around it, with no tensors and
//! no simulator:
//!
//! - [`rotation`]: 6D rotation <-> rotation matrix (pytorch3d convention: the first two
//!   rows) and the geodesic angle, with degenerate input an error, never a NaN;
//! - [`Pose`], [`WorldPose`], [`Motion`], [`WorldMotion`]: the two frames, the flat
//!   `[S, 10]` array form, and validation whose errors name the pose and the field;
//! - [`Camera`]: a pinhole camera mapping world points to `(u, v, z)` and back;
//! - [`resample`]: any demonstration of two or more keyframes to `S` poses at uniform
//!   times (cubic spline, slerp, linear grip);
//! - [`distance`]: the motion distance READ's training retrieval uses.
//!
//! ```
//! use nalgebra::{Point3, Rotation3, Vector3};
//! use read_motion::{Camera, WorldPose, WorldMotion, resample::resample_uniform};
//!
//! let camera = Camera::look_at(
//!     Point3::new(1.3, 0.0, 0.8), // eye
//!     Point3::new(0.45, 0.0, 0.1), // target
//!     Vector3::z(),               // up
//!     45.0,                       // vertical field of view, degrees
//!     128,
//!     128,
//! )?;
//! // A demonstration of three keyframes: start open, descend, close the gripper.
//! let down = Rotation3::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
//! let keyframes = [
//!     WorldPose::new(Point3::new(0.3, 0.0, 0.5), down, 1.0),
//!     WorldPose::new(Point3::new(0.5, 0.1, 0.2), down, 1.0),
//!     WorldPose::new(Point3::new(0.5, 0.1, 0.05), down, 0.0),
//! ];
//! let world = WorldMotion::new(resample_uniform(&keyframes, read_motion::DEFAULT_HORIZON)?);
//! let motion = world.to_camera(&camera)?;
//! motion.validate()?;
//! let flat = motion.to_flat(); // what the networks and the dataset store
//! assert_eq!(flat.len(), 101 * 10);
//! // Back to the world frame: the last pose is where the demonstration ended.
//! let back = motion.to_world(&camera)?;
//! assert!((back.poses()[100].position - keyframes[2].position).norm() < 1e-9);
//! # Ok::<(), read_motion::MotionError>(())
//! ```
#![deny(missing_docs)]

mod camera;
pub mod distance;
mod error;
mod motion;
mod pose;
pub mod resample;
pub mod rotation;

pub use camera::{Camera, Intrinsics};
pub use error::{MotionError, PoseField, PoseProblem};
pub use motion::{Motion, WorldMotion};
pub use pose::{
    DEFAULT_HORIZON, GRIP_CLOSED, GRIP_OPEN, GRIP_THRESHOLD, POSE_DIM, POSE_GRIP, POSE_ROT6D,
    POSE_UV, POSE_Z, Pose, WorldPose,
};

/// The nalgebra this crate's API takes and returns (positions, rotations, the camera
/// pose), re-exported so a user's types are the same version as this crate's.
pub use nalgebra;
pub use nalgebra::{Isometry3, Point3, Rotation3, Vector3};
