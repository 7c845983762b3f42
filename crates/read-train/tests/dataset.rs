//! A planner trained from an on-disk read-dataset: the training set reads its images from
//! the memory-mapped shards, with the same values and fingerprint as the same data in
//! memory, and observations made from episodes match the training images.

use read_dataset::Dataset;
use read_nets::Preset;
use read_planner::{
    DiffusionPlanner, Method, Observation, Planner, PlannerConfig, RetrievalDatabase, TrainingSet,
};
use read_train::{Progress, TrainConfig, train};

mod common;

fn write_dataset(dir: &std::path::Path, count: usize) {
    common::write_dataset(dir, count, "synthetic_reach", 0);
}

#[test]
fn a_dataset_trains_a_planner_and_its_episodes_are_observations() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path(), 7);
    let dataset = Dataset::open(dir.path()).unwrap();
    let set = TrainingSet::from_dataset(&dataset).unwrap();
    assert_eq!((set.len(), set.image_size(), set.horizon()), (7, [16, 16], 8));

    let episode = dataset.episode(4).unwrap();
    let hwc = episode.network_input();
    let observation = Observation::from_episode(&episode).unwrap();
    assert_eq!(observation.image(), &*set.image(4));
    // Channels-last: pixel (y, x), channel c of the observation is hwc[y, x, c].
    for (c, y, x) in [(0, 2, 3), (3, 9, 1), (2, 15, 15)] {
        assert_eq!(observation.image()[(y * 16 + x) * 4 + c], hwc[[y, x, c]]);
    }
    // The same values held in memory: the same batches and the same fingerprint.
    let images: Vec<f32> = dataset.episodes().flat_map(|e| e.network_image()).collect();
    let motions: Vec<f32> = dataset.episodes().flat_map(|e| e.motion.to_owned()).collect();
    let in_memory = TrainingSet::new(images, motions, [16, 16], 8, *dataset.camera()).unwrap();
    assert_eq!(in_memory.fingerprint(), set.fingerprint());
    let device = candle_core::Device::Cpu;
    let batch = |s: &TrainingSet| {
        s.images_tensor(&[6, 0, 4], &device)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap()
    };
    assert_eq!(batch(&set), batch(&in_memory));
    assert!(set.images_tensor(&[7], &device).is_err(), "index 7 of 7 episodes");
    // The depth channel is the dataset's near/far normalisation.
    let d = episode.depth[[9, 1]];
    assert!((observation.image()[(9 * 16 + 1) * 4 + 3] - (d - 0.2) / 1.0).abs() < 1e-6);
    assert_eq!(set.motion_flat(4), episode.motion.as_slice().unwrap());

    let config =
        PlannerConfig { inference_steps: 2, ..PlannerConfig::new(Method::Read, Preset::Tiny) };
    let schedule = TrainConfig { vae_steps: 2, steps: 2, ..TrainConfig::preset(Preset::Tiny) };
    let model = train(&set, &config, &schedule, None, Progress::Hidden).unwrap();
    assert_eq!(model.fingerprint, TrainingSet::from_dataset(&dataset).unwrap().fingerprint());
    let database = RetrievalDatabase::build(&model.weights, &set, &config.retrieval).unwrap();
    let planner = DiffusionPlanner::new(model, database).unwrap();
    assert_eq!(planner.plan(&observation).unwrap().retrieved.index, 4);
}

#[test]
fn the_fingerprint_of_the_committed_dataset_is_unchanged() {
    // The value of the earlier in-memory training set (its channels-first input transposed
    // to channels-last, then hashed), recomputed independently from the shards' bytes and
    // the documented formula; model directories store it, so reading batches from the
    // shards must not change it.
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../read-dataset/tests/fixtures/tiny-v1");
    let set = TrainingSet::from_dataset(&Dataset::open(dir).unwrap()).unwrap();
    assert_eq!(set.fingerprint(), FIXTURE_FINGERPRINT);
}

const FIXTURE_FINGERPRINT: &str = "2x7f166fa7";
