//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong in `read-nets`: bad configurations, inputs of the wrong
/// shape or with non-finite values, and checkpoints that do not match the network.
#[derive(Debug, thiserror::Error)]
pub enum NetsError {
    /// A file-system operation failed (an atomic write).
    #[error(transparent)]
    Fs(#[from] read_fs::FsError),
    /// A tensor operation failed inside candle.
    #[error(transparent)]
    Candle(#[from] candle_core::Error),
    /// A configuration value is out of range or inconsistent with another one.
    #[error("invalid config `{field}`: {reason}")]
    InvalidConfig {
        /// Dotted path of the offending field, e.g. `image.dims`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// An input tensor does not have the shape the network was configured for.
    #[error("input `{name}`: expected shape {expected}, got {actual:?}")]
    InputShape {
        /// Which input (e.g. `poses`).
        name: &'static str,
        /// The expected shape, in words (e.g. `[B, 101, 10]`).
        expected: String,
        /// The shape that was passed.
        actual: Vec<usize>,
    },
    /// An input holds a NaN or an infinity.
    #[error("input `{name}`: non-finite value at flat index {index}")]
    NonFinite {
        /// Which input.
        name: &'static str,
        /// Flat (row-major) index of the first bad value.
        index: usize,
    },
    /// The checkpoint lacks a tensor the network needs.
    #[error("checkpoint {path}: missing tensor `{name}`")]
    MissingTensor {
        /// The weights file.
        path: PathBuf,
        /// Name of the missing tensor.
        name: String,
    },
    /// A tensor in the checkpoint has a different shape than the configured network's.
    #[error(
        "checkpoint {path}: tensor `{name}` has shape {found:?}, the network expects {expected:?}"
    )]
    TensorShape {
        /// The weights file.
        path: PathBuf,
        /// Name of the tensor.
        name: String,
        /// Shape the network was built with.
        expected: Vec<usize>,
        /// Shape stored in the file.
        found: Vec<usize>,
    },
    /// The checkpoint holds a tensor the network does not use (a sign of a config mismatch).
    #[error("checkpoint {path}: tensor `{name}` is not used by the network")]
    UnexpectedTensor {
        /// The weights file.
        path: PathBuf,
        /// Name of the surplus tensor.
        name: String,
    },
    /// The checkpoint was written for another kind of network.
    #[error("checkpoint {path}: holds a `{found}` network, expected `{expected}`")]
    KindMismatch {
        /// The config file.
        path: PathBuf,
        /// Kind the caller asked for.
        expected: String,
        /// Kind stored in the file.
        found: String,
    },
    /// The checkpoint's config differs from the one the caller expects.
    #[error("checkpoint {path}: config field `{field}` is {found}, expected {expected}")]
    ConfigMismatch {
        /// The config file.
        path: PathBuf,
        /// Dotted path of the first differing field.
        field: String,
        /// Value the caller expects.
        expected: String,
        /// Value in the file.
        found: String,
    },
    /// Reading or writing a file failed.
    #[error("{path}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A config file is not valid JSON for the expected type.
    #[error("{path}: not valid JSON for this file")]
    Json {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: serde_json::Error,
    },
}

/// Shorthand for results in this crate.
pub type Result<T> = std::result::Result<T, NetsError>;

pub(crate) fn invalid(field: impl Into<String>, reason: impl Into<String>) -> NetsError {
    NetsError::InvalidConfig { field: field.into(), reason: reason.into() }
}
