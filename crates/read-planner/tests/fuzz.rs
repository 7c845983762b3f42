//! Mutation fuzzing of what read-rs reads from disk: a committed tiny dataset and the
//! committed default model directory are damaged at random (bit flips, byte overwrites,
//! truncations, insertions, numbers in the JSON replaced by extreme ones) and opened.
//!
//! Every mutation must end in a value or an error: no panic, no abort, no hang. A changed
//! byte in a checksummed file (a shard, a weight file, the database) must be an error.
//!
//! The seed is fixed, so a failure names a mutation that reproduces. CI runs a few hundred;
//! `READ_FUZZ_MUTATIONS=20000 cargo test -p read-planner --release --test fuzz` runs more.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use read_dataset::{Dataset, validate_dir};
use read_planner::ModelDir;

fn mutations(default: usize) -> usize {
    std::env::var("READ_FUZZ_MUTATIONS").ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

fn copy_dir(from: &Path, to: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    std::fs::create_dir_all(to).unwrap();
    let mut files = Vec::new();
    for entry in std::fs::read_dir(from).unwrap() {
        let entry = entry.unwrap();
        let bytes = std::fs::read(entry.path()).unwrap();
        let path = to.join(entry.file_name());
        std::fs::write(&path, &bytes).unwrap();
        files.push((path, bytes));
    }
    files.sort();
    files
}

/// Numbers that break careless arithmetic and allocation.
const EXTREMES: [&str; 8] = [
    "0",
    "-1",
    "18446744073709551615",
    "18446744073709551614",
    "4294967296",
    "1e308",
    "1000000000",
    "3",
];

/// A damaged copy of `bytes` and what was done, in words.
fn mutate(rng: &mut ChaCha8Rng, bytes: &[u8], json: bool) -> (Vec<u8>, String) {
    let mut out = bytes.to_vec();
    let at = rng.random_range(0..bytes.len().max(1));
    let what = match rng.random_range(0..if json { 6 } else { 5 }) {
        0 => {
            let bit = rng.random_range(0..8);
            out[at] ^= 1 << bit;
            format!("flip bit {bit} of byte {at}")
        }
        1 => {
            let value = rng.random::<u8>();
            out[at] = value;
            format!("set byte {at} to {value}")
        }
        2 => {
            out.truncate(at);
            format!("truncate to {at} bytes")
        }
        3 => {
            let n = rng.random_range(1..16);
            let extra: Vec<u8> = (0..n).map(|_| rng.random()).collect();
            out.splice(at..at, extra);
            format!("insert {n} random bytes at {at}")
        }
        4 => {
            let end = rng.random_range(at..bytes.len().max(at + 1)).min(bytes.len());
            let copy = bytes[at..end].to_vec();
            out.splice(at..at, copy);
            format!("duplicate bytes {at}..{end}")
        }
        _ => {
            // Replace the number nearest after `at` with an extreme one.
            let text = String::from_utf8_lossy(bytes);
            let start = (at..bytes.len()).find(|&i| bytes[i].is_ascii_digit()).unwrap_or(0);
            let end =
                (start..bytes.len()).find(|&i| !bytes[i].is_ascii_digit()).unwrap_or(bytes.len());
            let extreme = EXTREMES[rng.random_range(0..EXTREMES.len())];
            let mut replaced = text[..start].to_string();
            replaced.push_str(extreme);
            replaced.push_str(&text[end..]);
            out = replaced.into_bytes();
            format!("replace the number at {start}..{end} with {extreme}")
        }
    };
    (out, what)
}

/// Runs `f`, failing the test with `what` if it panics.
fn no_panic(what: &str, f: impl FnOnce()) {
    if catch_unwind(AssertUnwindSafe(f)).is_err() {
        panic!("panicked after: {what}");
    }
}

#[test]
fn damaged_datasets_give_errors_not_panics() {
    let source =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../read-dataset/tests/fixtures/tiny-v1");
    let dir = tempfile::tempdir().unwrap();
    let files = copy_dir(&source, dir.path());
    assert!(Dataset::open(dir.path()).is_ok(), "the fixture is valid");
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    for i in 0..mutations(400) {
        let (path, original) = &files[rng.random_range(0..files.len())];
        let json = path.extension().is_some_and(|e| e == "json");
        let (damaged, how) = mutate(&mut rng, original, json);
        std::fs::write(path, &damaged).unwrap();
        let what = format!("mutation {i}: {} of {}", how, path.display());
        no_panic(&what, || {
            let opened = Dataset::open(dir.path());
            if !json && damaged != *original {
                assert!(opened.is_err(), "{what}: a changed shard was accepted");
            }
            if let Ok(dataset) = opened {
                for episode in dataset.episodes() {
                    let _ =
                        (episode.camera_motion(), episode.world_motion(), episode.network_input());
                }
                let _ = dataset.validate();
            }
            let report = validate_dir(dir.path());
            let _ = report.problems.iter().map(ToString::to_string).count();
        });
        std::fs::write(path, original).unwrap();
    }
}

#[test]
fn damaged_model_directories_give_errors_not_panics() {
    let source = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/default-model");
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model");
    let files = copy_dir(&source, &model);
    assert!(ModelDir::load(&model).is_ok(), "the fixture is valid");
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    for i in 0..mutations(150) {
        let (path, original) = &files[rng.random_range(0..files.len())];
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        let json = name.ends_with(".json");
        let (damaged, how) = mutate(&mut rng, original, json);
        std::fs::write(path, &damaged).unwrap();
        let what = format!("mutation {i}: {how} of {name}");
        no_panic(&what, || {
            let loaded = ModelDir::load(&model);
            if name != "config.json" && damaged != *original {
                assert!(loaded.is_err(), "{what}: a changed checksummed file was accepted");
            }
            if let Err(e) = loaded {
                let _ = e.to_string();
            }
        });
        std::fs::write(path, original).unwrap();
    }
}
