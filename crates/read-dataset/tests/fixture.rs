//! A committed version-1 dataset (`tests/fixtures/tiny-v1`): today's reader must read it
//! with the values below, and today's writer must reproduce it byte for byte. A change
//! that breaks either changes the format, and needs a new version number.
//!
//! Regenerate (only together with a version change): `READ_DATASET_BLESS=1 cargo test -p
//! read-dataset --test fixture`.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Quaternion, Rotation3, Translation3, UnitQuaternion};
use ndarray::{Array2, Array3};
use read_dataset::{
    Dataset, DatasetHeader, DatasetWriter, DepthRange, Episode, ExistingFiles, Split, WriterOptions,
};
use read_motion::{Camera, Intrinsics, WorldMotion, WorldPose};

const FILES: [&str; 3] = ["manifest.json", "shard-00000.safetensors", "shard-00001.safetensors"];

fn fixture_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/tiny-v1")
}

/// A camera 1.5 m above (0.45, 0, 0) looking straight down, image x along world x: every
/// number exact in binary, so the fixture does not hang on rounding in a look-at.
fn camera() -> Camera {
    let intrinsics = Intrinsics { fx: 4.0, fy: 4.0, cx: 2.0, cy: 1.5, width: 5, height: 4 };
    // A half turn about world x: camera y (down in the image) is world -y, z is world -z.
    let rotation = UnitQuaternion::new_unchecked(Quaternion::new(0.0, 1.0, 0.0, 0.0));
    Camera::new(intrinsics, Isometry3::from_parts(Translation3::new(0.45, 0.0, 1.5), rotation))
        .unwrap()
}

/// Two episodes of 4 x 5 pixels and 3 poses, every number a simple pattern.
fn write_fixture(dir: &Path) {
    let header = DatasetHeader {
        task: "reach_target".into(),
        split: Split::Test,
        camera: camera(),
        depth_range: DepthRange { near: 0.25, far: 2.25 },
        horizon: 3,
    };
    let options = WriterOptions { shard_episodes: 1, existing: ExistingFiles::Replace };
    let mut writer = DatasetWriter::create(dir, header, options).unwrap();
    for e in 0..2usize {
        let rgb = Array3::from_shape_fn((4, 5, 3), |(r, c, ch)| (10 * r + c + 100 * ch + e) as u8);
        let depth = Array2::from_shape_fn((4, 5), |(r, c)| 0.5 + 0.25 * (r * 5 + c) as f32);
        // Pose 0 is straight below the camera; then up in z, closing the gripper.
        let poses = (0..3)
            .map(|i| {
                let position = Point3::new(0.45, 0.1 * e as f64, 0.1 + 0.1 * i as f64);
                WorldPose::new(position, Rotation3::identity(), 1.0 - 0.5 * i as f64)
            })
            .collect();
        let description = format!("fixture episode {e}");
        let episode = Episode::from_world_motion(
            &camera(),
            rgb,
            depth,
            &WorldMotion::new(poses),
            7 + e as u64,
            description,
        )
        .unwrap();
        writer.push(&episode).unwrap();
    }
    writer.finish().unwrap();
}

#[test]
fn the_committed_dataset_reads_with_known_values() {
    let dataset = Dataset::open(fixture_dir()).unwrap();
    assert!(dataset.validate().is_empty());
    assert_eq!((dataset.len(), dataset.horizon(), dataset.manifest().shards.len()), (2, 3, 2));
    let e1 = dataset.episode(1).unwrap();
    assert_eq!((e1.record.seed, e1.record.description.as_str()), (8, "fixture episode 1"));
    assert_eq!(e1.rgb[[2, 3, 1]], 10 * 2 + 3 + 100 + 1);
    assert_eq!(e1.depth[[3, 4]], 5.25);
    assert_eq!(
        e1.motion_world.row(2).to_vec(),
        [0.45, 0.1, 0.3, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0]
    );
    // Episode 0's first pose is below the camera: the image centre, 1.4 m deep; the
    // gripper's identity orientation is the camera's half turn, rows (1,0,0), (0,-1,0).
    let e0 = dataset.episode(0).unwrap();
    assert_eq!(e0.motion.row(0).to_vec(), [0.0, 0.0, 1.4, 1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0]);
    // Pose 1 of episode 1 is at (0.45, 0.1, 0.2): x_cam 0, y_cam -0.1, z 1.3, so
    // v_px = 4 * -0.1 / 1.3 + 1.5 and v = v_px / 3 * 2 - 1.
    let v = ((4.0 * -0.1 / 1.3 + 1.5) / 3.0 * 2.0 - 1.0) as f32;
    assert!((e1.motion[[1, 1]] - v).abs() < 1e-7, "{} vs {v}", e1.motion[[1, 1]]);
    assert_eq!(e0.motion[[1, 9]], 0.5);
    // Network input: depth 0.5 m in [0.25, 2.25] m is 0.125; red 13 is 13 / 255.
    let input = e0.network_input();
    assert_eq!(input[[0, 0, 3]], 0.125);
    assert_eq!(input[[1, 3, 0]], 13.0 / 255.0);
}

#[test]
fn the_writer_reproduces_the_committed_dataset() {
    if std::env::var_os("READ_DATASET_BLESS").is_some() {
        write_fixture(&fixture_dir());
    }
    let fresh = tempfile::tempdir().unwrap();
    write_fixture(fresh.path());
    for file in FILES {
        let committed = std::fs::read(fixture_dir().join(file)).unwrap();
        let written = std::fs::read(fresh.path().join(file)).unwrap();
        assert!(committed == written, "{file} differs from the committed version-1 fixture");
    }
}
