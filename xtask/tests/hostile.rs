//! `cargo xtask` as a hostile user drives it: a split directory that already holds files.

use std::process::Command;

#[test]
fn a_non_empty_split_names_the_flag_and_prints_no_stack_trace() {
    let dir = tempfile::tempdir().unwrap();
    let split = dir.path().join("RT").join("train");
    std::fs::create_dir_all(&split).unwrap();
    std::fs::write(split.join("precious.txt"), b"precious").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .args(["datasets", "--tasks", "RT", "--train", "1", "--validation", "0", "--test", "0"])
        .arg("--out")
        .arg(dir.path())
        // anyhow adds a stack trace to a Debug-printed error when this is set.
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("pass --replace to rebuild it"), "{stderr}");
    assert!(!stderr.contains("ExistingFiles"), "names the Rust API: {stderr}");
    assert!(!stderr.contains("Stack backtrace"), "{stderr}");
    assert_eq!(std::fs::read(split.join("precious.txt")).unwrap(), b"precious");
}
