//! Batch iteration (the training loop's data path) and full validation, on a dataset of
//! 128 episodes at 128 x 128 with S = 101 in shards of 32.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use nalgebra::{Point3, Rotation3, Vector3};
use ndarray::{Array2, Array3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use read_dataset::{
    BatchOptions, Dataset, DatasetHeader, DatasetWriter, DepthRange, Episode, OpenOptions, Split,
    WriterOptions,
};
use read_motion::{Camera, DEFAULT_HORIZON, WorldMotion, WorldPose};

const SIZE: u32 = 128;
const EPISODES: usize = 128;

fn build(dir: &std::path::Path) {
    let camera = Camera::look_at(
        Point3::new(1.3, 0.0, 0.8),
        Point3::new(0.45, 0.0, 0.1),
        Vector3::z(),
        45.0,
        SIZE,
        SIZE,
    )
    .unwrap();
    let header = DatasetHeader {
        task: "bench".into(),
        split: Split::Train,
        camera,
        depth_range: DepthRange { near: 0.1, far: 3.0 },
        horizon: DEFAULT_HORIZON,
    };
    let options = WriterOptions { shard_episodes: 32, ..WriterOptions::default() };
    let mut writer = DatasetWriter::create(dir, header, options).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let n = SIZE as usize;
    for seed in 0..EPISODES as u64 {
        let rgb = Array3::from_shape_fn((n, n, 3), |_| rng.random::<u8>());
        let depth = Array2::from_shape_fn((n, n), |_| rng.random_range(0.0f32..3.5));
        let poses = (0..DEFAULT_HORIZON)
            .map(|i| {
                let t = i as f64 / (DEFAULT_HORIZON - 1) as f64;
                let position =
                    Point3::new(0.3 + 0.3 * t, rng.random_range(-0.2..0.2), 0.4 - 0.3 * t);
                WorldPose::new(position, Rotation3::from_euler_angles(3.1, 0.0, t), 1.0 - t)
            })
            .collect();
        let episode =
            Episode::from_world_motion(&camera, rgb, depth, &WorldMotion::new(poses), seed, "")
                .unwrap();
        writer.push(&episode).unwrap();
    }
    writer.finish().unwrap();
}

fn batches(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    build(dir.path());
    let dataset = Dataset::open(dir.path()).unwrap();
    let mut group = c.benchmark_group("read-dataset");
    group.sample_size(20);
    let mut epoch = 0;
    group.bench_function("epoch of 128 episodes, 128x128, batch 32, shuffled", |b| {
        b.iter(|| {
            epoch += 1;
            for batch in dataset.batches(&BatchOptions::training(32, 7), epoch).unwrap() {
                black_box(&batch.images);
            }
        })
    });
    group.bench_function("validate 128 episodes, 128x128", |b| {
        b.iter(|| assert!(black_box(dataset.validate()).is_empty()))
    });
    // What the CRC-32 check at open costs: open with and without it, on this dataset or
    // on the one READ_BENCH_DATASET names (e.g. a 1000-episode split of `cargo xtask
    // datasets`), with its pages already in the page cache.
    let other = std::env::var_os("READ_BENCH_DATASET").map(std::path::PathBuf::from);
    let target = other.as_deref().unwrap_or(dir.path());
    let opened = Dataset::open(target).unwrap();
    let name = format!(
        "{} episodes, {}x{}",
        opened.len(),
        opened.image_size().height,
        opened.image_size().width
    );
    drop(opened);
    for verify_checksums in [false, true] {
        let options = OpenOptions { verify_checksums, ..OpenOptions::default() };
        let label = if verify_checksums { "open, checking CRC-32" } else { "open, no CRC-32" };
        group.bench_function(format!("{label}: {name}"), |b| {
            b.iter(|| black_box(Dataset::open_with(target, options).unwrap()))
        });
    }
    group.finish();
}

criterion_group!(benches, batches);
criterion_main!(benches);
