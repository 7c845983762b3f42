//! The Franka Emika Panda: modified-DH kinematics, limits, damped-least-squares IK and the
//! collision geometry of its links and gripper.
//!
//! Frames follow Craig's modified Denavit-Hartenberg convention as published by Franka
//! Emika: `T_i = RotX(alpha_{i-1}) TransX(a_{i-1}) RotZ(q_i) TransZ(d_i)`. The flange is
//! 0.107 m along joint 7's axis; the hand is rotated -45 deg about that axis and the tool
//! centre point (TCP, between the fingertips) is 0.1034 m past the flange.

use nalgebra::{
    Isometry3, Matrix6, Point3, Rotation3, Translation3, UnitQuaternion, Vector3, Vector6,
};
use serde::{Deserialize, Serialize};
use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use crate::error::SimError;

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

/// Settings of the damped-least-squares IK solver.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IkConfig {
    /// Maximum number of iterations (trial steps, one forward kinematics each) per solve.
    pub max_iterations: usize,
    /// Initial damping lambda of the step `J^T (J J^T + lambda^2 I)^-1 e`; the solver adapts
    /// it and never goes below a tenth of it.
    pub damping: f64,
    /// Weight of the rotation error (metres per radian) in the stacked error.
    pub rotation_weight: f64,
    /// Largest joint change per iteration (radians), for stability far from the target.
    pub max_step: f64,
    /// Gain of the null-space pull towards the middle of the joint ranges (0 for none);
    /// backed off whenever it stands in the way of reaching the target.
    pub posture_gain: f64,
    /// Converged when the position error is below this (metres) ...
    pub position_tolerance: f64,
    /// ... and the angle error below this (radians).
    pub angle_tolerance: f64,
}

impl IkConfig {
    /// The settings execution uses.
    pub fn standard() -> Self {
        Self {
            max_iterations: 150,
            damping: 0.02,
            rotation_weight: 0.3,
            max_step: 0.2,
            posture_gain: 0.1,
            position_tolerance: 1e-4,
            angle_tolerance: 1e-3,
        }
    }
}

impl Default for IkConfig {
    fn default() -> Self {
        Self::standard()
    }
}

/// The result of one IK solve: the best configuration found and how far it misses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// The joint configuration (always within the position limits).
    pub joints: Joints,
    /// Distance between the achieved and the requested TCP position (metres).
    pub position_error: f64,
    /// Geodesic angle between the achieved and the requested TCP rotation (radians).
    pub angle_error: f64,
    /// Iterations used.
    pub iterations: usize,
}

impl IkSolution {
    /// Whether the solution is within the given tolerances.
    pub fn within(&self, position_tolerance: f64, angle_tolerance: f64) -> bool {
        self.position_error <= position_tolerance && self.angle_error <= angle_tolerance
    }
}

/// One of the arm's collision capsules: a segment between two points, each fixed in a
/// link frame, and a radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkCapsule {
    /// Name, for collision reports.
    pub name: &'static str,
    /// Frame of the first end point: 0 = base, 1..=7 = joint frames, 8 = flange.
    pub frame_a: usize,
    /// First end point in `frame_a`.
    pub point_a: [f64; 3],
    /// Frame of the second end point.
    pub frame_b: usize,
    /// Second end point in `frame_b`.
    pub point_b: [f64; 3],
    /// Radius (metres).
    pub radius: f64,
    /// Whether this capsule rests on the table by design (the base), so table contact is
    /// not a collision.
    pub on_table: bool,
}

/// The arm's collision capsules, from the base to the flange. Radii follow the Panda's
/// link castings (about 6 cm near the shoulder, 4.5 cm at the flange).
pub const LINK_CAPSULES: [LinkCapsule; 6] = [
    LinkCapsule {
        name: "link0-1",
        frame_a: 0,
        point_a: [0.0, 0.0, 0.05],
        frame_b: 1,
        point_b: [0.0, 0.0, 0.0],
        radius: 0.07,
        on_table: true,
    },
    LinkCapsule {
        name: "link2-3",
        frame_a: 2,
        point_a: [0.0, 0.0, 0.0],
        frame_b: 3,
        point_b: [0.0, 0.0, 0.0],
        radius: 0.06,
        on_table: false,
    },
    LinkCapsule {
        name: "link4",
        frame_a: 3,
        point_a: [0.0, 0.0, 0.0],
        frame_b: 4,
        point_b: [0.0, 0.0, 0.0],
        radius: 0.06,
        on_table: false,
    },
    LinkCapsule {
        name: "link5",
        frame_a: 4,
        point_a: [0.0, 0.0, 0.0],
        frame_b: 5,
        point_b: [0.0, 0.0, 0.0],
        radius: 0.055,
        on_table: false,
    },
    LinkCapsule {
        name: "link6",
        frame_a: 6,
        point_a: [0.0, 0.0, 0.0],
        frame_b: 7,
        point_b: [0.0, 0.0, 0.0],
        radius: 0.05,
        on_table: false,
    },
    LinkCapsule {
        name: "link7",
        frame_a: 7,
        point_a: [0.0, 0.0, 0.0],
        frame_b: 8,
        point_b: [0.0, 0.0, -0.01],
        radius: 0.045,
        on_table: false,
    },
];

/// Half extents of the hand's box (hand frame: y is the finger-opening axis).
pub const HAND_HALF_EXTENTS: [f64; 3] = [0.03, 0.09, 0.029];
/// Centre of the hand's box along the hand's z axis (metres past the flange).
pub const HAND_CENTRE_Z: f64 = 0.029;
/// Half extents of one finger box (hand frame).
pub const FINGER_HALF_EXTENTS: [f64; 3] = [0.01, 0.006, 0.025];
/// Centre of the finger boxes along the hand's z axis; the tips end 5 mm past the TCP.
pub const FINGER_CENTRE_Z: f64 = TCP_OFFSET + 0.005 - 0.025;

/// Hand-from-finger transforms for a given opening (distance between the inner faces).
pub fn finger_offsets(opening: f64) -> [Isometry3<f64>; 2] {
    let w = opening.clamp(0.0, GRIPPER_MAX_OPENING);
    let y = w / 2.0 + FINGER_HALF_EXTENTS[1];
    [
        Isometry3::translation(0.0, y, FINGER_CENTRE_Z),
        Isometry3::translation(0.0, -y, FINGER_CENTRE_Z),
    ]
}

/// The Panda arm: kinematics, limits and IK.
#[derive(Debug, Clone, Copy, Default)]
pub struct Panda;

fn dh_transform(a: f64, alpha: f64, d: f64, theta: f64) -> Isometry3<f64> {
    let rot_x = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), alpha),
    );
    let trans_x = Isometry3::translation(a, 0.0, 0.0);
    let rot_z = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
    );
    let trans_z = Isometry3::translation(0.0, 0.0, d);
    rot_x * trans_x * rot_z * trans_z
}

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

/// The geodesic angle between two rotations (radians, in [0, pi]).
pub fn rotation_angle_between(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
    (a.inverse() * b).angle()
}

impl Panda {
    /// World-from-frame transforms of every joint, the flange, the hand and the TCP.
    pub fn forward(&self, q: &Joints) -> LinkFrames {
        let mut joints = [Isometry3::identity(); DOF];
        let mut t = Isometry3::identity();
        for i in 0..DOF {
            t *= dh_transform(DH_A[i], DH_ALPHA[i], DH_D[i], q[i]);
            joints[i] = t;
        }
        let flange = t * Isometry3::translation(0.0, 0.0, FLANGE_D);
        let hand = flange
            * Isometry3::from_parts(
                Translation3::identity(),
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), HAND_YAW),
            );
        let tcp = hand * Isometry3::translation(0.0, 0.0, TCP_OFFSET);
        LinkFrames { joints, flange, hand, tcp }
    }

    /// World-from-TCP of a configuration.
    pub fn tcp(&self, q: &Joints) -> Isometry3<f64> {
        self.forward(q).tcp
    }

    /// The world frame a capsule end point is expressed in (0 = base, 1..=7 joints, 8 flange).
    pub fn frame(frames: &LinkFrames, index: usize) -> Isometry3<f64> {
        match index {
            0 => Isometry3::identity(),
            1..=7 => frames.joints[index - 1],
            _ => frames.flange,
        }
    }

    /// World end points of every link capsule for a configuration.
    pub fn capsule_segments(&self, frames: &LinkFrames) -> Vec<(Point3<f64>, Point3<f64>)> {
        LINK_CAPSULES
            .iter()
            .map(|c| {
                let a = Self::frame(frames, c.frame_a) * Point3::from(c.point_a);
                let b = Self::frame(frames, c.frame_b) * Point3::from(c.point_b);
                (a, b)
            })
            .collect()
    }

    /// The 6x7 geometric Jacobian of the TCP (rows: linear velocity, angular velocity).
    pub fn jacobian(&self, frames: &LinkFrames) -> nalgebra::Matrix6xX<f64> {
        let j = Self::weighted_jacobian(frames, 1.0);
        nalgebra::Matrix6xX::from_column_slice(j.as_slice())
    }

    /// The 6x7 geometric Jacobian of the TCP with its angular rows scaled by
    /// `rotation_weight`, so that it maps joint steps onto the IK's stacked error.
    fn weighted_jacobian(frames: &LinkFrames, rotation_weight: f64) -> Matrix6x7 {
        let p = frames.tcp.translation.vector;
        let mut j = Matrix6x7::zeros();
        for i in 0..DOF {
            let z = frames.joints[i].rotation * Vector3::z();
            let o = frames.joints[i].translation.vector;
            let v = z.cross(&(p - o));
            for r in 0..3 {
                j[(r, i)] = v[r];
                j[(r + 3, i)] = rotation_weight * z[r];
            }
        }
        j
    }

    /// Forward kinematics of `q` and its IK error with respect to `target`.
    fn ik_residual(&self, target: &Isometry3<f64>, q: &Joints, cfg: &IkConfig) -> IkResidual {
        let frames = self.forward(q);
        let pos_err = target.translation.vector - frames.tcp.translation.vector;
        let rot_err = (target.rotation * frames.tcp.rotation.inverse()).scaled_axis();
        let mut error = Vector6::zeros();
        for r in 0..3 {
            error[r] = pos_err[r];
            error[r + 3] = cfg.rotation_weight * rot_err[r];
        }
        IkResidual {
            position_error: pos_err.norm(),
            angle_error: rot_err.norm(),
            cost: 0.5 * error.norm_squared(),
            error,
            frames,
        }
    }

    /// IK for a TCP pose, warm-started from `start`, staying within the joint position
    /// limits: a projected Levenberg-Marquardt descent on the stacked position and
    /// (weighted) rotation error. Always returns the best configuration found; check
    /// [`IkSolution::within`] for success.
    ///
    /// Each iteration holds the joints that sit at a limit while the error gradient pushes
    /// them further out (and frees them again as soon as it points inwards), solves the
    /// damped step for the others, and adds a pull towards the middle of the joint ranges
    /// in the null space of that step. A trial step is kept only if it lowers the error; the
    /// damping then adapts to how well the linear model predicted the decrease (Nielsen's
    /// rule). The posture pull is a secondary objective: a rejected step that contained it
    /// is retried without it and the pull is halved for the rest of the solve, so it can
    /// never hold the arm away from the target (it used to, by millimetres, near limits).
    pub fn inverse(&self, target: &Isometry3<f64>, start: &Joints, cfg: &IkConfig) -> IkSolution {
        let mut q = *start;
        clamp_to_limits(&mut q);
        let mut current = self.ik_residual(target, &q, cfg);
        let min_damping_sq = (IK_MIN_DAMPING_FRACTION * cfg.damping).powi(2);
        let projector_damping_sq = min_damping_sq.max(f64::EPSILON);
        // mu = lambda^2, the Levenberg-Marquardt damping of `J^T (J J^T + mu I)^-1`.
        let mut mu = (cfg.damping * cfg.damping).max(min_damping_sq);
        let mut mu_growth = 2.0;
        let mut posture_scale = if cfg.posture_gain > 0.0 { 1.0 } else { 0.0 };
        let mut iterations = 0;
        let converged = |r: &IkResidual| {
            r.position_error <= cfg.position_tolerance && r.angle_error <= cfg.angle_tolerance
        };
        while iterations < cfg.max_iterations && !converged(&current) {
            let mut j = Self::weighted_jacobian(&current.frames, cfg.rotation_weight);
            let full_jacobian = j;
            // Active set from the first-order optimality conditions: the descent
            // direction of 0.5 |e|^2 is J^T e.
            let descent = j.transpose() * current.error;
            let mut held = [false; DOF];
            for i in 0..DOF {
                held[i] = (q[i] <= Q_MIN[i] && descent[i] < 0.0)
                    || (q[i] >= Q_MAX[i] && descent[i] > 0.0);
                if held[i] {
                    j.column_mut(i).fill(0.0);
                }
            }
            // The damped step may still push a free joint that sits at a limit outwards
            // (it is not the gradient): hold that one too and solve again.
            let mut task_step = Vector7::zeros();
            for _ in 0..DOF {
                let normal = j * j.transpose() + Matrix6::identity() * mu;
                let Some(chol) = normal.cholesky() else { break };
                task_step = j.transpose() * chol.solve(&current.error);
                let mut changed = false;
                for i in 0..DOF {
                    let outwards = (q[i] <= Q_MIN[i] && task_step[i] < 0.0)
                        || (q[i] >= Q_MAX[i] && task_step[i] > 0.0);
                    if outwards && !held[i] {
                        held[i] = true;
                        j.column_mut(i).fill(0.0);
                        changed = true;
                    }
                }
                if !changed {
                    break;
                }
            }
            let posture_step = if posture_scale > 0.0 {
                posture_null_space_step(&q, &held, &j, projector_damping_sq)
                    .map(|g| g * (posture_scale * cfg.posture_gain))
            } else {
                None
            };

            let mut accepted = false;
            let with_posture = posture_step.map(|p| (task_step + p, true));
            for (step, includes_posture) in with_posture.into_iter().chain([(task_step, false)]) {
                iterations += 1;
                let largest = step.amax();
                let scale = if largest > cfg.max_step { cfg.max_step / largest } else { 1.0 };
                let mut candidate = q;
                for i in 0..DOF {
                    candidate[i] += step[i] * scale;
                }
                clamp_to_limits(&mut candidate);
                let trial = self.ik_residual(target, &candidate, cfg);
                if trial.cost < current.cost {
                    let applied = Vector7::from_fn(|i, _| candidate[i] - q[i]);
                    let predicted = current.cost
                        - 0.5 * (current.error - full_jacobian * applied).norm_squared();
                    let actual = current.cost - trial.cost;
                    let gain_ratio = if predicted > 0.0 { actual / predicted } else { 1.0 };
                    mu = (mu * (1.0 - (2.0 * gain_ratio - 1.0).powi(3)).max(1.0 / 3.0))
                        .max(min_damping_sq);
                    mu_growth = 2.0;
                    q = candidate;
                    current = trial;
                    accepted = true;
                    break;
                }
                if includes_posture {
                    posture_scale = if posture_scale > IK_MIN_POSTURE_SCALE {
                        0.5 * posture_scale
                    } else {
                        0.0
                    };
                }
                if iterations >= cfg.max_iterations {
                    break;
                }
            }
            if !accepted {
                mu *= mu_growth;
                mu_growth *= 2.0;
                // Steps this short change nothing: a (limit-constrained) local minimum.
                if mu > IK_MAX_DAMPING_SQ {
                    break;
                }
            }
        }
        IkSolution {
            joints: q,
            position_error: current.position_error,
            angle_error: current.angle_error,
            iterations,
        }
    }
}

/// The smallest Levenberg-Marquardt damping, as a fraction of [`IkConfig::damping`]: it
/// keeps steps bounded next to singularities.
const IK_MIN_DAMPING_FRACTION: f64 = 0.1;

/// Below this fraction of [`IkConfig::posture_gain`] the posture pull is dropped for the
/// rest of a solve rather than halved again (each try costs a forward kinematics).
const IK_MIN_POSTURE_SCALE: f64 = 1.0 / 64.0;

/// Squared damping beyond which a solve gives up: its steps are around 1e-8 of the
/// gradient, so nothing within the limits lowers the error any more.
const IK_MAX_DAMPING_SQ: f64 = 1e8;

type Matrix6x7 = nalgebra::SMatrix<f64, 6, DOF>;
type Vector7 = nalgebra::SVector<f64, DOF>;

/// One configuration's forward kinematics and IK error.
struct IkResidual {
    frames: LinkFrames,
    /// Stacked error: position (metres), then weighted rotation vector.
    error: Vector6<f64>,
    cost: f64,
    position_error: f64,
    angle_error: f64,
}

/// The pull of the free joints towards the middle of their ranges (each component in
/// [-1, 1]), projected onto the null space of the free-joint Jacobian `j` (held joints'
/// columns are zero) so that, to first order, it leaves the TCP where it is. The
/// projector `I - J^T (J J^T + eps I)^-1 J` is regularised only slightly, and not by the
/// solver's adaptive damping: a heavily damped projector would let the pull leak into the
/// task. `None` when the pull is zero.
fn posture_null_space_step(
    q: &Joints,
    held: &[bool; DOF],
    j: &Matrix6x7,
    projector_damping_sq: f64,
) -> Option<Vector7> {
    let mut pull = Vector7::zeros();
    for i in 0..DOF {
        if !held[i] {
            let mid = 0.5 * (Q_MIN[i] + Q_MAX[i]);
            let half = 0.5 * (Q_MAX[i] - Q_MIN[i]);
            pull[i] = (mid - q[i]) / half;
        }
    }
    if pull.iter().all(|v| *v == 0.0) {
        return None;
    }
    let normal = j * j.transpose() + Matrix6::identity() * projector_damping_sq;
    let chol = normal.cholesky()?;
    let mut projected = pull - j.transpose() * chol.solve(&(j * pull));
    for i in 0..DOF {
        if held[i] {
            projected[i] = 0.0;
        }
    }
    Some(projected)
}

/// Which part of the arm a collision shape belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ArmPart {
    /// One of the link capsules (index into [`LINK_CAPSULES`]).
    Link(usize),
    /// The hand's box.
    Hand,
    /// The left (+y) or right (-y) finger.
    Finger(usize),
}

impl ArmPart {
    /// A short name for collision reports.
    pub fn name(&self) -> &'static str {
        match self {
            ArmPart::Link(i) => LINK_CAPSULES[*i].name,
            ArmPart::Hand => "hand",
            ArmPart::Finger(0) => "left finger",
            ArmPart::Finger(_) => "right finger",
        }
    }

    /// Whether the part rests on the table by design.
    pub fn on_table(&self) -> bool {
        matches!(self, ArmPart::Link(i) if LINK_CAPSULES[*i].on_table)
    }
}

/// One world-frame collision shape of the arm.
#[derive(Clone)]
pub struct ArmShape {
    /// Which part it is.
    pub part: ArmPart,
    /// The parry shape.
    pub shape: parry3d::shape::SharedShape,
    /// Its world pose.
    pub pose: Isometry3<f64>,
}

/// The arm's collision shapes in their own frames, built once: link capsules (rigid in
/// their first end point's frame), the hand box and the two finger boxes.
#[derive(Clone)]
pub struct ArmGeometry {
    /// (part, shape) in the order [`ArmGeometry::world_poses`] returns poses.
    pub shapes: Vec<(ArmPart, parry3d::shape::SharedShape)>,
}

impl Default for ArmGeometry {
    fn default() -> Self {
        Self::new()
    }
}

impl ArmGeometry {
    /// Builds the shapes (the capsules' second end points are fixed in their first end
    /// point's frame because a joint's origin does not move in its parent's frame).
    pub fn new() -> Self {
        use parry3d::math::Vec3;
        use parry3d::shape::SharedShape;
        let frames = Panda.forward(&READY);
        let mut shapes = Vec::with_capacity(LINK_CAPSULES.len() + 3);
        for (i, c) in LINK_CAPSULES.iter().enumerate() {
            let frame_a = Panda::frame(&frames, c.frame_a);
            let b_world = Panda::frame(&frames, c.frame_b) * Point3::from(c.point_b);
            let b = frame_a.inverse_transform_point(&b_world);
            let shape = SharedShape::capsule(
                Vec3::new(c.point_a[0] as f32, c.point_a[1] as f32, c.point_a[2] as f32),
                Vec3::new(b.x as f32, b.y as f32, b.z as f32),
                c.radius as f32,
            );
            shapes.push((ArmPart::Link(i), shape));
        }
        let h = HAND_HALF_EXTENTS;
        shapes.push((ArmPart::Hand, SharedShape::cuboid(h[0] as f32, h[1] as f32, h[2] as f32)));
        let f = FINGER_HALF_EXTENTS;
        for i in 0..2 {
            shapes.push((
                ArmPart::Finger(i),
                SharedShape::cuboid(f[0] as f32, f[1] as f32, f[2] as f32),
            ));
        }
        ArmGeometry { shapes }
    }

    /// World poses of the shapes for a configuration's frames and a gripper opening.
    pub fn world_poses(frames: &LinkFrames, opening: f64) -> Vec<Isometry3<f64>> {
        let mut poses: Vec<Isometry3<f64>> =
            LINK_CAPSULES.iter().map(|c| Panda::frame(frames, c.frame_a)).collect();
        poses.push(frames.hand * Isometry3::translation(0.0, 0.0, HAND_CENTRE_Z));
        for offset in finger_offsets(opening) {
            poses.push(frames.hand * offset);
        }
        poses
    }

    /// Hand-from-shape poses of the hand box and fingers (the shapes after the capsules).
    pub fn hand_local_poses(opening: f64) -> [Isometry3<f64>; 3] {
        let [l, r] = finger_offsets(opening);
        [Isometry3::translation(0.0, 0.0, HAND_CENTRE_Z), l, r]
    }
}

/// The arm's collision shapes (link capsules, hand box, finger boxes) for a configuration
/// and gripper opening, in the world frame.
pub fn arm_shapes(frames: &LinkFrames, opening: f64) -> Vec<ArmShape> {
    let geometry = ArmGeometry::new();
    geometry
        .shapes
        .into_iter()
        .zip(ArmGeometry::world_poses(frames, opening))
        .map(|((part, shape), pose)| ArmShape { part, shape, pose })
        .collect()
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
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// With q1 = q3 = q5 = 0 the arm lies in the x-z plane, so its TCP follows from
    /// planar trigonometry, independently of the DH chain.
    fn planar_tcp(q2: f64, q4: f64, q6: f64) -> (f64, f64) {
        // Shoulder at height 0.333; upper arm 0.316 tilted by q2 from vertical.
        let (mut x, mut z) = (0.0, 0.333);
        let mut heading = q2; // angle from +z towards +x
        x += 0.316 * heading.sin();
        z += 0.316 * heading.cos();
        // Elbow offset 0.0825 perpendicular (towards +x at q2 = 0).
        x += 0.0825 * heading.cos();
        z -= 0.0825 * heading.sin();
        // Joint 4 bends in the plane (negative q4 folds the forearm forward).
        heading -= q4;
        x -= 0.0825 * heading.cos();
        z += 0.0825 * heading.sin();
        x += 0.384 * heading.sin();
        z += 0.384 * heading.cos();
        // Joint 6 (its zero is perpendicular to the forearm), then the 0.088 offset and the
        // flange + TCP along the last axis.
        heading -= q6;
        x += 0.088 * heading.cos();
        z -= 0.088 * heading.sin();
        let reach = FLANGE_D + TCP_OFFSET;
        x -= reach * heading.sin();
        z -= reach * heading.cos();
        (x, z)
    }

    #[test]
    fn ready_pose_matches_published_tcp() {
        let t = Panda.tcp(&READY);
        // Franka's ready pose puts the TCP at about (0.307, 0, 0.487), pointing down. By hand:
        // x = -0.316 s + 0.0825 s + 0.384 + 0.088 and z = 0.333 + 0.316 s + 0.0825 s + 0.0825
        // - 0.2104 with s = sin(pi/4).
        let s = FRAC_PI_4.sin();
        assert_relative_eq!(
            t.translation.x,
            -0.316 * s + 0.0825 * s + 0.384 + 0.088,
            epsilon = 1e-12
        );
        assert_relative_eq!(t.translation.x, 0.30689, epsilon = 1e-4);
        assert_relative_eq!(t.translation.y, 0.0, epsilon = 1e-9);
        assert_relative_eq!(
            t.translation.z,
            0.333 + 0.316 * s + 0.0825 * s + 0.0825 - 0.2104,
            epsilon = 1e-12
        );
        assert_relative_eq!(t.translation.z, 0.48689, epsilon = 1e-4);
        let r = t.rotation.to_rotation_matrix();
        let down = r * Vector3::z();
        assert!((down + Vector3::z()).norm() < 1e-9);
        // The fingers open along world y (the hand's y axis is world -y or +y).
        assert_relative_eq!((r * Vector3::y()).y.abs(), 1.0, epsilon = 1e-9);
    }

    #[test]
    fn zero_pose_is_straight_up() {
        let t = Panda.tcp(&[0.0; DOF]);
        // Straight up: z = 0.333 + 0.316 + 0.384 - 0.107 - 0.1034 (the last link points
        // down from the 0.088 offset at the top).
        assert_relative_eq!(t.translation.x, 0.088, epsilon = 1e-12);
        assert_relative_eq!(
            t.translation.z,
            0.333 + 0.316 + 0.384 - 0.107 - 0.1034,
            epsilon = 1e-12
        );
    }

    #[test]
    fn planar_configurations_match_independent_geometry() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..50 {
            let q2 = rng.random_range(Q_MIN[1]..Q_MAX[1]);
            let q4 = rng.random_range(Q_MIN[3]..Q_MAX[3]);
            let q6 = rng.random_range(Q_MIN[5]..Q_MAX[5]);
            let t = Panda.tcp(&[0.0, q2, 0.0, q4, 0.0, q6, 0.3]);
            let (x, z) = planar_tcp(q2, q4, q6);
            assert_relative_eq!(t.translation.x, x, epsilon = 1e-9);
            assert_relative_eq!(t.translation.y, 0.0, epsilon = 1e-9);
            assert_relative_eq!(t.translation.z, z, epsilon = 1e-9);
        }
    }

    #[test]
    fn joint_one_rotates_about_the_base_axis() {
        let a = Panda.tcp(&READY);
        let mut q = READY;
        q[0] = 0.7;
        let b = Panda.tcp(&q);
        let expected =
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.7) * a.translation.vector;
        assert!((b.translation.vector - expected).norm() < 1e-12);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let q = [0.3, -0.5, 0.2, -2.0, 0.4, 1.8, 0.1];
        let frames = Panda.forward(&q);
        let j = Panda.jacobian(&frames);
        let h = 1e-6;
        for i in 0..DOF {
            let mut qp = q;
            qp[i] += h;
            let tp = Panda.tcp(&qp);
            let dp = (tp.translation.vector - frames.tcp.translation.vector) / h;
            let dr = (tp.rotation * frames.tcp.rotation.inverse()).scaled_axis() / h;
            for r in 0..3 {
                assert_relative_eq!(j[(r, i)], dp[r], epsilon = 1e-5);
                assert_relative_eq!(j[(r + 3, i)], dr[r], epsilon = 1e-5);
            }
        }
    }

    fn random_config(rng: &mut ChaCha8Rng) -> Joints {
        let mut q = [0.0; DOF];
        for i in 0..DOF {
            let margin = 0.15 * (Q_MAX[i] - Q_MIN[i]);
            q[i] = rng.random_range(Q_MIN[i] + margin..Q_MAX[i] - margin);
        }
        q
    }

    #[test]
    fn ik_round_trips_random_reachable_poses() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let cfg = IkConfig::standard();
        let mut solved = 0;
        let trials = 60;
        for _ in 0..trials {
            let q_true = random_config(&mut rng);
            let target = Panda.tcp(&q_true);
            // Warm start near the answer, as execution does from the previous pose.
            let mut start = q_true;
            for v in start.iter_mut() {
                *v += rng.random_range(-0.25..0.25);
            }
            let sol = Panda.inverse(&target, &start, &cfg);
            let achieved = Panda.tcp(&sol.joints);
            // Recompute the errors independently of the solver's bookkeeping.
            let dp = (achieved.translation.vector - target.translation.vector).norm();
            let da = achieved.rotation.angle_to(&target.rotation);
            assert_relative_eq!(dp, sol.position_error, epsilon = 1e-9);
            if dp < 1e-3 && da < 0.5f64.to_radians() {
                solved += 1;
            }
            for i in 0..DOF {
                assert!(sol.joints[i] >= Q_MIN[i] && sol.joints[i] <= Q_MAX[i]);
            }
        }
        assert_eq!(solved, trials, "IK solved {solved}/{trials}");
    }

    #[test]
    fn ik_from_ready_reaches_workspace_poses() {
        // Top-down poses over the table, from the ready posture (no hint).
        let cfg = IkConfig::standard();
        let down = READY_ROTATION();
        for &(x, y, z) in &[(0.5, 0.0, 0.1), (0.4, 0.25, 0.05), (0.6, -0.2, 0.3), (0.35, -0.3, 0.2)]
        {
            let target = Isometry3::from_parts(Translation3::new(x, y, z), down);
            let sol = Panda.inverse(&target, &READY, &cfg);
            assert!(sol.within(1e-3, 0.5f64.to_radians()), "({x},{y},{z}): {sol:?}");
        }
    }

    #[allow(non_snake_case)]
    fn READY_ROTATION() -> UnitQuaternion<f64> {
        Panda.tcp(&READY).rotation
    }

    #[test]
    fn unreachable_pose_reports_failure() {
        let cfg = IkConfig::standard();
        let target = Isometry3::from_parts(Translation3::new(1.5, 0.0, 0.3), READY_ROTATION());
        let sol = Panda.inverse(&target, &READY, &cfg);
        assert!(!sol.within(0.01, 5f64.to_radians()));
        assert!(sol.position_error > 0.3);
    }

    #[test]
    fn ik_keeps_stepping_after_a_step_that_made_things_worse() {
        // Found by `fk_and_ik_agree_everywhere`: near the limits of joints 1 and 3 the first
        // step overshoots; the solver used to revert and then never step again. Once that
        // was fixed it stalled at 1.7 mm instead: the posture pull towards the middle of
        // the joint ranges was added to every step at full strength, and its second-order
        // (and, with the damping grown, first-order) effect on the TCP undid what the task
        // step gained, so the damping climbed to its cap and the same rejected step repeated.
        let u = [
            0.05,
            0.8714908644427467,
            0.05,
            0.8914026168464825,
            0.9079511583648959,
            0.47731139803135636,
            0.6814087208774521,
        ];
        let mut q = [0.0; DOF];
        for i in 0..DOF {
            q[i] = Q_MIN[i] + u[i] * (Q_MAX[i] - Q_MIN[i]);
        }
        let target = Panda.tcp(&q);
        let mut start = q;
        start[1] = (start[1] + 0.05).min(Q_MAX[1]);
        let sol = Panda.inverse(&target, &start, &IkConfig::standard());
        assert!(sol.position_error < 1e-3, "{sol:?}");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]

        /// Any reachable pose, up to and including the joint limits, from a warm start up to
        /// 0.1 rad off in every joint (execution's warm starts are closer): within 1 mm and
        /// 0.5 deg, inside the limits.
        #[test]
        fn ik_converges_from_any_nearby_start(
            u in proptest::collection::vec(0.0f64..=1.0, DOF),
            offset in proptest::collection::vec(-0.1f64..0.1, DOF),
        ) {
            let mut q = [0.0; DOF];
            let mut start = [0.0; DOF];
            for i in 0..DOF {
                q[i] = Q_MIN[i] + u[i] * (Q_MAX[i] - Q_MIN[i]);
                start[i] = q[i] + offset[i];
            }
            let target = Panda.tcp(&q);
            let sol = Panda.inverse(&target, &start, &IkConfig::standard());
            let achieved = Panda.tcp(&sol.joints);
            let dp = (achieved.translation.vector - target.translation.vector).norm();
            let da = achieved.rotation.angle_to(&target.rotation);
            proptest::prop_assert!(dp < 1e-3 && da < 0.5f64.to_radians(), "{:?}", sol);
            for i in 0..DOF {
                proptest::prop_assert!(sol.joints[i] >= Q_MIN[i] && sol.joints[i] <= Q_MAX[i]);
            }
        }

        /// Any configuration within the limits: FK gives a proper rotation, the TCP lies
        /// within the arm's reach of the shoulder, and a small IK step from the answer
        /// converges back to the same pose.
        #[test]
        fn fk_and_ik_agree_everywhere(u in proptest::collection::vec(0.05f64..0.95, DOF)) {
            let mut q = [0.0; DOF];
            for i in 0..DOF {
                q[i] = Q_MIN[i] + u[i] * (Q_MAX[i] - Q_MIN[i]);
            }
            let t = Panda.tcp(&q);
            let r = t.rotation.to_rotation_matrix();
            proptest::prop_assert!((r.matrix().determinant() - 1.0).abs() < 1e-9);
            let shoulder = Vector3::new(0.0, 0.0, DH_D[0]);
            let reach = DH_D[2] + DH_D[4] + 2.0 * 0.0825 + DH_A[6] + FLANGE_D + TCP_OFFSET;
            proptest::prop_assert!((t.translation.vector - shoulder).norm() <= reach + 1e-9);
            let mut start = q;
            start[1] = (start[1] + 0.05).min(Q_MAX[1]);
            let sol = Panda.inverse(&t, &start, &IkConfig::standard());
            proptest::prop_assert!(sol.position_error < 1e-3, "{:?}", sol);
        }
    }

    #[test]
    fn finger_offsets_follow_opening() {
        let [l, r] = finger_offsets(0.04);
        assert_relative_eq!(l.translation.y - r.translation.y, 0.04 + 2.0 * FINGER_HALF_EXTENTS[1]);
        let [l, _] = finger_offsets(1.0);
        assert_relative_eq!(l.translation.y, GRIPPER_MAX_OPENING / 2.0 + FINGER_HALF_EXTENTS[1]);
    }

    #[test]
    fn wrap_angle_is_in_range() {
        for a in [-7.0, -PI, 0.0, PI, 3.5, 10.0] {
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI);
            assert_relative_eq!(w.sin(), a.sin(), epsilon = 1e-12);
        }
    }
}
