//! Training-step throughput and plan latency on the synthetic reaching task.
//!
//! `cargo bench -p read-train --bench train`; `examples/timing.rs` measures the same in a dev build.

use criterion::{Criterion, criterion_group, criterion_main};
use read_nets::Preset;
use read_planner::{
    DiffusionPlanner, Method, Observation, Planner, PlannerConfig, RetrievalDatabase, synthetic,
};
use read_train::{Progress, TrainConfig, Trainer};

fn sizes(preset: Preset) -> ([usize; 2], usize) {
    match preset {
        Preset::Tiny => ([16, 16], 8),
        _ => ([64, 64], 101),
    }
}

fn train_steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("train_step");
    group.sample_size(10);
    for preset in [Preset::Tiny, Preset::Small] {
        let (size, horizon) = sizes(preset);
        let set = synthetic::reaching_set(32, size, horizon, 0).expect("synthetic set");
        for method in Method::ALL {
            let config = PlannerConfig::new(method, preset);
            // Skip the VAE phase: the denoiser step is what Alg. 2 repeats.
            let schedule =
                TrainConfig { vae_steps: 0, steps: u64::MAX / 2, ..TrainConfig::preset(preset) };
            let mut trainer = Trainer::new(&set, &config, &schedule).expect("trainer");
            group.bench_function(format!("{preset}/{method}/batch{}", schedule.batch_size), |b| {
                b.iter(|| trainer.run(trainer.step() + 1, None, Progress::Hidden).expect("step"));
            });
        }
    }
    group.finish();
}

fn plans(c: &mut Criterion) {
    let mut group = c.benchmark_group("plan");
    group.sample_size(10);
    let preset = Preset::Small;
    let (size, horizon) = sizes(preset);
    let set = synthetic::reaching_set(64, size, horizon, 0).expect("synthetic set");
    for method in Method::ALL {
        let config = PlannerConfig::new(method, preset);
        let schedule = TrainConfig { vae_steps: 1, steps: 1, ..TrainConfig::preset(preset) };
        let mut trainer = Trainer::new(&set, &config, &schedule).expect("trainer");
        trainer.run(u64::MAX, None, Progress::Hidden).expect("train");
        let model = trainer.finish().expect("model");
        let database =
            RetrievalDatabase::build(&model.weights, &set, &config.retrieval).expect("database");
        let mut planner = DiffusionPlanner::new(model, database).expect("planner");
        let observation = Observation::new(set.image(3).to_vec(), size).expect("observation");
        // A baseline's N is fixed by its sampler.
        let ns = if method.is_baseline() { vec![config.inference_steps] } else { vec![0, 1, 10] };
        for steps in ns {
            planner.set_inference_steps(steps).expect("steps");
            group.bench_function(format!("{preset}/{method}/N{steps}/db64"), |b| {
                b.iter(|| planner.plan(&observation).expect("plan"));
            });
        }
    }
    group.finish();
}

criterion_group!(benches, train_steps, plans);
criterion_main!(benches);
