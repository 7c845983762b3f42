//! Approximate k-NN with an HNSW graph (hnsw_rs 0.3.5), with save and load.
//!
//! # How hnsw_rs is wrapped, and why
//!
//! * **Distance.** The graph uses [`SquaredL2`], this crate's vectorised kernel, instead of
//!   hnsw_rs's scalar `DistL2`. Cosine indexes store unit vectors and use the same kernel.
//! * **Layers.** hnsw_rs's `file_dump` refuses graphs whose `max_layer` is not its maximum,
//!   16, so every graph is created with 16 layers (a bound, not a cost: the expected number
//!   of occupied layers is `ln(n) / ln(M)`).
//! * **Saved layout.** [`HnswIndex::save`] writes a directory: hnsw_rs's two dump files and
//!   a `header.json` of ours holding a format name and version, dimension, metric, entry
//!   count, build configuration, platform (hnsw_rs writes native-endian words) and the size
//!   and checksum of both dump files. The whole directory is written under a temporary name
//!   beside the target and renamed into place, so an interrupted save never leaves a half
//!   index at the target path.
//! * **Loading.** hnsw_rs's loader asserts, panics or even calls `process::exit` on
//!   malformed files, so nothing reaches it before the header, the file sizes, the
//!   checksums and hnsw_rs's own description block have been checked; every mismatch is a
//!   typed [`RetrievalError`]. A reloaded hnsw_rs graph borrows the `HnswIo` it came from;
//!   the index owns both in one heap cell (the `self_cell` crate, no `unsafe` here), so a
//!   loaded index is an ordinary owned value, answering exactly as the saved one did.
//! * **Quiet.** hnsw_rs prints to stdout only on paths this wrapper never takes: when
//!   `max_nb_connection > 256` (then it exits the process), from `modify_level_scale`, from
//!   debug dumps, when a dump or reload file cannot be opened, and when `max_layer != 16` at
//!   dump time. The configuration is validated, the files are created and checked by this
//!   module first, and the other calls are never made, so no output reaches the user's
//!   stdout (a test in `tests/quiet.rs` runs a build, save, load and search and checks
//!   stdout stays empty). This is more robust than redirecting file descriptor 1, which
//!   would swallow other threads' output too.
//! * **Insertion.** [`Insertion::Parallel`] inserts on the rayon pool; its graph depends on
//!   thread timing, so two builds may differ slightly. [`Insertion::Sequential`] is
//!   reproducible run to run (hnsw_rs seeds its level generator with a constant).

use std::fs::File;
use std::io::{BufReader, Write};
use std::path::Path;
use std::time::Instant;

use hnsw_rs::api::AnnT;
use hnsw_rs::hnswio::{HnswIo, load_description};
use hnsw_rs::prelude::Hnsw;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::checksum::Checksum;
use crate::distance::{
    Metric, SquaredL2, prepare_in_place, prepare_rows, validate_rows, validate_vector,
};
use crate::error::{Result, RetrievalError};
use crate::search::{Neighbour, VectorSearch};

/// Name written in every index header.
pub const HNSW_FORMAT: &str = "read-retrieval/hnsw";
/// The header format version this build writes and reads.
pub const HNSW_FORMAT_VERSION: u32 = 1;
/// Layers of every graph: hnsw_rs's maximum, the only value its `file_dump` accepts.
const MAX_LAYERS: usize = 16;
/// The largest `max_nb_connection` hnsw_rs accepts (it exits the process above it).
const MAX_CONNECTIONS_LIMIT: usize = 256;
const HEADER_FILE: &str = "header.json";
const DUMP_BASENAME: &str = "graph";

/// How vectors are inserted while building.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Insertion {
    /// On every rayon thread; fastest, the graph varies slightly with thread timing.
    Parallel,
    /// One at a time; reproducible graphs.
    Sequential,
}

/// HNSW build and search parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HnswConfig {
    /// Links per node and layer (`M`; layer 0 keeps up to `2 M`). 2..=256.
    pub max_connections: usize,
    /// Candidate list size while inserting; larger builds slower, better graphs.
    pub ef_construction: usize,
    /// Candidate list size while searching (raised to `k` when smaller); the recall/latency knob.
    pub ef_search: usize,
    /// Parallel or reproducible insertion.
    pub insertion: Insertion,
}

impl HnswConfig {
    /// Small, fast graphs for unit tests.
    pub fn tiny() -> Self {
        Self {
            max_connections: 8,
            ef_construction: 64,
            ef_search: 32,
            insertion: Insertion::Parallel,
        }
    }

    /// The default: `M = 16`, `ef_construction = 200`, `ef_search = 64`; recall@1 above 0.99
    /// on clustered embeddings at 100k entries (see `docs/performance.md`).
    pub fn small() -> Self {
        Self {
            max_connections: 16,
            ef_construction: 200,
            ef_search: 64,
            insertion: Insertion::Parallel,
        }
    }

    /// The measured choice for an index of `entries` vectors: [`HnswConfig::small`] up to
    /// 100k entries; above that `M = 32`, with `ef_search = 128` up to 500k entries and
    /// 192 beyond. On the clustered 256-d benchmark with 16-d intrinsic noise (`cargo
    /// xtask bench retrieval`, docs/performance.md) these give recall@1 0.998 at 500k
    /// (median query 1.29 ms) and 0.995 at 1M (1.48 ms), where `small()`'s graph needed
    /// `ef = 512` and 3.9 ms for 0.991 at 1M.
    pub fn for_size(entries: usize) -> Self {
        match entries {
            0..=100_000 => Self::small(),
            100_001..=500_000 => Self { max_connections: 32, ef_search: 128, ..Self::small() },
            _ => Self { max_connections: 32, ef_search: 192, ..Self::small() },
        }
    }

    /// Checks every field, naming the first that is out of range.
    pub fn validate(&self) -> Result<()> {
        let invalid = |field, value: usize, reason| RetrievalError::InvalidConfig {
            field,
            value: value.to_string(),
            reason,
        };
        if !(2..=MAX_CONNECTIONS_LIMIT).contains(&self.max_connections) {
            return Err(invalid(
                "max_connections",
                self.max_connections,
                "must be in 2..=256 (hnsw_rs's limit)",
            ));
        }
        if self.ef_construction == 0 {
            return Err(invalid("ef_construction", self.ef_construction, "must be positive"));
        }
        if self.ef_search == 0 {
            return Err(invalid("ef_search", self.ef_search, "must be positive"));
        }
        Ok(())
    }
}

impl Default for HnswConfig {
    fn default() -> Self {
        Self::small()
    }
}

type Graph<'a> = Hnsw<'a, f32, SquaredL2>;

self_cell::self_cell!(
    /// A reloaded graph together with the `HnswIo` it borrows.
    struct LoadedGraph {
        owner: HnswIo,
        #[not_covariant]
        dependent: Graph,
    }
);

enum GraphStore {
    Built(Graph<'static>),
    Loaded(LoadedGraph),
}

impl GraphStore {
    fn with<R>(&self, f: impl for<'a> FnOnce(&Graph<'a>) -> R) -> R {
        match self {
            GraphStore::Built(graph) => f(graph),
            GraphStore::Loaded(cell) => cell.with_dependent(|_, graph| f(graph)),
        }
    }
}

/// An HNSW index over f32 vectors; entry `i` is the `i`-th vector given to
/// [`build`](Self::build).
pub struct HnswIndex {
    graph: GraphStore,
    dim: usize,
    metric: Metric,
    len: usize,
    config: HnswConfig,
}

impl std::fmt::Debug for HnswIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HnswIndex")
            .field("dim", &self.dim)
            .field("metric", &self.metric)
            .field("len", &self.len)
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl HnswIndex {
    /// Builds an index over `vectors`, a flat array of rows of dimension `dim`.
    pub fn build(vectors: &[f32], dim: usize, metric: Metric, config: HnswConfig) -> Result<Self> {
        config.validate()?;
        let len = validate_rows("hnsw vectors", vectors, dim, metric)?;
        if len == 0 {
            return Err(RetrievalError::EmptyDatabase { what: "hnsw build" });
        }
        let started = Instant::now();
        let prepared;
        let rows: &[f32] = match metric {
            Metric::L2 => vectors,
            Metric::Cosine => {
                prepared = prepare_rows(vectors, dim, metric);
                &prepared
            }
        };
        let mut graph: Graph<'static> =
            Hnsw::new(config.max_connections, len, MAX_LAYERS, config.ef_construction, SquaredL2);
        match config.insertion {
            Insertion::Parallel => {
                let items: Vec<(&[f32], usize)> = rows.chunks_exact(dim).zip(0..).collect();
                graph.parallel_insert_slice(&items);
            }
            Insertion::Sequential => {
                for (index, row) in rows.chunks_exact(dim).enumerate() {
                    graph.insert_slice((row, index));
                }
            }
        }
        graph.set_searching_mode(true);
        tracing::info!(len, dim, seconds = started.elapsed().as_secs_f64(), "built HNSW index");
        Ok(Self { graph: GraphStore::Built(graph), dim, metric, len, config })
    }

    /// Dimension of every vector.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of entries.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false: an index has at least one entry.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The metric.
    pub fn metric(&self) -> Metric {
        self.metric
    }

    /// The build and search parameters.
    pub fn config(&self) -> HnswConfig {
        self.config
    }

    /// Changes the search candidate list size used by [`search`](Self::search).
    pub fn set_ef_search(&mut self, ef_search: usize) -> Result<()> {
        let config = HnswConfig { ef_search, ..self.config };
        config.validate()?;
        self.config = config;
        Ok(())
    }

    /// The (approximately) `min(k, len)` nearest entries, nearest first, at the configured
    /// `ef_search`.
    pub fn search(&self, query: &[f32], k: usize) -> Result<Vec<Neighbour>> {
        self.search_with_ef(query, k, self.config.ef_search)
    }

    /// As [`search`](Self::search) with an explicit candidate list size (raised to `k`).
    pub fn search_with_ef(&self, query: &[f32], k: usize, ef: usize) -> Result<Vec<Neighbour>> {
        validate_vector("query", query, self.dim, self.metric)?;
        let mut query = query.to_vec();
        prepare_in_place(&mut query, self.metric);
        Ok(self.search_prepared(&query, k, ef))
    }

    /// Searches each row of a flat array of queries, in parallel; results in query order.
    pub fn search_batch(&self, queries: &[f32], k: usize) -> Result<Vec<Vec<Neighbour>>> {
        validate_rows("query batch", queries, self.dim, self.metric)?;
        let queries = prepare_rows(queries, self.dim, self.metric);
        let ef = self.config.ef_search;
        Ok(queries.par_chunks_exact(self.dim).map(|q| self.search_prepared(q, k, ef)).collect())
    }

    fn search_prepared(&self, query: &[f32], k: usize, ef: usize) -> Vec<Neighbour> {
        let k = k.min(self.len);
        if k == 0 {
            return Vec::new();
        }
        let found = self.graph.with(|graph| graph.search(query, k, ef.max(k)));
        let mut out: Vec<Neighbour> = found
            .into_iter()
            .map(|n| Neighbour { index: n.d_id, distance: self.metric.from_squared_l2(n.distance) })
            .collect();
        out.sort_by(|a, b| a.order(b));
        out.truncate(k);
        out
    }

    /// Saves the index as a directory at `path` (see the module notes for the layout),
    /// replacing an index already saved there. A path holding anything else is left alone
    /// and reported as [`RetrievalError::WouldOverwrite`].
    pub fn save(&self, path: &Path) -> Result<()> {
        if path.file_name().is_none() {
            return Err(RetrievalError::Io {
                operation: "save index",
                path: path.to_path_buf(),
                source: std::io::Error::new(
                    std::io::ErrorKind::InvalidInput,
                    "path has no final component",
                ),
            });
        }
        if path.exists() && !path.join(HEADER_FILE).is_file() {
            return Err(RetrievalError::WouldOverwrite { path: path.to_path_buf() });
        }
        read_fs::replace_dir(path, |staging| self.write_dump(staging))?;
        Ok(())
    }

    fn write_dump(&self, dir: &Path) -> Result<()> {
        let basename =
            self.graph.with(|graph| graph.file_dump(dir, DUMP_BASENAME)).map_err(|e| {
                RetrievalError::Hnsw { operation: "dump the graph", message: format!("{e:#}") }
            })?;
        let graph = DumpFile::describe(dir, format!("{basename}.hnsw.graph"))?;
        let data = DumpFile::describe(dir, format!("{basename}.hnsw.data"))?;
        let header = Header {
            format: HNSW_FORMAT.to_string(),
            version: HNSW_FORMAT_VERSION,
            dim: self.dim,
            metric: self.metric,
            len: self.len,
            config: self.config,
            platform: Platform::current(),
            graph,
            data,
        };
        let text = serde_json::to_string_pretty(&header).expect("the header serialises");
        let header_path = dir.join(HEADER_FILE);
        let mut file =
            File::create(&header_path).map_err(io_error("create index header", &header_path))?;
        file.write_all(text.as_bytes())
            .and_then(|()| file.sync_all())
            .map_err(io_error("write index header", &header_path))?;
        Ok(())
    }

    /// Loads an index saved by [`save`](Self::save), checking the header, sizes and
    /// checksums before hnsw_rs reads anything.
    pub fn load(path: &Path) -> Result<Self> {
        let header_path = path.join(HEADER_FILE);
        // A header is a few hundred bytes; the bound keeps a damaged one from being read whole.
        let bytes = read_fs::read_bounded(&header_path, 1 << 20).map_err(|e| match e {
            read_fs::FsError::Io { source, .. } => {
                io_error("read index header", &header_path)(source)
            }
            other => other.into(),
        })?;
        let header = Header::parse(&header_path, &String::from_utf8_lossy(&bytes))?;
        for file in [&header.graph, &header.data] {
            file.verify(path)?;
        }
        let graph_path = path.join(&header.graph.name);
        let basename = header
            .graph
            .name
            .strip_suffix(".hnsw.graph")
            .filter(|base| header.data.name == format!("{base}.hnsw.data"))
            .ok_or_else(|| RetrievalError::InvalidHeader {
                path: header_path.clone(),
                reason: format!(
                    "dump files {:?} and {:?} do not form a pair",
                    header.graph.name, header.data.name
                ),
            })?
            .to_string();
        header.check_description(&graph_path)?;

        let io = HnswIo::new(path, &basename);
        let loaded = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            LoadedGraph::try_new(io, |io| io.load_hnsw_with_dist::<f32, SquaredL2>(SquaredL2))
        }));
        let cell = match loaded {
            Ok(Ok(cell)) => cell,
            Ok(Err(e)) => {
                return Err(RetrievalError::Hnsw {
                    operation: "load the graph",
                    message: format!("{e:#}"),
                });
            }
            Err(_) => {
                return Err(RetrievalError::CorruptFile {
                    path: graph_path,
                    reason: "hnsw_rs rejected the graph while loading it".to_string(),
                });
            }
        };
        let points = cell.with_dependent(|_, graph| graph.get_nb_point());
        if points != header.len {
            return Err(RetrievalError::CorruptFile {
                path: graph_path,
                reason: format!("the graph holds {points} points, the header says {}", header.len),
            });
        }
        Ok(Self {
            graph: GraphStore::Loaded(cell),
            dim: header.dim,
            metric: header.metric,
            len: header.len,
            config: header.config,
        })
    }

    /// As [`load`](Self::load), and checks the index has the dimension and metric the caller
    /// expects.
    pub fn load_expecting(path: &Path, dim: usize, metric: Metric) -> Result<Self> {
        let index = Self::load(path)?;
        if index.dim != dim {
            return Err(RetrievalError::DimensionMismatch {
                path: path.to_path_buf(),
                expected: dim,
                found: index.dim,
            });
        }
        if index.metric != metric {
            return Err(RetrievalError::MetricMismatch {
                path: path.to_path_buf(),
                expected: metric,
                found: index.metric,
            });
        }
        Ok(index)
    }
}

impl VectorSearch for HnswIndex {
    fn dim(&self) -> usize {
        self.dim
    }
    fn len(&self) -> usize {
        self.len
    }
    fn metric(&self) -> Metric {
        self.metric
    }
    fn search(&self, query: &[f32], k: usize) -> Result<Vec<Neighbour>> {
        HnswIndex::search(self, query, k)
    }
}

fn io_error(operation: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> RetrievalError {
    let path = path.to_path_buf();
    move |source| RetrievalError::Io { operation, path, source }
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Header {
    format: String,
    version: u32,
    dim: usize,
    metric: Metric,
    len: usize,
    config: HnswConfig,
    platform: Platform,
    graph: DumpFile,
    data: DumpFile,
}

/// The two fields read before anything else, so a newer version is reported as such rather
/// than as a parse failure.
#[derive(Deserialize)]
struct Preamble {
    format: Option<String>,
    version: Option<u32>,
}

impl Header {
    fn parse(path: &Path, text: &str) -> Result<Self> {
        let invalid =
            |reason: String| RetrievalError::InvalidHeader { path: path.to_path_buf(), reason };
        let preamble: Preamble = serde_json::from_str(text).map_err(|e| invalid(e.to_string()))?;
        if preamble.format.as_deref() != Some(HNSW_FORMAT) {
            return Err(invalid(format!(
                "format is {:?}, expected {HNSW_FORMAT:?}",
                preamble.format
            )));
        }
        let version = preamble.version.ok_or_else(|| invalid("no format version".to_string()))?;
        if version != HNSW_FORMAT_VERSION {
            return Err(RetrievalError::UnsupportedVersion {
                path: path.to_path_buf(),
                found: version,
                supported: HNSW_FORMAT_VERSION,
            });
        }
        let header: Header = serde_json::from_str(text).map_err(|e| invalid(e.to_string()))?;
        header.config.validate().map_err(|e| invalid(e.to_string()))?;
        if header.dim == 0 || header.len == 0 {
            return Err(invalid(format!(
                "dimension {} and length {} must be positive",
                header.dim, header.len
            )));
        }
        let here = Platform::current();
        if header.platform != here {
            return Err(RetrievalError::PlatformMismatch {
                path: path.to_path_buf(),
                found: header.platform.to_string(),
                expected: here.to_string(),
            });
        }
        Ok(header)
    }

    /// Cross-checks hnsw_rs's own description block (at the start of the graph file).
    fn check_description(&self, graph_path: &Path) -> Result<()> {
        let corrupt =
            |reason: String| RetrievalError::CorruptFile { path: graph_path.to_path_buf(), reason };
        let file = File::open(graph_path).map_err(io_error("open graph dump", graph_path))?;
        let description =
            load_description(&mut BufReader::new(file)).map_err(|e| corrupt(format!("{e:#}")))?;
        let expected_distance = std::any::type_name::<SquaredL2>();
        let checks = [
            ("dimension", description.dimension.to_string(), self.dim.to_string()),
            ("point count", description.nb_point.to_string(), self.len.to_string()),
            (
                "max connections",
                description.max_nb_connection.to_string(),
                self.config.max_connections.to_string(),
            ),
            ("layer count", description.nb_layer.to_string(), MAX_LAYERS.to_string()),
            ("distance", description.distname.clone(), expected_distance.to_string()),
            ("value type", description.t_name.clone(), std::any::type_name::<f32>().to_string()),
        ];
        for (what, found, expected) in checks {
            if found != expected {
                return Err(corrupt(format!(
                    "hnsw_rs description gives {what} {found}, the header {expected}"
                )));
            }
        }
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Platform {
    endian: String,
    pointer_bits: u32,
}

impl Platform {
    fn current() -> Self {
        let endian = if cfg!(target_endian = "little") { "little" } else { "big" };
        Self { endian: endian.to_string(), pointer_bits: usize::BITS }
    }
}

impl std::fmt::Display for Platform {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}-endian {}-bit", self.endian, self.pointer_bits)
    }
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct DumpFile {
    name: String,
    bytes: u64,
    checksum: String,
}

impl DumpFile {
    fn describe(dir: &Path, name: String) -> Result<Self> {
        let path = dir.join(&name);
        let file = File::open(&path).map_err(io_error("open dump file", &path))?;
        file.sync_all().map_err(io_error("sync dump file", &path))?;
        let (checksum, bytes) =
            Checksum::of_reader(BufReader::new(file)).map_err(io_error("read dump file", &path))?;
        Ok(Self { name, bytes, checksum: format!("{checksum:016x}") })
    }

    fn verify(&self, dir: &Path) -> Result<()> {
        let plain = Path::new(&self.name).file_name().is_some_and(|n| n == self.name.as_str());
        if !plain || self.name.starts_with('.') {
            return Err(RetrievalError::InvalidHeader {
                path: dir.join(HEADER_FILE),
                reason: format!("dump file name {:?} is not a plain file name", self.name),
            });
        }
        let path = dir.join(&self.name);
        let corrupt = |reason: String| RetrievalError::CorruptFile { path: path.clone(), reason };
        let file = File::open(&path).map_err(io_error("open dump file", &path))?;
        let actual_len = file.metadata().map_err(io_error("stat dump file", &path))?.len();
        if actual_len != self.bytes {
            return Err(corrupt(format!("{actual_len} bytes, the header says {}", self.bytes)));
        }
        let (checksum, _) =
            Checksum::of_reader(BufReader::new(file)).map_err(io_error("read dump file", &path))?;
        let checksum = format!("{checksum:016x}");
        if checksum != self.checksum {
            return Err(corrupt(format!(
                "checksum {checksum} does not match the header's {}",
                self.checksum
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize, dim: usize) -> Vec<f32> {
        (0..n * dim).map(|i| ((i * 2654435761) % 1009) as f32 / 97.0).collect()
    }

    #[test]
    fn config_validation_names_the_field() {
        let bad = HnswConfig { max_connections: 300, ..HnswConfig::small() };
        assert!(matches!(
            bad.validate(),
            Err(RetrievalError::InvalidConfig { field: "max_connections", .. })
        ));
        let bad = HnswConfig { ef_search: 0, ..HnswConfig::small() };
        assert!(matches!(
            bad.validate(),
            Err(RetrievalError::InvalidConfig { field: "ef_search", .. })
        ));
        assert!(HnswConfig::tiny().validate().is_ok());
        let json = serde_json::to_string(&HnswConfig::small()).unwrap();
        assert_eq!(serde_json::from_str::<HnswConfig>(&json).unwrap(), HnswConfig::small());
    }

    #[test]
    fn finds_exact_matches_of_database_members() {
        let dim = 8;
        let db = grid(300, dim);
        let index = HnswIndex::build(&db, dim, Metric::L2, HnswConfig::tiny()).unwrap();
        assert_eq!(index.len(), 300);
        for i in [0, 17, 299] {
            let got = index.search(&db[i * dim..(i + 1) * dim], 3).unwrap();
            assert_eq!(got[0].index, i);
            assert_eq!(got[0].distance, 0.0);
            assert!(got.windows(2).all(|w| w[0].distance <= w[1].distance));
        }
    }

    #[test]
    fn empty_build_and_bad_queries_are_errors() {
        assert!(matches!(
            HnswIndex::build(&[], 4, Metric::L2, HnswConfig::tiny()),
            Err(RetrievalError::EmptyDatabase { .. })
        ));
        let index = HnswIndex::build(&grid(10, 4), 4, Metric::L2, HnswConfig::tiny()).unwrap();
        assert!(matches!(index.search(&[0.0; 3], 1), Err(RetrievalError::ShapeMismatch { .. })));
        assert!(index.search(&[0.0; 4], 0).unwrap().is_empty());
        assert_eq!(index.search(&[0.0; 4], 50).unwrap().len(), 10);
    }

    #[test]
    fn header_rejects_other_formats_and_versions() {
        let path = Path::new("x/header.json");
        let err = Header::parse(path, r#"{"format": "something-else", "version": 1}"#).unwrap_err();
        assert!(matches!(err, RetrievalError::InvalidHeader { .. }), "{err}");
        let err = Header::parse(path, &format!(r#"{{"format": "{HNSW_FORMAT}", "version": 99}}"#))
            .unwrap_err();
        assert!(
            matches!(err, RetrievalError::UnsupportedVersion { found: 99, supported: 1, .. }),
            "{err}"
        );
        let err = Header::parse(path, "not json").unwrap_err();
        assert!(matches!(err, RetrievalError::InvalidHeader { .. }), "{err}");
    }

    #[test]
    fn the_configuration_for_a_size_grows_the_graph_and_the_search_with_the_index() {
        assert_eq!(HnswConfig::for_size(1_000), HnswConfig::small());
        assert_eq!(HnswConfig::for_size(100_000), HnswConfig::small());
        let large = HnswConfig::for_size(500_000);
        assert_eq!((large.max_connections, large.ef_search), (32, 128));
        let million = HnswConfig::for_size(1_000_000);
        assert_eq!((million.max_connections, million.ef_search), (32, 192));
        assert_eq!(million.ef_construction, HnswConfig::small().ef_construction);
        for n in [0, 100_001, 10_000_000] {
            HnswConfig::for_size(n).validate().unwrap();
        }
    }
}
