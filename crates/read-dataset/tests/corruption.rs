//! Every kind of damage is detected, as a typed error naming the file, tensor and episode.

mod common;

use std::borrow::Cow;
use std::path::Path;

use common::*;
use read_dataset::{Dataset, DatasetError, FORMAT_VERSION, ValueProblem, validate_dir};
use read_motion::{MotionError, PoseField, PoseProblem};
use safetensors::tensor::{Dtype, View};

fn open_error(dir: &Path) -> DatasetError {
    Dataset::open(dir).expect_err("the damaged dataset opened")
}

/// The problems `validate` finds in a dataset that opens.
fn problems(dir: &Path) -> Vec<DatasetError> {
    Dataset::open(dir).expect("structure is intact").validate()
}

#[test]
fn a_truncated_shard_is_detected_at_every_length() {
    let dir = tempfile::tempdir().unwrap();
    let (manifest, _) = small_dataset(dir.path());
    let path = dir.path().join(&manifest.shards[1].file);
    let original = std::fs::read(&path).unwrap();
    let header_end = tensor_offset(&original, "depth");
    let cuts = [
        0,
        4,
        8,
        9,
        header_end / 2,
        header_end - 1,
        header_end,
        header_end + 3,
        original.len() / 2,
        original.len() - 1,
    ];
    for cut in cuts {
        std::fs::write(&path, &original[..cut]).unwrap();
        match open_error(dir.path()) {
            DatasetError::ShardLength { file, expected, found } => {
                assert_eq!(file, path);
                assert_eq!((expected, found), (original.len() as u64, cut as u64));
            }
            other => panic!("cut at {cut}: {other}"),
        }
        // Even with a manifest that agrees with the short file, the shard's own
        // structure gives it away.
        reseal_shard(dir.path(), 1);
        let error = open_error(dir.path());
        assert!(
            matches!(error, DatasetError::ShardHeader { ref file, .. } if *file == path),
            "cut at {cut}: {error}"
        );
        std::fs::write(&path, &original).unwrap();
        reseal_shard(dir.path(), 1);
    }
    assert!(validate_dir(dir.path()).is_valid());
}

#[test]
fn every_flipped_header_bit_is_detected() {
    let dir = tempfile::tempdir().unwrap();
    let (manifest, _) = small_dataset(dir.path());
    let path = dir.path().join(&manifest.shards[0].file);
    let original = std::fs::read(&path).unwrap();
    let header_end = tensor_offset(&original, "depth");
    assert!(header_end > 200, "the whole header is {header_end} bytes");
    for at in 0..header_end {
        // One bit per byte, cycling through all eight bit positions along the header.
        let mask = 1u8 << (at % 8);
        let mut bytes = original.clone();
        bytes[at] ^= mask;
        std::fs::write(&path, &bytes).unwrap();
        // As found on disk: the checksum (or the structure) catches it.
        let report = validate_dir(dir.path());
        assert!(!report.is_valid(), "byte {at} ^ {mask:#x} went unnoticed");
        // With a manifest resealed to the damaged file, the structure alone does.
        reseal_shard(dir.path(), 0);
        let error = open_error(dir.path());
        assert!(
            matches!(
                error,
                DatasetError::ShardHeader { .. }
                    | DatasetError::MissingTensor { .. }
                    | DatasetError::UnexpectedTensor { .. }
                    | DatasetError::TensorDtype { .. }
                    | DatasetError::TensorShape { .. }
            ),
            "byte {at} ^ {mask:#x}: {error}"
        );
        assert!(error.to_string().contains("shard-00000.safetensors"), "{error}");
        std::fs::write(&path, &original).unwrap();
        reseal_shard(dir.path(), 0);
    }
}

#[test]
fn a_flipped_data_byte_fails_the_checksum() {
    let dir = tempfile::tempdir().unwrap();
    let (manifest, _) = small_dataset(dir.path());
    let path = dir.path().join(&manifest.shards[2].file);
    let mut bytes = std::fs::read(&path).unwrap();
    let at = tensor_offset(&bytes, "rgb") + 5;
    bytes[at] ^= 0x10;
    std::fs::write(&path, &bytes).unwrap();
    // `validate` reports it among the other problems...
    let found = validate_dir(dir.path()).problems;
    assert_eq!(found.len(), 1, "{found:?}");
    assert!(matches!(&found[0], DatasetError::ShardChecksum { file, expected, .. }
        if *file == path && *expected == manifest.shards[2].crc32));
    // ...and every other command refuses the dataset when it opens it.
    assert!(
        matches!(open_error(dir.path()), DatasetError::ShardChecksum { file, .. } if file == path)
    );
}

#[test]
fn a_missing_shard_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let (manifest, _) = small_dataset(dir.path());
    let path = dir.path().join(&manifest.shards[2].file);
    std::fs::remove_file(&path).unwrap();
    assert!(matches!(open_error(dir.path()), DatasetError::MissingShard { file } if file == path));
}

#[test]
fn nan_and_out_of_range_values_name_tensor_episode_pose_and_field() {
    let dir = tempfile::tempdir().unwrap();
    small_dataset(dir.path());
    // Episode 3 is the second episode of shard 1; pose 4's z is element 4 * 10 + 2.
    let element = |local: usize, pose: usize, field: usize| (local * HORIZON + pose) * 10 + field;
    poke_f32(dir.path(), 1, "motion", element(1, 4, 2), f32::NAN);
    // Episode 0, pose 6: the world grip is 1.5.
    poke_f32(dir.path(), 0, "motion_world", element(0, 6, 9), 1.5);
    // Episode 4 (shard 2), depth pixel (row 3, col 5) is infinite.
    poke_f32(dir.path(), 2, "depth", 3 * WIDTH as usize + 5, f32::INFINITY);
    // Episode 2 (shard 1, first), pose 1: camera-frame v no longer matches the world.
    poke_f32(dir.path(), 1, "motion", element(0, 1, 1), 0.123);
    for shard in 0..3 {
        reseal_shard(dir.path(), shard);
    }
    let found = problems(dir.path());
    assert_eq!(found.len(), 4, "{found:#?}");
    let shard = |i| shard_path(dir.path(), i);
    assert!(
        matches!(&found[0], DatasetError::InvalidMotion {
        file, tensor: "motion_world", episode: 0,
        source: MotionError::InvalidPose { index: 6, field: PoseField::Grip, problem: PoseProblem::GripOutOfRange(_) },
    } if *file == shard(0)),
        "{}",
        found[0]
    );
    assert!(
        matches!(&found[1], DatasetError::FrameMismatch {
        file, episode: 2, pose: 1, field: PoseField::V, ..
    } if *file == shard(1)),
        "{}",
        found[1]
    );
    assert!(
        matches!(
            &found[2],
            DatasetError::InvalidMotion {
                tensor: "motion",
                episode: 3,
                source: MotionError::InvalidPose {
                    index: 4,
                    field: PoseField::Z,
                    problem: PoseProblem::NotFinite(_)
                },
                ..
            }
        ),
        "{}",
        found[2]
    );
    assert!(
        matches!(
            &found[3],
            DatasetError::InvalidValue {
                tensor: "depth",
                episode: 4,
                problem: ValueProblem::DepthNotFinite { row: 3, col: 5, .. },
                ..
            }
        ),
        "{}",
        found[3]
    );
    let message = full(&found[2]);
    assert!(
        message.contains("shard-00001.safetensors")
            && message.contains("tensor `motion`")
            && message.contains("episode 3")
            && message.contains("pose 4, field z"),
        "{message}"
    );
}

/// Edits the manifest with `edit` and returns the error opening then gives.
fn with_manifest_edit(
    edit: impl FnOnce(&mut serde_json::Value),
) -> (tempfile::TempDir, DatasetError) {
    let dir = tempfile::tempdir().unwrap();
    small_dataset(dir.path());
    let mut manifest = read_manifest(dir.path());
    edit(&mut manifest);
    write_manifest(dir.path(), &manifest);
    let error = open_error(dir.path());
    (dir, error)
}

fn inconsistent(edit: impl FnOnce(&mut serde_json::Value), expected: &str) {
    let (_dir, error) = with_manifest_edit(edit);
    match &error {
        DatasetError::InconsistentManifest { path, problem } => {
            assert!(path.ends_with("manifest.json"));
            assert!(problem.contains(expected), "{problem:?} lacks {expected:?}");
        }
        other => panic!("expected an inconsistent manifest ({expected}), got {other}"),
    }
}

#[test]
fn an_edited_manifest_that_contradicts_itself_is_rejected() {
    inconsistent(|m| m["count"] = 6.into(), "count is 6 but 5 episode records");
    inconsistent(|m| m["episodes"][3]["index"] = 7.into(), "episode record 3 has index 7");
    inconsistent(|m| m["image"]["height"] = 13.into(), "the camera's intrinsics are 12x16");
    inconsistent(
        |m| m["shards"][1]["first_episode"] = 1.into(),
        "shard 1 (shard-00001.safetensors) starts at episode 1",
    );
    inconsistent(|m| m["depth"]["near"] = 5.0.into(), "0 <= near < far");
    inconsistent(|m| m["shards"][2]["file"] = "../elsewhere.safetensors".into(), "plain file name");
    inconsistent(|m| m["shards"][2]["file"] = "shard-00000.safetensors".into(), "listed twice");
    inconsistent(|m| m["horizon"] = 1.into(), "at least 2 poses");
    inconsistent(|m| m["version"] = 0.into(), "version 0");
    inconsistent(
        |m| {
            m["count"] = 4.into();
            m["episodes"].as_array_mut().unwrap().pop();
        },
        "the shards hold 5 episodes but count is 4",
    );
}

#[test]
fn an_edited_manifest_that_contradicts_its_shards_is_rejected() {
    // One episode moved from shard 0 to shard 1 in the manifest only.
    let (dir, error) = with_manifest_edit(|m| {
        m["shards"][0]["episodes"] = 1.into();
        m["shards"][1]["first_episode"] = 1.into();
        m["shards"][1]["episodes"] = 3.into();
    });
    match error {
        DatasetError::TensorShape { file, tensor: "depth", expected, found } => {
            assert_eq!(file, dir.path().join("shard-00000.safetensors"));
            assert_eq!(expected, [1, HEIGHT as usize, WIDTH as usize]);
            assert_eq!(found, [2, HEIGHT as usize, WIDTH as usize]);
        }
        other => panic!("{other}"),
    }
    // A different horizon: the motion tensors disagree.
    let (_dir, error) = with_manifest_edit(|m| m["horizon"] = (HORIZON + 1).into());
    assert!(matches!(error, DatasetError::TensorShape { tensor: "motion", .. }), "{error}");
    // A length that is not the file's.
    let (_dir, error) = with_manifest_edit(|m| m["shards"][1]["bytes"] = 10.into());
    assert!(matches!(error, DatasetError::ShardLength { expected: 10, .. }), "{error}");
    // A different camera: the motions no longer project from their world poses.
    let dir = tempfile::tempdir().unwrap();
    small_dataset(dir.path());
    let mut manifest = read_manifest(dir.path());
    manifest["camera"]["intrinsics"]["fx"] = 20.0.into();
    write_manifest(dir.path(), &manifest);
    let found = problems(dir.path());
    assert_eq!(found.len(), 5, "every episode disagrees: {found:?}");
    assert!(
        found.iter().all(|e| matches!(e, DatasetError::FrameMismatch { field: PoseField::U, .. }))
    );
}

#[test]
fn an_edited_manifest_that_is_not_the_format_is_rejected() {
    let (_d, e) = with_manifest_edit(|m| m["version"] = (FORMAT_VERSION + 1).into());
    assert!(
        matches!(e, DatasetError::UnsupportedVersion { found, supported: FORMAT_VERSION, .. } if found == u64::from(FORMAT_VERSION) + 1),
        "{e}"
    );
    assert!(e.to_string().contains("newer"), "{e}");
    // A newer version with fields this reader does not know still says "newer".
    let (_d, e) = with_manifest_edit(|m| {
        m["version"] = 7.into();
        m["new_field"] = true.into();
    });
    assert!(matches!(e, DatasetError::UnsupportedVersion { found: 7, .. }), "{e}");
    let (_d, e) = with_manifest_edit(|m| m["format"] = "something-else".into());
    assert!(
        matches!(e, DatasetError::WrongFormat { ref found, .. } if found == "something-else"),
        "{e}"
    );
    let (_d, e) = with_manifest_edit(|m| {
        let height = m["image"].as_object_mut().unwrap().remove("height").unwrap();
        m["image"]["hieght"] = height;
    });
    assert!(matches!(e, DatasetError::ManifestSyntax { .. }) && full(&e).contains("hieght"), "{e}");
    let (_d, e) = with_manifest_edit(|m| m["split"] = "training".into());
    assert!(matches!(e, DatasetError::ManifestSyntax { .. }), "{e}");
    let (_d, e) = with_manifest_edit(|m| m["camera"]["world_from_camera"][0][0] = 2.0.into());
    assert!(full(&e).contains("not a proper rotation"), "{e}");

    let dir = tempfile::tempdir().unwrap();
    small_dataset(dir.path());
    let text = std::fs::read_to_string(dir.path().join("manifest.json")).unwrap();
    std::fs::write(dir.path().join("manifest.json"), &text[..text.len() / 2]).unwrap();
    assert!(matches!(open_error(dir.path()), DatasetError::ManifestSyntax { .. }));
    std::fs::remove_file(dir.path().join("manifest.json")).unwrap();
    assert!(matches!(open_error(dir.path()), DatasetError::MissingManifest { .. }));
}

/// A tensor for rewriting shards by hand.
struct Raw {
    dtype: Dtype,
    shape: Vec<usize>,
    data: Vec<u8>,
}

impl View for &Raw {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.data)
    }
    fn data_len(&self) -> usize {
        self.data.len()
    }
}

/// Rewrites shard 0 with `edit` applied to its tensors, resealed in the manifest.
fn rewrite_shard(edit: impl FnOnce(&mut Vec<(String, Raw)>)) -> DatasetError {
    let dir = tempfile::tempdir().unwrap();
    small_dataset(dir.path());
    let path = shard_path(dir.path(), 0);
    let bytes = std::fs::read(&path).unwrap();
    let shard = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut tensors: Vec<(String, Raw)> = shard
        .tensors()
        .into_iter()
        .map(|(name, t)| {
            (name, Raw { dtype: t.dtype(), shape: t.shape().to_vec(), data: t.data().to_vec() })
        })
        .collect();
    edit(&mut tensors);
    let out = safetensors::serialize(tensors.iter().map(|(n, t)| (n.as_str(), t)), None).unwrap();
    std::fs::write(&path, out).unwrap();
    reseal_shard(dir.path(), 0);
    open_error(dir.path())
}

#[test]
fn wrong_dtypes_and_missing_or_extra_tensors_are_named() {
    let error = rewrite_shard(|tensors| {
        let (_, depth) = tensors.iter_mut().find(|(n, _)| n == "depth").unwrap();
        // The same depths as f64.
        let doubles: Vec<u8> = depth
            .data
            .chunks_exact(4)
            .flat_map(|c| f64::from(f32::from_le_bytes(c.try_into().unwrap())).to_le_bytes())
            .collect();
        *depth = Raw { dtype: Dtype::F64, shape: depth.shape.clone(), data: doubles };
    });
    assert!(
        matches!(error, DatasetError::TensorDtype { tensor: "depth", expected: "F32", ref found, .. } if found == "F64"),
        "{error}"
    );
    let error = rewrite_shard(|tensors| tensors.retain(|(n, _)| n != "motion_world"));
    assert!(matches!(error, DatasetError::MissingTensor { tensor: "motion_world", .. }), "{error}");
    let error = rewrite_shard(|tensors| {
        tensors.push((
            "joint_angles".into(),
            Raw { dtype: Dtype::F32, shape: vec![2, 7], data: vec![0; 56] },
        ))
    });
    assert!(
        matches!(error, DatasetError::UnexpectedTensor { ref tensor, .. } if tensor == "joint_angles"),
        "{error}"
    );
    let error = rewrite_shard(|tensors| {
        let (_, rgb) = tensors.iter_mut().find(|(n, _)| n == "rgb").unwrap();
        // Channels first instead of last.
        rgb.shape = vec![2, 3, HEIGHT as usize, WIDTH as usize];
    });
    assert!(matches!(error, DatasetError::TensorShape { tensor: "rgb", .. }), "{error}");
}

#[test]
fn shards_read_into_memory_survive_being_truncated() {
    // What `validate` relies on: a mapped shard truncated while open kills the process with
    // SIGBUS (docs/dataset-format.md), bytes read into memory cannot change.
    let dir = tempfile::tempdir().unwrap();
    let (_, episodes) = small_dataset(dir.path());
    let options = read_dataset::OpenOptions {
        access: read_dataset::ShardAccess::Read,
        ..read_dataset::OpenOptions::default()
    };
    let dataset = Dataset::open_with(dir.path(), options).unwrap();
    let mut truncated = 0;
    for entry in std::fs::read_dir(dir.path()).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "safetensors") {
            std::fs::OpenOptions::new().write(true).open(&path).unwrap().set_len(0).unwrap();
            truncated += 1;
        }
    }
    assert!(truncated > 1, "the fixture has several shards");
    assert!(dataset.validate().is_empty());
    for (view, episode) in dataset.episodes().zip(&episodes) {
        assert_eq!(view.rgb, episode.rgb.view());
        assert_eq!(view.depth, episode.depth.view());
    }
}

#[test]
fn a_tensor_named_twice_in_a_shard_header_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    small_dataset(dir.path());
    let manifest_path = dir.path().join("manifest.json");
    let mut manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&manifest_path).unwrap()).unwrap();
    let path = dir.path().join(manifest["shards"][0]["file"].as_str().unwrap());
    let bytes = std::fs::read(&path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header = std::str::from_utf8(&bytes[8..8 + n]).unwrap();
    // The same entry twice: a last-wins parser reads the same tensor, but the header is not
    // one the writer makes. Padded with spaces so the data stays 8-byte aligned.
    let value: serde_json::Value = serde_json::from_str(header).unwrap();
    let entry = serde_json::to_string(&value[read_dataset::RGB]).unwrap();
    let mut doubled = header.replacen('{', &format!("{{\"{}\":{entry},", read_dataset::RGB), 1);
    while doubled.len() % 8 != n % 8 {
        doubled.push(' ');
    }
    let mut damaged = (doubled.len() as u64).to_le_bytes().to_vec();
    damaged.extend_from_slice(doubled.as_bytes());
    damaged.extend_from_slice(&bytes[8 + n..]);
    std::fs::write(&path, &damaged).unwrap();
    // The manifest agrees with the new file, so only the header can be refused.
    manifest["shards"][0]["bytes"] = damaged.len().into();
    manifest["shards"][0]["crc32"] = crc32fast::hash(&damaged).into();
    std::fs::write(&manifest_path, serde_json::to_vec_pretty(&manifest).unwrap()).unwrap();
    let e = open_error(dir.path());
    assert!(full(&e).contains(&format!("key \"{}\" appears twice", read_dataset::RGB)), "{e}");
}
