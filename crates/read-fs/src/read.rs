//! Reading files that may not be what their name says.

use std::fs::{File, FileType};
use std::io::Read;
use std::path::Path;

use crate::{FsError, Result};

/// What a file type is, in words, for messages.
pub(crate) fn describe(file_type: FileType) -> &'static str {
    if file_type.is_dir() {
        return "a directory";
    }
    if file_type.is_symlink() {
        return "a symbolic link";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if file_type.is_fifo() {
            return "a FIFO";
        }
        if file_type.is_char_device() || file_type.is_block_device() {
            return "a device";
        }
        if file_type.is_socket() {
            return "a socket";
        }
    }
    if file_type.is_file() { "a regular file" } else { "not a regular file" }
}

/// Opens `path` for reading if it is a regular file (following symlinks).
///
/// The type is checked before opening, because opening a FIFO blocks until a writer
/// appears, and again on the open file, in case the path was swapped in between.
pub fn open_regular(path: &Path) -> Result<File> {
    let before = std::fs::metadata(path).map_err(FsError::io("read", path))?;
    if !before.is_file() {
        return Err(FsError::NotRegular {
            path: path.to_path_buf(),
            found: describe(before.file_type()),
            refused: "not read",
        });
    }
    let file = File::open(path).map_err(FsError::io("open", path))?;
    let after = file.metadata().map_err(FsError::io("read", path))?;
    if !after.is_file() {
        return Err(FsError::NotRegular {
            path: path.to_path_buf(),
            found: describe(after.file_type()),
            refused: "not read",
        });
    }
    Ok(file)
}

/// Reads the whole of `path`, a regular file of at most `limit` bytes; a longer file is
/// refused before anything is allocated for it, and a file that grows while it is read
/// is refused too.
pub fn read_bounded(path: &Path, limit: u64) -> Result<Vec<u8>> {
    let file = open_regular(path)?;
    let size = file.metadata().map_err(FsError::io("read", path))?.len();
    if size > limit {
        return Err(FsError::TooLarge { path: path.to_path_buf(), size, limit });
    }
    let mut bytes = Vec::with_capacity(usize::try_from(size).unwrap_or(0));
    file.take(limit.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(FsError::io("read", path))?;
    if bytes.len() as u64 > limit {
        return Err(FsError::TooLarge {
            path: path.to_path_buf(),
            size: bytes.len() as u64,
            limit,
        });
    }
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn regular_files_are_read_and_bounded() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a");
        std::fs::write(&path, b"12345").unwrap();
        assert_eq!(read_bounded(&path, 5).unwrap(), b"12345");
        let e = read_bounded(&path, 4).unwrap_err();
        assert!(matches!(e, FsError::TooLarge { size: 5, limit: 4, .. }), "{e}");
        assert!(e.to_string().contains("limit of 4 bytes"), "{e}");
    }

    #[test]
    fn directories_and_devices_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let e = read_bounded(dir.path(), 10).unwrap_err();
        assert!(e.to_string().contains("a directory, not a regular file"), "{e}");
        #[cfg(unix)]
        {
            // /dev/zero never ends: refused, not read until the limit.
            let e = read_bounded(Path::new("/dev/zero"), 10).unwrap_err();
            assert!(e.to_string().contains("a device"), "{e}");
        }
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_fifo_is_refused_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("fifo");
        let status = std::process::Command::new("mkfifo").arg(&fifo).status();
        if !status.is_ok_and(|s| s.success()) {
            return; // No mkfifo on this machine: nothing to test with.
        }
        let e = open_regular(&fifo).unwrap_err();
        assert!(e.to_string().contains("a FIFO"), "{e}");
    }
}
