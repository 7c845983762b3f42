//! The crate's error type.

use std::path::PathBuf;

/// What went wrong, with the path and the action.
#[derive(Debug, thiserror::Error)]
pub enum FsError {
    /// An operating-system error (the cause is the error's source).
    #[error("cannot {action} {path}")]
    Io {
        /// What was being done (`write`, `rename ... onto`, ...).
        action: &'static str,
        /// The file or directory.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The path is not a regular file (a directory, a FIFO, a device, a socket).
    #[error("{path} is {found}, not a regular file: {refused}")]
    NotRegular {
        /// The path.
        path: PathBuf,
        /// What it is, in words (`a directory`, `a FIFO`, ...).
        found: &'static str,
        /// What was refused (`not read`, `not replaced`).
        refused: &'static str,
    },
    /// A file larger than the caller allows.
    #[error("{path} is {size} bytes, more than the limit of {limit} bytes")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its length.
        size: u64,
        /// The largest length accepted.
        limit: u64,
    },
    /// Another live process holds the lock.
    #[error("{path} is locked by {}: {what} is in use by another process", holder_text(*holder))]
    Locked {
        /// The lock file.
        path: PathBuf,
        /// What the lock protects, in words.
        what: String,
        /// The holder's process id, when it wrote one.
        holder: Option<u32>,
    },
    /// A directory that [`replace_dir`](crate::replace_dir) was told not to replace.
    #[error("{path}: {reason}")]
    Refused {
        /// The directory.
        path: PathBuf,
        /// Why it is left alone.
        reason: String,
    },
}

fn holder_text(holder: Option<u32>) -> String {
    holder.map_or_else(|| "another process".into(), |pid| format!("process {pid}"))
}

impl FsError {
    pub(crate) fn io(
        action: &'static str,
        path: impl Into<PathBuf>,
    ) -> impl FnOnce(std::io::Error) -> FsError {
        let path = path.into();
        move |source| FsError::Io { action, path, source }
    }
}

/// Shorthand for this crate's results.
pub type Result<T, E = FsError> = std::result::Result<T, E>;
