//! `read_rs.train`: read-planner's resumable training, as `read-cli train` runs it
//! (presets, recipes, checkpoints beside the model, the model directory swapped into
//! place when complete).

use std::path::PathBuf;
use std::time::Instant;

use pyo3::prelude::*;
use pyo3::types::PyDict;
use read_dataset::Dataset;
use read_eval::{SimulatedJudge, TestSplit};
use read_nets::Preset;
use read_planner::{Method, ModelDir, ModelInput, TrainingSet};
use read_train::training_files::{
    CheckpointUse, Spelling, default_checkpoint, open_validation, prepare_output, save_trained,
    start_trainer,
};
use read_train::{
    Experimental, Progress, Recipe, ScheduleKind, TrainOptions, check_something_to_train,
};

use crate::error::{IntoPyResult, invalid};

/// A value that crosses `Python::detach`, which requires `Send`, although it never leaves
/// this thread: `detach` runs its closure on the calling thread. For the trainer, which
/// may hold a validation judge that is not `Send` (this function gives it none).
struct SameThread<T>(T);

// SAFETY: `Python::detach` calls its closure on the current thread and returns before
// anything else can reach the value; the value is never sent to another thread.
unsafe impl<T> Send for SameThread<T> {}

/// Each field of the training config and the keywords of `train` that set it (read-train's
/// `CONFIG_ROUTES` in Python's spelling), for the test that every field has a keyword.
#[pyfunction]
pub fn train_config_routes() -> Vec<(String, Vec<String>)> {
    read_train::CONFIG_ROUTES
        .iter()
        .map(|(field, options)| {
            let keywords = options.iter().map(|o| Spelling::Python.option(o)).collect();
            (field.to_string(), keywords)
        })
        .collect()
}

/// `experimental={...}`: read-train's [`Experimental`] settings by name, numbers (or `None`)
/// as values; an unknown name or a value of the wrong type is refused by name.
fn experiments(py: Python<'_>, given: &Bound<'_, PyDict>) -> PyResult<Experimental> {
    let mut settings = Experimental::default();
    for (key, value) in given.iter() {
        let key: String = key.extract()?;
        let json = if value.is_none() {
            serde_json::Value::Null
        } else if value.is_instance_of::<pyo3::types::PyBool>() {
            return Err(invalid(py, format!("experimental[{key:?}]: a number, not a bool")));
        } else if let Ok(n) = value.extract::<i64>() {
            serde_json::Value::from(n)
        } else if let Ok(x) = value.extract::<f64>() {
            serde_json::Value::from(x)
        } else {
            return Err(invalid(py, format!("experimental[{key:?}]: a number or None")));
        };
        settings = settings.with(&key, json).py(py)?;
    }
    Ok(settings)
}

/// Refuses the keywords of retired options with what happened to them (read-planner's
/// table), and any other unknown keyword as Python does.
fn refuse_retired(py: Python<'_>, extra: Option<&Bound<'_, PyDict>>) -> PyResult<()> {
    let Some((key, _)) = extra.and_then(|extra| extra.iter().next()) else { return Ok(()) };
    let key: String = key.extract()?;
    if read_train::Experimental::keys().contains(&key) {
        return Err(invalid(
            py,
            format!("{key} is now experimental={{\"{key}\": ...}} (read_rs.train's docstring)"),
        ));
    }
    match read_planner::retired::by_key(&key) {
        Some(option) => Err(invalid(py, option.message(&key))),
        None => Err(pyo3::exceptions::PyTypeError::new_err(format!(
            "train() got an unexpected keyword argument '{key}'"
        ))),
    }
}

fn parse<T: std::str::FromStr>(py: Python<'_>, s: &str, what: &str) -> PyResult<T>
where
    T::Err: std::fmt::Display,
{
    s.parse().map_err(|e| invalid(py, format!("{what}: {e}")))
}

/// Trains `method` (READ, a variant or a baseline: "read", "read-o", "read-l", "r2-diff",
/// "deterministic", "ddpm", "vpsde", "vpsde-cg", "vinn", "dmo-ebm") on the dataset at
/// `data` and writes the model directory `out`, as `read-cli train` does with the same options (read-planner's
/// `TrainOptions` and `training_files`, shared by both): `preset` gives the network sizes
/// (and, without `recipe`, the schedule); `recipe` ("quick", "standard", "full") is the
/// schedule `cargo xtask ablate` trains with; the other options override single fields
/// (`steps`: reverse-network steps, `read-cli train --train-steps`). With `validation` (a
/// held-out split of the same task), the run validates every `validate_every` steps,
/// executes the validation plans in read-sim with `validation_success`, keeps the weights
/// `select` chooses ("last", "best", "best-success") and the other candidate in
/// `out/best` or `out/last`. A checkpoint is written beside `out` every
/// `checkpoint_every` steps; after an interruption (Ctrl-C included, which saves one), the
/// same call with `resume=True` continues (an exception from `callback` stops it the same
/// way) and ends with the weights of an uninterrupted run. `progress` writes the step and
/// loss to stderr about a hundred times per run; `callback(step, total_steps, loss)` is
/// called instead when given. Returns a summary dict.
#[pyfunction]
#[pyo3(signature = (
    method, data, out, *, preset = "small", recipe = None, steps = None, vae_steps = None,
    batch_size = None, learning_rate = None, lr_schedule = None, warmup_steps = None,
    final_lr_fraction = None, ema = None, inference_steps = None, neighbours = None,
    lambda_ = None, theta_max = None, theta0 = None, solver = None, validation = None,
    validation_success = false, validate_every = None, select = None,
    experimental = None, vae_kl_weight = None,
    guidance_weight = None, shards = None, vae_from = None, seed = 0, checkpoint_every = None,
    checkpoint = None, resume = false, discard_checkpoint = false, progress = true,
    callback = None, **retired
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
    lr_schedule: Option<&str>,
    warmup_steps: Option<u64>,
    final_lr_fraction: Option<f64>,
    ema: Option<f64>,
    inference_steps: Option<usize>,
    neighbours: Option<usize>,
    lambda_: Option<f64>,
    theta_max: Option<f64>,
    theta0: Option<f64>,
    solver: Option<&str>,
    validation: Option<PathBuf>,
    validation_success: bool,
    validate_every: Option<u64>,
    select: Option<&str>,
    experimental: Option<Bound<'py, PyDict>>,
    vae_kl_weight: Option<f64>,
    guidance_weight: Option<f32>,
    shards: Option<usize>,
    vae_from: Option<PathBuf>,
    seed: u64,
    checkpoint_every: Option<u64>,
    checkpoint: Option<PathBuf>,
    resume: bool,
    discard_checkpoint: bool,
    progress: bool,
    callback: Option<Bound<'py, PyAny>>,
    retired: Option<Bound<'py, PyDict>>,
) -> PyResult<Bound<'py, PyDict>> {
    refuse_retired(py, retired.as_ref())?;
    let method: Method = parse(py, method, "method")?;
    let preset: Preset = parse(py, preset, "preset")?;
    let options = TrainOptions {
        recipe: recipe.map(|r| parse::<Recipe>(py, r, "recipe")).transpose()?,
        inference_steps,
        neighbours,
        lambda: lambda_,
        theta_max,
        theta0,
        solver: solver.map(|s| parse(py, s, "solver")).transpose()?,
        steps,
        vae_steps,
        batch_size,
        learning_rate,
        lr_schedule: match lr_schedule {
            None => None,
            Some("step") => Some(ScheduleKind::Step),
            Some("cosine") => Some(ScheduleKind::Cosine),
            Some(other) => {
                return Err(invalid(
                    py,
                    format!("lr_schedule `{other}`: use \"step\" or \"cosine\""),
                ));
            }
        },
        warmup_steps,
        final_lr_fraction,
        ema,
        validate_every,
        select: select.map(|s| parse(py, s, "select")).transpose()?,
        experimental: experimental.as_ref().map(|e| experiments(py, e)).transpose()?,
        vae_kl_weight,
        guidance_weight,
        checkpoint_every,
        shards,
    };
    if validation_success && validation.is_none() {
        return Err(invalid(py, "validation_success=True needs validation=\"DIR\""));
    }
    let spelling = Spelling::Python;
    options
        .check(method, vae_from.is_some(), validation.is_some(), validation_success, spelling)
        .py(py)?;
    let (config, schedule) = options.resolve(method, preset, seed, validation.is_some());
    config.validate().py_with(py, || "invalid planner settings".into())?;
    schedule.validate().py_with(py, || "invalid training settings".into())?;
    check_something_to_train(&config, &schedule, spelling).py(py)?;
    if resume && discard_checkpoint {
        return Err(invalid(py, "resume and discard_checkpoint contradict each other"));
    }
    let checkpoint = checkpoint.unwrap_or_else(|| default_checkpoint(&out));
    let checkpoint_use = CheckpointUse::of(resume, discard_checkpoint);
    let mut inputs = vec![("data", data.as_path())];
    inputs.extend(validation.as_deref().map(|p| ("validation", p)));
    inputs.extend(vae_from.as_deref().map(|p| ("vae_from", p)));
    // Held until the model is saved: the locks on out and the checkpoint.
    let guard = prepare_output(&out, &checkpoint, &inputs, checkpoint_use, spelling).py(py)?;
    let stderr = py.import("sys")?.getattr("stderr")?;
    if progress {
        for line in guard.notes() {
            stderr.call_method1("write", (format!("{line}\n"),))?;
        }
    }

    let dataset = py
        .detach(|| Dataset::open(&data))
        .py_with(py, || format!("cannot open dataset {}", data.display()))?;
    let set = py
        .detach(|| TrainingSet::from_dataset(&dataset))
        .py_with(py, || format!("cannot use {} for training", data.display()))?;
    let held_out = match &validation {
        None => None,
        Some(dir) => Some(
            py.detach(|| open_validation(dir, &dataset, "validation"))
                .py_with(py, || format!("cannot validate on {}", dir.display()))?,
        ),
    };
    let judge = match (&held_out, validation_success) {
        (Some((split, _)), true) => {
            Some(SimulatedJudge::new(TestSplit::new(split, None).py_with(py, || {
                format!(
                    "validation_success executes plans in read-sim, and {} is not a read-sim split",
                    split.dir().display()
                )
            })?))
        }
        _ => None,
    };
    let source = match (&vae_from, resume) {
        (Some(dir), false) => Some(
            py.detach(|| ModelDir::load(dir))
                .py_with(py, || format!("cannot load vae_from {}", dir.display()))?
                .0,
        ),
        _ => None,
    };
    let made = py.detach(|| {
        SameThread(start_trainer(
            &set,
            &config,
            &schedule,
            resume.then_some(checkpoint.as_path()),
            source.as_ref(),
            held_out.as_ref().map(|(_, held_out)| held_out),
            judge.map(|j| Box::new(j) as Box<dyn read_planner::ValidationJudge + Send>),
        ))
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
    let validated = held_out.is_some();
    let (set, config_ref, out_dir, input, checkpoint_path) =
        (&set, &config, out.as_path(), ModelInput::of(&dataset), checkpoint.as_path());
    let saved = py.detach(move || {
        let finishing = finishing;
        SameThread(save_trained(
            finishing.0,
            set,
            config_ref,
            validated,
            out_dir,
            &input,
            checkpoint_path,
        ))
    });
    let saved = saved.0.py_with(py, || format!("cannot write the model to {}", out.display()))?;
    drop(guard);
    let summary = PyDict::new(py);
    summary.set_item("out", out)?;
    summary.set_item("method", method.name())?;
    summary.set_item("preset", preset.name())?;
    summary.set_item("steps", steps_run)?;
    summary.set_item("total_steps", total)?;
    summary.set_item("final_loss", last_loss)?;
    summary.set_item("seconds", seconds)?;
    summary.set_item("database_len", saved.database_len)?;
    summary.set_item("inference_steps", config.inference_steps)?;
    summary.set_item("chosen", saved.chosen)?;
    summary.set_item("kept_beside", saved.other)?;
    Ok(summary)
}
