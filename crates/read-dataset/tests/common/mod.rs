//! Shared helpers of the integration tests: a camera, random valid episodes, small
//! datasets in temporary directories, and raw access to shard bytes.
#![allow(dead_code)]

use std::path::Path;

use nalgebra::{Point3, Rotation3, Vector3};
use ndarray::{Array2, Array3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use read_dataset::{
    DatasetHeader, DatasetWriter, DepthRange, Episode, Manifest, Split, WriterOptions,
};
use read_motion::{Camera, WorldMotion, WorldPose};

pub const HEIGHT: u32 = 12;
pub const WIDTH: u32 = 16;
pub const HORIZON: usize = 7;

/// The benchmark's "front" camera, at a small resolution.
pub fn camera(width: u32, height: u32) -> Camera {
    Camera::look_at(
        Point3::new(1.3, 0.0, 0.8),
        Point3::new(0.45, 0.0, 0.1),
        Vector3::z(),
        45.0,
        width,
        height,
    )
    .unwrap()
}

pub fn header(width: u32, height: u32, horizon: usize) -> DatasetHeader {
    DatasetHeader {
        task: "reach_target".into(),
        split: Split::Train,
        camera: camera(width, height),
        depth_range: DepthRange { near: 0.1, far: 3.0 },
        horizon,
    }
}

/// A random episode: noise image, depths in the range, a random world motion over the
/// table (always in front of the camera), random orientations and grips.
pub fn random_episode(rng: &mut ChaCha8Rng, header: &DatasetHeader, seed: u64) -> Episode {
    let image = header.image_size();
    let rgb = Array3::from_shape_fn((image.height, image.width, 3), |_| rng.random::<u8>());
    let depth =
        Array2::from_shape_fn((image.height, image.width), |_| rng.random_range(0.0f32..3.5));
    let poses = (0..header.horizon)
        .map(|_| {
            let position = Point3::new(
                rng.random_range(0.2..0.7),
                rng.random_range(-0.3..0.3),
                rng.random_range(0.0..0.5),
            );
            let rotation = Rotation3::from_euler_angles(
                rng.random_range(-3.0..3.0),
                rng.random_range(-1.5..1.5),
                rng.random_range(-3.0..3.0),
            );
            WorldPose::new(position, rotation, rng.random_range(0.0..=1.0))
        })
        .collect();
    let description = format!("random scene {seed}: {} objects", rng.random_range(1..5));
    Episode::from_world_motion(
        &header.camera,
        rgb,
        depth,
        &WorldMotion::new(poses),
        seed,
        description,
    )
    .unwrap()
}

pub fn random_episodes(seed: u64, header: &DatasetHeader, n: usize) -> Vec<Episode> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|i| random_episode(&mut rng, header, 1000 + i as u64)).collect()
}

/// Writes `episodes` into `dir` with `shard_episodes` per shard.
pub fn write(
    dir: &Path,
    header: &DatasetHeader,
    episodes: &[Episode],
    shard_episodes: usize,
) -> Manifest {
    let options = WriterOptions { shard_episodes, ..WriterOptions::default() };
    let mut writer = DatasetWriter::create(dir, header.clone(), options).unwrap();
    for episode in episodes {
        writer.push(episode).unwrap();
    }
    writer.finish().unwrap()
}

/// A small valid dataset: 5 episodes in shards of 2 (so 3 shards).
pub fn small_dataset(dir: &Path) -> (Manifest, Vec<Episode>) {
    let header = header(WIDTH, HEIGHT, HORIZON);
    let episodes = random_episodes(42, &header, 5);
    (write(dir, &header, &episodes, 2), episodes)
}

pub fn read_manifest(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap()
}

pub fn write_manifest(dir: &Path, manifest: &serde_json::Value) {
    std::fs::write(dir.join("manifest.json"), serde_json::to_vec_pretty(manifest).unwrap())
        .unwrap();
}

/// An error's message and its causes, as the command line prints them.
pub fn full(error: &(dyn std::error::Error + 'static)) -> String {
    let mut text = error.to_string();
    let mut cause = error.source();
    while let Some(e) = cause {
        text = format!("{text}: {e}");
        cause = e.source();
    }
    text
}

/// Makes the manifest's length and checksum of shard `shard` match its bytes on disk, so
/// that a test reaches the checks behind them.
pub fn reseal_shard(dir: &Path, shard: usize) {
    let mut manifest = read_manifest(dir);
    let file = manifest["shards"][shard]["file"].as_str().unwrap().to_owned();
    let bytes = std::fs::read(dir.join(file)).unwrap();
    manifest["shards"][shard]["bytes"] = bytes.len().into();
    manifest["shards"][shard]["crc32"] = crc32fast::hash(&bytes).into();
    write_manifest(dir, &manifest);
}

pub fn shard_path(dir: &Path, shard: usize) -> std::path::PathBuf {
    let manifest = read_manifest(dir);
    dir.join(manifest["shards"][shard]["file"].as_str().unwrap())
}

/// Byte offset in the shard file of `tensor`'s data, and the header length.
pub fn tensor_offset(bytes: &[u8], tensor: &str) -> usize {
    let (n, metadata) = safetensors::SafeTensors::read_metadata(bytes).unwrap();
    8 + n + metadata.info(tensor).unwrap().data_offsets.0
}

/// Overwrites one f32 of `tensor` in a shard (flat element index within the tensor).
pub fn poke_f32(dir: &Path, shard: usize, tensor: &str, element: usize, value: f32) {
    let path = shard_path(dir, shard);
    let mut bytes = std::fs::read(&path).unwrap();
    let at = tensor_offset(&bytes, tensor) + 4 * element;
    bytes[at..at + 4].copy_from_slice(&value.to_le_bytes());
    std::fs::write(&path, bytes).unwrap();
}
