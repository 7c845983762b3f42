//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong while training, saving, loading or running a planner.
#[derive(Debug, thiserror::Error)]
pub enum PlannerError {
    /// A configuration value is out of range or inconsistent with another one.
    #[error("invalid config `{field}`: {reason}")]
    InvalidConfig {
        /// Dotted path of the offending field, e.g. `train.batch_size`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The training data cannot be used (too few episodes, mismatched shapes, bad values).
    #[error("training data: {0}")]
    InvalidData(String),
    /// An observation or motion does not fit the model.
    #[error("input `{name}`: {reason}")]
    InvalidInput {
        /// Which input.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A file the model directory or a checkpoint needs is not there.
    #[error("missing file {path}")]
    MissingFile {
        /// The file that was expected.
        path: PathBuf,
    },
    /// A stored file has a format version this build does not read.
    #[error(
        "{path}: format version {found}, this build reads version {supported} (a model or \
         checkpoint of another version of read-rs: retrain it, or use the build that wrote it)"
    )]
    WrongVersion {
        /// The file.
        path: PathBuf,
        /// The version found in it.
        found: u32,
        /// The version this build writes and reads.
        supported: u32,
    },
    /// A stored tensor does not have the shape the configuration implies.
    #[error("{path}: tensor `{name}` has shape {found:?}, expected {expected:?}")]
    ShapeMismatch {
        /// The file.
        path: PathBuf,
        /// The tensor.
        name: String,
        /// The shape the configuration implies.
        expected: Vec<usize>,
        /// The shape in the file.
        found: Vec<usize>,
    },
    /// A stored file disagrees with another part of the model or with the run it should resume.
    #[error("{path}: {reason}")]
    Inconsistent {
        /// The file.
        path: PathBuf,
        /// What disagrees.
        reason: String,
    },
    /// Reading or writing a file failed.
    #[error("I/O on {path}")]
    Io {
        /// The file or directory.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A JSON file could not be read or written.
    #[error("JSON in {path}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: serde_json::Error,
    },
    /// A safetensors file could not be read or written.
    #[error("safetensors {path}: {reason}")]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// What failed.
        reason: String,
    },
    /// Training produced a non-finite loss.
    #[error("{phase} training diverged at step {step}: loss {loss}")]
    Diverged {
        /// Which network was being trained.
        phase: &'static str,
        /// The step at which the loss stopped being finite.
        step: u64,
        /// The loss value.
        loss: f32,
    },
    /// A run was asked for its result before its last step.
    #[error("training stopped at step {step} of {total}; resume it to finish")]
    Unfinished {
        /// Steps done.
        step: u64,
        /// Steps the configuration asks for.
        total: u64,
    },
    /// A stored file's bytes differ from the checksum recorded when it was written.
    #[error(
        "{path}: CRC-32 is {found:08x}, but {expected:08x} was recorded when it was written: the file is corrupt or was changed"
    )]
    Checksum {
        /// The file.
        path: PathBuf,
        /// The checksum recorded.
        expected: u32,
        /// The checksum of the bytes read.
        found: u32,
    },
    /// A save would replace (and so delete) something that is not a model directory.
    #[error("{path}: {reason}")]
    WouldReplace {
        /// The path given as the model directory.
        path: PathBuf,
        /// What is there, and why it is left alone.
        reason: String,
    },
    /// An option a method would silently ignore, or options that contradict each other or
    /// leave nothing to do: the message names them as the user wrote them.
    #[error("{0}")]
    InvalidOption(String),
    /// A training run's model directory or checkpoint cannot be used as given (a path
    /// that would delete an input, no checkpoint to resume from): the message says what to
    /// change.
    #[error("{0}")]
    Output(String),
    /// A new training run would overwrite the checkpoint of an interrupted one.
    #[error("{path} holds the checkpoint of an interrupted run: {hint}")]
    CheckpointExists {
        /// The checkpoint.
        path: PathBuf,
        /// How to continue it or throw it away.
        hint: String,
    },
    /// Another training holds the lock on the same output.
    #[error("another training {what}")]
    Busy {
        /// What the other training does, e.g. `writes the same --out`.
        what: String,
        /// The lock's error, naming the holder.
        #[source]
        source: read_fs::FsError,
    },
    /// A file-system operation failed (an atomic write, a directory swap, a lock).
    #[error(transparent)]
    Fs(#[from] read_fs::FsError),
    /// A tensor operation failed inside candle.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// A network failed (bad shapes, bad checkpoint, ...).
    #[error(transparent)]
    Nets(#[from] read_nets::NetsError),
    /// The SDE rejected a value.
    #[error(transparent)]
    Sde(#[from] read_sde::SdeError),
    /// Retrieval failed.
    #[error(transparent)]
    Retrieval(#[from] read_retrieval::RetrievalError),
    /// The dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] read_dataset::DatasetError),
    /// A motion is invalid.
    #[error(transparent)]
    Motion(#[from] read_motion::MotionError),
}

/// The crate's result type.
pub type Result<T, E = PlannerError> = std::result::Result<T, E>;

/// [`PlannerError::InvalidConfig`] for `field`.
pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> PlannerError {
    PlannerError::InvalidConfig { field: field.into(), reason: reason.into() }
}

/// An I/O error on `path` as a [`PlannerError`]: [`PlannerError::MissingFile`] when the
/// file is not there, [`PlannerError::Io`] otherwise.
pub fn io_error(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> PlannerError + '_ {
    move |source| {
        if source.kind() == std::io::ErrorKind::NotFound {
            PlannerError::MissingFile { path: path.to_path_buf() }
        } else {
            PlannerError::Io { path: path.to_path_buf(), source }
        }
    }
}
