//! The files around a training run, shared by `read-cli train` and `read_rs.train` so that
//! the two exclude, resume and replace each other's work by the same rules:
//!
//! - [`prepare_output`]: what the model directory may be (a path with a name, not an
//!   input, nothing but a model to replace), the locks held until the model is saved, the
//!   temporaries of dead runs removed, and the checkpoint rule (a new run never throws an
//!   interrupted run's checkpoint away unasked).
//! - [`open_validation`]: a held-out split of the same task whose seeds are disjoint from
//!   the training data's; [`start_trainer`]: the trainer, resumed or new (with an adopted
//!   motion VAE), validating and judged.
//! - [`save_trained`]: the chosen model with its database and input normalisation, the
//!   validation record and the model not chosen, staged and swapped into place, then the
//!   checkpoint removed.
//!
//! Messages name the options as the caller's user writes them ([`Spelling`]).

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use read_dataset::Dataset;
use read_fs::{Lock, remove_stale_temporaries, resolve};

use crate::Trainer;
use crate::config::{PlannerConfig, Selection, TrainConfig};
use crate::error::{PlannerError, Result, io_error};
use read_planner::{Model, ModelDir, ModelInput, RetrievalDatabase, TrainingSet, ValidationJudge};

/// The validation curve and the choice of weights, in a model directory trained with a
/// validation split.
pub const VALIDATION_FILE: &str = "validation.json";
/// The last step's model, inside a model directory whose weights were chosen by validation
/// from an earlier step (a complete model directory of its own).
pub const LAST_MODEL_DIR: &str = "last";
/// The best validation's model, inside a model directory that holds the last step's
/// weights, when the two differ (a complete model directory of its own).
pub const BEST_MODEL_DIR: &str = "best";
/// What a training run writes into a model directory besides [`ModelDir`]'s files, so
/// replacing a previous model deletes them too ([`ModelDir::check_replaceable`]).
pub const MODEL_EXTRAS: [&str; 3] = [VALIDATION_FILE, LAST_MODEL_DIR, BEST_MODEL_DIR];

/// How a new run treats a checkpoint left at its checkpoint path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CheckpointUse {
    /// Continue from it (it must exist).
    Resume,
    /// Delete it and start afresh.
    Discard,
    /// Start afresh, and refuse if one is there.
    Fresh,
}

impl CheckpointUse {
    /// From the two yes/no options (`resume`, `discard`); resuming wins, and callers refuse
    /// the two together.
    pub fn of(resume: bool, discard: bool) -> Self {
        match (resume, discard) {
            (true, _) => CheckpointUse::Resume,
            (false, true) => CheckpointUse::Discard,
            (false, false) => CheckpointUse::Fresh,
        }
    }
}

/// How the caller's user writes the options, for the messages: `read-cli train`'s flags
/// or `read_rs.train`'s keyword arguments.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spelling {
    /// `--train-steps`, `--resume`.
    Cli,
    /// `steps=`, `resume=True`.
    Python,
}

impl Spelling {
    /// The option named `name` (snake case, as [`crate::TrainOptions`]'s fields and
    /// `read-cli`'s flags without dashes): `--theta-max` or `theta_max`.
    pub fn option(self, name: &str) -> String {
        match self {
            Spelling::Cli => format!("--{}", name.replace('_', "-")),
            // Python's train() calls the reverse-network steps `steps`, and `lambda` is a
            // Python keyword.
            Spelling::Python => match name {
                "train_steps" => "steps".into(),
                "lambda" => "lambda_".into(),
                _ => name.into(),
            },
        }
    }

    /// The experiment `key` of [`crate::Experimental`]: `--experimental key=...` or
    /// `experimental={"key": ...}`.
    pub fn experiment(self, key: &str) -> String {
        match self {
            Spelling::Cli => format!("--experimental {key}=..."),
            Spelling::Python => format!("experimental={{\"{key}\": ...}}"),
        }
    }

    /// The yes/no option `name` given: `--resume` or `resume=True`.
    pub fn flag(self, name: &str) -> String {
        match self {
            Spelling::Cli => self.option(name),
            Spelling::Python => format!("{}=True", self.option(name)),
        }
    }

    /// The option `name` with the value `value`: `--select best` or `select="best"`.
    pub fn value(self, name: &str, value: &str) -> String {
        match self {
            Spelling::Cli => format!("{} {value}", self.option(name)),
            Spelling::Python => format!("{}=\"{value}\"", self.option(name)),
        }
    }

    fn same_options(self) -> &'static str {
        match self {
            Spelling::Cli => "same flags",
            Spelling::Python => "same options",
        }
    }
}

/// `.<name of path>.<suffix>` in the directory of `path`: where the checkpoint and the
/// lock of a model directory live.
pub fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let name = path.file_name().map_or_else(|| "model".into(), |n| n.to_string_lossy());
    parent(path).join(format!(".{name}.{suffix}"))
}

/// The checkpoint of a run writing `out` when none is named: `.<out name>.checkpoint.safetensors`
/// beside it.
pub fn default_checkpoint(out: &Path) -> PathBuf {
    sibling(out, "checkpoint.safetensors")
}

fn parent(path: &Path) -> &Path {
    path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."))
}

/// What [`prepare_output`] holds until the model is saved: the locks on the model directory
/// and on the checkpoint (released on drop, and by the kernel when the process dies), and
/// what it did that the user should hear of.
#[derive(Debug)]
pub struct OutputGuard {
    _locks: Vec<Lock>,
    notes: Vec<String>,
}

impl OutputGuard {
    /// What was cleaned up on the way: temporaries of interrupted runs, a discarded
    /// checkpoint.
    pub fn notes(&self) -> &[String] {
        &self.notes
    }
}

fn output_error(message: String) -> PlannerError {
    PlannerError::Output(message)
}

/// Checks `out` and the checkpoint before any training: `out` is a UTF-8 path with a
/// final name, it neither is nor contains an input (`inputs`: the user's name for it and
/// its path) or the checkpoint, and saving there deletes nothing but a model. Then takes
/// the locks, removes temporaries of dead runs beside both, and applies `checkpoint_use`.
pub fn prepare_output(
    out: &Path,
    checkpoint: &Path,
    inputs: &[(&str, &Path)],
    checkpoint_use: CheckpointUse,
    spelling: Spelling,
) -> Result<OutputGuard> {
    let flag = spelling.option("out");
    if out.to_str().is_none() {
        return Err(output_error(format!(
            "{flag} {}: the path is not valid UTF-8; choose a UTF-8 path",
            out.display()
        )));
    }
    match out.file_name() {
        Some(name) if name != "." && name != ".." => {}
        _ => {
            return Err(output_error(format!(
                "{flag} {}: give the model directory a name (e.g. runs/model), not `.`, `..` or \
                 a root",
                out.display()
            )));
        }
    }
    let resolved = resolve(out);
    let mut guarded: Vec<(&str, &Path)> = inputs.to_vec();
    guarded.push(("the checkpoint", checkpoint));
    for (name, input) in guarded {
        let input_resolved = resolve(input);
        if input_resolved == resolved || input_resolved.starts_with(&resolved) {
            return Err(output_error(format!(
                "{flag} {} would replace {name} {}: writing the model there deletes it; choose \
                 another {flag}",
                out.display(),
                input.display()
            )));
        }
    }
    ModelDir::check_replaceable(out, &MODEL_EXTRAS)?;

    let parent_dir = parent(out);
    std::fs::create_dir_all(parent_dir).map_err(io_error(parent_dir))?;
    let mut locks = vec![
        Lock::acquire(&sibling(out, "lock"), &format!("the model directory {}", out.display()))
            .map_err(|source| PlannerError::Busy {
                what: format!("writes the same {flag}"),
                source,
            })?,
    ];
    let checkpoint_lock = sibling(checkpoint, "lock");
    if checkpoint_lock != locks[0].path() {
        let dir = parent(checkpoint);
        std::fs::create_dir_all(dir).map_err(io_error(dir))?;
        locks.push(
            Lock::acquire(&checkpoint_lock, &format!("the checkpoint {}", checkpoint.display()))
                .map_err(|source| PlannerError::Busy {
                    what: "uses the same checkpoint".into(),
                    source,
                })?,
        );
    }
    let mut notes = Vec::new();
    for (dir, name) in [(parent_dir, out.file_name()), (parent(checkpoint), checkpoint.file_name())]
    {
        let name = name.and_then(|n| n.to_str());
        // Best effort: a temporary that cannot be listed or removed does no harm but space.
        if let Ok(removed) = remove_stale_temporaries(dir, name) {
            notes.extend(
                removed
                    .iter()
                    .map(|path| format!("removed {}, left by an interrupted run", path.display())),
            );
        }
    }

    let exists = checkpoint.exists();
    match checkpoint_use {
        CheckpointUse::Resume if !exists => {
            let resume = spelling.flag("resume");
            return Err(output_error(format!(
                "{resume}: there is no checkpoint at {} (train without {resume} to start)",
                checkpoint.display(),
            )));
        }
        CheckpointUse::Fresh if exists => {
            return Err(PlannerError::CheckpointExists {
                path: checkpoint.to_path_buf(),
                hint: format!(
                    "continue it with {} ({}), or start afresh with {}, which deletes it",
                    spelling.flag("resume"),
                    spelling.same_options(),
                    spelling.flag("discard_checkpoint")
                ),
            });
        }
        CheckpointUse::Discard if exists => {
            std::fs::remove_file(checkpoint).map_err(io_error(checkpoint))?;
            notes.push(format!(
                "{}: removed {}",
                spelling.flag("discard_checkpoint"),
                checkpoint.display()
            ));
        }
        _ => {}
    }
    Ok(OutputGuard { _locks: locks, notes })
}

/// Opens the held-out split at `dir` for validating a run on `training`: the same task,
/// and no episode seed in common with the training data (`name`: the user's name for the
/// option, for the messages).
pub fn open_validation(
    dir: &Path,
    training: &Dataset,
    name: &str,
) -> Result<(Dataset, TrainingSet)> {
    let held_out = Dataset::open(dir)?;
    let (task, training_task) = (&held_out.manifest().task, &training.manifest().task);
    if task != training_task {
        return Err(PlannerError::InvalidData(format!(
            "{name} {} is task `{task}`, the training data `{training_task}`",
            dir.display()
        )));
    }
    let seeds: HashSet<u64> = training.manifest().episodes.iter().map(|e| e.seed).collect();
    if let Some(e) = held_out.manifest().episodes.iter().find(|e| seeds.contains(&e.seed)) {
        return Err(PlannerError::InvalidData(format!(
            "{name} {} shares seed {} with the training data: a validation split must be held out",
            dir.display(),
            e.seed
        )));
    }
    let set = TrainingSet::from_dataset(&held_out)?;
    Ok((held_out, set))
}

/// The trainer of a run on `set`: resumed from the checkpoint `resume_from`, or new with
/// the motion VAE of `vae_from` adopted when given (a resumed run has it already);
/// validating on `validation` and judged by `judge` when given.
pub fn start_trainer<'a>(
    set: &'a TrainingSet,
    config: &PlannerConfig,
    schedule: &TrainConfig,
    resume_from: Option<&Path>,
    vae_from: Option<&Model>,
    validation: Option<&'a TrainingSet>,
    judge: Option<Box<dyn ValidationJudge + Send + 'a>>,
) -> Result<Trainer<'a>> {
    let mut trainer = match resume_from {
        Some(checkpoint) => Trainer::resume(set, config, schedule, checkpoint)?,
        None => {
            let mut trainer = Trainer::new(set, config, schedule)?;
            if let Some(source) = vae_from {
                trainer.adopt_vae(source)?;
            }
            trainer
        }
    };
    if let Some(validation) = validation {
        trainer = trainer.with_validation(validation)?;
    }
    if let Some(judge) = judge {
        trainer = trainer.with_judge(judge);
    }
    Ok(trainer)
}

/// What [`save_trained`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Saved {
    /// Demonstrations in the model's retrieval database.
    pub database_len: usize,
    /// Why the model's weights were chosen, when a validation split chose among them.
    pub chosen: Option<String>,
    /// The model kept beside the chosen one ([`LAST_MODEL_DIR`] or [`BEST_MODEL_DIR`]),
    /// when validation ran and the two differ.
    pub other: Option<&'static str>,
}

/// Finishes `trainer` (trained on `set`, with the settings `config`) and writes the model
/// to `out`: its retrieval database, the input normalisation `input`, and, when
/// `validated`, the validation record and the model not chosen (the last step's beside a
/// best validation's, or the best validation's beside the last step's, when they
/// differ). Everything is built in a staging directory beside `out` and swapped into place
/// ([`read_fs::replace_dir`]) only when complete; then `checkpoint`, which can no longer be
/// resumed from, is removed.
pub fn save_trained(
    trainer: Trainer<'_>,
    set: &TrainingSet,
    config: &PlannerConfig,
    validated: bool,
    out: &Path,
    input: &ModelInput,
    checkpoint: &Path,
) -> Result<Saved> {
    let (selection, steps) = (trainer.schedule().selection, trainer.schedule().steps);
    // The model not chosen, kept beside the chosen one when validation ran.
    let other = match (validated, selection) {
        (false, _) => None,
        (true, Selection::BestValidation | Selection::BestSuccess) => {
            Some((LAST_MODEL_DIR, trainer.last_model()?))
        }
        (true, Selection::Last) => trainer.best_model()?.map(|m| (BEST_MODEL_DIR, m)),
    };
    let (model, history) = trainer.finish_with_history()?;
    // The other model is kept only when it is not the chosen one's step.
    let best_step = history.best_by(selection).map(|r| r.step);
    let other = other.filter(|_| best_step.is_some() && best_step != Some(steps));
    let database = RetrievalDatabase::build(&model.weights, set, &config.retrieval)?;
    let other = match other {
        Some((name, other)) => {
            let db = RetrievalDatabase::build(&other.weights, set, &config.retrieval)?;
            Some((name, other, db))
        }
        None => None,
    };

    // Checked again: the directory may have changed during the training.
    ModelDir::check_replaceable(out, &MODEL_EXTRAS)?;
    let history_json = if validated {
        let path = out.join(VALIDATION_FILE);
        Some(
            serde_json::to_vec_pretty(&history)
                .map_err(|source| PlannerError::Json { path, source })?,
        )
    } else {
        None
    };
    let extra: Vec<(&str, &[u8])> =
        history_json.as_deref().map(|json| (VALIDATION_FILE, json)).into_iter().collect();
    read_fs::replace_dir(out, |staging| -> Result<()> {
        ModelDir::write_into(staging, &model, &database, Some(input.clone()), &extra)?;
        if let Some((name, other, other_database)) = &other {
            let dir = staging.join(name);
            ModelDir::save_with_input(&dir, other, other_database, Some(input.clone()))?;
        }
        Ok(())
    })?;
    if checkpoint.exists() {
        std::fs::remove_file(checkpoint).map_err(io_error(checkpoint))?;
    }
    Ok(Saved {
        database_len: database.len(),
        chosen: history.chosen.filter(|_| validated).map(|c| c.reason),
        other: other.map(|(name, _, _)| name),
    })
}
