//! hnsw_rs prints to stdout on some paths; this wrapper must never take them. The test runs
//! a build, save, load and search in a child process (this same test binary) and checks
//! that nothing at all is written to stdout between two markers.

use std::process::Command;

use read_retrieval::{ClusteredGaussian, HnswConfig, HnswIndex, Metric};

const CHILD_ENV: &str = "READ_RETRIEVAL_QUIET_CHILD";
const BEGIN: &str = "<<quiet-begin>>";
const END: &str = "<<quiet-end>>";

#[test]
fn hnsw_operations_write_nothing_to_stdout() {
    if std::env::var_os(CHILD_ENV).is_some() {
        return child();
    }
    let output = Command::new(std::env::current_exe().unwrap())
        .args([
            "hnsw_operations_write_nothing_to_stdout",
            "--exact",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, "1")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "child failed: {stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    let begin = stdout.find(BEGIN).expect("begin marker") + BEGIN.len();
    let end = stdout.find(END).expect("end marker");
    let between = &stdout[begin..end];
    assert!(between.trim().is_empty(), "hnsw_rs wrote to stdout: {between:?}");
}

fn child() {
    use std::io::Write;
    let dim = 16;
    let mixture = ClusteredGaussian::new(dim, 5, 0.3, 3);
    let db = mixture.sample(600, 0);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("index");
    print!("{BEGIN}");
    std::io::stdout().flush().unwrap();
    let index = HnswIndex::build(&db, dim, Metric::Cosine, HnswConfig::tiny()).unwrap();
    index.save(&path).unwrap();
    index.save(&path).unwrap();
    let loaded = HnswIndex::load(&path).unwrap();
    let hits = loaded.search_batch(&db[..10 * dim], 3).unwrap();
    assert_eq!(hits.len(), 10);
    // A damaged index is rejected without hnsw_rs printing either.
    std::fs::write(path.join("header.json"), b"{}").unwrap();
    assert!(HnswIndex::load(&path).is_err());
    std::io::stdout().flush().unwrap();
    print!("{END}");
    std::io::stdout().flush().unwrap();
}
