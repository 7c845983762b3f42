//! Executing a motion (BENCHMARK.md, "Executing a motion"): IK per pose, invalid poses
//! skipped, joint velocity limits, collisions with static obstacles, out of control after
//! too many invalid poses, success at any pose boundary or after a settle.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use read_motion::{GRIP_THRESHOLD, Motion, WorldPose};
use serde::{Deserialize, Serialize};

use crate::error::SimError;
use crate::physics::Simulation;
use crate::robot::{DOF, GRIPPER_MAX_OPENING, IkConfig, Joints, Panda, QD_MAX};
use crate::scene::Scene;

/// How a motion is executed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExecuteConfig {
    /// Wall-clock duration of the whole motion (seconds); the pose interval is
    /// `duration_s / S`.
    pub duration_s: f64,
    /// Physics steps per pose interval.
    pub substeps_per_pose: usize,
    /// Settle time after the last pose (seconds).
    pub settle_s: f64,
    /// A pose whose IK misses by more than this (metres) is invalid.
    pub ik_position_tolerance: f64,
    /// ... or by more than this angle (radians).
    pub ik_angle_tolerance: f64,
    /// More invalid poses than this fail the episode as out of control.
    pub max_invalid_poses: usize,
    /// Finger closing/opening speed (metres of opening per second).
    pub finger_speed: f64,
    /// The IK solver's settings.
    pub ik: IkConfig,
}

impl ExecuteConfig {
    /// The benchmark's settings: 10 s per motion, 6 physics steps per pose interval
    /// (about 16 ms at S = 101), 1 s settle, IK within 1 cm / 5 deg, 10 invalid poses.
    pub fn standard() -> Self {
        Self {
            duration_s: 10.0,
            substeps_per_pose: 6,
            settle_s: 1.0,
            ik_position_tolerance: 0.01,
            ik_angle_tolerance: 5f64.to_radians(),
            max_invalid_poses: 10,
            finger_speed: 0.2,
            ik: IkConfig::standard(),
        }
    }

    /// The same rules stepped more coarsely (3 physics steps per pose), for quick tests.
    pub fn coarse() -> Self {
        Self { substeps_per_pose: 3, ..Self::standard() }
    }

    /// Checks the fields.
    ///
    /// # Errors
    /// A non-positive duration or zero substeps.
    pub fn validate(&self) -> Result<(), SimError> {
        if !(self.duration_s > 0.0 && self.duration_s.is_finite()) {
            return Err(SimError::InvalidConfig {
                field: "duration_s",
                reason: format!("{} is not positive", self.duration_s),
            });
        }
        if self.substeps_per_pose == 0 {
            return Err(SimError::InvalidConfig {
                field: "substeps_per_pose",
                reason: "must be at least 1".into(),
            });
        }
        if !(self.settle_s >= 0.0 && self.settle_s.is_finite()) {
            return Err(SimError::InvalidConfig {
                field: "settle_s",
                reason: format!("{} is negative", self.settle_s),
            });
        }
        Ok(())
    }
}

impl Default for ExecuteConfig {
    fn default() -> Self {
        Self::standard()
    }
}

/// Why an episode ended the way it did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Verdict {
    /// The task's condition held at the end of pose `pose` (`None`: after the settle).
    Success {
        /// Pose index, or `None` for after the settle.
        pose: Option<usize>,
    },
    /// The arm touched a static obstacle, or forced a part on a joint more than
    /// [`crate::physics::PRESS_LIMIT`] against it, while moving towards pose `pose`.
    Collision {
        /// Pose index being executed.
        pose: usize,
        /// The arm part that touched.
        part: String,
        /// The obstacle.
        obstacle: String,
    },
    /// More than the allowed number of poses were invalid (IK miss or too fast).
    OutOfControl {
        /// Invalid poses counted when the episode was stopped.
        invalid: usize,
    },
    /// The motion ran to the end, the settle included, without meeting the condition.
    ConditionNotMet,
}

/// Why one pose was skipped.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum InvalidPose {
    /// Non-finite values or a degenerate rotation.
    Malformed,
    /// IK missed by this much (metres, radians).
    IkMiss {
        /// Position error.
        position_error: f64,
        /// Angle error.
        angle_error: f64,
    },
    /// A joint would exceed its velocity limit.
    TooFast {
        /// Joint index (0-based).
        joint: usize,
        /// Requested speed (rad/s).
        speed: f64,
    },
}

/// The result of executing a motion.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    /// Success or the reason for failure.
    pub verdict: Verdict,
    /// Number of poses skipped as invalid.
    pub invalid_poses: usize,
    /// (pose index, reason) of every skipped pose.
    pub invalid_details: Vec<(usize, InvalidPose)>,
    /// Number of poses executed.
    pub executed_poses: usize,
    /// The TCP at the end of the episode.
    pub final_tcp: [f64; 3],
}

impl Outcome {
    /// Whether the episode succeeded.
    pub fn is_success(&self) -> bool {
        matches!(self.verdict, Verdict::Success { .. })
    }

    /// A one-line reason ("success", "collision(12, hand, wall)", ...).
    pub fn reason(&self) -> String {
        match &self.verdict {
            Verdict::Success { pose: Some(p) } => format!("success(at pose {p})"),
            Verdict::Success { pose: None } => "success(after settle)".into(),
            Verdict::Collision { pose, part, obstacle } => {
                format!("collision({pose}, {part}, {obstacle})")
            }
            Verdict::OutOfControl { invalid } => format!("out-of-control({invalid})"),
            Verdict::ConditionNotMet => "condition-not-met".into(),
        }
    }
}

fn tcp_target(pose: &WorldPose) -> Option<Isometry3<f64>> {
    let p = pose.position;
    if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite() && pose.grip.is_finite()) {
        return None;
    }
    let m = pose.rotation.matrix();
    if !m.iter().all(|x| x.is_finite()) {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::new(p.x, p.y, p.z),
        UnitQuaternion::from_rotation_matrix(&pose.rotation),
    ))
}

/// Executes a camera-frame motion (as a planner outputs it) in the scene.
///
/// # Errors
/// An empty motion or an invalid config.
pub fn execute(scene: &Scene, motion: &Motion, cfg: &ExecuteConfig) -> Result<Outcome, SimError> {
    // A pose whose 6D rotation is degenerate is still a pose of the motion: it becomes
    // invalid (NaN) rather than aborting the episode.
    let world: Vec<Option<WorldPose>> =
        motion.poses().iter().map(|p| scene.camera.world_from_pose(p).ok()).collect();
    execute_poses(scene, &world, cfg)
}

/// Executes a world-frame motion.
///
/// # Errors
/// An empty motion or an invalid config.
pub fn execute_world(
    scene: &Scene,
    poses: &[WorldPose],
    cfg: &ExecuteConfig,
) -> Result<Outcome, SimError> {
    let world: Vec<Option<WorldPose>> = poses.iter().cloned().map(Some).collect();
    execute_poses(scene, &world, cfg)
}

fn execute_poses(
    scene: &Scene,
    poses: &[Option<WorldPose>],
    cfg: &ExecuteConfig,
) -> Result<Outcome, SimError> {
    cfg.validate()?;
    if poses.is_empty() {
        return Err(SimError::InvalidMotion("the motion has no poses".into()));
    }
    let interval = cfg.duration_s / poses.len() as f64;
    let dt = interval / cfg.substeps_per_pose as f64;
    let mut q: Joints = scene.start_joints;
    let mut opening = GRIPPER_MAX_OPENING;
    let mut closed = false;
    let mut sim = Simulation::new(scene, &q, opening, dt);
    let mut invalid_details = Vec::new();
    let mut executed = 0;
    let mut frames = Panda.forward(&q);

    let finish = |verdict: Verdict,
                  invalid_details: Vec<(usize, InvalidPose)>,
                  executed: usize,
                  tcp: &Isometry3<f64>| Outcome {
        verdict,
        invalid_poses: invalid_details.len(),
        invalid_details,
        executed_poses: executed,
        final_tcp: [tcp.translation.x, tcp.translation.y, tcp.translation.z],
    };

    for (index, pose) in poses.iter().enumerate() {
        // 1. World pose -> IK, warm-started from the last valid configuration.
        let mut target_q = None;
        let problem = match pose.as_ref().and_then(tcp_target) {
            None => Some(InvalidPose::Malformed),
            Some(target) => {
                let sol = Panda.inverse(&target, &q, &cfg.ik);
                if !sol.within(cfg.ik_position_tolerance, cfg.ik_angle_tolerance) {
                    Some(InvalidPose::IkMiss {
                        position_error: sol.position_error,
                        angle_error: sol.angle_error,
                    })
                } else {
                    let too_fast =
                        (0..DOF).find(|&j| (sol.joints[j] - q[j]).abs() > QD_MAX[j] * interval);
                    match too_fast {
                        Some(j) => Some(InvalidPose::TooFast {
                            joint: j,
                            speed: (sol.joints[j] - q[j]).abs() / interval,
                        }),
                        None => {
                            target_q = Some(sol.joints);
                            None
                        }
                    }
                }
            }
        };
        if let Some(problem) = problem {
            invalid_details.push((index, problem));
            if invalid_details.len() > cfg.max_invalid_poses {
                let invalid = invalid_details.len();
                return Ok(finish(
                    Verdict::OutOfControl { invalid },
                    invalid_details,
                    executed,
                    &frames.tcp,
                ));
            }
        }
        if let (Some(p), Some(_)) = (pose, target_q) {
            closed = p.grip < GRIP_THRESHOLD;
        }
        let start_q = q;
        let goal_q = target_q.unwrap_or(q);

        // 2. Joint-space interpolation over the substeps (the arm holds still through an
        // invalid pose's interval); the gripper follows the last valid command.
        for sub in 1..=cfg.substeps_per_pose {
            let s = sub as f64 / cfg.substeps_per_pose as f64;
            let mut qs = [0.0; DOF];
            for j in 0..DOF {
                qs[j] = start_q[j] + (goal_q[j] - start_q[j]) * s;
            }
            frames = Panda.forward(&qs);
            opening = update_gripper(&mut sim, &frames, opening, closed, dt, cfg);
            sim.set_arm(&frames, opening);
            sim.step();
            // 3. Contact with a static obstacle, or forcing a part against its joint,
            // fails the episode.
            if let Some(contact) =
                sim.static_contact(&frames, opening).or_else(|| sim.press_contact(&frames, opening))
            {
                return Ok(finish(
                    Verdict::Collision {
                        pose: index,
                        part: contact.part.to_string(),
                        obstacle: contact.obstacle,
                    },
                    invalid_details,
                    executed,
                    &frames.tcp,
                ));
            }
        }
        q = goal_q;
        if target_q.is_some() {
            executed += 1;
        }
        // 5. Success at any pose boundary.
        if scene.goal.is_met(&sim.state(&frames.tcp)) {
            return Ok(finish(
                Verdict::Success { pose: Some(index) },
                invalid_details,
                executed,
                &frames.tcp,
            ));
        }
    }

    // The settle: the arm holds its last configuration, physics runs on.
    let settle_steps = (cfg.settle_s / dt).round() as usize;
    for _ in 0..settle_steps {
        opening = update_gripper(&mut sim, &frames, opening, closed, dt, cfg);
        sim.set_arm(&frames, opening);
        sim.step();
    }
    let verdict = if scene.goal.is_met(&sim.state(&frames.tcp)) {
        Verdict::Success { pose: None }
    } else {
        Verdict::ConditionNotMet
    };
    Ok(finish(verdict, invalid_details, executed, &frames.tcp))
}

/// Moves the fingers one time step towards the command, attaching an object when they close
/// on its grasp region and releasing it when they open. Returns the new opening.
fn update_gripper(
    sim: &mut Simulation,
    frames: &crate::robot::LinkFrames,
    opening: f64,
    closed: bool,
    dt: f64,
    cfg: &ExecuteConfig,
) -> f64 {
    let step = cfg.finger_speed * dt;
    if closed {
        if sim.grasped().is_some() {
            return opening;
        }
        let next = (opening - step).max(0.0);
        // The fingers reach the object when the opening comes down to its width.
        if let Some((index, width)) = sim.graspable_at(&frames.tcp)
            && next <= width + 0.004
            && opening >= width
        {
            sim.attach(index, &frames.hand);
            return next.max(width);
        }
        next
    } else {
        sim.release();
        (opening + step).min(GRIPPER_MAX_OPENING)
    }
}
