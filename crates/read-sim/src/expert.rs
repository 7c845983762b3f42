//! Scripted experts: per task, randomised waypoints joined by minimum-jerk segments and
//! resampled to `S` poses. A demonstration is kept only if its execution succeeds.

use nalgebra::{Point3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use read_motion::resample::{resample_timed, slerp};
use read_motion::{GRIP_CLOSED, GRIP_OPEN, WorldMotion, WorldPose};
use std::f64::consts::{FRAC_PI_2, PI};

use crate::error::SimError;
use crate::execute::{ExecuteConfig, Outcome, execute_world};
use crate::robot::Panda;
use crate::scene::{Dynamics, Scene};
use crate::task::{BUTTON_CAP_HALF_HEIGHT, HANDLE_HEIGHT, HANDLE_STANDOFF, Task};

mod part2;

/// A target of the scripted motion: where the TCP goes, how it is turned, the grip on the
/// way, and how long the segment towards it takes (relative units).
#[derive(Debug, Clone, Copy)]
pub struct Waypoint {
    /// TCP position.
    pub position: Point3<f64>,
    /// TCP rotation.
    pub rotation: Rotation3<f64>,
    /// Grip during the segment (1 open, 0 closed).
    pub grip: f64,
    /// Relative duration of the segment that ends here.
    pub duration: f64,
}

/// The minimum-jerk time scaling `10 t^3 - 15 t^4 + 6 t^5`.
pub fn min_jerk(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

/// Joins waypoints from `start` with minimum-jerk segments (position lerp, rotation slerp,
/// both along the same scaling; the grip switches at the segment start) and resamples the
/// result to `horizon` poses at uniform times.
///
/// # Errors
/// Fewer than one waypoint or a non-positive duration.
pub fn min_jerk_motion(
    start: &WorldPose,
    waypoints: &[Waypoint],
    horizon: usize,
) -> Result<Vec<WorldPose>, SimError> {
    const SAMPLES_PER_SEGMENT: usize = 24;
    if waypoints.is_empty() {
        return Err(SimError::InvalidMotion("an expert needs at least one waypoint".into()));
    }
    let mut times = vec![0.0];
    let mut poses = vec![*start];
    let mut t0 = 0.0;
    let mut from = *start;
    for (i, w) in waypoints.iter().enumerate() {
        if w.duration.is_nan() || w.duration <= 0.0 {
            return Err(SimError::InvalidMotion(format!(
                "waypoint {i} has duration {}",
                w.duration
            )));
        }
        for k in 1..=SAMPLES_PER_SEGMENT {
            let tau = k as f64 / SAMPLES_PER_SEGMENT as f64;
            let s = min_jerk(tau);
            let position = from.position + (w.position - from.position) * s;
            let rotation = slerp(&from.rotation, &w.rotation, s);
            times.push(t0 + w.duration * tau);
            poses.push(WorldPose { position, rotation, grip: w.grip });
        }
        t0 += w.duration;
        from = WorldPose { position: w.position, rotation: w.rotation, grip: w.grip };
    }
    Ok(resample_timed(&times, &poses, horizon)?)
}

/// The TCP pose of the robot's start posture (grip open).
pub fn start_pose(scene: &Scene) -> WorldPose {
    let tcp = Panda.tcp(&scene.start_joints);
    WorldPose {
        position: Point3::from(tcp.translation.vector),
        rotation: tcp.rotation.to_rotation_matrix(),
        grip: GRIP_OPEN,
    }
}

/// The start posture's (top-down) TCP rotation turned by `yaw` about world z.
fn down(scene: &Scene, yaw: f64) -> Rotation3<f64> {
    Rotation3::from_axis_angle(&Vector3::z_axis(), yaw) * start_pose(scene).rotation
}

/// A scripted expert's demonstration of a scene.
#[derive(Debug, Clone)]
pub struct Demonstration {
    /// The world-frame motion.
    pub motion: WorldMotion,
    /// Its execution outcome (successful).
    pub outcome: Outcome,
    /// Which expert attempt produced it (0-based).
    pub attempt: u32,
    /// The homotopy chosen ("left"/"right" for RW, "clockwise"/"counter-clockwise" for TT,
    /// "" otherwise).
    pub variant: &'static str,
}

/// Settings of the expert.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExpertConfig {
    /// Poses per motion.
    pub horizon: usize,
    /// Attempts (fresh random variations) before giving up on a scene.
    pub attempts: u32,
    /// How the candidate motions are executed.
    pub execute: ExecuteConfig,
}

impl ExpertConfig {
    /// 101 poses, 3 attempts, standard execution.
    pub fn standard() -> Self {
        Self {
            horizon: read_motion::DEFAULT_HORIZON,
            attempts: 3,
            execute: ExecuteConfig::standard(),
        }
    }
}

/// One randomised candidate motion for a scene (not yet checked by execution); `rng`
/// drives the variation.
///
/// # Errors
/// A scene whose objects do not match its task.
pub fn propose(
    scene: &Scene,
    rng: &mut ChaCha8Rng,
    horizon: usize,
) -> Result<(Vec<WorldPose>, &'static str), SimError> {
    let start = start_pose(scene);
    let fail = |reason: &str| SimError::ExpertFailed {
        task: scene.task.code(),
        seed: scene.seed,
        reason: reason.into(),
    };
    let pos = |name: &str| -> Result<Point3<f64>, SimError> {
        let i = scene.object_index(name).ok_or_else(|| fail(&format!("no object `{name}`")))?;
        Ok(Point3::from(scene.objects[i].pose.translation.vector))
    };
    let mut variant = "";
    let waypoints: Vec<Waypoint> = match scene.task {
        Task::RT => {
            let target = pos("target")?;
            let yaw = rng.random_range(-0.6..0.6);
            let r = down(scene, yaw);
            let offset = Vector3::new(
                rng.random_range(-0.008..0.008),
                rng.random_range(-0.008..0.008),
                rng.random_range(-0.008..0.008),
            );
            let mut w = Vec::new();
            if rng.random_bool(0.5) {
                let above = target + Vector3::new(0.0, 0.0, rng.random_range(0.05..0.12));
                w.push(Waypoint {
                    position: above,
                    rotation: r,
                    grip: GRIP_OPEN,
                    duration: jitter(rng, 3.0),
                });
            }
            w.push(Waypoint {
                position: target + offset,
                rotation: r,
                grip: GRIP_OPEN,
                duration: jitter(rng, 3.0),
            });
            w.push(Waypoint {
                position: target + offset,
                rotation: r,
                grip: GRIP_OPEN,
                duration: jitter(rng, 1.0),
            });
            w
        }
        Task::PB => {
            let cap = pos("button")?;
            let cap_top = cap.z + BUTTON_CAP_HALF_HEIGHT;
            let r = down(scene, rng.random_range(-FRAC_PI_2..FRAC_PI_2));
            let xy = Vector3::new(
                cap.x + rng.random_range(-0.004..0.004),
                cap.y + rng.random_range(-0.004..0.004),
                0.0,
            );
            let above = Point3::new(xy.x, xy.y, cap_top + rng.random_range(0.06..0.12));
            // The fingertips end 5 mm past the TCP: press them 10-13 mm into the cap's travel.
            let press = Point3::new(xy.x, xy.y, cap_top + 0.005 - rng.random_range(0.010..0.013));
            vec![
                Waypoint {
                    position: above,
                    rotation: r,
                    grip: GRIP_CLOSED,
                    duration: jitter(rng, 3.0),
                },
                Waypoint {
                    position: press,
                    rotation: r,
                    grip: GRIP_CLOSED,
                    duration: jitter(rng, 2.0),
                },
                Waypoint {
                    position: press,
                    rotation: r,
                    grip: GRIP_CLOSED,
                    duration: jitter(rng, 0.8),
                },
                Waypoint {
                    position: above,
                    rotation: r,
                    grip: GRIP_CLOSED,
                    duration: jitter(rng, 1.5),
                },
            ]
        }
        Task::PC => {
            let cup = pos("red cup")?;
            let yaw = rng.random_range(-FRAC_PI_2..FRAC_PI_2);
            // Tilt about the finger axis: the fingers stay parallel to the cup's wall.
            let tilt = rng.random_range(-0.3..0.3);
            let r = down(scene, yaw) * Rotation3::from_axis_angle(&Vector3::y_axis(), tilt);
            let approach = r * Vector3::z();
            let grasp = Point3::new(cup.x, cup.y, cup.z + 0.015 + rng.random_range(-0.01..0.01));
            let pre = grasp - approach * rng.random_range(0.08..0.14);
            let lift = grasp + Vector3::new(0.0, 0.0, rng.random_range(0.15..0.2));
            vec![
                Waypoint {
                    position: pre,
                    rotation: r,
                    grip: GRIP_OPEN,
                    duration: jitter(rng, 3.0),
                },
                Waypoint {
                    position: grasp,
                    rotation: r,
                    grip: GRIP_OPEN,
                    duration: jitter(rng, 1.5),
                },
                Waypoint {
                    position: grasp,
                    rotation: r,
                    grip: GRIP_CLOSED,
                    duration: jitter(rng, 0.8),
                },
                Waypoint {
                    position: lift,
                    rotation: r,
                    grip: GRIP_CLOSED,
                    duration: jitter(rng, 2.0),
                },
                Waypoint {
                    position: lift,
                    rotation: r,
                    grip: GRIP_CLOSED,
                    duration: jitter(rng, 0.5),
                },
            ]
        }
        Task::PR => {
            let cube_i = scene.object_index("cube").ok_or_else(|| fail("no cube"))?;
            let cube = pos("cube")?;
            let bin = pos("bin")?;
            let (_, _, cube_yaw) = scene.objects[cube_i].pose.rotation.euler_angles();
            // Fingers on two opposite faces: the cube's yaw modulo 90 deg, near the default.
            let yaw = (cube_yaw / FRAC_PI_2).fract() * FRAC_PI_2;
            let yaw = yaw + if rng.random_bool(0.5) { FRAC_PI_2 } else { 0.0 };
            let yaw = if yaw > FRAC_PI_2 { yaw - PI } else { yaw } + rng.random_range(-0.06..0.06);
            let r = down(scene, yaw);
            let grasp = Point3::new(cube.x, cube.y, cube.z + rng.random_range(-0.003..0.004));
            let above = grasp + Vector3::new(0.0, 0.0, rng.random_range(0.08..0.12));
            let carry = rng.random_range(0.2..0.26);
            let lift = Point3::new(grasp.x, grasp.y, carry);
            let over = Point3::new(
                bin.x + rng.random_range(-0.02..0.02),
                bin.y + rng.random_range(-0.02..0.02),
                carry,
            );
            let drop = Point3::new(over.x, over.y, rng.random_range(0.14..0.17));
            let r_drop = down(scene, yaw + rng.random_range(-0.3..0.3));
            vec![
                Waypoint {
                    position: above,
                    rotation: r,
                    grip: GRIP_OPEN,
                    duration: jitter(rng, 2.5),
                },
                Waypoint {
                    position: grasp,
                    rotation: r,
                    grip: GRIP_OPEN,
                    duration: jitter(rng, 1.2),
                },
                Waypoint {
                    position: grasp,
                    rotation: r,
                    grip: GRIP_CLOSED,
                    duration: jitter(rng, 0.7),
                },
                Waypoint {
                    position: lift,
                    rotation: r,
                    grip: GRIP_CLOSED,
                    duration: jitter(rng, 1.5),
                },
                Waypoint {
                    position: over,
                    rotation: r_drop,
                    grip: GRIP_CLOSED,
                    duration: jitter(rng, 2.0),
                },
                Waypoint {
                    position: drop,
                    rotation: r_drop,
                    grip: GRIP_CLOSED,
                    duration: jitter(rng, 1.0),
                },
                Waypoint {
                    position: drop,
                    rotation: r_drop,
                    grip: GRIP_OPEN,
                    duration: jitter(rng, 0.6),
                },
                Waypoint {
                    position: drop + Vector3::new(0.0, 0.0, 0.08),
                    rotation: r_drop,
                    grip: GRIP_OPEN,
                    duration: jitter(rng, 0.8),
                },
            ]
        }
        Task::RW => {
            let target = pos("target")?;
            let wall_i = scene.object_index("wall").ok_or_else(|| fail("no wall"))?;
            let wall = &scene.objects[wall_i];
            let half_width = match wall.parts[0].shape {
                crate::scene::Shape::Cuboid { half_extents } => half_extents[1],
                _ => return Err(fail("the wall is not a box")),
            };
            let wall_x = wall.pose.translation.x;
            let wall_y = wall.pose.translation.y;
            let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            variant = if side > 0.0 { "left" } else { "right" };
            // The hand turns to point sideways (a roll about world x), so the wrist and
            // forearm stay beyond the wall's end while the fingertips reach behind it.
            let roll = -side * (FRAC_PI_2 + rng.random_range(-0.15..0.15));
            let r = Rotation3::from_axis_angle(&Vector3::x_axis(), roll)
                * Rotation3::from_axis_angle(&Vector3::z_axis(), rng.random_range(-0.15..0.15))
                * start_pose(scene).rotation;
            let before = Point3::new(
                wall_x - rng.random_range(0.08..0.12),
                wall_y + side * (half_width + rng.random_range(0.2..0.25)),
                target.z + rng.random_range(0.0..0.06),
            );
            let after = Point3::new(
                target.x + rng.random_range(-0.01..0.01),
                wall_y + side * (half_width + rng.random_range(0.16..0.2)),
                target.z + rng.random_range(-0.01..0.02),
            );
            let offset = Vector3::new(
                rng.random_range(-0.006..0.006),
                rng.random_range(-0.006..0.006),
                rng.random_range(-0.006..0.006),
            );
            vec![
                Waypoint {
                    position: before,
                    rotation: r,
                    grip: GRIP_OPEN,
                    duration: jitter(rng, 4.5),
                },
                Waypoint {
                    position: after,
                    rotation: r,
                    grip: GRIP_OPEN,
                    duration: jitter(rng, 2.0),
                },
                Waypoint {
                    position: target + offset,
                    rotation: r,
                    grip: GRIP_OPEN,
                    duration: jitter(rng, 2.0),
                },
                Waypoint {
                    position: target + offset,
                    rotation: r,
                    grip: GRIP_OPEN,
                    duration: jitter(rng, 0.8),
                },
            ]
        }
        Task::OD => {
            let drawer_i = scene.object_index("drawer").ok_or_else(|| fail("no drawer"))?;
            let drawer = &scene.objects[drawer_i];
            let Dynamics::Prismatic { axis, .. } = drawer.dynamics else {
                return Err(fail("the drawer is not prismatic"));
            };
            let out = Vector3::from(axis).normalize();
            let handle = drawer.pose * Point3::new(HANDLE_STANDOFF, 0.0, 0.0);
            debug_assert!((handle.z - HANDLE_HEIGHT).abs() < 1e-9);
            // Top-down, the fingers closing along the pull direction around the bar (hand
            // y = -out keeps joint 7 well inside its range).
            let yaw = (-out.x).atan2(out.y);
            let yaw = yaw + rng.random_range(-0.1..0.1);
            let r = down(scene, yaw);
            let grasp = handle
                + out * rng.random_range(-0.003..0.003)
                + Vector3::new(0.0, 0.0, rng.random_range(-0.003..0.003));
            let pre = grasp
                + Vector3::new(
                    rng.random_range(-0.01..0.01),
                    rng.random_range(-0.01..0.01),
                    rng.random_range(0.07..0.12),
                );
            let pulled = grasp + out * rng.random_range(0.135..0.15);
            vec![
                Waypoint {
                    position: pre,
                    rotation: r,
                    grip: GRIP_OPEN,
                    duration: jitter(rng, 3.0),
                },
                Waypoint {
                    position: grasp,
                    rotation: r,
                    grip: GRIP_OPEN,
                    duration: jitter(rng, 1.5),
                },
                Waypoint {
                    position: grasp,
                    rotation: r,
                    grip: GRIP_CLOSED,
                    duration: jitter(rng, 0.7),
                },
                Waypoint {
                    position: pulled,
                    rotation: r,
                    grip: GRIP_CLOSED,
                    duration: jitter(rng, 2.5),
                },
                Waypoint {
                    position: pulled,
                    rotation: r,
                    grip: GRIP_CLOSED,
                    duration: jitter(rng, 0.5),
                },
            ]
        }
        Task::SB | Task::SL | Task::CB | Task::TT | Task::PK | Task::IP => {
            let (waypoints, homotopy) = part2::propose(scene, rng)?;
            variant = homotopy;
            waypoints
        }
    };
    Ok((min_jerk_motion(&start, &waypoints, horizon)?, variant))
}

/// A relative duration varied by -20% .. +25%.
fn jitter(rng: &mut ChaCha8Rng, base: f64) -> f64 {
    base * rng.random_range(0.8..1.25)
}

/// The expert's random stream for a scene (independent of the scene sampler's).
pub fn expert_rng(scene: &Scene) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(
        scene.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ ((scene.task as u64 + 1) << 56) ^ 0xE4E7,
    )
}

/// Runs the expert on a scene: up to `cfg.attempts` randomised candidates, each executed;
/// the first that succeeds is returned.
///
/// # Errors
/// [`SimError::ExpertFailed`] naming the last failure when no attempt succeeds.
pub fn demonstrate(scene: &Scene, cfg: &ExpertConfig) -> Result<Demonstration, SimError> {
    let mut rng = expert_rng(scene);
    let mut last = String::new();
    for attempt in 0..cfg.attempts {
        let (poses, variant) = propose(scene, &mut rng, cfg.horizon)?;
        let outcome = execute_world(scene, &poses, &cfg.execute)?;
        if outcome.is_success() {
            return Ok(Demonstration {
                motion: WorldMotion::new(poses),
                outcome,
                attempt,
                variant,
            });
        }
        last = outcome.reason();
    }
    Err(SimError::ExpertFailed {
        task: scene.task.code(),
        seed: scene.seed,
        reason: format!("{} attempts failed, last: {last}", cfg.attempts),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn min_jerk_has_the_right_shape() {
        assert_eq!(min_jerk(0.0), 0.0);
        assert_eq!(min_jerk(1.0), 1.0);
        assert_relative_eq!(min_jerk(0.5), 0.5);
        // Zero velocity at both ends (finite differences).
        assert!(min_jerk(1e-4) < 1e-10);
        assert!(1.0 - min_jerk(1.0 - 1e-4) < 1e-10);
    }

    #[test]
    fn motion_starts_at_start_and_ends_at_last_waypoint() {
        let scene = Scene::sample(Task::RT, 3, 64).unwrap();
        let start = start_pose(&scene);
        let end = Point3::new(0.5, 0.1, 0.2);
        let w = [Waypoint { position: end, rotation: start.rotation, grip: 0.0, duration: 1.0 }];
        let m = min_jerk_motion(&start, &w, 101).unwrap();
        assert_eq!(m.len(), 101);
        assert_relative_eq!((m[0].position - start.position).norm(), 0.0, epsilon = 1e-12);
        assert_relative_eq!((m[100].position - end).norm(), 0.0, epsilon = 1e-12);
        // Mid-way is half-way (min-jerk is symmetric).
        let mid = start.position + (end - start.position) * 0.5;
        assert!((m[50].position - mid).norm() < 1e-3);
    }
}
