//! Realism tests: the benchmark must reject motions a physical robot would fail with, and
//! accept the experts' demonstrations.

use nalgebra::{Point3, Vector3};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use read_motion::WorldPose;
use read_sim::expert::{Waypoint, min_jerk_motion, start_pose};
use read_sim::{
    Demonstration, ExecuteConfig, ExpertConfig, Scene, Task, Verdict, demonstrate, execute,
    execute_world,
};

fn demo(task: Task, seed: u64) -> (Scene, Demonstration) {
    let scene = Scene::sample(task, seed, 64).unwrap();
    let d = demonstrate(&scene, &ExpertConfig::standard())
        .unwrap_or_else(|e| panic!("{task} seed {seed}: {e}"));
    (scene, d)
}

#[test]
fn experts_succeed_on_a_sample_of_every_task() {
    // The full 200-seed rates are measured by the `expert_survey` example and `cargo xtask
    // datasets`; this checks a small sample quickly.
    for task in Task::ALL {
        let mut ok = 0;
        let seeds = 6;
        for seed in 1000..1000 + seeds {
            let scene = Scene::sample(task, seed, 64).unwrap();
            if let Ok(d) = demonstrate(&scene, &ExpertConfig::standard()) {
                assert!(d.outcome.is_success());
                ok += 1;
            }
        }
        assert!(ok >= seeds - 1, "{task}: expert succeeded on {ok}/{seeds}");
    }
}

#[test]
fn demonstrations_succeed_again_through_the_camera_frame() {
    for task in [Task::PC, Task::OD] {
        let (scene, d) = demo(task, 5);
        let motion = d.motion.to_camera(&scene.camera).unwrap();
        let outcome = execute(&scene, &motion, &ExecuteConfig::standard()).unwrap();
        assert!(outcome.is_success(), "{task}: {}", outcome.reason());
    }
}

#[test]
fn stopping_five_centimetres_short_fails_reach_target() {
    for seed in [1, 2, 3] {
        let (scene, d) = demo(Task::RT, seed);
        let target = Point3::from(scene.objects[0].pose.translation.vector);
        // Every pose is kept at least 5 cm from the target's centre.
        let short: Vec<WorldPose> = d
            .motion
            .poses()
            .iter()
            .map(|p| {
                let offset = p.position - target;
                let dist = offset.norm();
                let mut q = *p;
                if dist < 0.05 {
                    let dir = if dist > 1e-9 { offset / dist } else { Vector3::z() };
                    q.position = target + dir * 0.05;
                }
                q
            })
            .collect();
        let outcome = execute_world(&scene, &short, &ExecuteConfig::standard()).unwrap();
        assert_eq!(outcome.verdict, Verdict::ConditionNotMet, "seed {seed}: {}", outcome.reason());
    }
}

#[test]
fn a_motion_through_the_wall_is_a_collision() {
    let scene = Scene::sample(Task::RW, 4, 64).unwrap();
    let target = Point3::from(scene.objects[0].pose.translation.vector);
    let wall_x = scene.objects[1].pose.translation.x;
    let start = start_pose(&scene);
    let r = start.rotation;
    let waypoints = [
        Waypoint {
            position: Point3::new(wall_x - 0.12, target.y, target.z),
            rotation: r,
            grip: 1.0,
            duration: 3.0,
        },
        Waypoint { position: target, rotation: r, grip: 1.0, duration: 2.0 },
        Waypoint { position: target, rotation: r, grip: 1.0, duration: 1.0 },
    ];
    let poses = min_jerk_motion(&start, &waypoints, 101).unwrap();
    let outcome = execute_world(&scene, &poses, &ExecuteConfig::standard()).unwrap();
    match &outcome.verdict {
        Verdict::Collision { obstacle, .. } => assert_eq!(obstacle, "wall"),
        other => panic!("expected a collision with the wall, got {other:?}"),
    }
}

#[test]
fn shuffled_demonstrations_fail() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for task in [Task::PC, Task::PR, Task::OD, Task::RT] {
        let (scene, d) = demo(task, 11);
        let mut poses = d.motion.poses().to_vec();
        poses.shuffle(&mut rng);
        let outcome = execute_world(&scene, &poses, &ExecuteConfig::standard()).unwrap();
        assert!(!outcome.is_success(), "{task}: shuffled motion succeeded ({})", outcome.reason());
    }
}

#[test]
fn two_centimetre_noise_fails_push_button_more_often_than_not() {
    let normal = Normal::new(0.0, 0.02).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let trials = 10;
    let mut failures = 0;
    for seed in 0..trials {
        let (scene, d) = demo(Task::PB, seed);
        let noisy: Vec<WorldPose> = d
            .motion
            .poses()
            .iter()
            .map(|p| {
                let mut q = *p;
                q.position += Vector3::new(
                    normal.sample(&mut rng),
                    normal.sample(&mut rng),
                    normal.sample(&mut rng),
                );
                q
            })
            .collect();
        let outcome = execute_world(&scene, &noisy, &ExecuteConfig::standard()).unwrap();
        if !outcome.is_success() {
            failures += 1;
        }
    }
    assert!(failures * 2 > trials, "only {failures}/{trials} noisy presses failed");
}

#[test]
fn executing_twice_gives_the_same_outcome() {
    for task in [Task::PR, Task::PB] {
        let (scene, d) = demo(task, 21);
        // Perturb slightly so the run is not just the (already checked) expert run.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let poses: Vec<WorldPose> = d
            .motion
            .poses()
            .iter()
            .map(|p| {
                let mut q = *p;
                q.position.x += rng.random_range(-0.003..0.003);
                q
            })
            .collect();
        let a = execute_world(&scene, &poses, &ExecuteConfig::standard()).unwrap();
        let b = execute_world(&scene, &poses, &ExecuteConfig::standard()).unwrap();
        assert_eq!(a, b);
    }
}

#[test]
fn unreachable_motions_are_out_of_control() {
    let scene = Scene::sample(Task::RT, 0, 64).unwrap();
    let start = start_pose(&scene);
    let far: Vec<WorldPose> = (0..101)
        .map(|i| {
            let mut p = start;
            p.position = Point3::new(1.6, 0.0, 0.3 + 0.001 * i as f64);
            p
        })
        .collect();
    let outcome = execute_world(&scene, &far, &ExecuteConfig::standard()).unwrap();
    assert_eq!(outcome.verdict, Verdict::OutOfControl { invalid: 11 });
    assert_eq!(outcome.reason(), "out-of-control(11)");
}

#[test]
fn pressing_the_button_without_holding_it_down_fails() {
    // The same demonstration lifted 2 cm: the fingers stop above the cap's travel.
    let (scene, d) = demo(Task::PB, 3);
    let lifted: Vec<WorldPose> = d
        .motion
        .poses()
        .iter()
        .map(|p| {
            let mut q = *p;
            q.position.z += 0.02;
            q
        })
        .collect();
    let outcome = execute_world(&scene, &lifted, &ExecuteConfig::standard()).unwrap();
    assert_eq!(outcome.verdict, Verdict::ConditionNotMet, "{}", outcome.reason());
}

#[test]
fn a_cup_lifted_without_closing_the_gripper_stays_on_the_table() {
    let (scene, d) = demo(Task::PC, 8);
    let open: Vec<WorldPose> =
        d.motion.poses().iter().map(|p| WorldPose { grip: 1.0, ..*p }).collect();
    let outcome = execute_world(&scene, &open, &ExecuteConfig::standard()).unwrap();
    assert!(!outcome.is_success(), "{}", outcome.reason());
}
