//! READ's plan latency at the `small` preset over a 1000-demonstration database and at the
//! `paper` preset over 100, N = 1, 10 and 100, one plan at a time with the image features
//! computed once per plan (encoding, retrieval and the N refinement calls all timed).
//!
//! `cargo bench -p read-planner --bench plan_latency` (`-- small/` for one preset). The
//! networks are freshly initialised, not trained: a plan's cost does not depend on the
//! weights' values, and the paper preset's training would take days on a CPU. Its own
//! bench target, because building the databases encodes every demonstration's image
//! whatever criterion's filter: 1000 images of 256x256 through the paper preset's encoder
//! took more than 15 minutes on one thread, so its database is 100 (retrieval is then a
//! smaller part of its plan than of a 1000-entry one).

use candle_core::Device;
use criterion::{Criterion, criterion_group, criterion_main};
use read_nets::Preset;
use read_planner::{
    DiffusionPlanner, Method, Model, NetworkConfigs, Observation, Planner, PlannerConfig,
    RetrievalDatabase, TrainConfig, Weights, synthetic,
};

/// READ with freshly initialised networks of `preset` over synthetic reaching episodes at
/// the preset's image size (its database), and one observation to plan from.
fn untrained_planner(preset: Preset) -> (DiffusionPlanner, Observation) {
    let (size, horizon, demonstrations) = match preset {
        Preset::Paper => ([256, 256], 101, 100),
        _ => ([64, 64], 101, 1000),
    };
    let set = synthetic::reaching_set(demonstrations, size, horizon, 0).expect("synthetic set");
    let config = PlannerConfig::new(Method::Read, preset);
    let networks = NetworkConfigs::fitted(preset, size, horizon).expect("networks");
    let weights = Weights::initial(Method::Read, &networks, &Device::Cpu, 0).expect("weights");
    let database = RetrievalDatabase::build(&weights, &set, &config.retrieval).expect("database");
    let model = Model {
        config,
        train: TrainConfig::preset(preset),
        networks,
        fingerprint: set.fingerprint(),
        weights,
    };
    // Not a database scene: an episode of another seed.
    let unseen = synthetic::reaching_set(1, size, horizon, 1).expect("observation");
    let observation = Observation::new(unseen.image(0).to_vec(), size).expect("observation");
    (DiffusionPlanner::new(model, database).expect("planner"), observation)
}

fn plan_latency(c: &mut Criterion) {
    let mut group = c.benchmark_group("plan");
    group.sample_size(10);
    for preset in [Preset::Small, Preset::Paper] {
        let (mut planner, observation) = untrained_planner(preset);
        let entries = planner.database().len();
        for steps in [1, 10, 100] {
            planner.set_inference_steps(steps).expect("steps");
            group.bench_function(format!("{preset}/read/db{entries}/N{steps}"), |b| {
                b.iter(|| planner.plan(&observation).expect("plan"));
            });
        }
    }
    group.finish();
}

criterion_group!(benches, plan_latency);
criterion_main!(benches);
