//! An advisory lock: one writer per output at a time.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

use crate::{FsError, Result};

/// An exclusive advisory lock on a lock file, held until dropped.
///
/// The lock is the operating system's (`flock` on Unix, `LockFileEx` on Windows), not the
/// file's existence: the kernel releases it when its process exits, however it exits, so a
/// crash never leaves a stale lock behind. The file holds the holder's process id, for the
/// message another process gets. Dropping the lock deletes the file; a process that opened
/// the file just before the deletion notices that it locked a deleted file and tries again.
#[derive(Debug)]
pub struct Lock {
    path: PathBuf,
    file: Option<File>,
}

impl Lock {
    /// Takes the lock at `path` without waiting; `what` names what it protects, for the
    /// error another process gets ([`FsError::Locked`]).
    pub fn acquire(path: &Path, what: &str) -> Result<Lock> {
        for _ in 0..16 {
            let mut file = OpenOptions::new()
                .read(true)
                .write(true)
                .create(true)
                .truncate(false)
                .open(path)
                .map_err(FsError::io("open the lock file", path))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(TryLockError::WouldBlock) => {
                    let mut text = String::new();
                    let _ = file.read_to_string(&mut text);
                    return Err(FsError::Locked {
                        path: path.to_path_buf(),
                        what: what.to_string(),
                        holder: text.trim().parse().ok(),
                    });
                }
                Err(TryLockError::Error(source)) => {
                    return Err(FsError::Io { action: "lock", path: path.to_path_buf(), source });
                }
            }
            if !same_file(&file, path) {
                // Locked a file its previous holder deleted meanwhile: take the new one.
                continue;
            }
            file.set_len(0).map_err(FsError::io("write", path))?;
            file.rewind().map_err(FsError::io("write", path))?;
            write!(file, "{}", std::process::id()).map_err(FsError::io("write", path))?;
            return Ok(Lock { path: path.to_path_buf(), file: Some(file) });
        }
        Err(FsError::Refused {
            path: path.to_path_buf(),
            reason: "the lock file keeps being replaced by other processes".into(),
        })
    }

    /// The lock file.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Whether `path` still names the open `file`.
fn same_file(file: &File, path: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (file.metadata(), std::fs::metadata(path)) {
            (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        let _ = (file, path);
        true
    }
}

impl Drop for Lock {
    fn drop(&mut self) {
        // Delete while still holding the lock, so nobody can lock this file in between.
        let _ = std::fs::remove_file(&self.path);
        if let Some(file) = self.file.take() {
            let _ = file.unlock();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_until_the_first_lets_go() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(".model.lock");
        let first = Lock::acquire(&path, "the model directory").unwrap();
        let e = Lock::acquire(&path, "the model directory").unwrap_err();
        let message = e.to_string();
        assert!(
            message.contains(&format!("locked by process {}", std::process::id())),
            "{message}"
        );
        assert!(message.contains("the model directory is in use"), "{message}");
        drop(first);
        assert!(!path.exists(), "the lock file is removed with the lock");
        let again = Lock::acquire(&path, "the model directory").unwrap();
        assert_eq!(again.path(), path);
    }

    #[test]
    fn a_lock_file_left_by_a_crash_is_not_a_lock() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(".model.lock");
        // What a killed holder leaves: the file with its process id, but no lock.
        std::fs::write(&path, b"4194305").unwrap();
        let lock = Lock::acquire(&path, "x").unwrap();
        assert_eq!(std::fs::read_to_string(lock.path()).unwrap(), std::process::id().to_string());
    }
}
