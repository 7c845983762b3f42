//! The crate's one error type. Every error about stored data names the file, and where it
//! applies the tensor and the episode, so that a user can find the bad record.

use std::fmt;
use std::path::PathBuf;

use read_motion::{MotionError, PoseField};
use safetensors::SafeTensorError;
use thiserror::Error;

/// What is wrong with one stored value that is not part of a motion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ValueProblem {
    /// A depth pixel is NaN or infinite.
    DepthNotFinite {
        /// Pixel row.
        row: usize,
        /// Pixel column.
        col: usize,
        /// The stored value.
        value: f32,
    },
    /// A depth pixel is negative (depths are distances in metres; 0 marks "no reading").
    DepthNegative {
        /// Pixel row.
        row: usize,
        /// Pixel column.
        col: usize,
        /// The stored value.
        value: f32,
    },
}

impl fmt::Display for ValueProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ValueProblem::DepthNotFinite { row, col, value } => {
                write!(f, "depth at pixel (row {row}, col {col}) is {value}, not finite")
            }
            ValueProblem::DepthNegative { row, col, value } => {
                write!(f, "depth at pixel (row {row}, col {col}) is {value}, negative")
            }
        }
    }
}

/// Errors of `read-dataset`.
#[derive(Debug, Error)]
pub enum DatasetError {
    /// An operating-system error on a file or directory.
    #[error("{path}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The directory has no `manifest.json`: it is not a dataset, or its build was
    /// interrupted (the manifest is written last).
    #[error(
        "{path}: no manifest.json: not a dataset, or an interrupted build (the manifest is written last)"
    )]
    MissingManifest {
        /// The expected manifest path.
        path: PathBuf,
    },
    /// The dataset directory itself does not exist.
    #[error("{path}: no such directory")]
    MissingDirectory {
        /// The directory.
        path: PathBuf,
    },
    /// The manifest is not JSON, or not JSON of this format (a missing, misspelt or
    /// mistyped field).
    #[error("{path}: not a valid manifest")]
    ManifestSyntax {
        /// The manifest.
        path: PathBuf,
        /// The parser's message, with line and column.
        #[source]
        source: serde_json::Error,
    },
    /// The manifest names another format.
    #[error("{path}: format is {found:?}, expected \"read-dataset\"")]
    WrongFormat {
        /// The manifest.
        path: PathBuf,
        /// The `format` field found.
        found: String,
    },
    /// The dataset was written by a newer version of the format.
    #[error(
        "{path}: format version {found} is newer than this reader's version {supported}; update read-dataset"
    )]
    UnsupportedVersion {
        /// The manifest.
        path: PathBuf,
        /// The version in the manifest.
        found: u64,
        /// The newest version this crate reads.
        supported: u32,
    },
    /// The manifest parses but contradicts itself (counts, indices, shard ranges, image
    /// size, depth range, camera).
    #[error("{path}: {problem}")]
    InconsistentManifest {
        /// The manifest.
        path: PathBuf,
        /// What disagrees with what.
        problem: String,
    },
    /// A JSON file (the manifest, a shard's header) has an object with a key twice.
    #[error("{path}: {detail}: a key given twice is ambiguous; keep one")]
    DuplicateKey {
        /// The file.
        path: PathBuf,
        /// The key, with line and column.
        detail: String,
    },
    /// A shard is a symbolic link to a file outside the dataset directory.
    #[error(
        "{file}: a symbolic link to {target}, outside the dataset directory: shards must live in the dataset"
    )]
    ShardOutsideDataset {
        /// The shard's path in the dataset.
        file: PathBuf,
        /// Where the link leads.
        target: PathBuf,
    },
    /// A directory to be replaced holds a file no dataset writer wrote.
    #[error(
        "{path}: holds `{file}`, which is not part of a dataset: refusing to replace (and so delete) it"
    )]
    NotADataset {
        /// The directory.
        path: PathBuf,
        /// The foreign entry.
        file: String,
    },
    /// A file-system operation failed (a regular-file check, a bound, an atomic write).
    #[error(transparent)]
    Fs(#[from] read_fs::FsError),
    /// A shard named in the manifest does not exist.
    #[error("{file}: shard listed in manifest.json is missing")]
    MissingShard {
        /// The shard's path.
        file: PathBuf,
    },
    /// A shard's length differs from the manifest's record (a truncated or replaced file).
    #[error("{file}: {found} bytes, manifest.json says {expected} (truncated or replaced?)")]
    ShardLength {
        /// The shard.
        file: PathBuf,
        /// Length recorded in the manifest.
        expected: u64,
        /// Length on disk.
        found: u64,
    },
    /// A shard's CRC-32 differs from the manifest's record: its bytes changed.
    #[error(
        "{file}: CRC-32 is {found:08x}, manifest.json says {expected:08x}: the shard's bytes changed"
    )]
    ShardChecksum {
        /// The shard.
        file: PathBuf,
        /// Checksum recorded in the manifest.
        expected: u32,
        /// Checksum of the bytes on disk.
        found: u32,
    },
    /// A shard is not a readable safetensors file (bad header length, JSON, offsets).
    #[error("{file}: not a valid safetensors file")]
    ShardHeader {
        /// The shard.
        file: PathBuf,
        /// The safetensors parser's error.
        #[source]
        source: SafeTensorError,
    },
    /// A shard lacks one of the four tensors.
    #[error("{file}: tensor `{tensor}` is missing")]
    MissingTensor {
        /// The shard.
        file: PathBuf,
        /// The missing tensor's name.
        tensor: &'static str,
    },
    /// A shard holds a tensor this format does not define.
    #[error(
        "{file}: tensor `{tensor}` is not part of the format (expected rgb, depth, motion, motion_world)"
    )]
    UnexpectedTensor {
        /// The shard.
        file: PathBuf,
        /// The unexpected tensor's name.
        tensor: String,
    },
    /// A tensor has the wrong element type.
    #[error("{file}: tensor `{tensor}` has dtype {found}, expected {expected}")]
    TensorDtype {
        /// The shard.
        file: PathBuf,
        /// The tensor.
        tensor: &'static str,
        /// The dtype the format requires.
        expected: &'static str,
        /// The dtype stored.
        found: String,
    },
    /// A tensor has the wrong shape for the manifest's counts and sizes.
    #[error("{file}: tensor `{tensor}` has shape {found:?}, the manifest implies {expected:?}")]
    TensorShape {
        /// The shard.
        file: PathBuf,
        /// The tensor.
        tensor: &'static str,
        /// Shape implied by the manifest.
        expected: Vec<usize>,
        /// Shape stored.
        found: Vec<usize>,
    },
    /// An `f32` tensor does not start on a 4-byte boundary, so it cannot be viewed in
    /// place. Files written by the `safetensors` libraries are always aligned.
    #[error(
        "{file}: tensor `{tensor}` starts at byte {offset}, not a multiple of 4; rewrite the shard with the safetensors library"
    )]
    MisalignedTensor {
        /// The shard.
        file: PathBuf,
        /// The tensor.
        tensor: &'static str,
        /// Byte offset of its data in the file.
        offset: usize,
    },
    /// A stored value outside a motion is invalid.
    #[error("{file}, tensor `{tensor}`, episode {episode}: {problem}")]
    InvalidValue {
        /// The shard that holds (or would hold) the episode.
        file: PathBuf,
        /// The tensor.
        tensor: &'static str,
        /// The episode's index in the dataset.
        episode: usize,
        /// What is wrong, and where in the array.
        problem: ValueProblem,
    },
    /// A pose of a stored motion is invalid (NaN, grip outside `[0, 1]`, degenerate
    /// rotation, behind the camera).
    #[error("{file}, tensor `{tensor}`, episode {episode}: invalid pose")]
    InvalidMotion {
        /// The shard that holds (or would hold) the episode.
        file: PathBuf,
        /// `motion` or `motion_world`.
        tensor: &'static str,
        /// The episode's index in the dataset.
        episode: usize,
        /// The pose and field at fault.
        #[source]
        source: MotionError,
    },
    /// The camera-frame motion is not the world-frame motion seen through the
    /// manifest's camera.
    #[error(
        "{file}, tensor `motion`, episode {episode}, pose {pose}, field {field}: stored {stored}, but `motion_world` through the manifest's camera gives {expected}"
    )]
    FrameMismatch {
        /// The shard.
        file: PathBuf,
        /// The episode's index in the dataset.
        episode: usize,
        /// The pose's index in the motion.
        pose: usize,
        /// The field that disagrees.
        field: PoseField,
        /// The value in `motion`.
        stored: f64,
        /// The value computed from `motion_world` and the camera.
        expected: f64,
    },
    /// An episode handed to the writer does not have the dataset's shape.
    #[error("episode {episode}: `{tensor}` has shape {found:?}, the dataset needs {expected:?}")]
    EpisodeShape {
        /// The episode's index in the dataset being written.
        episode: usize,
        /// The tensor.
        tensor: &'static str,
        /// Shape the dataset needs.
        expected: Vec<usize>,
        /// Shape given.
        found: Vec<usize>,
    },
    /// An episode index past the end.
    #[error("episode {index} is out of range: the dataset has {count} episodes")]
    EpisodeOutOfRange {
        /// The index asked for.
        index: usize,
        /// The dataset's episode count.
        count: usize,
    },
    /// The writer's target directory already holds files.
    #[error(
        "{path}: directory is not empty; choose another directory, or replace the dataset in it (ExistingFiles::Replace)"
    )]
    AlreadyExists {
        /// The directory.
        path: PathBuf,
    },
    /// A [`DatasetHeader`](crate::DatasetHeader) that describes no dataset.
    #[error("invalid dataset header: {0}")]
    InvalidHeader(String),
    /// Writer or batch options that cannot work (a zero shard or batch size).
    #[error("invalid options: {0}")]
    InvalidOptions(String),
    /// A dataset with no episodes.
    #[error("{path}: a dataset needs at least one episode")]
    Empty {
        /// The directory.
        path: PathBuf,
    },
    /// Safetensors stores little-endian numbers; reading them in place needs a
    /// little-endian machine.
    #[error("read-dataset reads shards in place and needs a little-endian machine")]
    BigEndianHost,
}

impl DatasetError {
    pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(std::io::Error) -> DatasetError {
        let path = path.into();
        move |source| DatasetError::Io { path, source }
    }
}

/// Shorthand for this crate's results.
pub type Result<T, E = DatasetError> = std::result::Result<T, E>;
