//! Simulator benchmarks: rendering at three resolutions, one full execution, one expert.
//! `cargo bench -p read-sim --bench sim`.

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;

use read_sim::{
    ExecuteConfig, ExpertConfig, RayScene, RenderConfig, Scene, Task, demonstrate, execute_world,
    front_camera,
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

fn expert(c: &mut Criterion) {
    let scene = Scene::sample(Task::PC, 5, 128).expect("scene");
    let cfg = ExpertConfig::standard();
    c.bench_function("expert/PC demonstrate", |b| {
        b.iter(|| black_box(demonstrate(&scene, &cfg).expect("demo")))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = render, execute, expert
}
criterion_main!(benches);
