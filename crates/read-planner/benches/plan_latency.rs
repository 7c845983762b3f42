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
//! smaller part of its plan than of a 1000-entry one). A preset none of whose benchmarks
//! the filter names is not built at all, so `-- small/` profiles the plan and not the
//! paper preset's database.

use candle_core::Device;
use criterion::{Criterion, criterion_group, criterion_main};
use read_nets::Preset;
use read_planner::{
    DiffusionPlanner, Method, Model, NetworkConfigs, Observation, Planner, PlannerConfig,
    RetrievalDatabase, TrainingRecord, Weights, synthetic,
};

/// READ with freshly initialised networks of `preset` over synthetic reaching episodes at
/// the preset's image size (its database), and one observation to plan from.
fn untrained_planner(preset: Preset) -> (DiffusionPlanner, Observation) {
    let size = if preset == Preset::Paper { [256, 256] } else { [64, 64] };
    let (horizon, demonstrations) = (101, database_size(preset));
    let set = synthetic::reaching_set(demonstrations, size, horizon, 0).expect("synthetic set");
    let config = PlannerConfig::new(Method::Read, preset);
    let networks = NetworkConfigs::fitted(preset, size, horizon).expect("networks");
    let weights = Weights::initial(Method::Read, &networks, &Device::Cpu, 0).expect("weights");
    let database = RetrievalDatabase::build(&weights, &set, &config.retrieval).expect("database");
    let model = Model {
        config,
        train: TrainingRecord::default(),
        networks,
        fingerprint: set.fingerprint(),
        weights,
    };
    // Not a database scene: an episode of another seed.
    let unseen = synthetic::reaching_set(1, size, horizon, 1).expect("observation");
    let observation = Observation::new(unseen.image(0).to_vec(), size).expect("observation");
    (DiffusionPlanner::new(model, database).expect("planner"), observation)
}

const STEPS: [usize; 3] = [1, 10, 100];

fn database_size(preset: Preset) -> usize {
    if preset == Preset::Paper { 100 } else { 1000 }
}

fn bench_name(preset: Preset, steps: usize) -> String {
    format!("{preset}/read/db{}/N{steps}", database_size(preset))
}

/// Whether criterion's filter (the first free argument, matched as a substring of
/// `plan/<name>`) selects any of `preset`'s benchmarks. A filter with regex syntax in it
/// selects every preset, so that nothing it would match goes unbuilt.
fn selected(preset: Preset) -> bool {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(filter) = args.iter().find(|a| !a.starts_with('-') && !a.is_empty()) else {
        return true;
    };
    filter.contains(|c: char| "^$.*+?()[]{}|\\".contains(c))
        || STEPS
            .iter()
            .any(|&n| format!("plan/{}", bench_name(preset, n)).contains(filter.as_str()))
}

fn plan_latency(c: &mut Criterion) {
    let mut group = c.benchmark_group("plan");
    group.sample_size(10);
    for preset in [Preset::Small, Preset::Paper].into_iter().filter(|&p| selected(p)) {
        let (mut planner, observation) = untrained_planner(preset);
        assert_eq!(planner.database().len(), database_size(preset));
        for steps in STEPS {
            planner.set_inference_steps(steps).expect("steps");
            group.bench_function(bench_name(preset, steps), |b| {
                b.iter(|| planner.plan(&observation).expect("plan"));
            });
        }
    }
    group.finish();
}

criterion_group!(benches, plan_latency);
criterion_main!(benches);
