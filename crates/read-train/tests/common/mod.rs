//! A small on-disk dataset for the tests that read one.

use ndarray::{Array2, Array3};
use read_dataset::{DatasetHeader, DatasetWriter, DepthRange, Episode, Split, WriterOptions};
use read_motion::Motion;
use read_planner::synthetic;

/// Writes `count` synthetic episodes of `task` with seeds `first_seed..` (RGB from the
/// synthetic image, depth 0.3 + 0.4 * blob).
pub fn write_dataset(dir: &std::path::Path, count: usize, task: &str, first_seed: u64) {
    let size = [16, 16];
    let horizon = 8;
    let camera = synthetic::camera(size).unwrap();
    let header = DatasetHeader {
        task: task.into(),
        split: Split::Train,
        camera,
        depth_range: DepthRange { near: 0.2, far: 1.2 },
        horizon,
    };
    let mut writer = DatasetWriter::create(
        dir,
        header,
        WriterOptions { shard_episodes: 3, ..WriterOptions::default() },
    )
    .unwrap();
    for i in 0..count {
        let u = -0.7 + 1.4 * i as f32 / count as f32;
        let (image, motion) = synthetic::episode(u, 0.5 - u * 0.5, size, horizon);
        let rgb = Array3::from_shape_fn((16, 16, 3), |(y, x, c)| {
            (image[(y * 16 + x) * 4 + c] * 255.0).round() as u8
        });
        let depth = Array2::from_shape_fn((16, 16), |(y, x)| 0.3 + 0.4 * image[(y * 16 + x) * 4]);
        let world = Motion::from_flat(&motion, horizon).unwrap().to_world(&camera).unwrap();
        let seed = first_seed + i as u64;
        let episode =
            Episode::from_world_motion(&camera, rgb, depth, &world, seed, "synthetic").unwrap();
        writer.push(&episode).unwrap();
    }
    writer.finish().unwrap();
}
