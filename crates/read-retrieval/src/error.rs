//! The crate's one error type.

use std::path::PathBuf;

use crate::distance::Metric;

/// The error a sampler passed to the re-rank may return (candle, I/O, anything).
pub type SamplerError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Everything that can go wrong in `read-retrieval`. Each variant names what was wrong and
/// where: the input (`what`), the row, the file.
#[derive(Debug, thiserror::Error)]
pub enum RetrievalError {
    /// A vector dimension of zero was given.
    #[error("{what}: the vector dimension must be positive")]
    ZeroDimension {
        /// Which input.
        what: &'static str,
    },
    /// A single vector or feature block had the wrong number of values.
    #[error("{what}: expected {expected} values, got {found}")]
    ShapeMismatch {
        /// Which input.
        what: &'static str,
        /// Values expected.
        expected: usize,
        /// Values given.
        found: usize,
    },
    /// A flat array of vectors whose length is not a multiple of the dimension.
    #[error("{what}: {len} values do not split into vectors of dimension {dim}")]
    RaggedInput {
        /// Which input.
        what: &'static str,
        /// Number of values given.
        len: usize,
        /// The vector dimension.
        dim: usize,
    },
    /// A NaN or infinite value.
    #[error("{what}: value {component} of vector {row} is not finite ({value})")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Vector (row) index.
        row: usize,
        /// Component within the vector.
        component: usize,
        /// The offending value.
        value: f32,
    },
    /// A zero vector under the cosine metric, where the direction is undefined.
    #[error("{what}: vector {row} has zero norm, so its cosine distance is undefined")]
    ZeroNorm {
        /// Which input.
        what: &'static str,
        /// Vector (row) index.
        row: usize,
    },
    /// An entry index outside the database.
    #[error("{what}: index {index} is out of range for a database of {len} entries")]
    IndexOutOfRange {
        /// Which input.
        what: &'static str,
        /// The index given.
        index: usize,
        /// Database size.
        len: usize,
    },
    /// An operation that needs at least one entry was given none.
    #[error("{what}: the database is empty")]
    EmptyDatabase {
        /// Which operation.
        what: &'static str,
    },
    /// More neighbours were asked for than the database holds (besides the query itself).
    #[error(
        "asked for {requested} neighbours of each entry but only {available} other entries exist"
    )]
    NotEnoughEntries {
        /// Neighbours asked for.
        requested: usize,
        /// Other entries available.
        available: usize,
    },
    /// Two inputs that must describe the same database disagree in size.
    #[error("{what}: {left} entries versus {right}")]
    LengthMismatch {
        /// Which pair of inputs.
        what: &'static str,
        /// Size of the first.
        left: usize,
        /// Size of the second.
        right: usize,
    },
    /// Motions of different lengths cannot be compared by the motion distance.
    #[error("motion {motion} has {found} poses, motion 0 has {expected}")]
    HorizonMismatch {
        /// The motion whose length differs.
        motion: usize,
        /// Poses in motion 0.
        expected: usize,
        /// Poses in this motion.
        found: usize,
    },
    /// A configuration value outside its valid range.
    #[error("invalid configuration: {field} = {value}: {reason}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// Its value, as text.
        value: String,
        /// What is required.
        reason: &'static str,
    },
    /// An atomic directory swap failed.
    #[error(transparent)]
    Fs(#[from] read_fs::FsError),
    /// A file system operation failed.
    #[error("{path}: {operation} failed")]
    Io {
        /// What was being done.
        operation: &'static str,
        /// The path involved.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The index header is missing, unreadable or not ours.
    #[error("{path}: not a read-retrieval HNSW index header: {reason}")]
    InvalidHeader {
        /// The header file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// The index was written in a format version this build does not read.
    #[error(
        "{path}: index format version {found} is not supported (this build reads version {supported})"
    )]
    UnsupportedVersion {
        /// The header file.
        path: PathBuf,
        /// Version in the file.
        found: u32,
        /// Version this build reads.
        supported: u32,
    },
    /// The index holds vectors of another dimension than the caller expects.
    #[error("{path}: the index holds vectors of dimension {found}, expected {expected}")]
    DimensionMismatch {
        /// The index directory.
        path: PathBuf,
        /// Dimension the caller expects.
        expected: usize,
        /// Dimension in the file.
        found: usize,
    },
    /// The index uses another metric than the caller expects.
    #[error("{path}: the index uses the {found} metric, expected {expected}")]
    MetricMismatch {
        /// The index directory.
        path: PathBuf,
        /// Metric the caller expects.
        expected: Metric,
        /// Metric in the file.
        found: Metric,
    },
    /// An index file was written on an incompatible platform (hnsw_rs dumps native-endian words).
    #[error("{path}: written on a {found} platform, this one is {expected}")]
    PlatformMismatch {
        /// The header file.
        path: PathBuf,
        /// Platform recorded in the file.
        found: String,
        /// This platform.
        expected: String,
    },
    /// An index file is truncated, altered or inconsistent with its header.
    #[error("{path}: corrupt index file: {reason}")]
    CorruptFile {
        /// The file.
        path: PathBuf,
        /// What does not match.
        reason: String,
    },
    /// Saving would replace something that is not a read-retrieval index.
    #[error("{path}: exists and is not a read-retrieval HNSW index; refusing to overwrite it")]
    WouldOverwrite {
        /// The target path.
        path: PathBuf,
    },
    /// hnsw_rs reported a failure.
    #[error("hnsw_rs failed to {operation}: {message}")]
    Hnsw {
        /// What hnsw_rs was doing.
        operation: &'static str,
        /// Its message.
        message: String,
    },
    /// The query-image feature sampler of the re-rank failed.
    #[error(
        "the trajectory feature sampler failed on {batch} trajectories, the first of database entry {entry}: {source}"
    )]
    Sampler {
        /// The first database entry of the failed batch.
        entry: usize,
        /// Trajectories in the failed batch.
        batch: usize,
        /// The sampler's error.
        #[source]
        source: SamplerError,
    },
}

/// Shorthand for results of this crate.
pub type Result<T, E = RetrievalError> = std::result::Result<T, E>;
