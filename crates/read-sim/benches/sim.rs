//! Simulator benchmarks: rendering at three resolutions, one full execution, the IK solves
//! of that execution alone, one expert, and every task's render and execution.
//! `cargo bench -p read-sim --bench sim` (`-- tasks/` for the per-task pair only).

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use read_sim::{
    ExecuteConfig, ExpertConfig, IkConfig, Panda, RayScene, RenderConfig, Scene, Task, demonstrate,
    execute_world, front_camera,
};

fn render(c: &mut Criterion) {
    let scene = Scene::sample(Task::PR, 3, 128).expect("scene");
    let shapes = RayScene::from_scene(&scene);
    let cfg = RenderConfig::standard();
    let mut group = c.benchmark_group("render");
    for res in [64u32, 128, 256] {
        let camera = front_camera(res).expect("camera");
        group.bench_with_input(BenchmarkId::from_parameter(res), &res, |b, _| {
            b.iter(|| black_box(shapes.render(&camera, &cfg)))
        });
    }
    group.finish();
}

fn execute(c: &mut Criterion) {
    let scene = Scene::sample(Task::PR, 3, 128).expect("scene");
    let demo = demonstrate(&scene, &ExpertConfig::standard()).expect("demo");
    let poses = demo.motion.poses().to_vec();
    let cfg = ExecuteConfig::standard();
    c.bench_function("execute/PR 101 poses", |b| {
        b.iter(|| black_box(execute_world(&scene, &poses, &cfg).expect("execute")))
    });
}

/// The 101 IK solves of one execution, each warm-started from the previous solution as
/// `execute` does, without the physics around them.
fn inverse_kinematics(c: &mut Criterion) {
    let scene = Scene::sample(Task::PR, 3, 128).expect("scene");
    let demo = demonstrate(&scene, &ExpertConfig::standard()).expect("demo");
    let targets: Vec<Isometry3<f64>> = demo
        .motion
        .poses()
        .iter()
        .map(|p| {
            Isometry3::from_parts(
                Translation3::from(p.position.coords),
                UnitQuaternion::from_rotation_matrix(&p.rotation),
            )
        })
        .collect();
    let cfg = IkConfig::standard();
    c.bench_function("ik/PR 101 poses warm-started", |b| {
        b.iter(|| {
            let mut q = scene.start_joints;
            for target in &targets {
                q = Panda.inverse(target, &q, &cfg).joints;
            }
            black_box(q)
        })
    });
}

fn expert(c: &mut Criterion) {
    let scene = Scene::sample(Task::PC, 5, 128).expect("scene");
    let cfg = ExpertConfig::standard();
    c.bench_function("expert/PC demonstrate", |b| {
        b.iter(|| black_box(demonstrate(&scene, &cfg).expect("demo")))
    });
}

/// Each task's scene rendered at 128x128 (what the datasets store) and its expert motion
/// executed: the two costs of evaluating one episode besides planning.
fn tasks(c: &mut Criterion) {
    let camera = front_camera(128).expect("camera");
    let render_cfg = RenderConfig::standard();
    let execute_cfg = ExecuteConfig::standard();
    let mut group = c.benchmark_group("tasks");
    for task in Task::ALL {
        let scene = Scene::sample(task, 3, 128).expect("scene");
        let shapes = RayScene::from_scene(&scene);
        group.bench_function(BenchmarkId::new("render128", task.code()), |b| {
            b.iter(|| black_box(shapes.render(&camera, &render_cfg)))
        });
        let demo = demonstrate(&scene, &ExpertConfig::standard()).expect("demo");
        let poses = demo.motion.poses().to_vec();
        group.bench_function(BenchmarkId::new("execute", task.code()), |b| {
            b.iter(|| black_box(execute_world(&scene, &poses, &execute_cfg).expect("execute")))
        });
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = render, execute, inverse_kinematics, expert, tasks
}
criterion_main!(benches);
