//! # read-fs: file-system operations that cannot lose or half-write data
//!
//! Every read-rs tool writes files that someone will rely on later (datasets, model
//! directories, checkpoints, plots) and reads files that someone else made. The same five
//! rules apply everywhere, so they live here once:
//!
//! - **A file is replaced whole or not at all.** [`write_atomic`] and
//!   [`write_atomic_with`] write to a hidden temporary beside the target (so the rename
//!   stays on one file system), sync it and rename it over the target. A reader sees the
//!   old or the new file, never a mixture; a failed write removes its temporary.
//! - **Only regular files are replaced.** A rename onto `/dev/full` (as root) replaces the
//!   device node, and a rename onto a directory or a symlink's name does not do what the
//!   user meant: the target must be absent or a regular file ([`FsError::NotRegular`]).
//! - **A directory is swapped whole.** [`replace_dir`] builds the new contents in a
//!   staging directory beside the target and exchanges the two only when the new one is
//!   complete, so an interruption leaves the old directory or the new one.
//! - **Reads open regular files only, and only so much of them.** [`open_regular`]
//!   refuses FIFOs (which block), devices (`/dev/zero` never ends) and directories;
//!   [`read_bounded`] refuses a file above a limit before allocating anything.
//! - **One writer at a time, and no litter.** [`Lock`] is an advisory lock the kernel
//!   releases when its process dies, so a crash leaves no stale lock to clear by hand;
//!   temporaries are named after their process, and [`remove_stale_temporaries`] deletes
//!   those whose process is gone.
//!
//! Every error is an [`FsError`] naming the path and what was being done.
//!
//! ## Example
//!
//! ```
//! # fn main() -> Result<(), read_fs::FsError> {
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("report.json");
//! read_fs::write_atomic(&path, b"{}")?;
//! assert_eq!(read_fs::read_bounded(&path, 1 << 20)?, b"{}");
//! // Anything but a regular file is refused as a target.
//! assert!(read_fs::write_atomic(dir.path(), b"{}").is_err());
//! # Ok(())
//! # }
//! ```

#![deny(missing_docs)]

mod error;
mod lock;
mod read;
mod write;

pub use error::{FsError, Result};
pub use lock::Lock;
pub use read::{open_regular, read_bounded};
pub use write::{
    is_temporary_name, remove_stale_temporaries, replace_dir, resolve, swap_dir, temporary_sibling,
    write_atomic, write_atomic_with,
};
