//! What every read-cli test needs: the binary, its output as text, and the expectations on
//! an exit.
#![allow(dead_code)] // each test binary uses its own part

use std::ffi::OsStr;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use nalgebra::{Point3, Rotation3};
use ndarray::{Array2, Array3};
use read_dataset::{DatasetHeader, DatasetWriter, DepthRange, Episode, Split, WriterOptions};
use read_motion::{Camera, WorldMotion, WorldPose};

/// The committed default model (READ, small, reach_target at 64 x 64) and its test image.
pub fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures")
}

/// Runs `read-cli` with `args`.
pub fn read_cli<S: AsRef<OsStr>>(args: &[S]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_read-cli")).args(args).output().unwrap()
}

/// Bytes of a stream as text.
pub fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Runs `read-cli` and returns stdout, failing the test with stderr on a non-zero exit.
pub fn ok<S: AsRef<OsStr>>(args: &[S]) -> String {
    let out = read_cli(args);
    assert!(out.status.success(), "exit {:?}: {}", out.status, text(&out.stderr));
    text(&out.stdout)
}

/// Runs `read-cli`, expecting exit `code` and `needle` in stderr (and no panic), and
/// returns stderr.
pub fn exits<S: AsRef<OsStr>>(args: &[S], code: i32, needle: &str) -> String {
    let out = read_cli(args);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "stderr: {stderr}");
    assert!(stderr.contains(needle), "expected `{needle}` in: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
}

/// A test split of `count` episodes of `task` seen by `camera`, in shards of 2: four
/// poses descending from z = 0.3 to 0.15, red 10 per seed, depth 1.5 m everywhere.
pub fn write_dataset(dir: &Path, task: &str, count: u64, camera: Camera, depth: DepthRange) {
    let header = DatasetHeader {
        task: task.into(),
        split: Split::Test,
        camera,
        depth_range: depth,
        horizon: 4,
    };
    let options = WriterOptions { shard_episodes: 2, ..WriterOptions::default() };
    let mut writer = DatasetWriter::create(dir, header, options).unwrap();
    let (width, height) = (camera.intrinsics.width as usize, camera.intrinsics.height as usize);
    for seed in 0..count {
        let poses = (0..4)
            .map(|i| {
                let z = 0.3 - 0.05 * i as f64;
                WorldPose::new(Point3::new(0.5, 0.05 * seed as f64, z), Rotation3::identity(), 0.5)
            })
            .collect();
        let rgb = Array3::from_elem((height, width, 3), 10 * seed as u8);
        let depth = Array2::from_elem((height, width), 1.5f32);
        let motion = WorldMotion::new(poses);
        let episode =
            Episode::from_world_motion(&camera, rgb, depth, &motion, seed, "a scene").unwrap();
        writer.push(&episode).unwrap();
    }
    writer.finish().unwrap();
}
