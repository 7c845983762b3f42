//! Writing through temporaries: whole files, whole directories, and cleaning up after
//! processes that died half-way.

use std::ffi::OsStr;
use std::fs::File;
use std::io::Write;
use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::read::describe;
use crate::{FsError, Result};

/// The kinds of temporaries this crate makes, the middle part of their names.
const TAGS: [&str; 3] = ["tmp", "staging", "old"];

/// Distinguishes temporaries of one process.
static SEQUENCE: AtomicU64 = AtomicU64::new(0);

/// A fresh hidden name beside `path` for a temporary of kind `tag` (`tmp`, `staging` or
/// `old`): `.<name>.<tag>-<pid>-<n>`. The process id in the name is what lets
/// [`remove_stale_temporaries`] tell a live writer's file from a dead one's.
pub fn temporary_sibling(path: &Path, tag: &str) -> PathBuf {
    debug_assert!(TAGS.contains(&tag), "unknown temporary tag {tag}");
    let name = path.file_name().map_or_else(|| "unnamed".into(), OsStr::to_string_lossy);
    let n = SEQUENCE.fetch_add(1, Ordering::Relaxed);
    parent_of(path).join(format!(".{name}.{tag}-{}-{n}", std::process::id()))
}

/// The process id in a temporary's name made by [`temporary_sibling`], or `None` for any
/// other name.
pub fn is_temporary_name(name: &str) -> Option<u32> {
    let rest = name.strip_prefix('.')?;
    let (_, suffix) = rest.rsplit_once('.')?;
    let mut parts = suffix.split('-');
    let (tag, pid, n) = (parts.next()?, parts.next()?, parts.next()?);
    if parts.next().is_some() || !TAGS.contains(&tag) || n.parse::<u64>().is_err() {
        return None;
    }
    pid.parse().ok()
}

/// The directory that holds `path` (`.` for a bare name).
fn parent_of(path: &Path) -> &Path {
    path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// Fails unless `path` is absent or a regular file (not followed if it is a symlink).
fn check_replaceable_file(path: &Path) -> Result<()> {
    match std::fs::symlink_metadata(path) {
        Ok(meta) if meta.is_file() => Ok(()),
        Ok(meta) => Err(FsError::NotRegular {
            path: path.to_path_buf(),
            found: describe(meta.file_type()),
            refused: "not replaced (outputs replace only regular files)",
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(source) => Err(FsError::Io { action: "inspect", path: path.to_path_buf(), source }),
    }
}

/// Makes renames inside `dir` durable where the platform allows syncing a directory.
fn sync_dir(dir: &Path) {
    #[cfg(unix)]
    if let Ok(d) = File::open(dir) {
        // Best effort: the rename itself has happened; a failed sync does not undo it.
        let _ = d.sync_all();
    }
    #[cfg(not(unix))]
    let _ = dir;
}

/// Writes `bytes` to `path` through a temporary beside it: written, synced, renamed. `path`
/// must be absent or a regular file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_with(path, |tmp| -> Result<()> {
        let mut file = File::create_new(tmp).map_err(FsError::io("create", tmp))?;
        file.write_all(bytes).map_err(FsError::io("write", tmp))?;
        file.sync_all().map_err(FsError::io("sync", tmp))
    })
}

/// Calls `write` with a temporary path beside `path`, then syncs that file and renames it
/// onto `path`. `path` must be absent or a regular file; on any failure the temporary is
/// removed and `path` is untouched.
pub fn write_atomic_with<E: From<FsError>>(
    path: &Path,
    write: impl FnOnce(&Path) -> std::result::Result<(), E>,
) -> std::result::Result<(), E> {
    check_replaceable_file(path)?;
    let tmp = temporary_sibling(path, "tmp");
    let finish = || -> std::result::Result<(), E> {
        write(&tmp)?;
        File::open(&tmp).and_then(|f| f.sync_all()).map_err(FsError::io("sync", &tmp))?;
        // Checked again just before the rename: the target may have changed meanwhile.
        check_replaceable_file(path)?;
        std::fs::rename(&tmp, path).map_err(FsError::io("rename a temporary onto", path))?;
        Ok(())
    };
    let result = finish();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    } else {
        sync_dir(parent_of(path));
    }
    result
}

/// Replaces the directory `dir` (absent, or a directory the caller has decided may be
/// replaced) with one that `build` fills: `build` gets a fresh staging directory beside
/// `dir`, and only when it succeeds is the old `dir` moved aside, the staging directory
/// renamed to `dir`, and the old one deleted. On failure the staging directory is removed
/// and `dir` is untouched.
pub fn replace_dir<E: From<FsError>>(
    dir: &Path,
    build: impl FnOnce(&Path) -> std::result::Result<(), E>,
) -> std::result::Result<(), E> {
    let exists = match std::fs::symlink_metadata(dir) {
        Ok(meta) if meta.is_dir() => true,
        Ok(meta) => {
            return Err(FsError::NotRegular {
                path: dir.to_path_buf(),
                found: describe(meta.file_type()),
                refused: "not replaced by a directory",
            }
            .into());
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => false,
        Err(source) => {
            return Err(FsError::Io { action: "inspect", path: dir.to_path_buf(), source }.into());
        }
    };
    let parent = parent_of(dir);
    std::fs::create_dir_all(parent).map_err(FsError::io("create", parent))?;
    let staging = temporary_sibling(dir, "staging");
    std::fs::create_dir(&staging).map_err(FsError::io("create", &staging))?;
    if let Err(e) = build(&staging) {
        let _ = std::fs::remove_dir_all(&staging);
        return Err(e);
    }
    let swapped = swap_dir(&staging, dir, exists);
    if swapped.is_err() {
        let _ = std::fs::remove_dir_all(&staging);
    }
    Ok(swapped?)
}

/// Puts the complete directory `staging` (made beside `dir`, e.g. by
/// [`temporary_sibling`]`(dir, "staging")`) in the place of `dir`, which is absent or a
/// directory (`exists`): the old one is moved aside, `staging` renamed, the old one
/// deleted. On failure `dir` is as it was and `staging` is left for the caller.
pub fn swap_dir(staging: &Path, dir: &Path, exists: bool) -> Result<()> {
    sync_dir(staging);
    if exists {
        let old = temporary_sibling(dir, "old");
        std::fs::rename(dir, &old).map_err(FsError::io("move aside", dir))?;
        if let Err(source) = std::fs::rename(staging, dir) {
            let _ = std::fs::rename(&old, dir);
            return Err(FsError::Io { action: "move into place", path: dir.to_path_buf(), source });
        }
        // The new directory is in place; an old one that cannot be deleted now is a stale
        // temporary that the next start removes.
        let _ = std::fs::remove_dir_all(&old);
    } else {
        std::fs::rename(staging, dir).map_err(FsError::io("move into place", dir))?;
    }
    sync_dir(parent_of(dir));
    Ok(())
}

/// Whether process `pid` is running. Where that cannot be known, every process counts as
/// running, so nothing is removed.
fn process_alive(pid: u32) -> bool {
    if pid == std::process::id() {
        return true;
    }
    if cfg!(target_os = "linux") { Path::new("/proc").join(pid.to_string()).exists() } else { true }
}

/// Deletes the temporaries in `dir` (files and directories named by
/// [`temporary_sibling`]) whose process is no longer running, optionally only those of
/// the target named `of`; returns what it removed. A missing `dir` holds none; an entry
/// that cannot be removed is skipped (it is tried again at the next start).
pub fn remove_stale_temporaries(dir: &Path, of: Option<&str>) -> Result<Vec<PathBuf>> {
    let entries = match std::fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => return Err(FsError::Io { action: "list", path: dir.to_path_buf(), source }),
    };
    let mut removed = Vec::new();
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(name) = name.to_str() else { continue };
        let Some(pid) = is_temporary_name(name) else { continue };
        if let Some(target) = of
            && !name.starts_with(&format!(".{target}."))
        {
            continue;
        }
        if process_alive(pid) {
            continue;
        }
        let path = entry.path();
        let gone = match entry.file_type() {
            Ok(t) if t.is_dir() => std::fs::remove_dir_all(&path).is_ok(),
            Ok(_) => std::fs::remove_file(&path).is_ok(),
            Err(_) => false,
        };
        if gone {
            removed.push(path);
        }
    }
    Ok(removed)
}

/// `path` made absolute with its existing part resolved (symlinks, `..`), so that two
/// paths to the same place compare equal even when the last parts do not exist yet.
pub fn resolve(path: &Path) -> PathBuf {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut existing = absolute.as_path();
    let mut rest = Vec::new();
    loop {
        if let Ok(real) = existing.canonicalize() {
            let mut out = real;
            for part in rest.iter().rev() {
                match part {
                    Component::ParentDir => {
                        out.pop();
                    }
                    Component::CurDir => {}
                    other => out.push(other.as_os_str()),
                }
            }
            return out;
        }
        match (existing.parent(), existing.components().next_back()) {
            (Some(parent), Some(last)) => {
                rest.push(last);
                existing = parent;
            }
            _ => return absolute,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_is_replaced_whole_and_its_temporary_removed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("out.json");
        write_atomic(&path, b"old").unwrap();
        write_atomic(&path, b"new").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        // A failing writer leaves the old file and no temporary.
        let failed = write_atomic_with(&path, |tmp| -> Result<()> {
            std::fs::write(tmp, b"half").unwrap();
            Err(FsError::Refused { path: tmp.to_path_buf(), reason: "test".into() })
        });
        assert!(failed.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().flatten().collect();
        assert_eq!(names.len(), 1, "{names:?}");
    }

    #[test]
    fn only_regular_files_are_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("sub");
        std::fs::create_dir(&sub).unwrap();
        let e = write_atomic(&sub, b"x").unwrap_err();
        assert!(e.to_string().contains("a directory, not a regular file"), "{e}");
        assert!(sub.is_dir());
        #[cfg(unix)]
        {
            let link = dir.path().join("link");
            std::os::unix::fs::symlink("/dev/null", &link).unwrap();
            let e = write_atomic(&link, b"x").unwrap_err();
            assert!(e.to_string().contains("a symbolic link"), "{e}");
            let e = write_atomic(Path::new("/dev/null"), b"x").unwrap_err();
            assert!(e.to_string().contains("a device"), "{e}");
        }
    }

    #[test]
    fn a_directory_is_swapped_only_when_complete() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("model");
        replace_dir(&target, |d| {
            std::fs::write(d.join("a"), b"1").map_err(FsError::io("write", d))
        })
        .unwrap();
        let failed = replace_dir(&target, |d| -> Result<()> {
            std::fs::write(d.join("b"), b"2").unwrap();
            Err(FsError::Refused { path: d.to_path_buf(), reason: "interrupted".into() })
        });
        assert!(failed.is_err());
        assert!(target.join("a").is_file() && !target.join("b").exists());
        replace_dir(&target, |d| {
            std::fs::write(d.join("b"), b"2").map_err(FsError::io("write", d))
        })
        .unwrap();
        assert!(!target.join("a").exists() && target.join("b").is_file());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1, "no staging or old left");
    }

    #[test]
    fn temporary_names_carry_their_process() {
        let t = temporary_sibling(Path::new("runs/m.safetensors"), "tmp");
        let name = t.file_name().unwrap().to_str().unwrap();
        assert_eq!(is_temporary_name(name), Some(std::process::id()));
        assert_eq!(t.parent(), Some(Path::new("runs")));
        for other in ["m.safetensors", ".m.tmp", ".m.tmp-12", ".m.cache-1-2", "m.tmp-1-2"] {
            assert_eq!(is_temporary_name(other), None, "{other}");
        }
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn stale_temporaries_of_dead_processes_are_removed() {
        let dir = tempfile::tempdir().unwrap();
        // A process id above the kernel's maximum (4194304) is never running.
        let dead = dir.path().join(".m.tmp-4194305-0");
        let dead_dir = dir.path().join(".m.staging-4194305-1");
        let other = dir.path().join(".n.tmp-4194305-0");
        let alive = temporary_sibling(&dir.path().join("m"), "tmp");
        for f in [&dead, &other, &alive] {
            std::fs::write(f, b"x").unwrap();
        }
        std::fs::create_dir(&dead_dir).unwrap();
        let mut removed = remove_stale_temporaries(dir.path(), Some("m")).unwrap();
        removed.sort();
        let mut expected = vec![dead, dead_dir];
        expected.sort();
        assert_eq!(removed, expected);
        assert!(alive.exists() && other.exists());
    }

    #[test]
    fn resolve_treats_new_paths_like_existing_ones() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().canonicalize().unwrap();
        assert_eq!(resolve(&dir.path().join("a/../b")), real.join("b"));
        assert_eq!(resolve(&dir.path().join("new/x")), real.join("new/x"));
        assert_eq!(resolve(dir.path()), real);
    }
}
