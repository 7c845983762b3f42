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

mod experiments;
mod plot;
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

use crate::datasets::TEST_SEED;
use experiments::{EvalSpec, Sweep, Table, Training, reference_slug, requirements};
use report::{EvalReport, Provenance, Results};
use runner::Job;
pub(crate) use runner::write_atomic;

/// Options of `cargo xtask ablate`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The 30-minute profile: RT, PB, RW; 200 train / 50 test episodes; a short schedule
    /// (600 VAE + 1200 reverse-network steps at batch 8, learning rate 1e-3); Table 3 sweeps
    /// N only. Flags given explicitly override it.
    #[arg(long)]
    quick: bool,
    /// Comma-separated task codes [default: RT,PB,RW with --quick, else all six].
    #[arg(long)]
    tasks: Option<String>,
    /// Comma-separated methods (read, read-o, read-l).
    #[arg(long, default_value = "read,read-o,read-l")]
    methods: String,
    /// Comma-separated tables (1, 2a, 2b, 2c, 3).
    #[arg(long, default_value = "1,2a,2b,2c,3")]
    tables: String,
    /// Comma-separated Table 3 sweeps (n, k, lambda, theta-max; k, lambda and theta-max
    /// retrain READ twice each) [default: n with --quick, else all].
    #[arg(long)]
    sweeps: Option<String>,
    /// Training episodes per task [default: 200 with --quick, else 1000].
    #[arg(long)]
    train: Option<usize>,
    /// Test episodes per task [default: 50 with --quick, else 100].
    #[arg(long)]
    test: Option<usize>,
    /// Image resolution of the datasets (the small preset takes 64).
    #[arg(long, default_value_t = 64)]
    resolution: u32,
    /// Network preset (tiny, small, paper).
    #[arg(long, default_value = "small")]
    preset: String,
    /// Reverse-network training steps [default: quick 1200, else 5000 (the small preset's)].
    #[arg(long)]
    steps: Option<u64>,
    /// Motion-VAE pretraining steps [default: quick 600, else 2000 (the small preset's)].
    #[arg(long)]
    vae_steps: Option<u64>,
    /// Episodes per training step [default: quick 8, else 16 (the small preset's)].
    #[arg(long)]
    batch_size: Option<usize>,
    /// Adam's base learning rate [default: quick 1e-3, else 1e-4 (the paper's)]. A short
    /// schedule barely moves the weights at 1e-4: with 600 steps, READ's success on RW rose
    /// from 3/50 to 37/50 at 1e-3.
    #[arg(long)]
    learning_rate: Option<f64>,
    /// Seed of every training run.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Processes run at once [default: the number of CPUs].
    #[arg(long)]
    jobs: Option<usize>,
    /// Datasets, models, evaluations and logs [default: targets/ablate/<quick|full>].
    #[arg(long)]
    work: Option<PathBuf>,
    /// Where the tables go [default: docs/results/<quick|full>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Test episodes per task drawn as overlays (retrieved and refined motion).
    #[arg(long, default_value_t = 2)]
    overlays: usize,
    /// List the jobs and exit.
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
    test: usize,
    resolution: u32,
    preset: String,
    steps: u64,
    vae_steps: u64,
    batch_size: usize,
    learning_rate: f64,
    seed: u64,
    jobs: usize,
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
        let quick = args.quick;
        let profile = if quick { "quick" } else { "full" };
        let tasks = list::<Task, _>(
            args.tasks.as_deref().unwrap_or(if quick { "RT,PB,RW" } else { "RT,PB,PC,PR,RW,OD" }),
            "tasks",
        )?;
        let mut methods = list::<Method, _>(&args.methods, "methods")?;
        methods.sort_by_key(|m| Method::ALL.iter().position(|a| a == m));
        methods.dedup();
        let tables: BTreeSet<Table> =
            list::<Table, _>(&args.tables, "tables")?.into_iter().collect();
        let sweeps = list::<Sweep, _>(
            args.sweeps.as_deref().unwrap_or(if quick { "n" } else { "n,k,lambda,theta-max" }),
            "sweeps",
        )?
        .into_iter()
        .collect();
        if ![64, 128, 256].contains(&args.resolution) {
            bail!("--resolution must be 64, 128 or 256, not {}", args.resolution);
        }
        if !["tiny", "small", "paper"].contains(&args.preset.as_str()) {
            bail!("--preset must be tiny, small or paper, not `{}`", args.preset);
        }
        let jobs = args
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from))
            .max(1);
        let settings = Settings {
            profile,
            tasks,
            methods,
            tables,
            sweeps,
            train: args.train.unwrap_or(if quick { 200 } else { 1000 }),
            test: args.test.unwrap_or(if quick { 50 } else { 100 }),
            resolution: args.resolution,
            preset: args.preset.clone(),
            steps: args.steps.unwrap_or(if quick { 1200 } else { 5000 }),
            vae_steps: args.vae_steps.unwrap_or(if quick { 600 } else { 2000 }),
            batch_size: args.batch_size.unwrap_or(if quick { 8 } else { 16 }),
            learning_rate: args.learning_rate.unwrap_or(if quick { 1e-3 } else { 1e-4 }),
            seed: args.seed,
            jobs,
            overlays: args.overlays,
            work: args.work.clone().unwrap_or_else(|| Path::new("targets/ablate").join(profile)),
            out: args.out.clone().unwrap_or_else(|| Path::new("docs/results").join(profile)),
        };
        if settings.train < 11 {
            bail!("--train {}: Table 2a needs at least 11 training episodes", settings.train);
        }
        if settings.test == 0 {
            bail!("--test must be at least 1");
        }
        Ok(settings)
    }

    fn data_dir(&self, task: Task, split: Split) -> PathBuf {
        self.work.join("data").join(task.code()).join(split.to_string())
    }

    fn model_dir(&self, task: Task, training: Training) -> PathBuf {
        self.work.join("models").join(task.code()).join(training.slug())
    }

    fn eval_path(&self, task: Task, spec: EvalSpec) -> PathBuf {
        self.work.join("evals").join(task.code()).join(format!("{}.json", spec.slug()))
    }

    fn reference_eval_path(&self, task: Task, kind: ReferenceKind) -> PathBuf {
        self.work.join("evals").join(task.code()).join(format!("{}.json", reference_slug(kind)))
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
    if args.dry_run {
        for job in &jobs {
            let done = if job.is_done() { " (done)" } else { "" };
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
        for &spec in &needs.evals {
            let report = EvalReport::load(&settings.eval_path(task, spec))?;
            results.reports.insert((task, spec.slug()), report);
        }
        for &kind in &needs.references {
            let report = EvalReport::load(&settings.reference_eval_path(task, kind))?;
            results.reports.insert((task, reference_slug(kind)), report);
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
        for (split, count, first_seed) in
            [(Split::Train, s.train, 0), (Split::Test, s.test, TEST_SEED)]
        {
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
    trainings.sort_by_key(|t| std::cmp::Reverse(t.method.uses_vae()));
    let mut jobs = Vec::new();
    let mut model_job = BTreeMap::new();
    for &training in &trainings {
        for &task in &s.tasks {
            let out = s.model_dir(task, training);
            let mut args: Vec<String> = vec![
                "train".into(),
                "--method".into(),
                training.method.name().into(),
                "--data".into(),
                s.data_dir(task, Split::Train).display().to_string(),
                "--preset".into(),
                s.preset.clone(),
                "--out".into(),
                out.display().to_string(),
                "--steps".into(),
                s.steps.to_string(),
                "--vae-steps".into(),
                s.vae_steps.to_string(),
                "--batch-size".into(),
                s.batch_size.to_string(),
                "--learning-rate".into(),
                s.learning_rate.to_string(),
                "--seed".into(),
                s.seed.to_string(),
            ];
            args.extend(training.variant.train_flags());
            args.push("--quiet".into());
            model_job.insert((task, training.slug()), jobs.len());
            let log = format!("train-{}", training.slug());
            jobs.push(read_cli_job(s, read_cli, task, log, args, out, Vec::new()));
        }
    }
    let mut evals = needs.evals.clone();
    evals.sort_by_key(|e| std::cmp::Reverse(e.steps));
    for &spec in &evals {
        for &task in &s.tasks {
            let out = s.eval_path(task, spec);
            let mut args: Vec<String> = vec![
                "eval".into(),
                "--model".into(),
                s.model_dir(task, spec.training).display().to_string(),
                "--data".into(),
                s.data_dir(task, Split::Test).display().to_string(),
                "--json".into(),
                out.display().to_string(),
            ];
            args.extend(spec.eval_flags());
            args.push("--quiet".into());
            let deps = vec![model_job[&(task, spec.training.slug())]];
            let log = format!("eval-{}", spec.slug());
            jobs.push(read_cli_job(s, read_cli, task, log, args, out, deps));
        }
    }
    // The reference planners answer from the training split itself: no model, no dependency.
    for &kind in &needs.references {
        for &task in &s.tasks {
            let out = s.reference_eval_path(task, kind);
            let args: Vec<String> = vec![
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
            let log = format!("eval-{}", reference_slug(kind));
            jobs.push(read_cli_job(s, read_cli, task, log, args, out, Vec::new()));
        }
    }
    for &method in &s.methods {
        let training = Training { method, variant: experiments::Variant::Default };
        for &task in &s.tasks {
            let Some(&dep) = model_job.get(&(task, training.slug())) else { continue };
            for episode in 0..s.overlays.min(s.test) {
                let out = overlay_path(&s.work, task, method, episode);
                let args = vec![
                    "infer".into(),
                    "--model".into(),
                    s.model_dir(task, training).display().to_string(),
                    "--dataset".into(),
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
                 (seeds from 0) and {} test episodes (seeds from {TEST_SEED}; seeds whose expert \
                 fails are skipped)",
                s.train,
                s.test,
                r = s.resolution
            ),
            format!(
                "training: preset {}, {} motion-VAE steps (READ, READ-L) then {} reverse-network \
                 steps at batch {}, learning rate {}, training seed {}; inference noise seed 0",
                s.preset, s.vae_steps, s.steps, s.batch_size, s.learning_rate, s.seed
            ),
            format!(
                "run: {minutes:.1} min wall time on {cpus} CPU(s) with {} worker process(es) of \
                 one thread each; {} job(s) ran, {} reused from an earlier run",
                s.jobs, summary.ran, summary.reused
            ),
        ],
    }
}

/// The tables, CSVs, the plot and the overlays, each written atomically.
fn write_results(s: &Settings, results: &Results, provenance: &Provenance) -> anyhow::Result<()> {
    let (md, csvs) = report::render(results, &s.tables, &s.methods, &s.sweeps, provenance);
    runner::write_atomic(&s.out.join("tables.md"), md.as_bytes())?;
    for (name, csv) in csvs {
        runner::write_atomic(&s.out.join(name), csv.as_bytes())?;
    }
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
