//! `read-cli train`: train READ, READ-O or READ-L on a dataset and write a model directory.
//!
//! The model directory is read-planner's ([`ModelDir`]), with the input normalisation of
//! the data ([`ModelInput`]: the task, and the depth range and camera that `infer
//! --image/--depth` needs to turn a raw depth map into the network's input) recorded in its
//! manifest. Everything is written into a staging directory beside `--out` and swapped into
//! place, so `--out` is either absent, the old model or the complete new one. What `--out`
//! may be, the locks and the checkpoint rules are in [`crate::outdir`].

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use read_dataset::Dataset;
use read_eval::{SimulatedJudge, TestSplit};
use read_nets::Preset;
use read_planner::{
    LrSchedule, Method, ModelDir, ModelInput, PlannerConfig, Progress, Recipe, RetrievalDatabase,
    ReverseSolver, Selection, StepLr, TrainConfig, Trainer, TrainingSet, ValidationHistory,
    WarmupCosine,
};

use crate::outdir::{CheckpointUse, sibling};
use crate::output::{note, outln};

/// The validation curve and the choice of weights, in a model directory trained with
/// `--validation`.
pub const VALIDATION_FILE: &str = "validation.json";
/// The last step's model, inside a model directory whose weights were chosen by validation
/// from an earlier step (a complete model directory of its own).
pub const LAST_MODEL_DIR: &str = "last";
/// The best validation's model, inside a model directory that holds the last step's
/// weights, when the two differ (a complete model directory of its own).
pub const BEST_MODEL_DIR: &str = "best";
/// What `train` writes into a model directory besides read-planner's files, so replacing a
/// previous model deletes them too ([`ModelDir::check_replaceable`]).
const MODEL_EXTRAS: [&str; 3] = [VALIDATION_FILE, LAST_MODEL_DIR, BEST_MODEL_DIR];

/// The candidate not chosen as the model: its subdirectory name, its weights and database.
type OtherModel<'a> = (&'a str, &'a read_planner::Model, &'a RetrievalDatabase);

/// The learning-rate schedules, as clap values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ScheduleArg {
    /// The authors' StepLR(5000, 0.99).
    Step,
    /// Linear warm-up over --warmup-steps, then cosine decay to --final-lr-fraction.
    Cosine,
}

/// Which weights become the model, as clap values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SelectArg {
    /// The last step's weights.
    Last,
    /// The weights of the validation with the lowest mean plan distance to the validation
    /// experts (needs --validation).
    Best,
    /// The weights of the validation whose plans succeeded most often when executed on the
    /// validation split in read-sim (needs --validation-success).
    BestSuccess,
}

/// Train a planner: motion-VAE pretraining, then the reverse network (Alg. 2).
///
/// Every hyper-parameter not given takes the preset's (or the paper's) value; the model's
/// `config.json` records them all. A checkpoint is written every `--checkpoint-every`
/// steps; after an interruption, the same command with `--resume` continues from it and
/// ends with the same weights as an uninterrupted run.
#[derive(clap::Args)]
pub struct Args {
    /// The method: READ, a variant, or a baseline (read_planner::baselines).
    #[arg(long, value_parser = crate::flags::method())]
    method: Method,
    /// The training dataset directory (holding manifest.json).
    #[arg(long)]
    data: PathBuf,
    /// Network sizes (and, without --recipe, the preset's training schedule).
    #[arg(long, value_parser = crate::flags::preset(), default_value = "small")]
    preset: Preset,
    /// A named training schedule, exactly as `cargo xtask ablate`'s profiles train: quick
    /// (600 VAE + 1200 reverse steps at batch 8), standard (1000 + 2400 at batch 16) or
    /// full (2000 + 5000 at batch 16), each at learning rate 1e-3, validating ten times
    /// with --validation (read_planner::Recipe); flags given explicitly override it.
    #[arg(long)]
    recipe: Option<Recipe>,
    /// The model directory to write. A previous model there is replaced once the new one is
    /// complete; a directory holding anything else, or one that is or contains an input
    /// (--data, --validation, --vae-from, the checkpoint), is refused before training.
    #[arg(long)]
    out: PathBuf,
    /// N: reverse-network calls per plan, stored in the model, 0 to 10000 [default: 10 for
    /// read and cold-diffusion read-o, 100 for Euler-Maruyama; a baseline's own: 1 for
    /// deterministic, 1000 for ddpm and r2-diff, 0 (adaptive) for vpsde and vpsde-cg]. 0
    /// plans by retrieval alone (read's family, r2-diff).
    #[arg(long = "inference-steps", short = 'n', allow_hyphen_values = true,
          value_parser = crate::flags::inference_steps)]
    inference_steps: Option<usize>,
    /// K: each training motion is paired with one of its K nearest other motions, 1 to 1000
    /// [default: 3].
    #[arg(long = "neighbours", short = 'k', allow_hyphen_values = true,
          value_parser = crate::flags::neighbours)]
    neighbours: Option<usize>,
    /// lambda: the IR-SDE's stationary standard deviation [default: 0.5].
    #[arg(long)]
    lambda: Option<f64>,
    /// theta_max: theta(1) of the IR-SDE [default: 2.0].
    #[arg(long)]
    theta_max: Option<f64>,
    /// theta0: theta(0) of the IR-SDE [default: 0.01].
    #[arg(long)]
    theta0: Option<f64>,
    /// READ-O's reverse solver [default: euler-maruyama].
    #[arg(long, value_parser = crate::flags::solver())]
    solver: Option<ReverseSolver>,
    /// Reverse-network training steps, 0 or more [default: the preset's]. (`--steps`
    /// before; refinement calls per plan are --inference-steps.)
    #[arg(long = "train-steps", alias = "steps", allow_hyphen_values = true,
          value_parser = crate::flags::training_steps)]
    steps: Option<u64>,
    /// Motion-VAE pretraining steps (read, read-l), 0 or more [default: the preset's].
    #[arg(long, allow_hyphen_values = true, value_parser = crate::flags::training_steps)]
    vae_steps: Option<u64>,
    /// Episodes per step, 1 to 1024 [default: the preset's].
    #[arg(long, allow_hyphen_values = true, value_parser = crate::flags::batch_size)]
    batch_size: Option<usize>,
    /// Adam's base learning rate [default: 1e-4].
    #[arg(long)]
    learning_rate: Option<f64>,
    /// Learning-rate schedule within each phase [default: step].
    #[arg(long, value_enum)]
    lr_schedule: Option<ScheduleArg>,
    /// Warm-up steps of the cosine schedule [default: 5 % of each phase's steps].
    #[arg(long)]
    warmup_steps: Option<u64>,
    /// The cosine schedule's final rate as a fraction of the base rate [default: 0.05].
    #[arg(long)]
    final_lr_fraction: Option<f64>,
    /// Keep an exponential moving average of the reverse network's weights with this decay
    /// (e.g. 0.999) and plan with it [default: no average, the paper's setting].
    #[arg(long)]
    ema: Option<f64>,
    /// A held-out dataset (same task and camera, seeds disjoint from --data and from the
    /// test split) to validate on during training, without the simulator.
    #[arg(long)]
    validation: Option<PathBuf>,
    /// Also execute each validation's plans on the validation split in read-sim and record
    /// their success rate (about 60 ms per episode and validation; the split must be a
    /// read-sim task's).
    #[arg(long, requires = "validation")]
    validation_success: bool,
    /// Reverse-network steps between validations [default: a tenth of --train-steps, with
    /// --validation].
    #[arg(long)]
    validate_every: Option<u64>,
    /// Which weights become the model [default: last]; with --validation the other one is
    /// kept too, in OUT/best or OUT/last, when they differ.
    #[arg(long, value_enum)]
    select: Option<SelectArg>,
    /// Fraction of training samples drawn at t = 1 with the retrieved motion itself as
    /// input, as Alg. 1's first call sees it (a departure from Alg. 2) [default: 0, the
    /// paper's].
    #[arg(long)]
    clean_start_fraction: Option<f64>,
    /// Shift each training image by up to this many pixels (uniform on each axis, border
    /// replicated), with its motions shifted alike in the image plane: augmentation against
    /// memorising a small dataset [default: 0, the paper's; planning never shifts].
    #[arg(long, value_name = "PIXELS")]
    augment_shift: Option<u32>,
    /// Weight of the depth's MSE in the reverse network's loss, the other pose keys
    /// weighing 1 [default: 1, the paper's].
    #[arg(long, value_name = "W")]
    depth_loss_weight: Option<f64>,
    /// VPSDE+CG's guidance weight w, stored in the model: eps = w eps(x | image, retrieved)
    /// + (1 - w) eps(x | image) [default: 1, the conditional prediction alone].
    #[arg(long, allow_hyphen_values = true)]
    guidance_weight: Option<f32>,
    /// Reuse the motion VAE of this model directory (trained by read or read-l on the same
    /// data with the same seed and VAE schedule) instead of pretraining it again: the
    /// result is bit-identical, in less time. Anything else is refused.
    #[arg(long, value_name = "MODEL")]
    vae_from: Option<PathBuf>,
    /// Seed of the initial weights and of every step's randomness.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Steps between checkpoints (0: only at the end of each phase) [default: the preset's].
    #[arg(long)]
    checkpoint_every: Option<u64>,
    /// The checkpoint file (default: `.<OUT name>.checkpoint.safetensors` beside OUT).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Continue the interrupted run saved in the checkpoint (same data and flags).
    #[arg(long, conflicts_with = "discard_checkpoint")]
    resume: bool,
    /// Delete an interrupted run's checkpoint and start afresh (without it, a new run
    /// refuses to overwrite one).
    #[arg(long)]
    discard_checkpoint: bool,
    /// No progress bar.
    #[arg(long, short = 'q')]
    quiet: bool,
}

impl Args {
    /// The planner and training configs: the preset's, with the flags on top.
    fn configs(&self) -> (PlannerConfig, TrainConfig) {
        let method = self.method;
        let preset = self.preset;
        let mut planner = PlannerConfig::new(method, preset);
        if let Some(solver) = self.solver {
            planner.solver = solver;
            planner.inference_steps =
                PlannerConfig::default_inference_steps(method, planner.solver);
        }
        if let Some(n) = self.inference_steps {
            planner.inference_steps = n;
        }
        if let Some(k) = self.neighbours {
            planner.neighbours = k;
        }
        if let Some(w) = self.guidance_weight {
            planner.baselines.guidance_weight = f64::from(w);
        }
        if let Some(lambda) = self.lambda {
            planner.sde.lambda = lambda;
        }
        if let Some(theta_max) = self.theta_max {
            planner.sde.theta1 = theta_max;
        }
        if let Some(theta0) = self.theta0 {
            planner.sde.theta0 = theta0;
        }
        let base = match self.recipe {
            Some(recipe) => {
                let mut t = recipe.train_config();
                if self.validation.is_none() {
                    // A recipe validates only when it is given a validation set.
                    t.validate_every = 0;
                    t.selection = Selection::Last;
                }
                t
            }
            None => TrainConfig::preset(preset),
        };
        let mut train = TrainConfig { seed: self.seed, ..base };
        if let Some(steps) = self.steps {
            train.steps = steps;
        }
        if let Some(steps) = self.vae_steps {
            train.vae_steps = steps;
        }
        if let Some(b) = self.batch_size {
            train.batch_size = b;
        }
        if let Some(lr) = self.learning_rate {
            train.learning_rate = lr;
        }
        if let Some(every) = self.checkpoint_every {
            train.checkpoint_every = every;
        }
        let cosine = self.lr_schedule == Some(ScheduleArg::Cosine)
            || (self.lr_schedule.is_none()
                && (self.warmup_steps.is_some() || self.final_lr_fraction.is_some()));
        if cosine {
            train.schedule = LrSchedule::WarmupCosine(WarmupCosine {
                warmup_steps: self.warmup_steps.unwrap_or(train.steps / 20),
                final_fraction: self.final_lr_fraction.unwrap_or(0.05),
            });
        } else if self.lr_schedule == Some(ScheduleArg::Step) {
            train.schedule = LrSchedule::Step(StepLr { step_size: 5_000, gamma: 0.99 });
        }
        if let Some(decay) = self.ema {
            train.ema_decay = Some(decay);
        }
        if let Some(fraction) = self.clean_start_fraction {
            train.clean_start_fraction = fraction;
        }
        if let Some(pixels) = self.augment_shift {
            train.augment_shift = pixels;
        }
        if let Some(weight) = self.depth_loss_weight {
            train.depth_loss_weight = weight;
        }
        if self.validation.is_some() {
            train.validate_every = self.validate_every.unwrap_or(if train.validate_every > 0 {
                train.validate_every
            } else {
                (train.steps / 10).max(1)
            });
        } else if let Some(every) = self.validate_every {
            train.validate_every = every;
        }
        match self.select {
            Some(SelectArg::Last) => train.selection = Selection::Last,
            Some(SelectArg::Best) => train.selection = Selection::BestValidation,
            Some(SelectArg::BestSuccess) => train.selection = Selection::BestSuccess,
            None => {}
        }
        (planner, train)
    }

    /// Flags that would be silently ignored are errors: `--solver` only means something for
    /// READ-O (READ always runs Alg. 1's loop, READ-L Euler-Maruyama in latent space).
    fn check_flags(&self) -> anyhow::Result<()> {
        let method = self.method;
        if self.solver.is_some() && method != Method::ReadO {
            bail!("--solver chooses READ-O's reverse loop; {method} has a fixed one");
        }
        if self.guidance_weight.is_some() && method != Method::VpsdeCg {
            bail!("--guidance-weight is vpsde-cg's classifier-free guidance; {method} has none");
        }
        if method.is_baseline() {
            let given = [
                ("--neighbours", self.neighbours.is_some()),
                ("--lambda", self.lambda.is_some()),
                ("--theta-max", self.theta_max.is_some()),
                ("--theta0", self.theta0.is_some()),
                ("--vae-from", self.vae_from.is_some()),
            ];
            if let Some((flag, _)) = given.iter().find(|(_, given)| *given) {
                bail!("{flag} sets READ's IR-SDE, neighbours or motion VAE; {method} has none");
            }
        }
        if self.select == Some(SelectArg::BestSuccess) && !self.validation_success {
            bail!("--select best-success needs --validation-success (and --validation DIR)");
        }
        Ok(())
    }

    fn checkpoint_path(&self) -> PathBuf {
        self.checkpoint.clone().unwrap_or_else(|| sibling(&self.out, "checkpoint.safetensors"))
    }
}

/// Writes `model` with `database` and the input normalisation `input` to `out`, with the
/// validation curve and the other model when validation ran: built in a staging directory
/// beside `out` and swapped into place ([`read_fs::replace_dir`]) only when complete.
fn save_model(
    out: &Path,
    model: &read_planner::Model,
    database: &RetrievalDatabase,
    input: &ModelInput,
    validation: Option<(&ValidationHistory, Option<OtherModel<'_>>)>,
) -> anyhow::Result<()> {
    // Checked again: the directory may have changed during the training.
    ModelDir::check_replaceable(out, &MODEL_EXTRAS)
        .with_context(|| format!("--out {}", out.display()))?;
    let history = match validation {
        Some((history, _)) => {
            Some(serde_json::to_vec_pretty(history).context("cannot serialise the validations")?)
        }
        None => None,
    };
    let extra: Vec<(&str, &[u8])> =
        history.as_deref().map(|json| (VALIDATION_FILE, json)).into_iter().collect();
    read_fs::replace_dir(out, |staging| -> anyhow::Result<()> {
        ModelDir::write_into(staging, model, database, Some(input.clone()), &extra)
            .with_context(|| format!("cannot write the model to {}", out.display()))?;
        if let Some((_, Some((name, other, other_database)))) = validation {
            let dir = staging.join(name);
            ModelDir::save_with_input(&dir, other, other_database, Some(input.clone()))
                .with_context(|| format!("cannot write the {name} model to {}", out.display()))?;
        }
        Ok(())
    })
}

/// Trains and writes the model.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    args.check_flags()?;
    let (config, schedule) = args.configs();
    config.validate().context("invalid planner settings")?;
    schedule.validate().context("invalid training settings")?;
    if schedule.steps == 0 && (schedule.vae_steps == 0 || !config.method.uses_vae()) {
        bail!(
            "--train-steps 0{}: nothing would be trained (the model would be its random \
             initialisation); give at least one training step",
            if config.method.uses_vae() { " and --vae-steps 0" } else { "" }
        );
    }
    let checkpoint = args.checkpoint_path();
    let checkpoint_use = match (args.resume, args.discard_checkpoint) {
        (true, _) => CheckpointUse::Resume,
        (false, true) => CheckpointUse::Discard,
        (false, false) => CheckpointUse::Fresh,
    };
    let mut inputs: Vec<(&str, &Path)> = vec![("--data", &args.data)];
    inputs.extend(args.validation.as_deref().map(|p| ("--validation", p)));
    inputs.extend(args.vae_from.as_deref().map(|p| ("--vae-from", p)));
    // Held until the model is saved: the locks on --out and the checkpoint.
    let _guard =
        crate::outdir::prepare(&args.out, &checkpoint, &inputs, &MODEL_EXTRAS, checkpoint_use)?;
    let dataset = Dataset::open(&args.data)
        .with_context(|| format!("cannot open dataset {}", args.data.display()))?;
    let set = TrainingSet::from_dataset(&dataset)
        .with_context(|| format!("cannot use {} for training", args.data.display()))?;
    let manifest = dataset.manifest();
    if schedule.validate_every > 0 && args.validation.is_none() {
        bail!("--validate-every and --select best need --validation DIR");
    }
    let held_out = match &args.validation {
        None => None,
        Some(dir) => Some(
            Dataset::open(dir)
                .with_context(|| format!("cannot open validation dataset {}", dir.display()))?,
        ),
    };
    let validation = match (&args.validation, &held_out) {
        (Some(dir), Some(held_out)) => {
            if held_out.manifest().task != manifest.task {
                bail!(
                    "--validation {} is task `{}`, --data is `{}`",
                    dir.display(),
                    held_out.manifest().task,
                    manifest.task
                );
            }
            let train_seeds: std::collections::HashSet<u64> =
                manifest.episodes.iter().map(|e| e.seed).collect();
            if let Some(e) = held_out.manifest().episodes.iter().find(|e| train_seeds.contains(&e.seed))
            {
                bail!(
                    "--validation {} shares seed {} with --data: a validation split must be held out",
                    dir.display(),
                    e.seed
                );
            }
            Some(
                TrainingSet::from_dataset(held_out)
                    .with_context(|| format!("cannot use {} for validation", dir.display()))?,
            )
        }
        _ => None,
    };
    let judge = match (&held_out, args.validation_success) {
        (Some(held_out), true) => {
            let split = TestSplit::new(held_out, None).with_context(|| {
                format!(
                    "--validation-success executes plans in read-sim, and {} is not a read-sim \
                     split",
                    held_out.dir().display()
                )
            })?;
            Some(SimulatedJudge::new(split))
        }
        _ => None,
    };
    note!(
        "training {} ({} preset) on {} episodes of {} ({} split, {}x{}, {} poses)",
        config.method,
        config.preset,
        set.len(),
        manifest.task,
        manifest.split,
        set.image_size()[0],
        set.image_size()[1],
        set.horizon()
    )?;

    let mut trainer = if args.resume {
        let trainer = Trainer::resume(&set, &config, &schedule, &checkpoint)
            .with_context(|| format!("cannot resume from {}", checkpoint.display()))?;
        note!(
            "resuming at step {} of {} from {}",
            trainer.step(),
            trainer.total_steps(),
            checkpoint.display()
        )?;
        trainer
    } else {
        Trainer::new(&set, &config, &schedule).context("cannot set up training")?
    };
    if let Some(dir) = &args.vae_from
        && !args.resume
    {
        let (source, _) = ModelDir::load(dir)
            .with_context(|| format!("cannot load --vae-from {}", dir.display()))?;
        trainer.adopt_vae(&source).with_context(|| format!("--vae-from {}", dir.display()))?;
        note!("motion VAE adopted from {}", dir.display())?;
    }
    if let Some(held_out) = &validation {
        trainer = trainer.with_validation(held_out).context("cannot set up validation")?;
    }
    if let Some(judge) = judge {
        trainer = trainer.with_judge(Box::new(judge));
    }
    let progress = if args.quiet { Progress::Hidden } else { Progress::Bar };
    let (started, first_step) = (std::time::Instant::now(), trainer.step());
    trainer.run(u64::MAX, Some(&checkpoint), progress).context("training failed")?;
    let last_loss = trainer.losses().last().copied();
    let (seconds, steps) = (started.elapsed().as_secs_f64(), trainer.step() - first_step);
    // The model not chosen, kept beside the chosen one when validation ran.
    let other = match (validation.is_some(), schedule.selection) {
        (false, _) => None,
        (true, Selection::BestValidation | Selection::BestSuccess) => {
            Some((LAST_MODEL_DIR, trainer.last_model().context("cannot copy the last model")?))
        }
        (true, Selection::Last) => trainer
            .best_model()
            .context("cannot copy the best validation's model")?
            .map(|m| (BEST_MODEL_DIR, m)),
    };
    let (model, history) = trainer.finish_with_history().context("training did not finish")?;
    if let Some(chosen) = &history.chosen
        && validation.is_some()
    {
        note!("chosen weights: {}", chosen.reason)?;
    }
    // The other model is kept only when it is not the chosen one's step.
    let best_step = history.best_by(schedule.selection).map(|r| r.step);
    let last = other.filter(|_| best_step.is_some() && best_step != Some(schedule.steps));

    let database = RetrievalDatabase::build(&model.weights, &set, &config.retrieval)
        .context("cannot build the retrieval database")?;
    let last = match last {
        Some((name, other)) => {
            let db = RetrievalDatabase::build(&other.weights, &set, &config.retrieval)
                .with_context(|| format!("cannot build the {name} model's retrieval database"))?;
            Some((name, other, db))
        }
        None => None,
    };
    save_model(
        &args.out,
        &model,
        &database,
        &ModelInput::of(&dataset),
        validation.as_ref().map(|_| (&history, last.as_ref().map(|(n, m, d)| (*n, m, d)))),
    )?;
    // The run is complete and saved: its checkpoint can no longer be resumed from.
    if checkpoint.exists() {
        std::fs::remove_file(&checkpoint)
            .with_context(|| format!("cannot remove {}", checkpoint.display()))?;
    }
    let loss = last_loss.map_or_else(|| "-".into(), |l| format!("{l:.5}"));
    outln!(
        "{}: {} model, {} database entries, N = {}, final loss {loss}, {steps} steps in {seconds:.0} s \
         ({:.2} steps/s)",
        args.out.display(),
        config.method,
        database.len(),
        config.inference_steps,
        steps as f64 / seconds.max(1e-9)
    )?;
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn parse(extra: &[&str]) -> Args {
        let mut argv = vec!["train", "--method", "read-o", "--data", "d", "--out", "m"];
        argv.extend_from_slice(extra);
        Cli::try_parse_from(argv).unwrap().args
    }

    #[test]
    fn flags_override_the_preset_and_the_papers_values() {
        let (planner, train) = parse(&[
            "--preset",
            "tiny",
            "-n",
            "7",
            "-k",
            "5",
            "--lambda",
            "0.3",
            "--theta-max",
            "1.5",
            "--theta0",
            "0.02",
            "--steps",
            "9",
            "--vae-steps",
            "4",
            "--batch-size",
            "2",
            "--learning-rate",
            "0.001",
            "--seed",
            "3",
            "--checkpoint-every",
            "2",
        ])
        .configs();
        assert_eq!(planner.method, Method::ReadO);
        assert_eq!(planner.preset, Preset::Tiny);
        assert_eq!((planner.inference_steps, planner.neighbours), (7, 5));
        assert_eq!((planner.sde.lambda, planner.sde.theta1, planner.sde.theta0), (0.3, 1.5, 0.02));
        assert_eq!((train.steps, train.vae_steps, train.batch_size), (9, 4, 2));
        assert_eq!((train.learning_rate, train.seed, train.checkpoint_every), (0.001, 3, 2));
    }

    #[test]
    fn unset_flags_keep_the_defaults() {
        let (planner, train) = parse(&[]).configs();
        assert_eq!(planner, PlannerConfig::new(Method::ReadO, Preset::Small));
        assert_eq!(train, TrainConfig::preset(Preset::Small));
        // Choosing the cold-diffusion loop changes READ-O's default N to 10.
        let (planner, _) = parse(&["--solver", "cold-diffusion"]).configs();
        assert_eq!((planner.solver, planner.inference_steps), (ReverseSolver::ColdDiffusion, 10));
    }

    #[test]
    fn solver_is_an_error_where_it_would_be_ignored() {
        assert!(parse(&["--solver", "cold-diffusion"]).check_flags().is_ok());
        let mut argv = vec!["train", "--method", "read", "--data", "d", "--out", "m"];
        argv.extend(["--solver", "euler-maruyama"]);
        let e = Cli::try_parse_from(argv).unwrap().args.check_flags().unwrap_err();
        assert!(e.to_string().contains("--solver"), "{e}");
    }

    #[test]
    fn the_checkpoint_sits_beside_the_model() {
        assert_eq!(parse(&[]).checkpoint_path(), Path::new("./.m.checkpoint.safetensors"));
        assert_eq!(
            sibling(Path::new("runs/rt"), "x"),
            Path::new("runs/.rt.x"),
            "hidden file in the model's parent"
        );
    }
}
