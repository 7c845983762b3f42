//! `cargo xtask ablate`: reproduces the paper's comparison of READ with READ-O and READ-L
//! (Tables 1-3) on the simulated benchmark.
//!
//! Per task it builds (or reuses) the train and test datasets, trains each model the
//! selected tables need with `read-cli train`, evaluates each table cell with `read-cli
//! eval` (every plan executed in read-sim), and writes the tables as Markdown and CSV with
//! the command, commit, seeds and 95 % intervals, a plot of success against N, and example
//! overlays. Training and evaluation run as separate processes on `--jobs` workers, one
//! thread each (the faster setting on this machine: docs/performance.md). Work is kept
//! under `--work`; a model or evaluation whose command line is unchanged is reused, so an
//! interrupted run continues where it stopped and a second table reuses the first's models.

mod estimate;
mod experiments;
mod plot;
mod profile;
mod report;
mod runner;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, bail};
use indicatif::MultiProgress;
use read_dataset::{Dataset, Split};
use read_planner::{Method, ReferenceKind};
use read_sim::Task;
use read_train::{Recipe, ValidationHistory};

use crate::datasets::{TEST_SEED, VALIDATION_SEED};
use experiments::{EvalSpec, Sweep, Table, Training, reference_slug, requirements};
use profile::Profile;
use report::{EvalReport, Provenance, Results};
use runner::Job;
pub(crate) use runner::write_atomic;

/// Options of `cargo xtask ablate`.
///
/// Three profiles ([`Profile`]: tasks, data size, recipe, seeds, tables); flags given
/// explicitly override them. Without a profile flag the default (standard) profile runs:
/// the six tasks, three seeds, Tables 1 and 2b, at most 2 hours on 2 cores.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The 30-minute profile: RT, PB, RW; 200 train / 50 validation / 50 test episodes; the
    /// quick recipe; seed 0; every table, Table 3 sweeping N and clean starts.
    #[arg(long, conflicts_with = "full")]
    quick: bool,
    /// The long profile for more compute: all tasks, 1000 train / 100 validation / 100 test
    /// episodes, the full recipe (about 40 minutes per model on one core), seeds 0, 1, 2,
    /// every table and sweep.
    #[arg(long)]
    full: bool,
    /// Comma-separated task codes [default: RT,PB,RW with --quick, else all six].
    #[arg(long)]
    tasks: Option<String>,
    /// Comma-separated methods (read, read-o, read-l, and the baselines r2-diff,
    /// deterministic, ddpm, vpsde, vpsde-cg, vinn, dmo-ebm: Table 1 rows; Tables 2a and 2b
    /// use READ's family only).
    #[arg(long, default_value = "read,read-o,read-l")]
    methods: String,
    /// Comma-separated tables (1, 2a, 2b, 2c, 3) [default: 1,2b for the default profile,
    /// else all].
    #[arg(long)]
    tables: Option<String>,
    /// Comma-separated Table 3 sweeps (n, k, lambda, theta-max, clean-start,
    /// retrieval-loss, decoded-start; k, lambda and theta-max retrain READ twice each,
    /// clean-start and retrieval-loss once, n and decoded-start are inference only)
    /// [default: n, clean-start, retrieval-loss and decoded-start with --quick, all with
    /// --full].
    #[arg(long)]
    sweeps: Option<String>,
    /// Training episodes per task [default: 1000 with --full, else 200].
    #[arg(long)]
    train: Option<usize>,
    /// Test episodes per task [default: 100 with --full, else 50].
    #[arg(long)]
    test: Option<usize>,
    /// Validation episodes per task, for model selection [default: 100 with --full, else 50].
    #[arg(long)]
    validation: Option<usize>,
    /// Image resolution of the datasets (the small preset takes 64).
    #[arg(long, default_value_t = 64)]
    resolution: u32,
    /// Network preset (tiny, small, paper).
    #[arg(long, default_value = "small")]
    preset: String,
    /// Reverse-network training steps [default: the profile's recipe's]. (`--steps`
    /// before.)
    #[arg(long = "train-steps", alias = "steps")]
    steps: Option<u64>,
    /// Motion-VAE pretraining steps [default: the recipe's].
    #[arg(long)]
    vae_steps: Option<u64>,
    /// Episodes per training step [default: the recipe's].
    #[arg(long)]
    batch_size: Option<usize>,
    /// Adam's base learning rate [default: the recipe's, 1e-3]. A short schedule barely
    /// moves the weights at the paper's 1e-4: with 600 steps, READ's success on RW rose
    /// from 3/50 to 37/50 at 1e-3.
    #[arg(long)]
    learning_rate: Option<f64>,
    /// Extra `read-cli train` flags for every training (e.g. "--ema 0.99 --lr-schedule
    /// step"), for recipe experiments; recorded in the tables' provenance.
    #[arg(long, allow_hyphen_values = true)]
    train_flags: Option<String>,
    /// Comma-separated training seeds: every model is trained once per seed, and every
    /// table reports the per-seed rates, their mean and spread, and the pooled interval
    /// [default: 0 with --quick, else 0,1,2].
    #[arg(long, conflicts_with = "seed")]
    seeds: Option<String>,
    /// One training seed (the same as `--seeds SEED`).
    #[arg(long)]
    seed: Option<u64>,
    /// Processes run at once [default: the number of CPUs].
    #[arg(long)]
    jobs: Option<usize>,
    /// Test episodes each evaluation plans per batch of network calls (`read-cli eval
    /// --batch-size`): 16 evaluates about 1.7 times as fast (docs/performance.md), and a
    /// batched plan can differ from a single one in the last bits, so the tables of a run
    /// are reproducible given this value [default: 1, one at a time].
    #[arg(long, default_value_t = 1)]
    eval_batch_size: usize,
    /// Datasets, models, evaluations and logs [default: targets/ablate/PROFILE, the profile's name].
    #[arg(long)]
    work: Option<PathBuf>,
    /// Where the tables go [default: docs/results/PROFILE].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Test episodes per task drawn as overlays (retrieved and refined motion).
    #[arg(long, default_value_t = 2)]
    overlays: usize,
    /// List the jobs, marking those an earlier run already did, and exit (the estimate
    /// printed first counts only the jobs left).
    #[arg(long)]
    dry_run: bool,
}

/// The resolved settings of a run.
#[derive(Debug)]
struct Settings {
    profile: &'static str,
    tasks: Vec<Task>,
    methods: Vec<Method>,
    tables: BTreeSet<Table>,
    sweeps: BTreeSet<Sweep>,
    train: usize,
    validation: usize,
    test: usize,
    resolution: u32,
    preset: String,
    recipe: Recipe,
    steps: u64,
    vae_steps: u64,
    batch_size: usize,
    learning_rate: f64,
    extra_train_flags: Vec<String>,
    /// Reverse-network steps between validations.
    validate_every: u64,
    /// The recipe's, which `read-cli train` uses unless told otherwise.
    recipe_validate_every: u64,
    /// Training seeds, distinct, in the order given.
    seeds: Vec<u64>,
    jobs: usize,
    /// Episodes per batch of each evaluation's plans.
    eval_batch_size: usize,
    overlays: usize,
    work: PathBuf,
    out: PathBuf,
}

fn list<T: std::str::FromStr<Err = E>, E: Into<anyhow::Error>>(
    text: &str,
    what: &str,
) -> anyhow::Result<Vec<T>> {
    let items = text
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse::<T>().map_err(Into::into))
        .collect::<anyhow::Result<Vec<T>>>()
        .with_context(|| format!("in --{what} {text}"))?;
    if items.is_empty() {
        bail!("--{what} selects nothing");
    }
    Ok(items)
}

impl Settings {
    fn resolve(args: &Args) -> anyhow::Result<Settings> {
        let profile = if args.quick {
            Profile::QUICK
        } else if args.full {
            Profile::FULL
        } else {
            Profile::STANDARD
        };
        let recipe = profile.recipe;
        let schedule = recipe.train_config(Method::Read);
        let tasks = list::<Task, _>(args.tasks.as_deref().unwrap_or(profile.tasks), "tasks")?;
        let mut methods = list::<Method, _>(&args.methods, "methods")?;
        methods.sort_by_key(|m| Method::ALL.iter().position(|a| a == m));
        methods.dedup();
        let tables: BTreeSet<Table> =
            list::<Table, _>(args.tables.as_deref().unwrap_or(profile.tables), "tables")?
                .into_iter()
                .collect();
        let sweeps = list::<Sweep, _>(args.sweeps.as_deref().unwrap_or(profile.sweeps), "sweeps")?
            .into_iter()
            .collect();
        if ![64, 128, 256].contains(&args.resolution) {
            bail!("--resolution must be 64, 128 or 256, not {}", args.resolution);
        }
        if !(1..=1024).contains(&args.eval_batch_size) {
            bail!("--eval-batch-size must be between 1 and 1024, not {}", args.eval_batch_size);
        }
        if !["tiny", "small", "paper"].contains(&args.preset.as_str()) {
            bail!("--preset must be tiny, small or paper, not `{}`", args.preset);
        }
        let jobs = args
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from))
            .max(1);
        let settings = Settings {
            profile: profile.name,
            tasks,
            methods,
            tables,
            sweeps,
            train: args.train.unwrap_or(profile.train),
            validation: args.validation.unwrap_or(profile.validation),
            test: args.test.unwrap_or(profile.test),
            resolution: args.resolution,
            preset: args.preset.clone(),
            recipe,
            steps: args.steps.unwrap_or(schedule.steps),
            validate_every: (args.steps.unwrap_or(schedule.steps) / profile.validations).max(1),
            recipe_validate_every: schedule.validate_every,
            vae_steps: args.vae_steps.unwrap_or(schedule.vae_steps),
            batch_size: args.batch_size.unwrap_or(schedule.batch_size),
            learning_rate: args.learning_rate.unwrap_or(schedule.learning_rate),
            extra_train_flags: args
                .train_flags
                .as_deref()
                .map(|f| f.split_whitespace().map(String::from).collect())
                .unwrap_or_default(),
            seeds: match (args.seeds.as_deref(), args.seed) {
                (None, None) => experiments::seeds(Some(profile.seeds), None)?,
                (seeds, seed) => experiments::seeds(seeds, seed)?,
            },
            jobs,
            eval_batch_size: args.eval_batch_size,
            overlays: args.overlays,
            work: args
                .work
                .clone()
                .unwrap_or_else(|| Path::new("targets/ablate").join(profile.name)),
            out: args.out.clone().unwrap_or_else(|| Path::new("docs/results").join(profile.name)),
        };
        if settings.train < 11 {
            bail!("--train {}: Table 2a needs at least 11 training episodes", settings.train);
        }
        if settings.test == 0 {
            bail!("--test must be at least 1");
        }
        if settings.validation == 0 {
            bail!("--validation must be at least 1: models are chosen on the validation split");
        }
        Ok(settings)
    }

    /// `read-cli eval`'s batch flag, given only when it is not the default, so that the
    /// evaluations of earlier runs (one at a time) are reused.
    fn eval_batch_flags(&self) -> Vec<String> {
        if self.eval_batch_size == 1 {
            Vec::new()
        } else {
            vec!["--batch-size".into(), self.eval_batch_size.to_string()]
        }
    }

    /// The `read-cli train` flags for the schedule values given on ablate's command line
    /// that differ from the recipe's: the recipe is the one definition of the rest.
    fn schedule_overrides(&self) -> Vec<String> {
        let recipe = self.recipe.train_config(Method::Read);
        let mut flags = Vec::new();
        if self.steps != recipe.steps {
            flags.extend(["--train-steps".into(), self.steps.to_string()]);
        }
        if self.vae_steps != recipe.vae_steps {
            flags.extend(["--vae-steps".into(), self.vae_steps.to_string()]);
        }
        if self.batch_size != recipe.batch_size {
            flags.extend(["--batch-size".into(), self.batch_size.to_string()]);
        }
        if self.learning_rate != recipe.learning_rate {
            flags.extend(["--learning-rate".into(), self.learning_rate.to_string()]);
        }
        flags
    }

    fn data_dir(&self, task: Task, split: Split) -> PathBuf {
        self.work.join("data").join(task.code()).join(split.to_string())
    }

    fn model_dir(&self, task: Task, training: Training, seed: u64) -> PathBuf {
        self.work.join("models").join(task.code()).join(format!("seed{seed}")).join(training.slug())
    }

    fn eval_path(&self, task: Task, spec: EvalSpec, seed: u64) -> PathBuf {
        let dir = self.work.join("evals").join(task.code()).join(format!("seed{seed}"));
        dir.join(format!("{}.json", spec.slug()))
    }

    /// The training seed a reference planner's evaluation depends on: each seed for the
    /// random demonstration (its draws are seeded), none for the deterministic ones.
    fn reference_seeds(&self, kind: ReferenceKind) -> Vec<Option<u64>> {
        match kind {
            ReferenceKind::Random => self.seeds.iter().copied().map(Some).collect(),
            ReferenceKind::Mean | ReferenceKind::Pixel => vec![None],
        }
    }

    fn reference_eval_path(&self, task: Task, kind: ReferenceKind, seed: Option<u64>) -> PathBuf {
        let mut dir = self.work.join("evals").join(task.code());
        if let Some(seed) = seed {
            dir = dir.join(format!("seed{seed}"));
        }
        dir.join(format!("{}.json", reference_slug(kind)))
    }
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    let started = Instant::now();
    let settings = Settings::resolve(&args)?;
    let commit = commit()?;
    let needs = requirements(&settings.tables, &settings.methods, &settings.sweeps)?;
    let read_cli = build_read_cli(args.dry_run)?;
    let jobs = jobs(&settings, &needs, &read_cli);
    println!(
        "ablate ({}): {} task(s) x {} model(s) and {} evaluation(s) each; {} jobs on {} worker(s); \
         work in {}",
        settings.profile,
        settings.tasks.len(),
        needs.trainings.len(),
        needs.evals.len(),
        jobs.len(),
        settings.jobs,
        settings.work.display()
    );
    let left = estimate::remaining(&jobs, settings.jobs);
    println!(
        "estimated time: {:.0} min for the {} job(s) not done yet, on an idle machine (the \
         per-step costs in xtask/src/ablate/estimate.rs)",
        left.minutes, left.jobs
    );
    if args.dry_run {
        for (job, done) in jobs.iter().zip(runner::reusable(&jobs)) {
            let done = if done { " (done)" } else { "" };
            println!("{}{done}: read-cli {}", job.name, job.args.join(" "));
        }
        return Ok(());
    }
    datasets(&settings)?;
    let progress = MultiProgress::new();
    let summary = runner::run(&jobs, settings.jobs, &progress)?;
    let minutes = started.elapsed().as_secs_f64() / 60.0;
    println!(
        "{} job(s) ran, {} reused, in {minutes:.1} min (datasets included)",
        summary.ran, summary.reused
    );
    let mut results = Results { tasks: settings.tasks.clone(), ..Results::default() };
    for &task in &settings.tasks {
        for &seed in &settings.seeds {
            for &spec in &needs.evals {
                let report = EvalReport::load(&settings.eval_path(task, spec, seed))?;
                results.insert(task, spec.slug(), Some(seed), report);
            }
        }
        for &kind in &needs.references {
            for seed in settings.reference_seeds(kind) {
                let report = EvalReport::load(&settings.reference_eval_path(task, kind, seed))?;
                results.insert(task, reference_slug(kind), seed, report);
            }
        }
    }
    let provenance = provenance(&settings, commit, minutes, &summary);
    write_results(&settings, &results, &provenance)?;
    println!("tables: {}", settings.out.join("tables.md").display());
    Ok(())
}

/// The commit the run measures, `-dirty` when tracked files differ from it.
fn commit() -> anyhow::Result<String> {
    let git = |args: &[&str]| -> anyhow::Result<String> {
        let out = Command::new("git").args(args).output().context("cannot run git")?;
        if !out.status.success() {
            bail!("git {} failed", args.join(" "));
        }
        Ok(String::from_utf8_lossy(&out.stdout).trim().to_string())
    };
    let hash = git(&["rev-parse", "--short=12", "HEAD"])?;
    let dirty = !git(&["status", "--porcelain", "--untracked-files=no"])?.is_empty();
    Ok(if dirty { format!("{hash}-dirty") } else { hash })
}

/// Builds `read-cli` beside this xtask binary (same profile: `cargo xtask` is a release
/// build) and returns its path.
pub(crate) fn build_read_cli(dry_run: bool) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot find the xtask binary")?;
    let path = exe.with_file_name(format!("read-cli{}", std::env::consts::EXE_SUFFIX));
    if dry_run {
        return Ok(path);
    }
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut build = vec!["build", "--package", "read-cli"];
    if !cfg!(debug_assertions) {
        build.push("--release");
    }
    let status =
        Command::new(cargo).args(build).status().context("cannot run cargo build for read-cli")?;
    if !status.success() {
        bail!("building read-cli failed ({status})");
    }
    if !path.exists() {
        bail!("cargo built read-cli but {} does not exist", path.display());
    }
    Ok(path)
}

/// Builds each task's train and test datasets unless a matching one is there.
fn datasets(s: &Settings) -> anyhow::Result<()> {
    for &task in &s.tasks {
        for (split, count, first_seed) in [
            (Split::Train, s.train, 0),
            (Split::Validation, s.validation, VALIDATION_SEED),
            (Split::Test, s.test, TEST_SEED),
        ] {
            let dir = s.data_dir(task, split);
            if dataset_matches(&dir, count, first_seed, s.resolution) {
                continue;
            }
            let report = crate::datasets::replace_split(
                task,
                split,
                count,
                first_seed,
                &s.work.join("data"),
                s.resolution,
            )?;
            println!(
                "{task} {split}: {} episodes, expert success {:.1}%, {:.1}s",
                report.episodes,
                100.0 * report.episodes as f64 / report.seeds_tried as f64,
                report.seconds
            );
        }
    }
    Ok(())
}

fn dataset_matches(dir: &Path, count: usize, first_seed: u64, resolution: u32) -> bool {
    let Ok(dataset) = Dataset::open(dir) else { return false };
    let size = dataset.image_size();
    dataset.len() == count
        && size.width == resolution as usize
        && size.height == resolution as usize
        && dataset.manifest().episodes.first().is_some_and(|e| e.seed == first_seed)
}

/// Trainings first (longest first), then evaluations (most reverse-network calls first),
/// then overlays; each depends on its model.
fn jobs(s: &Settings, needs: &experiments::Requirements, read_cli: &Path) -> Vec<Job> {
    let mut trainings = needs.trainings.clone();
    // The motion-VAE methods first, READ's default before its variants: they adopt its VAE.
    trainings.sort_by_key(|t| {
        (std::cmp::Reverse(t.method.uses_vae()), t.variant != experiments::Variant::Default)
    });
    let read_trained = trainings.iter().any(|t| t.method == Method::Read);
    let mut jobs = Vec::new();
    let mut model_job = BTreeMap::new();
    for &training in &trainings {
        for (&task, &seed) in s.tasks.iter().flat_map(|t| s.seeds.iter().map(move |e| (t, e))) {
            let out = s.model_dir(task, training, seed);
            let mut args: Vec<String> = vec![
                "train".into(),
                "--method".into(),
                training.method.name().into(),
                "--data".into(),
                s.data_dir(task, Split::Train).display().to_string(),
                "--preset".into(),
                s.preset.clone(),
                "--recipe".into(),
                s.recipe.name().into(),
                "--validation".into(),
                s.data_dir(task, Split::Validation).display().to_string(),
                "--out".into(),
                out.display().to_string(),
                "--seed".into(),
                seed.to_string(),
            ];
            args.extend(s.schedule_overrides());
            if s.validate_every != s.recipe_validate_every {
                args.extend(["--validate-every".into(), s.validate_every.to_string()]);
            }
            args.extend(training.variant.train_flags());
            args.extend(s.extra_train_flags.iter().cloned());
            // A job killed half-way is run again from scratch (the runner's rule), so its
            // checkpoint is not resumed; read-cli refuses to overwrite one without this.
            args.push("--discard-checkpoint".into());
            args.push("--quiet".into());
            // READ-L and READ's variants pretrain exactly READ's motion VAE (same data, seed
            // and schedule; no variant touches the VAE): reuse it rather than train it
            // again (bit-identical, a test checks it for READ-L and one for a variant).
            let read = Training { method: Method::Read, variant: experiments::Variant::Default };
            let mut deps = Vec::new();
            if training.adopts_reads_vae()
                && let Some(&read_job) = model_job.get(&(task, read.slug(), seed))
            {
                args.push("--vae-from".into());
                args.push(s.model_dir(task, read, seed).display().to_string());
                deps.push(read_job);
            }
            model_job.insert((task, training.slug(), seed), jobs.len());
            let log = format!("seed{seed}/train-{}", training.slug());
            let mut job = read_cli_job(s, read_cli, task, log, args, out, deps);
            // `--recipe NAME` on the command line; what the name means is recorded too.
            job.context.push(format!(
                "recipe {}: {}",
                s.recipe.name(),
                serde_json::to_string(&s.recipe.train_config(training.method)).unwrap_or_default()
            ));
            job.estimate_s = estimate::training_seconds(s, training, read_trained);
            jobs.push(job);
        }
    }
    let mut evals = needs.evals.clone();
    evals.sort_by_key(|e| std::cmp::Reverse(e.steps));
    for &spec in &evals {
        for (&task, &seed) in s.tasks.iter().flat_map(|t| s.seeds.iter().map(move |e| (t, e))) {
            let out = s.eval_path(task, spec, seed);
            let mut args: Vec<String> = vec![
                "eval".into(),
                "--model".into(),
                s.model_dir(task, spec.training, seed).display().to_string(),
                "--data".into(),
                s.data_dir(task, Split::Test).display().to_string(),
                "--json".into(),
                out.display().to_string(),
            ];
            args.extend(spec.eval_flags());
            args.extend(s.eval_batch_flags());
            args.push("--quiet".into());
            let deps = vec![model_job[&(task, spec.training.slug(), seed)]];
            let log = format!("seed{seed}/eval-{}", spec.slug());
            let mut job = read_cli_job(s, read_cli, task, log, args, out, deps);
            job.estimate_s = estimate::eval_seconds(s, spec);
            jobs.push(job);
        }
    }
    // The reference planners answer from the training split itself: no model, no dependency.
    for &kind in &needs.references {
        for (&task, seed) in
            s.tasks.iter().flat_map(|t| s.reference_seeds(kind).into_iter().map(move |e| (t, e)))
        {
            let out = s.reference_eval_path(task, kind, seed);
            let mut args: Vec<String> = vec![
                "eval".into(),
                "--reference".into(),
                kind.name().into(),
                "--database".into(),
                s.data_dir(task, Split::Train).display().to_string(),
                "--data".into(),
                s.data_dir(task, Split::Test).display().to_string(),
                "--json".into(),
                out.display().to_string(),
                "--quiet".into(),
            ];
            args.extend(s.eval_batch_flags());
            let mut log = format!("eval-{}", reference_slug(kind));
            if let Some(seed) = seed {
                args.extend(["--reference-seed".into(), seed.to_string()]);
                log = format!("seed{seed}/{log}");
            }
            jobs.push(read_cli_job(s, read_cli, task, log, args, out, Vec::new()));
        }
    }
    // Overlays of the first seed's models.
    let seed = s.seeds[0];
    for &method in &s.methods {
        let training = Training { method, variant: experiments::Variant::Default };
        for &task in &s.tasks {
            let Some(&dep) = model_job.get(&(task, training.slug(), seed)) else { continue };
            for episode in 0..s.overlays.min(s.test) {
                let out = overlay_path(&s.work, task, method, episode);
                let args = vec![
                    "infer".into(),
                    "--model".into(),
                    s.model_dir(task, training, seed).display().to_string(),
                    "--data".into(),
                    s.data_dir(task, Split::Test).display().to_string(),
                    "--episode".into(),
                    episode.to_string(),
                    "--overlay".into(),
                    out.display().to_string(),
                ];
                let log = format!("overlay-{}-{episode}", method.name());
                jobs.push(read_cli_job(s, read_cli, task, log, args, out, vec![dep]));
            }
        }
    }
    jobs
}

/// A `read-cli` job of `task`, logging to `logs/<task>/<log>.log` under the work directory.
fn read_cli_job(
    s: &Settings,
    read_cli: &Path,
    task: Task,
    log: String,
    args: Vec<String>,
    output: PathBuf,
    deps: Vec<usize>,
) -> Job {
    Job {
        name: format!("{} {}", task.code(), log),
        program: read_cli.to_path_buf(),
        args,
        env: vec![("RAYON_NUM_THREADS".to_string(), "1".to_string())],
        log: s.work.join("logs").join(task.code()).join(format!("{log}.log")),
        output,
        deps,
        context: Vec::new(),
        estimate_s: 0.0,
    }
}

fn overlay_path(work: &Path, task: Task, method: Method, episode: usize) -> PathBuf {
    work.join("overlays").join(format!("{}-{}-{episode}.png", task.code(), method.name()))
}

fn provenance(s: &Settings, commit: String, minutes: f64, summary: &runner::Summary) -> Provenance {
    let words: Vec<String> = std::env::args().skip_while(|a| a != "ablate").collect();
    let command = format!("cargo xtask {}", words.join(" "));
    let codes: Vec<&str> = s.tasks.iter().map(|t| t.code()).collect();
    let methods: Vec<&str> = s.methods.iter().map(|m| m.name()).collect();
    let cpus = std::thread::available_parallelism().map_or(1, usize::from);
    Provenance {
        command,
        commit,
        lines: vec![
            format!("tasks: {}; methods: {}", codes.join(", "), methods.join(", ")),
            format!(
                "data: read-sim expert demonstrations at {r}x{r}, {} training episodes per task \
                 (seeds from 0), {} validation episodes (seeds from {VALIDATION_SEED}) and {} test \
                 episodes (seeds from {TEST_SEED}; seeds whose expert fails are skipped)",
                s.train,
                s.validation,
                s.test,
                r = s.resolution
            ),
            format!(
                "training: preset {}, recipe {} ({} motion-VAE steps at KL weight {} for READ and \
                 READ-L, then {} reverse-network steps at batch {}, learning rate {}{}), weights \
                 chosen on the validation split; training seed(s) {}; inference noise seed 0",
                s.preset,
                s.recipe,
                s.vae_steps,
                s.recipe.train_config(Method::Read).vae_kl_weight.unwrap_or_default(),
                s.steps,
                s.batch_size,
                s.learning_rate,
                if s.extra_train_flags.is_empty() {
                    String::new()
                } else {
                    format!(", extra flags `{}`", s.extra_train_flags.join(" "))
                },
                s.seeds.iter().map(u64::to_string).collect::<Vec<_>>().join(", ")
            ),
            format!(
                "run: {minutes:.1} min wall time on {cpus} CPU(s) with {} worker process(es) of \
                 one thread each; {} job(s) ran, {} reused from an earlier run",
                s.jobs, summary.ran, summary.reused
            ),
        ],
    }
}

/// READ's validation curves as PNGs, one series per task from the first seed's default
/// READ model (the mean plan distance, and the validation loss over the training loss,
/// whose rise above 1 is overfitting), and a CSV with every seed's.
fn write_validation_curves(s: &Settings) -> anyhow::Result<()> {
    let training = Training { method: Method::Read, variant: experiments::Variant::Default };
    let (mut curves, mut gaps) = (Vec::new(), Vec::new());
    let mut csv = String::from(
        "task,seed,step,loss,train_loss,plan_distance,retrieval_distance,success,chosen\n",
    );
    let optional = |v: Option<f64>| v.map_or_else(String::new, |v| v.to_string());
    for &task in &s.tasks {
        for (i, &seed) in s.seeds.iter().enumerate() {
            let path = s.model_dir(task, training, seed).join("validation.json");
            let Ok(bytes) = std::fs::read(&path) else { continue };
            let history: ValidationHistory = serde_json::from_slice(&bytes)
                .with_context(|| format!("{} is not a validation history", path.display()))?;
            let chosen = history.chosen.as_ref().map(|c| c.step);
            for r in &history.records {
                csv += &format!(
                    "{},{seed},{},{},{},{},{},{},{}\n",
                    task.code(),
                    r.step,
                    r.loss,
                    optional(r.train_loss.map(f64::from)),
                    r.plan_distance,
                    r.retrieval_distance,
                    optional(r.success),
                    chosen == Some(r.step)
                );
            }
            if i == 0 {
                curves.push((
                    task.code().to_string(),
                    history.records.iter().map(|r| (r.step, r.plan_distance)).collect(),
                ));
                let gap = history.records.iter().filter_map(|r| {
                    let train = f64::from(r.train_loss?);
                    (train > 0.0).then(|| (r.step, f64::from(r.loss) / train))
                });
                gaps.push((task.code().to_string(), gap.collect::<Vec<_>>()));
            }
        }
    }
    if curves.is_empty() {
        return Ok(());
    }
    let img = plot::metric_against_step(
        &format!("READ: VALIDATION PLAN DISTANCE (SEED {})", s.seeds[0]),
        "MEAN MOTION DISTANCE TO THE EXPERT (VALIDATION SPLIT)",
        &curves,
    );
    plot::save(&img, &s.out.join("validation.png"))?;
    if gaps.iter().any(|(_, g)| !g.is_empty()) {
        let img = plot::metric_against_step(
            &format!("READ: VALIDATION LOSS / TRAINING LOSS (SEED {})", s.seeds[0]),
            "HELD-OUT OVER TRAINING DENOISER LOSS (1: NO GAP)",
            &gaps,
        );
        plot::save(&img, &s.out.join("validation_gap.png"))?;
    }
    runner::write_atomic(&s.out.join("validation.csv"), csv.as_bytes())
}

/// The tables, CSVs, the plot and the overlays, each written atomically.
fn write_results(s: &Settings, results: &Results, provenance: &Provenance) -> anyhow::Result<()> {
    let (md, csvs) = report::render(results, &s.tables, &s.methods, &s.sweeps, provenance);
    runner::write_atomic(&s.out.join("tables.md"), md.as_bytes())?;
    for (name, csv) in csvs {
        runner::write_atomic(&s.out.join(name), csv.as_bytes())?;
    }
    write_validation_curves(s)?;
    let series = report::success_against_n(results);
    if series.iter().any(|(_, points)| points.len() >= 2) {
        let img = plot::success_against_n("READ: SUCCESS AGAINST N", &series);
        plot::save(&img, &s.out.join("success_vs_n.png"))?;
    }
    for &method in &s.methods {
        for &task in &s.tasks {
            for episode in 0..s.overlays.min(s.test) {
                let from = overlay_path(&s.work, task, method, episode);
                if from.exists() {
                    let to = s.out.join("overlays").join(from.file_name().unwrap_or_default());
                    let bytes = std::fs::read(&from)
                        .with_context(|| format!("cannot read {}", from.display()))?;
                    runner::write_atomic(&to, &bytes)?;
                }
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser as _;

    #[derive(clap::Parser)]
    struct Cli {
        #[command(flatten)]
        args: Args,
    }

    fn settings(flags: &[&str]) -> Settings {
        let argv = std::iter::once("ablate").chain(flags.iter().copied());
        Settings::resolve(&Cli::try_parse_from(argv).unwrap().args).unwrap()
    }

    #[test]
    fn the_default_profile_is_six_tasks_three_seeds_tables_one_and_two_b() {
        let s = settings(&[]);
        assert_eq!(s.profile, "standard");
        assert_eq!(s.tasks.len(), 6);
        assert_eq!(s.seeds, [0, 1, 2]);
        assert_eq!(s.tables, BTreeSet::from([Table::T1, Table::T2b]));
        assert_eq!((s.train, s.validation, s.test), (200, 50, 50));
        assert_eq!(s.work, Path::new("targets/ablate/standard"));
        assert_eq!((s.validate_every, s.recipe_validate_every), (480, 240), "five validations");
        let quick = settings(&["--quick"]);
        assert_eq!(quick.validate_every, quick.recipe_validate_every, "the recipe's ten");
        assert!(quick.schedule_overrides().is_empty(), "the recipe says it all");
    }

    #[test]
    fn a_retrained_variant_costs_its_measured_step_cost() {
        use experiments::{Training, Variant};
        let s = settings(&["--quick"]);
        let read = |variant| Training { method: Method::Read, variant };
        let plain = estimate::training_seconds(&s, read(Variant::Default), true);
        let clean = estimate::training_seconds(&s, read(Variant::CleanStart(0.25)), false);
        assert_eq!(clean, plain, "clean starts change the inputs, not the step");
        // Beside READ's default a variant adopts its VAE and costs less.
        let adopted = estimate::training_seconds(&s, read(Variant::CleanStart(0.25)), true);
        assert!(adopted < 0.8 * plain, "{adopted} against {plain}");
        // Twice the reverse steps at the same validations (both adopt the VAE).
        let retrieval = estimate::training_seconds(&s, read(Variant::RetrievalLoss(1.0)), true);
        assert!(
            retrieval > 1.5 * adopted && retrieval < 2.0 * adopted,
            "{retrieval} against {adopted}"
        );
    }

    #[test]
    fn explicit_flags_override_the_profile() {
        let s = settings(&["--quick", "--seed", "3", "--tables", "1", "--train", "40"]);
        assert_eq!((s.profile, s.seeds.as_slice(), s.train), ("quick", [3].as_slice(), 40));
        assert_eq!(s.tables, BTreeSet::from([Table::T1]));
        let s = settings(&["--quick", "--train-steps", "50", "--learning-rate", "0.001"]);
        assert_eq!(s.schedule_overrides(), ["--train-steps", "50"], "1e-3 is the recipe's rate");
        let s = settings(&["--full", "--seeds", "4,5"]);
        assert_eq!(
            (s.train, s.seeds.as_slice(), s.recipe),
            (1000, [4, 5].as_slice(), Recipe::Full)
        );
        assert_eq!(settings(&["--quick"]).seeds, [0]);
    }

    #[test]
    fn read_l_and_reads_variants_adopt_the_default_reads_vae_and_wait_for_it() {
        let s = settings(&["--quick", "--tasks", "PB"]);
        let needs = requirements(&s.tables, &s.methods, &s.sweeps).unwrap();
        let all = jobs(&s, &needs, Path::new("read-cli"));
        let trainings: Vec<(usize, &Job)> =
            all.iter().enumerate().filter(|(_, j)| j.args[0] == "train").collect();
        let model = |j: &Job| j.output.display().to_string();
        let (read_at, read) = *trainings
            .iter()
            .find(|(_, j)| model(j).ends_with("/read"))
            .expect("READ's default is trained");
        assert!(!read.args.contains(&"--vae-from".to_string()), "READ trains its own VAE");
        let mut adopters = 0;
        for (_, job) in &trainings {
            let method = &job.args[job.args.iter().position(|a| a == "--method").unwrap() + 1];
            let adopts = job.args.iter().position(|a| a == "--vae-from");
            if method == "read-o" || job.output == read.output {
                assert!(adopts.is_none(), "{}", model(job));
                continue;
            }
            let at = adopts.unwrap_or_else(|| panic!("{} adopts READ's VAE", model(job)));
            assert_eq!(job.args[at + 1], model(read));
            assert!(job.deps.contains(&read_at), "{} waits for READ", model(job));
            adopters += 1;
        }
        assert!(adopters >= 3, "READ-L, clean starts and the retrieval objective: {adopters}");
    }

    #[test]
    fn evaluations_plan_one_at_a_time_unless_asked_for_batches() {
        let eval_args = |flags: &[&str]| -> Vec<Vec<String>> {
            let s = settings(flags);
            let needs = requirements(&s.tables, &s.methods, &s.sweeps).unwrap();
            jobs(&s, &needs, Path::new("read-cli"))
                .into_iter()
                .filter(|j| j.args.first().is_some_and(|a| a == "eval"))
                .map(|j| j.args)
                .collect()
        };
        let single = eval_args(&["--quick"]);
        assert!(!single.is_empty());
        assert!(single.iter().all(|a| !a.contains(&"--batch-size".to_string())));
        let batched = eval_args(&["--quick", "--eval-batch-size", "16"]);
        assert_eq!(batched.len(), single.len());
        for args in &batched {
            let at = args.iter().position(|a| a == "--batch-size").expect("every eval batches");
            assert_eq!(args[at + 1], "16");
        }
        if let Err(e) = Settings::resolve(
            &Cli::try_parse_from(["ablate", "--quick", "--eval-batch-size", "0"]).unwrap().args,
        ) {
            assert!(e.to_string().contains("--eval-batch-size"), "{e}");
        } else {
            panic!("a batch of 0 episodes is refused");
        }
    }
}
