//! Realism tests of the benchmark's second six tasks (SB, SL, CB, TT, PK, IP): the expert's
//! motion moved a few centimetres (or turned, where the task is about orientation) fails, a
//! motion into an obstacle is a collision naming it, and executing is deterministic.

use nalgebra::{Point3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use read_motion::WorldPose;
use read_sim::expert::{Waypoint, min_jerk_motion, start_pose};
use read_sim::{
    Demonstration, ExecuteConfig, ExpertConfig, Scene, Task, Verdict, demonstrate, execute_world,
};

const PART_TWO: [Task; 6] = [Task::SB, Task::SL, Task::CB, Task::TT, Task::PK, Task::IP];

fn demo(task: Task, seed: u64) -> (Scene, Demonstration) {
    let scene = Scene::sample(task, seed, 64).unwrap();
    let d = demonstrate(&scene, &ExpertConfig::standard())
        .unwrap_or_else(|e| panic!("{task} seed {seed}: {e}"));
    (scene, d)
}

fn run(scene: &Scene, poses: &[WorldPose]) -> read_sim::Outcome {
    execute_world(scene, poses, &ExecuteConfig::standard()).unwrap()
}

/// The motion with every pose moved by `offset`.
fn shifted(poses: &[WorldPose], offset: Vector3<f64>) -> Vec<WorldPose> {
    poses.iter().map(|p| WorldPose { position: p.position + offset, ..*p }).collect()
}

/// The motion with every pose from the first closed-grip one on moved by `offset`, blended
/// in over `blend` poses (the grasp itself is left alone, the placing is moved).
fn shifted_after_grasp(poses: &[WorldPose], offset: Vector3<f64>, blend: usize) -> Vec<WorldPose> {
    let first_closed = poses.iter().position(|p| p.grip < 0.5).expect("the motion grasps");
    // Start moving once the hand has lifted: a quarter of the remaining motion later.
    let from = first_closed + (poses.len() - first_closed) / 4;
    poses
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let w = if i < from { 0.0 } else { ((i - from) as f64 / blend as f64).min(1.0) };
            WorldPose { position: p.position + offset * w, ..*p }
        })
        .collect()
}

/// The motion with its orientation turned by `angle` about the tool's own axis (the hand's
/// z axis), blended in over the first 20 poses (a jump at the start would only break the
/// joint speed limit), positions kept.
fn turned_about_tool_axis(poses: &[WorldPose], angle: f64) -> Vec<WorldPose> {
    poses
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let turn =
                Rotation3::from_axis_angle(&Vector3::z_axis(), angle * (i as f64 / 20.0).min(1.0));
            WorldPose { rotation: p.rotation * turn, ..*p }
        })
        .collect()
}

fn assert_fails(task: Task, seed: u64, what: &str, outcome: &read_sim::Outcome) {
    assert!(!outcome.is_success(), "{task} seed {seed}: {what} succeeded ({})", outcome.reason());
}

#[test]
fn standing_still_fails_every_new_task() {
    for task in PART_TWO {
        for seed in 0..3 {
            let scene = Scene::sample(task, seed, 64).unwrap();
            let still = vec![start_pose(&scene); 101];
            let outcome = run(&scene, &still);
            assert_eq!(outcome.verdict, Verdict::ConditionNotMet, "{task} seed {seed}");
        }
    }
}

#[test]
fn placing_four_centimetres_off_fails_stack_blocks_and_the_knife() {
    for task in [Task::SB, Task::PK] {
        for seed in [1, 2, 3] {
            let (scene, d) = demo(task, seed);
            // Along the support's own axes: the board is longer than it is wide.
            let support = scene.objects[1].pose.rotation;
            for axis in [Vector3::x(), -Vector3::y()] {
                let offset = support * axis * 0.04;
                let moved = shifted_after_grasp(d.motion.poses(), offset, 10);
                assert_fails(
                    task,
                    seed,
                    &format!("placing moved by {offset:?}"),
                    &run(&scene, &moved),
                );
            }
            let whole = shifted(d.motion.poses(), Vector3::new(0.03, 0.03, 0.0));
            assert_fails(task, seed, "the whole motion moved 4 cm", &run(&scene, &whole));
        }
    }
}

#[test]
fn pushing_from_five_centimetres_aside_or_short_fails_slide_block() {
    for seed in [1, 2, 3] {
        let (scene, d) = demo(Task::SL, seed);
        let block = scene.objects[0].pose.translation.vector;
        let target = scene.objects[1].pose.translation.vector;
        let along = Vector3::new(target.x - block.x, target.y - block.y, 0.0).normalize();
        let across = Vector3::new(-along.y, along.x, 0.0);
        for (what, offset) in [("aside", across * 0.05), ("short", -along * 0.05)] {
            let outcome = run(&scene, &shifted(d.motion.poses(), offset));
            assert_fails(Task::SL, seed, what, &outcome);
        }
    }
}

#[test]
fn inserting_a_centimetre_off_the_hole_fails() {
    for seed in [1, 2, 3] {
        let (scene, d) = demo(Task::IP, seed);
        for offset in [Vector3::new(0.01, 0.0, 0.0), Vector3::new(0.0, 0.01, 0.0)] {
            let moved = shifted_after_grasp(d.motion.poses(), offset, 10);
            assert_fails(
                Task::IP,
                seed,
                &format!("insertion moved by {offset:?}"),
                &run(&scene, &moved),
            );
        }
    }
}

/// Both senses of a turn by `degrees` about the tool axis fail; at least one keeps the
/// wrist in range, so the physics, not the IK, decides.
fn assert_turned_grasps_fail(task: Task, degrees: f64) {
    for seed in [1, 2, 3] {
        let (scene, d) = demo(task, seed);
        let mut physical = 0;
        for angle in [degrees.to_radians(), -degrees.to_radians()] {
            let outcome = run(&scene, &turned_about_tool_axis(d.motion.poses(), angle));
            assert_fails(task, seed, &format!("a grasp turned {angle:.2} rad"), &outcome);
            if !matches!(outcome.verdict, Verdict::OutOfControl { .. }) {
                physical += 1;
            }
        }
        assert!(physical > 0, "{task} seed {seed}: both turned grasps were out of control");
    }
}

#[test]
fn grasping_the_knife_turned_thirty_degrees_fails() {
    // Beyond the 20 deg a bar tolerates, the fingers close on the knife askew.
    assert_turned_grasps_fail(Task::PK, 30.0);
}

#[test]
fn grasping_the_lever_along_its_length_fails() {
    // A quarter turn puts the fingers along the bar, which is longer than they open. (A
    // smaller turn can still work the lever like a spanner, as it would a real one.)
    assert_turned_grasps_fail(Task::TT, 90.0);
}

#[test]
fn turning_the_tap_without_turning_the_hand_fails() {
    // The expert's positions with the grasp orientation held throughout: the lever cannot
    // follow a hand that does not turn with it, and slips out of the fingers.
    for seed in [1, 2, 3] {
        let (scene, d) = demo(Task::TT, seed);
        let poses = d.motion.poses();
        let grasp = poses.iter().position(|p| p.grip < 0.5).unwrap();
        let held: Vec<WorldPose> =
            poses
                .iter()
                .enumerate()
                .map(|(i, p)| {
                    if i > grasp { WorldPose { rotation: poses[grasp].rotation, ..*p } } else { *p }
                })
                .collect();
        assert_fails(Task::TT, seed, "an unturned hand", &run(&scene, &held));
    }
}

#[test]
fn passing_over_the_lid_or_stopping_half_way_fails_close_box() {
    // The lid closes from a push anywhere on it, so sideways shifts of a few centimetres
    // still close it (as they would a real lid); raised 4 cm the fingers pass over it, and
    // a push that stops half-way along the arc leaves it open.
    for seed in [1, 2, 3] {
        let (scene, d) = demo(Task::CB, seed);
        let raised = shifted(d.motion.poses(), Vector3::new(0.0, 0.0, 0.04));
        assert_fails(Task::CB, seed, "raised 4 cm", &run(&scene, &raised));

        let read_sim::Dynamics::Revolute { hinge, axis, upper: open, .. } =
            scene.objects[1].dynamics
        else {
            panic!("the lid is not revolute");
        };
        let (hinge, axis) = (Point3::from(Vector3::from(hinge)), Vector3::from(axis));
        let closed_direction = -(scene.objects[0].pose.rotation * Vector3::x());
        // The TCP's angle about the hinge from the closed lid's direction.
        let angle = |p: &WorldPose| {
            let r = p.position - hinge;
            let r = r - axis * r.dot(&axis);
            r.angle(&closed_direction)
        };
        let poses = d.motion.poses();
        let contact = poses.iter().position(|p| angle(p) < open + 0.1).expect("reaches the lid");
        let half = contact
            + poses[contact..].iter().position(|p| angle(p) < open / 2.0).expect("pushes on");
        let stopped: Vec<WorldPose> = poses
            .iter()
            .enumerate()
            .map(|(i, p)| if i > half { poses[half] } else { *p })
            .collect();
        assert_fails(Task::CB, seed, "a push stopped half-way", &run(&scene, &stopped));
    }
}

#[test]
fn turning_the_tap_from_two_centimetres_above_fails() {
    for seed in [1, 2, 3] {
        let (scene, d) = demo(Task::TT, seed);
        let raised = shifted(d.motion.poses(), Vector3::new(0.0, 0.0, 0.02));
        assert_fails(Task::TT, seed, "raised 2 cm", &run(&scene, &raised));
    }
}

/// A straight, slow descent from the start posture to `point` from `height` above it
/// (gripper closed).
fn descent_to(scene: &Scene, point: Point3<f64>, height: f64) -> Vec<WorldPose> {
    let start = start_pose(scene);
    let above = Point3::new(point.x, point.y, point.z + height);
    let waypoints = [
        Waypoint { position: above, rotation: start.rotation, grip: 0.0, duration: 3.0 },
        Waypoint { position: point, rotation: start.rotation, grip: 0.0, duration: 3.0 },
        Waypoint { position: point, rotation: start.rotation, grip: 0.0, duration: 1.0 },
    ];
    min_jerk_motion(&start, &waypoints, 101).unwrap()
}

#[test]
fn a_motion_into_an_obstacle_is_a_collision_naming_it() {
    for seed in [0, 1] {
        for (task, obstacle) in [
            (Task::SB, "table"),
            (Task::SL, "table"),
            (Task::CB, "box"),
            (Task::TT, "lever"),
            (Task::PK, "board"),
            (Task::IP, "hole block"),
        ] {
            let scene = Scene::sample(task, seed, 64).unwrap();
            let point = match obstacle {
                // Beside the blocks, into the table top.
                "table" => {
                    let p = scene.objects[0].pose.translation.vector;
                    let q = scene.objects[1].pose.translation.vector;
                    Point3::new((p.x + q.x) / 2.0, (p.y + q.y) / 2.0, -0.02)
                }
                // Onto the far half of a side wall of the box (the lid stands over the near
                // wall), from above the open lid's top, so the arm does not meet the lid.
                "box" => {
                    scene.objects[0].pose
                        * Point3::new(-0.04, read_sim::task::BOX_HALF_WIDTH - 0.005, 0.04)
                }
                // Down onto the lever, pressing it against its joint (the tap below).
                "lever" => Point3::from(scene.objects[1].pose.translation.vector),
                // Onto a wall of the hole block, beside the hole.
                "hole block" => scene.objects[1].pose * Point3::new(0.04, 0.0, 0.0),
                name => {
                    let i = scene.object_index(name).unwrap();
                    Point3::from(scene.objects[i].pose.translation.vector)
                }
            };
            let height = if task == Task::CB { 0.3 } else { 0.15 };
            let outcome = run(&scene, &descent_to(&scene, point, height));
            match &outcome.verdict {
                Verdict::Collision { obstacle: hit, .. } => {
                    assert_eq!(hit, obstacle, "{task} seed {seed}: {:?}", outcome.verdict)
                }
                other => panic!(
                    "{task} seed {seed}: expected a collision with {obstacle}, got {other:?}"
                ),
            }
        }
    }
}

#[test]
fn a_sideways_motion_into_the_tap_is_a_collision_naming_it() {
    for seed in [0, 1] {
        let scene = Scene::sample(Task::TT, seed, 64).unwrap();
        // Low, and across the lever, so the tap's body is what the fingers meet first.
        let centre = scene.objects[0].pose.translation.vector;
        let tap = Point3::new(centre.x, centre.y, 0.03);
        let across = scene.objects[1].pose.rotation * Vector3::y();
        let across = if across.x > 0.0 { across } else { -across };
        let start = start_pose(&scene);
        let beside = tap - across * 0.12;
        let waypoints = [
            Waypoint {
                position: beside + Vector3::z() * 0.15,
                rotation: start.rotation,
                grip: 0.0,
                duration: 3.0,
            },
            Waypoint { position: beside, rotation: start.rotation, grip: 0.0, duration: 2.0 },
            Waypoint { position: tap, rotation: start.rotation, grip: 0.0, duration: 3.0 },
        ];
        let outcome = run(&scene, &min_jerk_motion(&start, &waypoints, 101).unwrap());
        match &outcome.verdict {
            Verdict::Collision { obstacle, .. } => assert_eq!(obstacle, "tap", "seed {seed}"),
            other => panic!("seed {seed}: expected a collision with the tap, got {other:?}"),
        }
    }
}

#[test]
fn executing_a_new_task_twice_gives_the_same_outcome() {
    for task in PART_TWO {
        let (scene, d) = demo(task, 21);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let poses: Vec<WorldPose> = d
            .motion
            .poses()
            .iter()
            .map(|p| {
                let mut q = *p;
                q.position.y += rng.random_range(-0.003..0.003);
                q
            })
            .collect();
        assert_eq!(run(&scene, &poses), run(&scene, &poses), "{task}");
    }
}
