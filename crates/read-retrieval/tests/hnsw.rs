//! HNSW against exact search, save/load round trips and damaged index files.

use std::fs;
use std::path::Path;

use read_retrieval::{
    ClusteredGaussian, ExactIndex, HNSW_FORMAT_VERSION, HnswConfig, HnswIndex, Insertion, Metric,
    RetrievalError, recall_at_k,
};

const DIM: usize = 32;

fn data() -> (Vec<f32>, Vec<f32>) {
    let mixture = ClusteredGaussian::new(DIM, 40, 0.25, 11);
    (mixture.sample(4000, 0), mixture.sample(200, 1))
}

#[test]
fn recall_at_default_ef_is_at_least_0_99_on_clustered_data() {
    let (db, queries) = data();
    for metric in [Metric::L2, Metric::Cosine] {
        let exact = ExactIndex::from_vectors(&db, DIM, metric).unwrap();
        let hnsw = HnswIndex::build(&db, DIM, metric, HnswConfig::default()).unwrap();
        let truth = exact.search_batch(&queries, 10).unwrap();
        let approx = hnsw.search_batch(&queries, 10).unwrap();
        let r1 = recall_at_k(&approx, &truth, 1);
        let r10 = recall_at_k(&approx, &truth, 10);
        eprintln!("{metric}: recall@1 {r1:.4}, recall@10 {r10:.4}");
        assert!(r1 >= 0.99, "{metric}: recall@1 {r1}");
        // Distances reported by HNSW are true metric distances.
        for (a, t) in approx.iter().zip(&truth) {
            if a[0].index == t[0].index {
                assert!((a[0].distance - t[0].distance).abs() <= 1e-4 * t[0].distance.max(1.0));
            }
        }
    }
}

#[test]
fn save_then_load_answers_identically() {
    let (db, queries) = data();
    let dir = tempfile::tempdir().unwrap();
    for metric in [Metric::L2, Metric::Cosine] {
        let path = dir.path().join(format!("index-{metric}"));
        let hnsw = HnswIndex::build(&db, DIM, metric, HnswConfig::tiny()).unwrap();
        hnsw.save(&path).unwrap();
        let loaded = HnswIndex::load(&path).unwrap();
        assert_eq!(loaded.len(), hnsw.len());
        assert_eq!(loaded.dim(), DIM);
        assert_eq!(loaded.metric(), metric);
        assert_eq!(loaded.config(), hnsw.config());
        assert_eq!(
            loaded.search_batch(&queries, 10).unwrap(),
            hnsw.search_batch(&queries, 10).unwrap()
        );
        // A loaded index saves again (over the old one) and still answers the same.
        loaded.save(&path).unwrap();
        let again = HnswIndex::load_expecting(&path, DIM, metric).unwrap();
        assert_eq!(
            again.search_batch(&queries, 3).unwrap(),
            hnsw.search_batch(&queries, 3).unwrap()
        );
        // No staging or replaced directories are left beside the index.
        let leftovers: Vec<_> = fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|name| name.starts_with('.'))
            .collect();
        assert!(leftovers.is_empty(), "{leftovers:?}");
    }
}

#[test]
fn sequential_insertion_is_reproducible() {
    let (db, queries) = data();
    let config = HnswConfig { insertion: Insertion::Sequential, ..HnswConfig::tiny() };
    let a = HnswIndex::build(&db[..1000 * DIM], DIM, Metric::L2, config).unwrap();
    let b = HnswIndex::build(&db[..1000 * DIM], DIM, Metric::L2, config).unwrap();
    assert_eq!(a.search_batch(&queries, 5).unwrap(), b.search_batch(&queries, 5).unwrap());
}

fn saved_index(path: &Path) {
    let (db, _) = data();
    HnswIndex::build(&db[..500 * DIM], DIM, Metric::L2, HnswConfig::tiny())
        .unwrap()
        .save(path)
        .unwrap();
}

fn dump_file(path: &Path, suffix: &str) -> std::path::PathBuf {
    fs::read_dir(path)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().ends_with(suffix))
        .unwrap()
}

fn edit_header(path: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let header_path = path.join("header.json");
    let mut header: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(&header_path).unwrap()).unwrap();
    edit(&mut header);
    fs::write(&header_path, serde_json::to_string(&header).unwrap()).unwrap();
}

#[test]
fn mismatched_expectations_are_typed_errors() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("index");
    saved_index(&path);
    let err = HnswIndex::load_expecting(&path, DIM + 1, Metric::L2).unwrap_err();
    assert!(
        matches!(err, RetrievalError::DimensionMismatch { expected: 33, found: 32, .. }),
        "{err}"
    );
    let err = HnswIndex::load_expecting(&path, DIM, Metric::Cosine).unwrap_err();
    assert!(matches!(err, RetrievalError::MetricMismatch { .. }), "{err}");
}

#[test]
fn damaged_index_files_are_typed_errors() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("index");

    // Missing directory or header.
    let err = HnswIndex::load(&dir.path().join("absent")).unwrap_err();
    assert!(matches!(err, RetrievalError::Io { .. }), "{err}");

    // A flipped byte in the middle of the data dump.
    saved_index(&path);
    let data = dump_file(&path, ".hnsw.data");
    let mut bytes = fs::read(&data).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0x40;
    fs::write(&data, &bytes).unwrap();
    let err = HnswIndex::load(&path).unwrap_err();
    assert!(
        matches!(err, RetrievalError::CorruptFile { ref reason, .. } if reason.contains("checksum")),
        "{err}"
    );

    // A truncated graph dump.
    saved_index(&path);
    let graph = dump_file(&path, ".hnsw.graph");
    let bytes = fs::read(&graph).unwrap();
    fs::write(&graph, &bytes[..bytes.len() - 10]).unwrap();
    let err = HnswIndex::load(&path).unwrap_err();
    assert!(
        matches!(err, RetrievalError::CorruptFile { ref reason, .. } if reason.contains("bytes")),
        "{err}"
    );

    // A missing dump file.
    saved_index(&path);
    fs::remove_file(dump_file(&path, ".hnsw.data")).unwrap();
    assert!(matches!(HnswIndex::load(&path).unwrap_err(), RetrievalError::Io { .. }));

    // A newer format version.
    saved_index(&path);
    edit_header(&path, |h| h["version"] = serde_json::json!(HNSW_FORMAT_VERSION + 1));
    let err = HnswIndex::load(&path).unwrap_err();
    assert!(
        matches!(err, RetrievalError::UnsupportedVersion { found: 2, supported: 1, .. }),
        "{err}"
    );

    // A header whose dimension disagrees with hnsw_rs's own description.
    saved_index(&path);
    edit_header(&path, |h| h["dim"] = serde_json::json!(DIM * 2));
    let err = HnswIndex::load(&path).unwrap_err();
    assert!(
        matches!(err, RetrievalError::CorruptFile { ref reason, .. } if reason.contains("dimension")),
        "{err}"
    );

    // A header from another platform.
    saved_index(&path);
    edit_header(&path, |h| h["platform"]["pointer_bits"] = serde_json::json!(32));
    assert!(matches!(HnswIndex::load(&path).unwrap_err(), RetrievalError::PlatformMismatch { .. }));

    // A dump file name that escapes the directory.
    saved_index(&path);
    edit_header(&path, |h| h["graph"]["name"] = serde_json::json!("../elsewhere.hnsw.graph"));
    assert!(matches!(HnswIndex::load(&path).unwrap_err(), RetrievalError::InvalidHeader { .. }));

    // Garbage instead of a header.
    saved_index(&path);
    fs::write(path.join("header.json"), b"\x00\x01 not json").unwrap();
    assert!(matches!(HnswIndex::load(&path).unwrap_err(), RetrievalError::InvalidHeader { .. }));
}

#[test]
fn save_refuses_to_replace_something_else() {
    let dir = tempfile::tempdir().unwrap();
    let target = dir.path().join("precious");
    fs::create_dir(&target).unwrap();
    fs::write(target.join("notes.txt"), b"keep me").unwrap();
    let (db, _) = data();
    let hnsw = HnswIndex::build(&db[..100 * DIM], DIM, Metric::L2, HnswConfig::tiny()).unwrap();
    assert!(matches!(hnsw.save(&target), Err(RetrievalError::WouldOverwrite { .. })));
    assert_eq!(fs::read(target.join("notes.txt")).unwrap(), b"keep me");
    let file = dir.path().join("file");
    fs::write(&file, b"x").unwrap();
    assert!(matches!(hnsw.save(&file), Err(RetrievalError::WouldOverwrite { .. })));
}
