//! `read-cli train`: train READ, READ-O or READ-L on a dataset and write a model directory.
//!
//! The model directory is read-planner's ([`ModelDir`]), with the input normalisation of
//! the data ([`ModelInput`]: the task, and the depth range and camera that `infer
//! --image/--depth` needs to turn a raw depth map into the network's input) recorded in its
//! manifest. Everything is written into a staging directory beside `--out` and swapped into
//! place, so `--out` is either absent, the old model or the complete new one. What `--out`
//! may be, the locks, the checkpoint rules, the validation split's checks and the saving
//! are read-planner's [`read_train::training_files`], which `read_rs.train` shares.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use read_dataset::Dataset;
use read_eval::{SimulatedJudge, TestSplit};
use read_nets::Preset;
use read_train::training_files::{
    CheckpointUse, Spelling, default_checkpoint, open_validation, prepare_output,
    save_trained, start_trainer,
};
use read_planner::{Method, ModelDir, ModelInput, PlannerConfig, ReverseSolver, TrainingSet};
use read_train::{
    Experimental, Progress, Recipe, ScheduleKind, Selection, TrainConfig, TrainOptions,
    check_something_to_train,
};

use crate::output::{note, outln};

/// The learning-rate schedules, as clap values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ScheduleArg {
    /// The authors' StepLR(5000, 0.99).
    Step,
    /// Linear warm-up over --warmup-steps, then cosine decay to --final-lr-fraction.
    Cosine,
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
    /// A named training schedule, exactly as `cargo xtask ablate`'s profiles train
    /// (read_train::Recipe); flags given explicitly override it.
    #[arg(long, long_help = recipe_help())]
    recipe: Option<Recipe>,
    /// The model directory to write. A previous model there is replaced once the new one is
    /// complete; a directory holding anything else, or one that is or contains an input
    /// (--data, --validation, --vae-from, the checkpoint), is refused before training.
    #[arg(long)]
    out: PathBuf,
    /// N: reverse-network calls per plan, stored in the model, 0 to 10000 [default: 10 for
    /// read and cold-diffusion read-o, 100 for Euler-Maruyama; a baseline's own: 1 for
    /// deterministic, 1000 for ddpm and r2-diff, 0 (adaptive) for vpsde and vpsde-cg, 0 for
    /// vinn (its regression calls no network), 20 descent steps for dmo-ebm]. 0 plans by
    /// retrieval alone (read's family, r2-diff, dmo-ebm).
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
    #[arg(long, value_parser = crate::flags::selection())]
    select: Option<Selection>,
    /// An experiment beyond the paper's Alg. 2, KEY=VALUE, repeatable (each off by
    /// default; docs/results measures them): clean_start_fraction=F (training samples at
    /// t = 1 with the retrieved motion as input, as Alg. 1's first call sees it),
    /// augment_shift=PIXELS (image shifts with the motions shifted alike),
    /// retrieval_loss_weight=W and retrieval_temperature=T (an InfoNCE retrieval objective
    /// on the image encoder, read and read-o), vae_depth_weight=W (the motion VAE's depth
    /// term, read and read-l).
    #[arg(long = "experimental", value_name = "KEY=VALUE", value_parser = experiment)]
    experimental: Vec<(String, serde_json::Value)>,
    /// Weight of the KL term in the motion VAE's loss (read, read-l), stored in the model's
    /// VAE config [default: the preset's, the authors' 0.01].
    #[arg(long, value_name = "W")]
    vae_kl_weight: Option<f64>,
    /// VPSDE+CG's guidance weight w, stored in the model: eps = w eps(x | image, retrieved)
    /// + (1 - w) eps(x | image) [default: 1, the conditional prediction alone].
    #[arg(long, allow_hyphen_values = true)]
    guidance_weight: Option<f32>,
    /// Data-parallel shards of each step's batch (read, read-o, read-l): each shard's loss
    /// and gradients are computed on their own, on as many threads as RAYON_NUM_THREADS
    /// allows, and summed in shard order, so the result depends on the shard count and
    /// not on the threads. Each shard draws its noise from its own generator, so a sharded
    /// run is not bit-identical to an unsharded one [default: 1, unsharded].
    #[arg(long, value_name = "S")]
    shards: Option<usize>,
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
    /// The flags as read-train's options (the same as `read_rs.train`'s keywords).
    fn options(&self) -> TrainOptions {
        TrainOptions {
            recipe: self.recipe,
            inference_steps: self.inference_steps,
            neighbours: self.neighbours,
            lambda: self.lambda,
            theta_max: self.theta_max,
            theta0: self.theta0,
            solver: self.solver,
            steps: self.steps,
            vae_steps: self.vae_steps,
            batch_size: self.batch_size,
            learning_rate: self.learning_rate,
            lr_schedule: self.lr_schedule.map(|s| match s {
                ScheduleArg::Step => ScheduleKind::Step,
                ScheduleArg::Cosine => ScheduleKind::Cosine,
            }),
            warmup_steps: self.warmup_steps,
            final_lr_fraction: self.final_lr_fraction,
            ema: self.ema,
            validate_every: self.validate_every,
            select: self.select,
            experimental: (!self.experimental.is_empty()).then_some(self.experimental()),
            vae_kl_weight: self.vae_kl_weight,
            guidance_weight: self.guidance_weight,
            checkpoint_every: self.checkpoint_every,
            shards: self.shards,
        }
    }

    /// The experiments of `--experimental`, each checked alone by its parser.
    fn experimental(&self) -> Experimental {
        self.experimental.iter().fold(Experimental::default(), |settings, (key, value)| {
            settings.with(key, value.clone()).unwrap_or(settings)
        })
    }

    /// The planner and training configs: the preset's (or the recipe's), with the flags on
    /// top.
    fn configs(&self) -> (PlannerConfig, TrainConfig) {
        self.options().resolve(self.method, self.preset, self.seed, self.validation.is_some())
    }

    /// Flags that would be silently ignored are errors (`--solver` only means something
    /// for READ-O, a baseline has no IR-SDE), as are choices that need other flags.
    fn check_flags(&self) -> anyhow::Result<()> {
        self.options().check(
            self.method,
            self.vae_from.is_some(),
            self.validation.is_some(),
            self.validation_success,
            Spelling::Cli,
        )?;
        Ok(())
    }

    fn checkpoint_path(&self) -> PathBuf {
        self.checkpoint.clone().unwrap_or_else(|| default_checkpoint(&self.out))
    }
}

/// `--recipe`'s long help, from the recipes themselves (`Recipe::describe`), so it cannot
/// drift from what they train.
/// `--experimental KEY=VALUE`: a key of read-train's [`Experimental`] and a value of its
/// type (checked here, so that the settings fold without errors).
fn experiment(pair: &str) -> Result<(String, serde_json::Value), String> {
    let settings = Experimental::default().with_pairs(&[pair]).map_err(|e| e.to_string())?;
    let (key, _) = pair.split_once('=').unwrap_or((pair, ""));
    let key = key.trim().to_string();
    let value = serde_json::to_value(settings)
        .ok()
        .and_then(|v| v.get(&key).cloned())
        .ok_or_else(|| format!("no experiment `{key}`"))?;
    Ok((key, value))
}

fn recipe_help() -> String {
    let recipes: Vec<String> = Recipe::ALL.iter().map(|r| format!("- {}", r.describe())).collect();
    format!(
        "A named training schedule, exactly as `cargo xtask ablate`'s profiles train (quick: \
         --quick, standard: the default profile, full: --full), validating ten times with \
         --validation (read_train::Recipe); flags given explicitly override it. The motion \
         VAE's steps and KL weight apply to READ and READ-L only.\n{}",
        recipes.join("\n")
    )
}

/// Trains and writes the model.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    args.check_flags()?;
    let (config, schedule) = args.configs();
    config.validate().context("invalid planner settings")?;
    schedule.validate().context("invalid training settings")?;
    check_something_to_train(&config, &schedule, Spelling::Cli)?;
    let checkpoint = args.checkpoint_path();
    let checkpoint_use = CheckpointUse::of(args.resume, args.discard_checkpoint);
    let mut inputs: Vec<(&str, &Path)> = vec![("--data", &args.data)];
    inputs.extend(args.validation.as_deref().map(|p| ("--validation", p)));
    inputs.extend(args.vae_from.as_deref().map(|p| ("--vae-from", p)));
    // Held until the model is saved: the locks on --out and the checkpoint.
    let guard = prepare_output(&args.out, &checkpoint, &inputs, checkpoint_use, Spelling::Cli)?;
    for line in guard.notes() {
        note!("{line}")?;
    }
    let dataset = Dataset::open(&args.data)
        .with_context(|| format!("cannot open dataset {}", args.data.display()))?;
    let set = TrainingSet::from_dataset(&dataset)
        .with_context(|| format!("cannot use {} for training", args.data.display()))?;
    let manifest = dataset.manifest();
    let validation = match &args.validation {
        None => None,
        Some(dir) => Some(
            open_validation(dir, &dataset, "--validation")
                .with_context(|| format!("cannot validate on {}", dir.display()))?,
        ),
    };
    let judge = match (&validation, args.validation_success) {
        (Some((held_out, _)), true) => {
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

    let vae_source = match (&args.vae_from, args.resume) {
        (Some(dir), false) => Some(
            ModelDir::load(dir)
                .with_context(|| format!("cannot load --vae-from {}", dir.display()))?
                .0,
        ),
        _ => None,
    };
    let resume_from = args.resume.then_some(checkpoint.as_path());
    let mut trainer = start_trainer(
        &set,
        &config,
        &schedule,
        resume_from,
        vae_source.as_ref(),
        validation.as_ref().map(|(_, held_out)| held_out),
        judge.map(|j| Box::new(j) as Box<dyn read_planner::ValidationJudge + Send>),
    )
    .with_context(|| match resume_from {
        Some(path) => format!("cannot resume from {}", path.display()),
        None => "cannot set up training".into(),
    })?;
    if args.resume {
        note!(
            "resuming at step {} of {} from {}",
            trainer.step(),
            trainer.total_steps(),
            checkpoint.display()
        )?;
    }
    if let (Some(dir), Some(_)) = (&args.vae_from, &vae_source) {
        note!("motion VAE adopted from {}", dir.display())?;
    }
    let progress = if args.quiet { Progress::Hidden } else { Progress::Bar };
    let (started, first_step) = (std::time::Instant::now(), trainer.step());
    trainer.run(u64::MAX, Some(&checkpoint), progress).context("training failed")?;
    let last_loss = trainer.losses().last().copied();
    let (seconds, steps) = (started.elapsed().as_secs_f64(), trainer.step() - first_step);
    let saved = save_trained(
        trainer,
        &set,
        &config,
        validation.is_some(),
        &args.out,
        &ModelInput::of(&dataset),
        &checkpoint,
    )
    .with_context(|| format!("cannot write the model to {}", args.out.display()))?;
    drop(guard);
    if let Some(reason) = &saved.chosen {
        note!("chosen weights: {reason}")?;
    }
    let loss = last_loss.map_or_else(|| "-".into(), |l| format!("{l:.5}"));
    outln!(
        "{}: {} model, {} database entries, N = {}, final loss {loss}, {steps} steps in {seconds:.0} s \
         ({:.2} steps/s)",
        args.out.display(),
        config.method,
        saved.database_len,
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
    fn every_training_config_field_has_a_flag() {
        use clap::CommandFactory;
        let command = Cli::command();
        let flags: Vec<String> = command
            .get_arguments()
            .filter_map(|a| a.get_long().map(|l| format!("--{l}")))
            .collect();
        for (field, options) in read_train::CONFIG_ROUTES {
            for option in *options {
                let flag = read_train::training_files::Spelling::Cli.option(option);
                assert!(flags.contains(&flag), "{field}: no {flag} among {flags:?}");
            }
        }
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
            read_train::training_files::sibling(Path::new("runs/rt"), "x"),
            Path::new("runs/.rt.x"),
            "hidden file in the model's parent"
        );
    }
}
