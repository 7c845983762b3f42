//! `read_rs.train`: read-planner's resumable training, as `read-cli train` runs it
//! (presets, recipes, checkpoints beside the model, the model directory swapped into
//! place when complete).

use std::path::{Path, PathBuf};
use std::time::Instant;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use read_dataset::Dataset;
use read_nets::Preset;
use read_planner::{
    Method, ModelDir, ModelInput, PlannerConfig, Progress, Recipe, RetrievalDatabase, Selection,
    TrainConfig, Trainer, TrainingSet,
};

use crate::error::{IntoPyResult, file, invalid};

/// `.<name>.<suffix>` beside `path`: where `read-cli train` keeps the checkpoint and the
/// lock of a model directory, so the two exclude and resume each other.
fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let name = path.file_name().map_or_else(|| "model".into(), |n| n.to_string_lossy());
    let parent = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    parent.join(format!(".{name}.{suffix}"))
}

/// A value that crosses `Python::detach`, which requires `Send`, although it never leaves
/// this thread: `detach` runs its closure on the calling thread. For the trainer, which
/// may hold a validation judge that is not `Send` (this function gives it none).
struct SameThread<T>(T);

// SAFETY: `Python::detach` calls its closure on the current thread and returns before
// anything else can reach the value; the value is never sent to another thread.
unsafe impl<T> Send for SameThread<T> {}

fn parse<T: std::str::FromStr>(py: Python<'_>, s: &str, what: &str) -> PyResult<T>
where
    T::Err: std::fmt::Display,
{
    s.parse().map_err(|e| invalid(py, format!("{what}: {e}")))
}

/// Trains `method` ("read", "read-o" or "read-l") on the dataset at `data` and writes the
/// model directory `out`, as `read-cli train` does with the same options: `preset` gives
/// the network sizes (and, without `recipe`, the schedule); `recipe` ("quick",
/// "standard", "full") is the schedule `cargo xtask ablate` trains with; the other
/// options override single fields. A checkpoint is written beside `out` every
/// `checkpoint_every` steps; after an interruption (Ctrl-C included, which saves one), the
/// same call with `resume=True` continues (an exception from `callback` stops it the same
/// way) and ends with the weights of an uninterrupted
/// run. `progress` writes the step and loss to stderr about a hundred times per run;
/// `callback(step, total_steps, loss)` is called instead when given. Returns a summary dict.
#[pyfunction]
#[pyo3(signature = (
    method, data, out, *, preset = "small", recipe = None, steps = None, vae_steps = None,
    batch_size = None, learning_rate = None, inference_steps = None, neighbours = None,
    seed = 0, checkpoint_every = None, checkpoint = None, resume = false,
    discard_checkpoint = false, progress = true, callback = None
))]
#[allow(clippy::too_many_arguments)]
pub fn train<'py>(
    py: Python<'py>,
    method: &str,
    data: PathBuf,
    out: PathBuf,
    preset: &str,
    recipe: Option<&str>,
    steps: Option<u64>,
    vae_steps: Option<u64>,
    batch_size: Option<usize>,
    learning_rate: Option<f64>,
    inference_steps: Option<usize>,
    neighbours: Option<usize>,
    seed: u64,
    checkpoint_every: Option<u64>,
    checkpoint: Option<PathBuf>,
    resume: bool,
    discard_checkpoint: bool,
    progress: bool,
    callback: Option<Bound<'py, PyAny>>,
) -> PyResult<Bound<'py, PyDict>> {
    let method: Method = parse(py, method, "method")?;
    let preset: Preset = parse(py, preset, "preset")?;
    let mut config = PlannerConfig::new(method, preset);
    if let Some(n) = inference_steps {
        config.inference_steps = n;
    }
    if let Some(k) = neighbours {
        config.neighbours = k;
    }
    let mut schedule = match recipe {
        Some(name) => {
            let recipe: Recipe = parse(py, name, "recipe")?;
            // A recipe validates only when given a validation set, which train() does not take.
            TrainConfig { validate_every: 0, selection: Selection::Last, ..recipe.train_config() }
        }
        None => TrainConfig::preset(preset),
    };
    schedule.seed = seed;
    if let Some(n) = steps {
        schedule.steps = n;
    }
    if let Some(n) = vae_steps {
        schedule.vae_steps = n;
    }
    if let Some(b) = batch_size {
        schedule.batch_size = b;
    }
    if let Some(lr) = learning_rate {
        schedule.learning_rate = lr;
    }
    if let Some(every) = checkpoint_every {
        schedule.checkpoint_every = every;
    }
    config.validate().py_with(py, || "invalid planner settings".into())?;
    schedule.validate().py_with(py, || "invalid training settings".into())?;
    if schedule.steps == 0 && (schedule.vae_steps == 0 || method == Method::ReadO) {
        return Err(invalid(
            py,
            "nothing would be trained (steps and vae_steps are 0): give at least one step",
        ));
    }
    if resume && discard_checkpoint {
        return Err(invalid(py, "resume and discard_checkpoint contradict each other"));
    }
    match out.file_name() {
        Some(name) if name != "." && name != ".." => {}
        _ => {
            return Err(invalid(
                py,
                format!("out {}: give the model directory a name", out.display()),
            ));
        }
    }
    let checkpoint = checkpoint.unwrap_or_else(|| sibling(&out, "checkpoint.safetensors"));
    ModelDir::check_replaceable(&out, &[]).py_with(py, || format!("out {}", out.display()))?;
    if let Some(parent) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .py_with(py, || format!("cannot create {}", parent.display()))?;
    }
    let _lock = read_fs::Lock::acquire(
        &sibling(&out, "lock"),
        &format!("the model directory {}", out.display()),
    )
    .py_with(py, || "another training writes the same out".into())?;
    match (resume, checkpoint.exists()) {
        (true, false) => {
            return Err(file(
                py,
                format!(
                    "resume: there is no checkpoint at {} (train without resume to start)",
                    checkpoint.display()
                ),
            ));
        }
        (false, true) if !discard_checkpoint => {
            return Err(invalid(
                py,
                format!(
                    "{} holds the checkpoint of an interrupted run: continue it with \
                     resume=True (same options), or start afresh with discard_checkpoint=True",
                    checkpoint.display()
                ),
            ));
        }
        (false, true) => std::fs::remove_file(&checkpoint)
            .py_with(py, || format!("cannot remove {}", checkpoint.display()))?,
        _ => {}
    }

    let dataset = py
        .detach(|| Dataset::open(&data))
        .py_with(py, || format!("cannot open dataset {}", data.display()))?;
    let set = py
        .detach(|| TrainingSet::from_dataset(&dataset))
        .py_with(py, || format!("cannot use {} for training", data.display()))?;
    let made = py.detach(|| {
        SameThread(if resume {
            Trainer::resume(&set, &config, &schedule, &checkpoint)
        } else {
            Trainer::new(&set, &config, &schedule)
        })
    });
    let mut trainer = made.0.py_with(py, || {
        if resume {
            format!("cannot resume from {}", checkpoint.display())
        } else {
            "cannot set up training".into()
        }
    })?;
    let total = trainer.total_steps();
    let (started, first_step) = (Instant::now(), trainer.step());
    // Short runs between which Ctrl-C is noticed and progress reported.
    let chunk = (total / 100).max(1);
    let stderr = py.import("sys")?.getattr("stderr")?;
    while trainer.step() < total {
        let until = trainer.step().saturating_add(chunk);
        let running = SameThread(&mut trainer);
        let path = checkpoint.as_path();
        py.detach(move || {
            let running = running;
            running.0.run(until, Some(path), Progress::Hidden)
        })
        .py_with(py, || "training failed".into())?;
        // Ctrl-C, or an exception from the callback, stops the run resumably.
        let mut stopped = py.check_signals().err();
        let loss = trainer.losses().last().copied();
        if let Some(callback) = &callback {
            if let Err(e) = callback.call1((trainer.step(), total, loss)) {
                stopped.get_or_insert(e);
            }
        } else if progress {
            let loss = loss.map_or_else(|| "-".into(), |l| format!("{l:.5}"));
            let end = if trainer.step() >= total { "\n" } else { "" };
            stderr.call_method1(
                "write",
                (format!("\rtraining {}/{total} steps, loss {loss}{end}", trainer.step()),),
            )?;
        }
        if let Some(stop) = stopped {
            if trainer.step() < total {
                trainer.save_checkpoint(&checkpoint).py_with(py, || {
                    format!("cannot save the checkpoint {}", checkpoint.display())
                })?;
            }
            return Err(stop);
        }
    }
    let last_loss = trainer.losses().last().copied();
    let (seconds, steps_run) = (started.elapsed().as_secs_f64(), trainer.step() - first_step);
    let finishing = SameThread(trainer);
    let (set, out_dir, settings, input) =
        (&set, out.as_path(), &config.retrieval, ModelInput::of(&dataset));
    let saved = py.detach(move || {
        let finishing = finishing;
        let model = finishing.0.finish()?;
        let database = RetrievalDatabase::build(&model.weights, set, settings)?;
        ModelDir::save_with_input(out_dir, &model, &database, Some(input))?;
        Ok::<_, read_planner::PlannerError>(database.len())
    });
    let database_len =
        saved.py_with(py, || format!("cannot write the model to {}", out.display()))?;
    if checkpoint.exists() {
        std::fs::remove_file(&checkpoint)
            .py_with(py, || format!("cannot remove {}", checkpoint.display()))?;
    }
    let summary = PyDict::new(py);
    summary.set_item("out", out)?;
    summary.set_item("method", method.name())?;
    summary.set_item("preset", preset.name())?;
    summary.set_item("steps", steps_run)?;
    summary.set_item("total_steps", total)?;
    summary.set_item("final_loss", last_loss)?;
    summary.set_item("seconds", seconds)?;
    summary.set_item("database_len", database_len)?;
    summary.set_item("inference_steps", config.inference_steps)?;
    Ok(summary)
}
