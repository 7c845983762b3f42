//! `read-cli dataset inspect|validate` as a user runs them: exit codes and messages.

use std::path::Path;
use std::process::Output;

use nalgebra::{Point3, Vector3};
use read_dataset::DepthRange;
use read_motion::Camera;

mod common;
use common::*;

fn dataset_command(sub: &str, dir: &Path) -> Output {
    read_cli(&["dataset".as_ref(), sub.as_ref(), dir.as_os_str()])
}

/// Three episodes of 6 x 8 pixels and 4 poses, in shards of 2.
fn write_dataset(dir: &Path) {
    let camera = Camera::look_at(
        Point3::new(1.3, 0.0, 0.8),
        Point3::new(0.45, 0.0, 0.1),
        Vector3::z(),
        45.0,
        8,
        6,
    )
    .unwrap();
    common::write_dataset(dir, "push_button", 3, camera, DepthRange { near: 0.2, far: 2.0 });
}

#[test]
fn a_valid_dataset_validates_and_inspects() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path());
    let out = dataset_command("validate", dir.path());
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("valid (3 episodes checked)"));

    let out = dataset_command("inspect", dir.path());
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    let report = text(&out.stdout);
    for expected in [
        "task       push_button (test split)",
        "episodes   3 in 2 shard(s)",
        "image      6 x 8 (height x width)",
        "horizon    4 poses",
        "near 0.2 m, far 2 m",
        "motion [3, 4, 10] f32",
        "at (1.300, 0.000, 0.800) m",
        "shard-00001.safetensors  episodes 2..3",
    ] {
        assert!(report.contains(expected), "missing {expected:?} in\n{report}");
    }
    // Value ranges: red is 0, 10, 20 per episode; world z runs 0.3 down to 0.15.
    let line = |prefix: &str| {
        report.lines().find(|l| l.trim_start().starts_with(prefix)).unwrap().to_owned()
    };
    assert!(
        line("rgb red").contains("max    20.0000") && line("rgb red").contains("mean    10.0000"),
        "{}",
        line("rgb red")
    );
    assert!(
        line("world z").contains("min     0.1500") && line("world z").contains("max     0.3000"),
        "{}",
        line("world z")
    );
    assert!(line("depth (m)").contains("min     1.5000"), "{}", line("depth (m)"));
}

#[test]
fn an_invalid_dataset_fails_with_every_problem_named() {
    let dir = tempfile::tempdir().unwrap();
    write_dataset(dir.path());
    // Overwrite one byte of shard 1's data: the checksum no longer matches.
    let shard = dir.path().join("shard-00001.safetensors");
    let mut bytes = std::fs::read(&shard).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0xff;
    std::fs::write(&shard, bytes).unwrap();
    let out = dataset_command("validate", dir.path());
    assert_eq!(out.status.code(), Some(1));
    let errors = text(&out.stderr);
    assert!(errors.contains("INVALID, 1 problem(s)"), "{errors}");
    assert!(errors.contains("shard-00001.safetensors: CRC-32"), "{errors}");

    std::fs::remove_file(&shard).unwrap();
    for sub in ["validate", "inspect"] {
        let out = dataset_command(sub, dir.path());
        assert_eq!(out.status.code(), Some(1), "{sub}");
        let errors = text(&out.stderr);
        assert!(
            errors.contains("shard-00001.safetensors: shard listed in manifest.json is missing"),
            "{errors}"
        );
        assert!(!errors.contains("panicked"), "{errors}");
    }
}

#[test]
fn a_directory_that_is_not_a_dataset_is_an_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    for sub in ["validate", "inspect"] {
        let out = dataset_command(sub, &dir.path().join("nothing-here"));
        assert_eq!(out.status.code(), Some(1), "{sub}");
        let errors = text(&out.stderr);
        assert!(errors.contains("no such directory"), "{errors}");
        assert!(!errors.contains("panicked"), "{errors}");
    }
    std::fs::write(dir.path().join("manifest.json"), "{ not json").unwrap();
    let out = dataset_command("validate", dir.path());
    assert_eq!(out.status.code(), Some(1));
    assert!(text(&out.stderr).contains("manifest.json"), "{}", text(&out.stderr));
    // A usage error is clap's exit status 2.
    assert_eq!(read_cli(&["dataset"]).status.code(), Some(2));
}
