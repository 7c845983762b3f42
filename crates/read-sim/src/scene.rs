//! Scenes: the table, the objects on it (shape, pose, colour, dynamics, grasp region) and
//! the fixed camera and robot start.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d::math::{Pose, Vec3};
use parry3d::shape::SharedShape;
use read_motion::Camera;
use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::robot::{Joints, READY};
use crate::task::{Task, TaskGoal};

/// A primitive shape, in its part's local frame (cylinders and capsules along local z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Shape {
    /// An axis-aligned box given by its half extents (metres).
    Cuboid {
        /// Half extents along local x, y, z.
        half_extents: [f64; 3],
    },
    /// A sphere.
    Sphere {
        /// Radius (metres).
        radius: f64,
    },
    /// A cylinder along local z.
    Cylinder {
        /// Half of its height (metres).
        half_height: f64,
        /// Radius (metres).
        radius: f64,
    },
}

impl Shape {
    /// The parry shape and the extra local rotation that maps parry's y-axis cylinders onto
    /// our z-axis convention.
    pub fn to_parry(&self) -> (SharedShape, Isometry3<f64>) {
        match *self {
            Shape::Cuboid { half_extents: h } => {
                (SharedShape::cuboid(h[0] as f32, h[1] as f32, h[2] as f32), Isometry3::identity())
            }
            Shape::Sphere { radius } => (SharedShape::ball(radius as f32), Isometry3::identity()),
            Shape::Cylinder { half_height, radius } => (
                SharedShape::cylinder(half_height as f32, radius as f32),
                Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(
                        &Vector3::x_axis(),
                        std::f64::consts::FRAC_PI_2,
                    ),
                ),
            ),
        }
    }
}

/// One rigid piece of an object: a shape at a local pose with a colour.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Part {
    /// The shape.
    pub shape: Shape,
    /// Object-from-part transform.
    pub local: Isometry3<f64>,
    /// Linear RGB albedo in [0, 1].
    pub colour: [f32; 3],
}

/// How an object moves.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Dynamics {
    /// Fixed in the world; the arm touching it is a collision (walls, bins, cabinets).
    Static,
    /// Drawn and tested for success, but without physics (floating targets).
    Marker,
    /// A free rigid body with friction that the arm can push and grasp.
    Dynamic {
        /// Mass (kg).
        mass: f64,
        /// Coulomb friction coefficient.
        friction: f64,
    },
    /// A body on a prismatic joint to the world (drawers, button caps): it slides along
    /// `axis` (world frame, unit) between `lower` and `upper` metres from where it starts,
    /// with viscous damping, and a spring pulling it back to 0 when `stiffness` > 0.
    Prismatic {
        /// Sliding direction, world frame.
        axis: [f64; 3],
        /// Lower travel limit (metres).
        lower: f64,
        /// Upper travel limit (metres).
        upper: f64,
        /// Mass (kg).
        mass: f64,
        /// Viscous damping of the joint (N s / m).
        damping: f64,
        /// Spring stiffness towards the start position (N / m); 0 for none.
        stiffness: f64,
    },
    /// A body on a revolute joint to the world (box lids, tap levers): it turns about the
    /// line through `hinge` along `axis` (world frame; positive angles by the right-hand
    /// rule) between `lower` and `upper` radians from where it starts, with viscous
    /// damping, and a spring pulling it back to 0 when `stiffness` > 0.
    Revolute {
        /// A point on the joint axis, world frame.
        hinge: [f64; 3],
        /// The joint axis, world frame.
        axis: [f64; 3],
        /// Lower angle limit (radians).
        lower: f64,
        /// Upper angle limit (radians).
        upper: f64,
        /// Mass (kg).
        mass: f64,
        /// Viscous damping of the joint (N m s / rad).
        damping: f64,
        /// Spring stiffness towards the start angle (N m / rad); 0 for none.
        stiffness: f64,
    },
}

impl Dynamics {
    /// Whether the object moves on a joint to the world (prismatic or revolute).
    pub fn is_articulated(&self) -> bool {
        matches!(self, Dynamics::Prismatic { .. } | Dynamics::Revolute { .. })
    }
}

/// Where an object can be grasped: a box in the object's frame that must contain the TCP
/// when the gripper closes, the finger opening that holds it, and, for objects that only
/// fit between the fingers one way (a bar, a lever), the direction the fingers must close
/// along.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GraspRegion {
    /// Object-from-region transform.
    pub local: Isometry3<f64>,
    /// Half extents of the region box (metres).
    pub half_extents: [f64; 3],
    /// Finger opening while holding the object (metres).
    pub width: f64,
    /// The direction (region frame, either sign) the fingers must close along, within
    /// [`GRASP_AXIS_TOLERANCE`]; `None` when any direction holds the object.
    #[serde(default)]
    pub closing_axis: Option<[f64; 3]>,
}

/// How far (radians) the fingers' closing direction may be from a grasp region's closing
/// axis: beyond it the fingers close on the bar's ends or across its length and miss.
pub const GRASP_AXIS_TOLERANCE: f64 = 0.35;

impl GraspRegion {
    /// Whether a world point lies in the region of an object at `object_pose`.
    pub fn contains(&self, object_pose: &Isometry3<f64>, point: &Point3<f64>) -> bool {
        let p = (object_pose * self.local).inverse_transform_point(point);
        (0..3).all(|i| p[i].abs() <= self.half_extents[i])
    }

    /// Whether fingers closing along the world direction `closing` can hold the object at
    /// `object_pose` (always, for regions without a closing axis).
    pub fn accepts_closing(&self, object_pose: &Isometry3<f64>, closing: &Vector3<f64>) -> bool {
        let Some(axis) = self.closing_axis else { return true };
        let world = (object_pose * self.local).rotation * Vector3::from(axis);
        let cos = world.normalize().dot(&closing.normalize()).abs();
        cos >= GRASP_AXIS_TOLERANCE.cos()
    }
}

/// An object of a scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneObject {
    /// A short name ("target", "wall", "drawer", ...), used in outcomes.
    pub name: String,
    /// World-from-object at the start of the episode.
    pub pose: Isometry3<f64>,
    /// The rigid parts.
    pub parts: Vec<Part>,
    /// How it moves.
    pub dynamics: Dynamics,
    /// Where it can be grasped, if it can.
    pub grasp: Option<GraspRegion>,
}

/// World-frame parry shapes of an object at a pose: (shape, world pose, colour).
pub fn world_parts(
    object_pose: &Isometry3<f64>,
    parts: &[Part],
) -> Vec<(SharedShape, Isometry3<f64>, [f32; 3])> {
    parts
        .iter()
        .map(|p| {
            let (shape, fix) = p.shape.to_parry();
            (shape, object_pose * p.local * fix, p.colour)
        })
        .collect()
}

/// Converts an f64 nalgebra isometry to parry's f32 pose.
pub fn to_parry_pose(iso: &Isometry3<f64>) -> Pose {
    let t = iso.translation.vector;
    let q = iso.rotation.coords;
    Pose::from_parts(
        Vec3::new(t.x as f32, t.y as f32, t.z as f32),
        parry3d::math::Rotation::from_xyzw(q.x as f32, q.y as f32, q.z as f32, q.w as f32)
            .normalize(),
    )
}

/// Converts parry's f32 pose back to an f64 nalgebra isometry.
pub fn from_parry_pose(pose: &Pose) -> Isometry3<f64> {
    let t = pose.translation;
    let q = pose.rotation;
    Isometry3::from_parts(
        Translation3::new(t.x as f64, t.y as f64, t.z as f64),
        UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            q.w as f64, q.x as f64, q.y as f64, q.z as f64,
        )),
    )
}

/// Half extents of the table top (its top face is z = 0).
pub const TABLE_HALF_EXTENTS: [f64; 3] = [0.8, 0.8, 0.025];
/// Centre of the table top.
pub const TABLE_CENTRE: [f64; 3] = [0.35, 0.0, -0.025];
/// The table's colour (light wood).
pub const TABLE_COLOUR: [f32; 3] = [0.72, 0.6, 0.45];

/// A complete episode scene: the task, its seed, the objects, the fixed camera and the
/// robot's start posture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// The task this scene was sampled for.
    pub task: Task,
    /// The seed it was sampled from.
    pub seed: u64,
    /// The objects, excluding the table (which is implicit: top at z = 0).
    pub objects: Vec<SceneObject>,
    /// The task's success goal, referring to objects by index.
    pub goal: TaskGoal,
    /// The fixed camera (see [`front_camera`]).
    pub camera: Camera,
    /// The robot's start joint configuration.
    pub start_joints: Joints,
}

impl Scene {
    /// Builds a scene for `task` from `seed` at the given square image resolution.
    ///
    /// # Errors
    /// A resolution the camera rejects (zero).
    pub fn sample(task: Task, seed: u64, resolution: u32) -> Result<Scene, SimError> {
        let camera = front_camera(resolution)?;
        let (objects, goal) = task.sample_objects(seed);
        Ok(Scene { task, seed, objects, goal, camera, start_joints: READY })
    }

    /// The index of the object called `name`.
    pub fn object_index(&self, name: &str) -> Option<usize> {
        self.objects.iter().position(|o| o.name == name)
    }

    /// A one-line human description of the scene (used in dataset manifests).
    pub fn describe(&self) -> String {
        let mut s = format!("{} seed {}:", self.task.name(), self.seed);
        for o in &self.objects {
            let t = o.pose.translation.vector;
            s.push_str(&format!(" {} at ({:.3}, {:.3}, {:.3});", o.name, t.x, t.y, t.z));
        }
        s
    }
}

/// The camera position of the "front" camera: opposite the robot and above it.
pub const FRONT_CAMERA_EYE: [f64; 3] = [1.5, 0.0, 0.9];
/// The point the front camera looks at.
pub const FRONT_CAMERA_TARGET: [f64; 3] = [0.35, 0.0, 0.3];
/// Vertical field of view of the front camera (degrees).
pub const FRONT_CAMERA_FOV_DEG: f64 = 50.0;

/// The fixed "front" camera at a square resolution.
///
/// # Errors
/// A zero resolution.
pub fn front_camera(resolution: u32) -> Result<Camera, SimError> {
    if resolution == 0 {
        return Err(SimError::InvalidConfig {
            field: "resolution",
            reason: "must be positive".into(),
        });
    }
    Ok(Camera::look_at(
        Point3::from(FRONT_CAMERA_EYE),
        Point3::from(FRONT_CAMERA_TARGET),
        Vector3::z(),
        FRONT_CAMERA_FOV_DEG,
        resolution,
        resolution,
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn parry_pose_round_trips() {
        let iso = Isometry3::from_parts(
            Translation3::new(0.1, -0.2, 0.3),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1),
        );
        let back = from_parry_pose(&to_parry_pose(&iso));
        assert!((back.translation.vector - iso.translation.vector).norm() < 1e-6);
        assert!(back.rotation.angle_to(&iso.rotation) < 1e-6);
    }

    #[test]
    fn grasp_region_contains_its_centre_only() {
        let region = GraspRegion {
            local: Isometry3::translation(0.0, 0.0, 0.05),
            half_extents: [0.01, 0.02, 0.03],
            width: 0.04,
            closing_axis: None,
        };
        let pose = Isometry3::translation(1.0, 0.0, 0.0);
        assert!(region.contains(&pose, &Point3::new(1.0, 0.0, 0.05)));
        assert!(region.contains(&pose, &Point3::new(1.009, 0.019, 0.079)));
        assert!(!region.contains(&pose, &Point3::new(1.0, 0.0, 0.0)));
        assert!(!region.contains(&pose, &Point3::new(1.02, 0.0, 0.05)));
    }

    #[test]
    fn cylinder_is_along_local_z() {
        let (shape, fix) = Shape::Cylinder { half_height: 0.1, radius: 0.02 }.to_parry();
        let aabb = shape.compute_aabb(&to_parry_pose(&fix));
        assert_relative_eq!(aabb.maxs.z, 0.1, epsilon = 1e-6);
        assert_relative_eq!(aabb.maxs.x, 0.02, epsilon = 1e-6);
    }

    #[test]
    fn zero_resolution_is_rejected() {
        assert!(front_camera(0).is_err());
        assert!(front_camera(64).is_ok());
    }
}
