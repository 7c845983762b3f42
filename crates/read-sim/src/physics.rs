//! The rapier3d world of an episode: the table, static obstacles, dynamic and articulated
//! objects, the arm as kinematic bodies, and grasping by fixed joints.

use nalgebra::{Isometry3, Vector3};
use parry3d::query::intersection_test;
use parry3d::shape::SharedShape;
use rapier3d::prelude::{
    ActiveCollisionTypes, ColliderBuilder, ColliderHandle, FixedJointBuilder, Group,
    ImpulseJointHandle, InteractionGroups, InteractionTestMode, MotorModel, PhysicsWorld,
    PrismaticJointBuilder, RevoluteJointBuilder, RigidBodyBuilder, RigidBodyHandle,
};

use crate::robot::{ArmGeometry, ArmPart, Joints, LinkFrames, Panda};
use crate::scene::{
    Dynamics, Scene, SceneObject, Shape, TABLE_CENTRE, TABLE_HALF_EXTENTS, from_parry_pose,
    to_parry_pose, world_parts,
};
use crate::task::WorldState;

const GROUP_STATIC: Group = Group::GROUP_1;
const GROUP_DYNAMIC: Group = Group::GROUP_2;
const GROUP_ARTICULATED: Group = Group::GROUP_3;
const GROUP_ARM: Group = Group::GROUP_4;

fn groups(member: Group, filter: Group) -> InteractionGroups {
    InteractionGroups::new(member, filter, InteractionTestMode::And)
}

fn v3(v: &Vector3<f64>) -> rapier3d::math::Vector {
    rapier3d::math::Vector::new(v.x as f32, v.y as f32, v.z as f32)
}

/// Friction of static obstacles (walls, bins, boards, hole blocks).
const STATIC_FRICTION: f32 = 0.6;
/// Friction of articulated parts (drawers, lids, levers).
const ARTICULATED_FRICTION: f32 = 0.5;

/// How close (metres) two shapes come before the solver adds a speculative contact
/// between them. Rapier's default (2 cm) is wider than insert_peg's 2 mm clearance: its
/// speculative contacts with the hole's rim hold a centred peg on top of the hole. Half the
/// clearance lets it in; dynamic bodies keep CCD against tunnelling.
pub const CONTACT_PREDICTION: f64 = 0.001;

/// How deep (metres) the arm may overlap a part on a joint before it counts as a collision
/// with it (see [`Simulation::press_contact`]); the experts' pushes, presses and pulls stay
/// under 1.5 mm.
pub const PRESS_LIMIT: f64 = 0.005;

/// The settle rule: an object counts as at rest when its centre moves slower than this
/// (m/s) ...
pub const REST_LINEAR_SPEED: f64 = 0.02;
/// ... and it turns slower than this (rad/s).
pub const REST_ANGULAR_SPEED: f64 = 0.3;

/// The joint of an articulated object, as the success conditions read it.
#[derive(Debug, Clone, Copy)]
enum JointKind {
    /// Travel along a world axis.
    Prismatic { axis: Vector3<f64> },
    /// Rotation about an axis fixed in the object's frame.
    Revolute { local_axis: Vector3<f64> },
}

/// Colliders for every part of an object on `body`, the mass (if given) shared equally.
fn insert_part_colliders(
    world: &mut PhysicsWorld,
    body: RigidBodyHandle,
    object: &SceneObject,
    mass: Option<f64>,
    friction: f32,
    interaction: InteractionGroups,
) {
    let per_part = mass.map(|m| m / object.parts.len() as f64);
    for part in &object.parts {
        let (shape, fix) = part.shape.to_parry();
        let mut collider = ColliderBuilder::new(shape)
            .position(to_parry_pose(&(part.local * fix)))
            .friction(friction)
            .collision_groups(interaction);
        if let Some(m) = per_part {
            collider = collider.mass(m as f32);
        }
        world.insert_collider(collider, Some(body));
    }
}

/// The moving body of a prismatic or revolute object. Its joint's spring and damper carry
/// the load (a part-1 decision kept: gravity would only sag a button's spring), and it
/// touches the arm and free objects but not the static furniture it is mounted in.
fn insert_articulated_body(
    world: &mut PhysicsWorld,
    object: &SceneObject,
    mass: f64,
) -> RigidBodyHandle {
    let pose = to_parry_pose(&object.pose);
    let body = world
        .insert_body(RigidBodyBuilder::dynamic().pose(pose).can_sleep(false).gravity_scale(0.0));
    insert_part_colliders(
        world,
        body,
        object,
        Some(mass),
        ARTICULATED_FRICTION,
        groups(GROUP_ARTICULATED, GROUP_DYNAMIC | GROUP_ARM),
    );
    body
}

/// What the arm touched: which part and which obstacle.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Contact {
    /// The arm part.
    pub part: &'static str,
    /// The obstacle's name ("table" or a scene object's name).
    pub obstacle: String,
}

/// A static obstacle for the arm-collision test.
struct Obstacle {
    shape: SharedShape,
    pose: parry3d::math::Pose,
    /// `None` for the table, else the scene object index.
    object: Option<usize>,
}

/// The physics of one episode.
pub struct Simulation {
    world: PhysicsWorld,
    names: Vec<String>,
    object_bodies: Vec<Option<RigidBodyHandle>>,
    joints: Vec<Option<JointKind>>,
    grasp_regions: Vec<Option<crate::scene::GraspRegion>>,
    start_poses: Vec<Isometry3<f64>>,
    link_bodies: Vec<RigidBodyHandle>,
    hand_body: RigidBodyHandle,
    finger_colliders: [ColliderHandle; 2],
    obstacles: Vec<Obstacle>,
    /// Every object's parts as (shape, object-from-shape), for overlap tests.
    parts: Vec<Vec<(SharedShape, Isometry3<f64>)>>,
    geometry: ArmGeometry,
    grasp: Option<Grasp>,
    /// Set when a held object slipped out; the fingers hold nothing until they open again.
    slipped: bool,
}

/// A held object: its fixed joint to the hand and where it sat in the hand when grasped.
struct Grasp {
    object: usize,
    joint: ImpulseJointHandle,
    hand_from_object: Isometry3<f64>,
}

/// The grip's limit: a held object pulled this far (metres) from where it sat in the hand
/// ...
pub const SLIP_DISTANCE: f64 = 0.01;
/// ... or turned this much (radians) slips out of the fingers. A part jammed against a
/// wall, a lever or drawer dragged off its joint's path, lose the grasp rather than pass
/// through what blocks them.
pub const SLIP_ANGLE: f64 = 0.3;

impl Simulation {
    /// Builds the world of a scene with the arm at `joints` and the gripper at `opening`,
    /// stepping with time step `dt` (seconds).
    pub fn new(scene: &Scene, joints: &Joints, opening: f64, dt: f64) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = rapier3d::math::Vector::new(0.0, 0.0, -9.81);
        world.integration_parameters.dt = dt as f32;
        world.integration_parameters.normalized_prediction_distance = CONTACT_PREDICTION as f32;
        let mut obstacles = Vec::new();

        let table_pose = Isometry3::translation(TABLE_CENTRE[0], TABLE_CENTRE[1], TABLE_CENTRE[2]);
        let (table_shape, _) = Shape::Cuboid { half_extents: TABLE_HALF_EXTENTS }.to_parry();
        let table = world.insert_body(RigidBodyBuilder::fixed().pose(to_parry_pose(&table_pose)));
        world.insert_collider(
            ColliderBuilder::new(table_shape.clone())
                .friction(0.8)
                .collision_groups(groups(GROUP_STATIC, GROUP_DYNAMIC)),
            Some(table),
        );
        obstacles.push(Obstacle {
            shape: table_shape,
            pose: to_parry_pose(&table_pose),
            object: None,
        });

        let mut object_bodies = Vec::new();
        let mut object_joints = Vec::new();
        for (index, object) in scene.objects.iter().enumerate() {
            let pose = to_parry_pose(&object.pose);
            let mut joint_kind = None;
            let body = match object.dynamics {
                Dynamics::Marker => None,
                Dynamics::Static => {
                    let body = world.insert_body(RigidBodyBuilder::fixed().pose(pose));
                    insert_part_colliders(
                        &mut world,
                        body,
                        object,
                        None,
                        STATIC_FRICTION,
                        groups(GROUP_STATIC, GROUP_DYNAMIC),
                    );
                    for (shape, world_pose, _) in world_parts(&object.pose, &object.parts) {
                        obstacles.push(Obstacle {
                            shape,
                            pose: to_parry_pose(&world_pose),
                            object: Some(index),
                        });
                    }
                    Some(body)
                }
                Dynamics::Dynamic { mass, friction } => {
                    // Pushable: never asleep, or the kinematic arm would tunnel through it.
                    let body = world.insert_body(
                        RigidBodyBuilder::dynamic().pose(pose).can_sleep(false).ccd_enabled(true),
                    );
                    insert_part_colliders(
                        &mut world,
                        body,
                        object,
                        Some(mass),
                        friction as f32,
                        groups(GROUP_DYNAMIC, Group::ALL),
                    );
                    Some(body)
                }
                Dynamics::Prismatic { axis, lower, upper, mass, damping, stiffness } => {
                    let axis_world = Vector3::from(axis).normalize();
                    joint_kind = Some(JointKind::Prismatic { axis: axis_world });
                    let body = insert_articulated_body(&mut world, object, mass);
                    // The anchor sits where the object starts, with the same orientation, so
                    // both joint frames coincide at travel 0.
                    let anchor = world.insert_body(RigidBodyBuilder::fixed().pose(pose));
                    let local_axis = object.pose.rotation.inverse() * axis_world;
                    let joint = PrismaticJointBuilder::new(v3(&local_axis))
                        .limits([lower as f32, upper as f32])
                        .motor_model(MotorModel::ForceBased)
                        .motor_position(0.0, stiffness as f32, damping as f32)
                        .contacts_enabled(false);
                    world.impulse_joints.insert(anchor, body, joint, true);
                    Some(body)
                }
                Dynamics::Revolute { hinge, axis, lower, upper, mass, damping, stiffness } => {
                    let local_axis = object.pose.rotation.inverse() * Vector3::from(axis);
                    let local_axis = local_axis.normalize();
                    joint_kind = Some(JointKind::Revolute { local_axis });
                    let body = insert_articulated_body(&mut world, object, mass);
                    // As for prismatic joints: an anchor at the object's start pose, the hinge
                    // point expressed in that shared frame, so the angle is 0 at the start.
                    let anchor = world.insert_body(RigidBodyBuilder::fixed().pose(pose));
                    let local_hinge = object
                        .pose
                        .inverse_transform_point(&nalgebra::Point3::from(Vector3::from(hinge)));
                    let joint = RevoluteJointBuilder::new(v3(&local_axis))
                        .local_anchor1(v3(&local_hinge.coords))
                        .local_anchor2(v3(&local_hinge.coords))
                        .limits([lower as f32, upper as f32])
                        .motor_model(MotorModel::ForceBased)
                        .motor_position(0.0, stiffness as f32, damping as f32)
                        .contacts_enabled(false);
                    world.impulse_joints.insert(anchor, body, joint, true);
                    Some(body)
                }
            };
            object_bodies.push(body);
            object_joints.push(joint_kind);
        }

        let geometry = ArmGeometry::new();
        let frames = Panda.forward(joints);
        let poses = ArmGeometry::world_poses(&frames, opening);
        let arm_groups = groups(GROUP_ARM, GROUP_DYNAMIC | GROUP_ARTICULATED);
        let mut link_bodies = Vec::new();
        let mut hand_parts = Vec::new();
        for ((part, shape), pose) in geometry.shapes.iter().zip(&poses) {
            match part {
                ArmPart::Link(_) => {
                    let body = world.insert_body(
                        RigidBodyBuilder::kinematic_position_based().pose(to_parry_pose(pose)),
                    );
                    world.insert_collider(
                        ColliderBuilder::new(shape.clone())
                            .friction(0.8)
                            .collision_groups(arm_groups)
                            .active_collision_types(ActiveCollisionTypes::default()),
                        Some(body),
                    );
                    link_bodies.push(body);
                }
                _ => hand_parts.push(shape.clone()),
            }
        }
        let hand_body = world.insert_body(
            RigidBodyBuilder::kinematic_position_based().pose(to_parry_pose(&frames.hand)),
        );
        let local = ArmGeometry::hand_local_poses(opening);
        let mut handles = Vec::new();
        for (shape, local) in hand_parts.into_iter().zip(local) {
            handles.push(
                world.insert_collider(
                    ColliderBuilder::new(shape)
                        .position(to_parry_pose(&local))
                        .friction(1.0)
                        .collision_groups(arm_groups),
                    Some(hand_body),
                ),
            );
        }
        let finger_colliders = [handles[1], handles[2]];

        Simulation {
            world,
            names: scene.objects.iter().map(|o| o.name.clone()).collect(),
            object_bodies,
            joints: object_joints,
            grasp_regions: scene.objects.iter().map(|o| o.grasp).collect(),
            start_poses: scene.objects.iter().map(|o| o.pose).collect(),
            link_bodies,
            hand_body,
            finger_colliders,
            obstacles,
            parts: scene
                .objects
                .iter()
                .map(|o| world_parts(&Isometry3::identity(), &o.parts))
                .map(|parts| parts.into_iter().map(|(shape, local, _)| (shape, local)).collect())
                .collect(),
            geometry,
            grasp: None,
            slipped: false,
        }
    }

    /// Moves the arm's kinematic bodies to a configuration (reached at the end of the next
    /// step) and the fingers to an opening.
    pub fn set_arm(&mut self, frames: &LinkFrames, opening: f64) {
        let poses = ArmGeometry::world_poses(frames, opening);
        for (body, pose) in self.link_bodies.iter().zip(&poses) {
            if let Some(b) = self.world.bodies.get_mut(*body) {
                b.set_next_kinematic_position(to_parry_pose(pose));
            }
        }
        if let Some(b) = self.world.bodies.get_mut(self.hand_body) {
            b.set_next_kinematic_position(to_parry_pose(&frames.hand));
        }
        let local = ArmGeometry::hand_local_poses(opening);
        for (i, handle) in self.finger_colliders.iter().enumerate() {
            if let Some(c) = self.world.colliders.get_mut(*handle) {
                c.set_position_wrt_parent(to_parry_pose(&local[i + 1]));
            }
        }
    }

    /// Advances the world by one time step; a held object pulled out of place by more
    /// than the grip's limit ([`SLIP_DISTANCE`], [`SLIP_ANGLE`]) slips out of the fingers.
    pub fn step(&mut self) {
        self.world.step();
        let Some(grasp) = &self.grasp else { return };
        let Some(hand) = self.world.bodies.get(self.hand_body) else { return };
        let hand_from_object =
            from_parry_pose(hand.position()).inverse() * self.object_pose(grasp.object);
        let error = grasp.hand_from_object.inverse() * hand_from_object;
        if error.translation.vector.norm() > SLIP_DISTANCE || error.rotation.angle() > SLIP_ANGLE {
            self.detach();
            self.slipped = true;
        }
    }

    /// Whether the last held object slipped out since the fingers last opened.
    pub fn slipped(&self) -> bool {
        self.slipped
    }

    fn detach(&mut self) {
        if let Some(grasp) = self.grasp.take() {
            self.world.impulse_joints.remove(grasp.joint, true);
        }
    }

    /// The current world pose of object `index` (its start pose for markers).
    pub fn object_pose(&self, index: usize) -> Isometry3<f64> {
        match self.object_bodies[index].and_then(|h| self.world.bodies.get(h)) {
            Some(body) => from_parry_pose(body.position()),
            None => self.start_poses[index],
        }
    }

    /// The object held by the gripper, if any.
    pub fn grasped(&self) -> Option<usize> {
        self.grasp.as_ref().map(|g| g.object)
    }

    /// The grasp width of the object whose grasp region contains the TCP and accepts the
    /// fingers' closing direction (the TCP's y axis), if any; none after a slip until the
    /// fingers open.
    pub fn graspable_at(&self, tcp: &Isometry3<f64>) -> Option<(usize, f64)> {
        if self.slipped {
            return None;
        }
        let p = nalgebra::Point3::from(tcp.translation.vector);
        let closing = tcp.rotation * Vector3::y();
        (0..self.names.len()).find_map(|i| {
            let region = self.grasp_regions[i]?;
            self.object_bodies[i]?;
            let pose = self.object_pose(i);
            (region.contains(&pose, &p) && region.accepts_closing(&pose, &closing))
                .then_some((i, region.width))
        })
    }

    /// Attaches object `index` to the hand with a fixed joint at their current relative
    /// pose (contacts between hand and object off while held).
    pub fn attach(&mut self, index: usize, hand: &Isometry3<f64>) {
        let Some(body) = self.object_bodies[index] else { return };
        if self.grasp.is_some() {
            return;
        }
        let hand_from_object = hand.inverse() * self.object_pose(index);
        let joint = FixedJointBuilder::new()
            .local_frame1(to_parry_pose(&hand_from_object))
            .local_frame2(rapier3d::math::Pose::IDENTITY)
            .contacts_enabled(false);
        let handle = self.world.impulse_joints.insert(self.hand_body, body, joint, true);
        self.grasp = Some(Grasp { object: index, joint: handle, hand_from_object });
    }

    /// Opens the grip: releases the held object, if any, and ends a slip.
    pub fn release(&mut self) {
        self.detach();
        self.slipped = false;
    }

    /// The first contact between the arm (at `frames`, gripper at `opening`) and a static
    /// obstacle: the table (below z = 0) for every part but the base, walls, bins, cabinets.
    pub fn static_contact(&self, frames: &LinkFrames, opening: f64) -> Option<Contact> {
        let poses = ArmGeometry::world_poses(frames, opening);
        for ((part, shape), pose) in self.geometry.shapes.iter().zip(&poses) {
            let arm_pose = to_parry_pose(pose);
            for obstacle in &self.obstacles {
                if obstacle.object.is_none() && part.on_table() {
                    continue;
                }
                let hit = intersection_test(
                    &arm_pose,
                    shape.as_ref(),
                    &obstacle.pose,
                    obstacle.shape.as_ref(),
                )
                .map(|r| r.intersecting)
                .unwrap_or(false);
                if hit {
                    let name = match obstacle.object {
                        None => "table".to_string(),
                        Some(i) => self.names[i].clone(),
                    };
                    return Some(Contact { part: part.name(), obstacle: name });
                }
            }
        }
        None
    }

    /// The first overlap deeper than [`PRESS_LIMIT`] of the arm at `frames` with a part on a
    /// joint (drawer, button cap, lid, lever) that the arm does not hold. The arm's bodies
    /// are kinematic, so the solver makes such a part give way however it is pushed; an
    /// overlap this deep means the arm forces it along a direction its joint blocks, where
    /// a real arm would be stopped.
    pub fn press_contact(&self, frames: &LinkFrames, opening: f64) -> Option<Contact> {
        let poses = ArmGeometry::world_poses(frames, opening);
        for (index, parts) in self.parts.iter().enumerate() {
            if self.joints[index].is_none() || self.grasped() == Some(index) {
                continue;
            }
            let pose = self.object_pose(index);
            for (shape, local) in parts {
                let object_pose = to_parry_pose(&(pose * local));
                for ((part, arm_shape), arm_pose) in self.geometry.shapes.iter().zip(&poses) {
                    let deep = parry3d::query::contact(
                        &to_parry_pose(arm_pose),
                        arm_shape.as_ref(),
                        &object_pose,
                        shape.as_ref(),
                        0.0,
                    )
                    .ok()
                    .flatten()
                    .is_some_and(|c| -(c.dist as f64) > PRESS_LIMIT);
                    if deep {
                        return Some(Contact {
                            part: part.name(),
                            obstacle: self.names[index].clone(),
                        });
                    }
                }
            }
        }
        None
    }

    /// Whether object `index` is at rest by the settle rule (markers and static objects
    /// always are).
    pub fn at_rest(&self, index: usize) -> bool {
        match self.object_bodies[index].and_then(|h| self.world.bodies.get(h)) {
            Some(body) => {
                let v = body.linvel();
                let w = body.angvel();
                (v.length() as f64) < REST_LINEAR_SPEED && (w.length() as f64) < REST_ANGULAR_SPEED
            }
            None => true,
        }
    }

    /// The joint position of object `index`: travel along a prismatic axis (metres), angle
    /// about a revolute axis (radians, right-hand rule), 0 for objects without a joint.
    pub fn joint_position(&self, index: usize) -> f64 {
        match self.joints[index] {
            Some(JointKind::Prismatic { axis }) => (self.object_pose(index).translation.vector
                - self.start_poses[index].translation.vector)
                .dot(&axis),
            Some(JointKind::Revolute { local_axis }) => {
                let relative =
                    self.start_poses[index].rotation.inverse() * self.object_pose(index).rotation;
                let q = relative.quaternion();
                let along = q.imag().dot(&local_axis);
                2.0 * along.atan2(q.w)
            }
            None => 0.0,
        }
    }

    /// The state a success condition needs, with the TCP at `tcp`.
    pub fn state(&self, tcp: &Isometry3<f64>) -> WorldState {
        let count = self.names.len();
        WorldState {
            tcp: *tcp,
            object_poses: (0..count).map(|i| self.object_pose(i)).collect(),
            start_poses: self.start_poses.clone(),
            joint_position: (0..count).map(|i| self.joint_position(i)).collect(),
            at_rest: (0..count).map(|i| self.at_rest(i)).collect(),
            grasped: self.grasped(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::{GRIPPER_MAX_OPENING, IkConfig};
    use crate::task::{PEG_HALF_LENGTH, Task};
    use nalgebra::{Translation3, UnitQuaternion};

    #[test]
    fn a_square_peg_dropped_over_its_hole_falls_in() {
        // With rapier's default 2 cm contact prediction the peg stays on the rim (2 mm
        // clearance), however well it is centred.
        for seed in 0..4 {
            let mut scene = Scene::sample(Task::IP, seed, 64).unwrap();
            let hole = scene.objects[1].pose;
            let offset = if seed % 2 == 0 { 0.0008 } else { -0.0008 };
            scene.objects[0].pose = Isometry3::from_parts(
                Translation3::new(
                    hole.translation.x + offset,
                    hole.translation.y,
                    0.05 + PEG_HALF_LENGTH,
                ),
                hole.rotation * UnitQuaternion::from_euler_angles(0.0, 0.0, 0.03),
            );
            let mut sim = Simulation::new(&scene, &scene.start_joints, GRIPPER_MAX_OPENING, 0.01);
            let frames = Panda.forward(&scene.start_joints);
            for _ in 0..100 {
                sim.set_arm(&frames, GRIPPER_MAX_OPENING);
                sim.step();
            }
            let peg = sim.object_pose(0).translation.z;
            assert!(scene.goal.is_met(&sim.state(&frames.tcp)), "seed {seed}: peg at z {peg:.4}");
        }
    }

    #[test]
    fn pressing_into_a_part_on_a_joint_is_a_contact_and_touching_it_is_not() {
        let scene = Scene::sample(Task::TT, 3, 64).unwrap();
        let sim = Simulation::new(&scene, &scene.start_joints, GRIPPER_MAX_OPENING, 0.01);
        let lever = scene.objects[1].pose;
        let down = Panda.tcp(&scene.start_joints).rotation;
        // Fingers along the bar (which is longer than they open), tips 5 mm past the TCP.
        let along =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let across = closing_yaw_rotation(&lever, &down);
        let at = |dz: f64, turn: UnitQuaternion<f64>| {
            let target = Isometry3::from_parts(
                Translation3::from(lever.translation.vector + Vector3::new(0.0, 0.0, dz)),
                turn * across,
            );
            let sol = Panda.inverse(&target, &scene.start_joints, &IkConfig::standard());
            assert!(sol.within(1e-3, 1e-2), "IK missed by {}", sol.position_error);
            Panda.forward(&sol.joints)
        };
        // Holding it: fingers either side of the bar, nothing pressed.
        assert_eq!(sim.press_contact(&at(0.0, UnitQuaternion::identity()), 0.016), None);
        // Just above it: tips 3 mm over the bar.
        assert_eq!(sim.press_contact(&at(0.018, along), 0.0), None);
        // Pushing down 1 cm into it.
        let pressed = sim.press_contact(&at(0.005, along), 0.0).expect("a press");
        assert_eq!(pressed.obstacle, "lever");
    }

    /// The top-down rotation whose fingers close across a lever at `lever`.
    fn closing_yaw_rotation(
        lever: &Isometry3<f64>,
        down: &UnitQuaternion<f64>,
    ) -> UnitQuaternion<f64> {
        let closing = down * Vector3::y();
        let want = lever.rotation * Vector3::y();
        let turn = want.y.atan2(want.x) - closing.y.atan2(closing.x);
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), turn) * down
    }
}
