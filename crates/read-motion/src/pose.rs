//! Single end-effector poses: in the camera/image frame ([`Pose`]) and in the world
//! frame ([`WorldPose`]).

use nalgebra::{Point3, Rotation3};
use serde::{Deserialize, Serialize};

use crate::{
    MotionError, PoseField, PoseProblem,
    rotation::{matrix_from_rot6d, rot6d_from_matrix},
};

/// Numbers per pose in a flat motion array: `u, v, z, r6 (6), g` (the order of
/// [`Pose::to_array`]); the parts sit at [`POSE_UV`], [`POSE_Z`], [`POSE_ROT6D`] and
/// [`POSE_GRIP`].
pub const POSE_DIM: usize = 10;
/// The normalised image coordinates `u, v` among a pose's [`POSE_DIM`] numbers.
pub const POSE_UV: std::ops::Range<usize> = 0..2;
/// The camera-frame depth `z` among a pose's numbers.
pub const POSE_Z: std::ops::Range<usize> = 2..3;
/// The 6D rotation among a pose's numbers.
pub const POSE_ROT6D: std::ops::Range<usize> = 3..9;
/// The grip among a pose's numbers.
pub const POSE_GRIP: std::ops::Range<usize> = 9..10;

/// Poses per motion in READ (times `i / 100`, `i = 0..=100`).
pub const DEFAULT_HORIZON: usize = 101;

/// Grip value of an open gripper. Grips below [`GRIP_THRESHOLD`] close the hand.
pub const GRIP_OPEN: f64 = 1.0;

/// Grip value of a closed gripper.
pub const GRIP_CLOSED: f64 = 0.0;

/// Grips below this value command a closed gripper.
pub const GRIP_THRESHOLD: f64 = 0.5;

/// An end-effector pose in the camera frame, as READ's networks see it.
///
/// `u, v` are image coordinates normalised to `[-1, 1]` with align-corners
/// (`u = u_px / (W - 1) * 2 - 1`), `z` is the camera-frame depth in metres, `rot6d` the
/// camera-frame orientation (first two rows of the rotation matrix), `grip` in `[0, 1]`
/// (1 = open).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Normalised horizontal image coordinate.
    pub u: f64,
    /// Normalised vertical image coordinate.
    pub v: f64,
    /// Camera-frame depth in metres.
    pub z: f64,
    /// Camera-frame orientation, 6D (pytorch3d convention).
    pub rot6d: [f64; 6],
    /// Gripper opening in `[0, 1]`; 1 is open.
    pub grip: f64,
}

impl Pose {
    /// The pose as 10 numbers, in the order of a flat motion array.
    pub fn to_array(&self) -> [f64; POSE_DIM] {
        let r = self.rot6d;
        [self.u, self.v, self.z, r[0], r[1], r[2], r[3], r[4], r[5], self.grip]
    }

    /// A pose from 10 numbers in flat-array order, without validation.
    pub fn from_array(a: &[f64; POSE_DIM]) -> Self {
        Pose { u: a[0], v: a[1], z: a[2], rot6d: [a[3], a[4], a[5], a[6], a[7], a[8]], grip: a[9] }
    }

    /// The camera-frame rotation this pose's 6D vector stands for.
    pub fn rotation(&self) -> Result<Rotation3<f64>, MotionError> {
        matrix_from_rot6d(&self.rot6d)
    }

    /// Checks the pose: every number finite, grip in `[0, 1]`, a non-degenerate rotation
    /// and a positive depth. `index` names the pose in the error.
    pub fn validate(&self, index: usize) -> Result<(), MotionError> {
        let fields = [(PoseField::U, self.u), (PoseField::V, self.v), (PoseField::Z, self.z)]
            .into_iter()
            .chain(self.rot6d.iter().enumerate().map(|(i, &x)| (PoseField::Rot6d(i), x)))
            .chain([(PoseField::Grip, self.grip)]);
        for (field, value) in fields {
            if !value.is_finite() {
                return Err(MotionError::pose(index, field, PoseProblem::NotFinite(value)));
            }
        }
        if !(0.0..=1.0).contains(&self.grip) {
            return Err(MotionError::pose(
                index,
                PoseField::Grip,
                PoseProblem::GripOutOfRange(self.grip),
            ));
        }
        if self.z <= 0.0 {
            return Err(MotionError::pose(index, PoseField::Z, PoseProblem::BehindCamera(self.z)));
        }
        if self.rotation().is_err() {
            return Err(MotionError::pose(
                index,
                PoseField::Rotation,
                PoseProblem::DegenerateRotation,
            ));
        }
        Ok(())
    }
}

/// An end-effector pose in the world frame: the tool centre point, its orientation and
/// the grip.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WorldPose {
    /// Tool centre point in metres.
    pub position: Point3<f64>,
    /// Orientation of the tool frame in the world.
    pub rotation: Rotation3<f64>,
    /// Gripper opening in `[0, 1]`; 1 is open.
    pub grip: f64,
}

impl WorldPose {
    /// A world pose from its parts.
    pub fn new(position: Point3<f64>, rotation: Rotation3<f64>, grip: f64) -> Self {
        WorldPose { position, rotation, grip }
    }

    /// The pose as 10 numbers: world position, world 6D rotation, grip.
    pub fn to_array(&self) -> [f64; POSE_DIM] {
        let p = self.position;
        let r = rot6d_from_matrix(&self.rotation);
        [p.x, p.y, p.z, r[0], r[1], r[2], r[3], r[4], r[5], self.grip]
    }

    /// A world pose from 10 numbers (position, 6D rotation, grip), checking every field.
    pub fn from_array(a: &[f64; POSE_DIM], index: usize) -> Result<Self, MotionError> {
        let fields = [PoseField::U, PoseField::V, PoseField::Z]
            .into_iter()
            .chain((0..6).map(PoseField::Rot6d))
            .chain([PoseField::Grip]);
        for (field, &value) in fields.zip(a) {
            if !value.is_finite() {
                return Err(MotionError::pose(index, field, PoseProblem::NotFinite(value)));
            }
        }
        if !(0.0..=1.0).contains(&a[9]) {
            return Err(MotionError::pose(
                index,
                PoseField::Grip,
                PoseProblem::GripOutOfRange(a[9]),
            ));
        }
        let rotation = matrix_from_rot6d(&[a[3], a[4], a[5], a[6], a[7], a[8]]).map_err(|_| {
            MotionError::pose(index, PoseField::Rotation, PoseProblem::DegenerateRotation)
        })?;
        Ok(WorldPose { position: Point3::new(a[0], a[1], a[2]), rotation, grip: a[9] })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn good_pose() -> Pose {
        Pose { u: 0.1, v: -0.2, z: 1.0, rot6d: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0], grip: 1.0 }
    }

    #[test]
    fn array_order_is_u_v_z_rot6d_grip() {
        let p = Pose { u: 1.0, v: 2.0, z: 3.0, rot6d: [4.0, 5.0, 6.0, 7.0, 8.0, 9.0], grip: 10.0 };
        assert_eq!(p.to_array(), [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0]);
        assert_eq!(Pose::from_array(&p.to_array()), p);
    }

    #[test]
    fn validation_names_field_and_problem() {
        let mut p = good_pose();
        p.grip = 1.5;
        assert_eq!(
            p.validate(7),
            Err(MotionError::pose(7, PoseField::Grip, PoseProblem::GripOutOfRange(1.5)))
        );
        let mut p = good_pose();
        p.rot6d[4] = f64::NAN;
        assert!(matches!(
            p.validate(3),
            Err(MotionError::InvalidPose { index: 3, field: PoseField::Rot6d(4), .. })
        ));
        let mut p = good_pose();
        p.z = -0.1;
        assert!(matches!(
            p.validate(0),
            Err(MotionError::InvalidPose {
                field: PoseField::Z,
                problem: PoseProblem::BehindCamera(_),
                ..
            })
        ));
        let mut p = good_pose();
        p.rot6d = [1.0, 0.0, 0.0, 1.0, 0.0, 0.0];
        assert!(matches!(
            p.validate(0),
            Err(MotionError::InvalidPose { field: PoseField::Rotation, .. })
        ));
        assert_eq!(good_pose().validate(0), Ok(()));
        let message = MotionError::pose(7, PoseField::Grip, PoseProblem::GripOutOfRange(1.5));
        assert_eq!(message.to_string(), "pose 7, field grip: value 1.5 is outside [0, 1]");
    }

    #[test]
    fn world_pose_round_trips_through_its_array() {
        let r = Rotation3::from_euler_angles(0.3, -0.4, 1.2);
        let w = WorldPose::new(Point3::new(0.5, -0.1, 0.3), r, 0.25);
        let back = WorldPose::from_array(&w.to_array(), 0).unwrap();
        approx::assert_relative_eq!(back.position, w.position, epsilon = 1e-12);
        approx::assert_relative_eq!(back.rotation, w.rotation, epsilon = 1e-12);
    }
}
