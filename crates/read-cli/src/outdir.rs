//! What `read-cli train` checks about its output before it trains, and holds while it does:
//! `--out` is a path it may replace, no input lives inside it, one training at a time
//! writes it, and an interrupted run's checkpoint is not thrown away by accident.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use read_fs::{Lock, remove_stale_temporaries, resolve};
use read_planner::ModelDir;

/// `.<name of path>.<suffix>` in the directory of `path`.
pub fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let name = path.file_name().map_or_else(|| "model".into(), |n| n.to_string_lossy());
    parent(path).join(format!(".{name}.{suffix}"))
}

fn parent(path: &Path) -> &Path {
    path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// What the checked output holds until the model is saved: the locks on `--out` and on
/// the checkpoint (released on drop and by the kernel when the process dies).
#[derive(Debug)]
pub struct OutputGuard {
    _locks: Vec<Lock>,
}

/// How `train` treats a checkpoint left at the checkpoint path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CheckpointUse {
    /// `--resume`: continue from it (it must exist).
    Resume,
    /// `--discard-checkpoint`: delete it and start afresh.
    Discard,
    /// Neither flag: start afresh, and refuse if one is there.
    Fresh,
}

/// Checks `out` and the checkpoint before any training: `out` is a UTF-8 path with a
/// final name, it is not and does not contain an input (`inputs`: flag and path) or the
/// checkpoint, and saving there deletes nothing but a model (with `model_extras`, the
/// names `train` adds to one). Then takes the locks, removes temporaries of dead runs
/// beside both, and applies `checkpoint_use`.
pub fn prepare(
    out: &Path,
    checkpoint: &Path,
    inputs: &[(&str, &Path)],
    model_extras: &[&str],
    checkpoint_use: CheckpointUse,
) -> anyhow::Result<OutputGuard> {
    if out.to_str().is_none() {
        bail!("--out {}: the path is not valid UTF-8; choose a UTF-8 path", out.display());
    }
    match out.file_name() {
        Some(name) if name != "." && name != ".." => {}
        _ => bail!(
            "--out {}: give the model directory a name (e.g. --out runs/model), not `.`, `..` or a root",
            out.display()
        ),
    }
    let resolved = resolve(out);
    let mut guarded: Vec<(&str, &Path)> = inputs.to_vec();
    guarded.push(("the checkpoint", checkpoint));
    for (flag, input) in guarded {
        let input_resolved = resolve(input);
        if input_resolved == resolved || input_resolved.starts_with(&resolved) {
            bail!(
                "--out {} would replace {flag} {}: writing the model there deletes it; choose another --out",
                out.display(),
                input.display()
            );
        }
    }
    ModelDir::check_replaceable(out, model_extras)
        .with_context(|| format!("--out {}", out.display()))?;

    let parent_dir = parent(out);
    std::fs::create_dir_all(parent_dir)
        .with_context(|| format!("cannot create {}", parent_dir.display()))?;
    let mut locks = vec![
        Lock::acquire(&sibling(out, "lock"), &format!("the model directory {}", out.display()))
            .context("another training writes the same --out")?,
    ];
    let checkpoint_lock = sibling(checkpoint, "lock");
    if checkpoint_lock != locks[0].path() {
        if let Some(dir) = checkpoint.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
        }
        locks.push(
            Lock::acquire(&checkpoint_lock, &format!("the checkpoint {}", checkpoint.display()))
                .context("another training uses the same checkpoint")?,
        );
    }
    for (dir, name) in [(parent_dir, out.file_name()), (parent(checkpoint), checkpoint.file_name())]
    {
        let name = name.and_then(|n| n.to_str());
        // Best effort: a temporary that cannot be listed or removed does no harm but space.
        if let Ok(removed) = remove_stale_temporaries(dir, name) {
            for path in removed {
                crate::output::note_line(format_args!(
                    "removed {}, left by an interrupted run",
                    path.display()
                ))?;
            }
        }
    }

    let exists = checkpoint.exists();
    match checkpoint_use {
        CheckpointUse::Resume if !exists => bail!(
            "--resume: there is no checkpoint at {} (train without --resume to start)",
            checkpoint.display()
        ),
        CheckpointUse::Fresh if exists => bail!(
            "{} holds the checkpoint of an interrupted run: continue it with --resume (same flags), \
             or start afresh with --discard-checkpoint, which deletes it",
            checkpoint.display()
        ),
        CheckpointUse::Discard if exists => {
            std::fs::remove_file(checkpoint)
                .with_context(|| format!("cannot remove {}", checkpoint.display()))?;
            crate::output::note_line(format_args!(
                "--discard-checkpoint: removed {}",
                checkpoint.display()
            ))?;
        }
        _ => {}
    }
    Ok(OutputGuard { _locks: locks })
}
