//! `read-cli eval`: plan every test episode, execute the plans in read-sim, report
//! (a front end to `read_eval`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use clap::builder::{PossibleValuesParser, TypedValueParser};
use indicatif::{ProgressBar, ProgressStyle};
use read_dataset::Dataset;
use read_eval::{EvalOptions, Evaluation, SceneCheck, TestSplit, evaluate, evaluate_diffusion};
use read_planner::{ReferenceKind, ReferencePlanner, RetrievalMode, TrainingSet};
use serde::Serialize;

use super::infer::{check_dataset_for, load_model};

/// `--scene-check`'s values: read-eval's names.
fn scene_check_parser() -> impl TypedValueParser<Value = SceneCheck> {
    PossibleValuesParser::new(SceneCheck::ALL.map(SceneCheck::name))
        .try_map(|name| name.parse::<SceneCheck>())
}

/// The reference planners, as clap values.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum ReferenceArg {
    /// The mean training motion, for every episode.
    Mean,
    /// A random training demonstration (seeded by `--reference-seed` and the image).
    Random,
    /// The demonstration of the nearest training image by L2 distance over the network input.
    Pixel,
}

impl From<ReferenceArg> for ReferenceKind {
    fn from(r: ReferenceArg) -> ReferenceKind {
        match r {
            ReferenceArg::Mean => ReferenceKind::Mean,
            ReferenceArg::Random => ReferenceKind::Random,
            ReferenceArg::Pixel => ReferenceKind::Pixel,
        }
    }
}

/// Evaluate a model, or a reference planner that learns nothing, on a test dataset of a
/// read-sim task.
///
/// Each episode's scene is re-created from the seed in the dataset's manifest (the task is
/// the manifest's), checked against the stored observation, planned from the stored
/// image, and the plan executed in read-sim. Prints the success rate with its 95 % Wilson
/// interval, the failure reasons, and the plan time per episode. Exits 0 whenever the
/// evaluation ran, whatever the success rate.
#[derive(clap::Args)]
pub struct Args {
    /// The model directory (written by `read-cli train`).
    #[arg(long, required_unless_present = "reference")]
    model: Option<PathBuf>,
    /// Evaluate a reference planner that learns nothing instead of a model, answering from
    /// the training demonstrations of `--database`.
    #[arg(long, value_enum, requires = "database", conflicts_with_all = ["model", "steps", "retrieve_from", "truth_neighbour", "solver", "start_time", "decoded_start"])]
    reference: Option<ReferenceArg>,
    /// The training dataset `--reference` answers from.
    #[arg(long, requires = "reference")]
    database: Option<PathBuf>,
    /// Seed of `--reference random`.
    #[arg(long, default_value_t = 0)]
    reference_seed: u64,
    /// The test dataset directory (a read-sim task, e.g. from `cargo xtask datasets`).
    #[arg(long)]
    data: PathBuf,
    /// N: reverse-network calls per plan, 0 to 10000 [default: the model's].
    #[arg(long = "inference-steps", short = 'n', alias = "steps",
          value_parser = crate::flags::inference_steps, allow_hyphen_values = true)]
    steps: Option<usize>,
    /// Retrieve from this dataset's demonstrations instead of the model's own database.
    #[arg(long)]
    retrieve_from: Option<PathBuf>,
    /// Start each plan from the RANK-th nearest database motion to the episode's expert
    /// motion (motion space) instead of image retrieval: the paper's Table 2a (ranks 1, 3,
    /// 10); rank 1 with `--inference-steps 0` is the "Cheat" upper bound of Table 2b.
    #[arg(long, value_name = "RANK")]
    truth_neighbour: Option<usize>,
    #[command(flatten)]
    start: crate::flags::ReverseStart,
    /// READ-O's reverse solver [default: the model's]; changing it does not change N. An
    /// error for READ and READ-L, whose loops are fixed by the method.
    #[arg(long, value_parser = crate::flags::solver())]
    solver: Option<read_planner::ReverseSolver>,
    /// Evaluate only the first this many episodes.
    #[arg(long)]
    limit: Option<usize>,
    /// Episodes planned per batch of network calls, 1 to 1024: faster than one at a time,
    /// and a batched plan can differ from a single one in the last bits, so a report is
    /// reproducible given its batch size (recorded in --json) [default: 1].
    #[arg(long, default_value_t = 1, value_parser = crate::flags::batch_size)]
    batch_size: usize,
    /// How the re-created scenes are checked against the dataset.
    #[arg(long, default_value = "render", value_parser = scene_check_parser())]
    scene_check: SceneCheck,
    /// Also write the report, with every episode's result, as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// No progress bar.
    #[arg(long, short = 'q')]
    quiet: bool,
}

/// The report `--json` writes: what was evaluated, then read-eval's evaluation.
#[derive(Debug, Serialize)]
struct Report {
    /// The model (none for a reference planner).
    model: Option<PathBuf>,
    /// `read`, `read-o`, `read-l`, or `reference-<kind>` for a reference planner.
    method: String,
    inference_steps: usize,
    /// READ-O's reverse solver, or the fixed one of READ and READ-L; none for a reference.
    solver: Option<read_planner::ReverseSolver>,
    /// The time the reverse process starts at (1 in the paper's Alg. 1); none for a
    /// reference.
    start_time: Option<f64>,
    /// Whether READ's first call read the VAE's decoding of the retrieved motion.
    decoded_start: bool,
    /// `image`, or `truth-neighbour-R` for the R-th motion-space neighbour of the truth;
    /// for a reference planner its kind (`mean`, `random`, `pixel`).
    retrieval: String,
    /// A reference planner's demonstrations (the training dataset).
    database: Option<PathBuf>,
    /// The seed of `--reference random`.
    reference_seed: Option<u64>,
    data: PathBuf,
    retrieve_from: Option<PathBuf>,
    scene_check: SceneCheck,
    /// Episodes planned per batch.
    batch_size: usize,
    #[serde(flatten)]
    evaluation: Evaluation,
}

/// Writes `bytes` atomically, only onto a regular file or a new path.
fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    read_fs::write_atomic(path, bytes).with_context(|| format!("cannot write {}", path.display()))
}

/// Runs the evaluation.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let dataset = Dataset::open(&args.data)
        .with_context(|| format!("cannot open dataset {}", args.data.display()))?;
    let split = TestSplit::new(&dataset, args.limit)?;
    if let Some(kind) = args.reference {
        return run_reference(&args, kind.into(), &dataset, &split);
    }
    let model = args.model.as_deref().context("give --model (or --reference)")?;
    let mut loaded = load_model(model, args.retrieve_from.as_deref(), args.steps, None)?;
    if let Some(solver) = args.solver {
        loaded.planner.set_solver(solver).context("--solver")?;
    }
    args.start.apply(&mut loaded.planner)?;
    let mode = match args.truth_neighbour {
        None => RetrievalMode::Image,
        Some(0) => bail!("--truth-neighbour counts from 1 (the nearest motion)"),
        Some(rank) => RetrievalMode::NearestToTruth { rank },
    };
    let planner = &loaded.planner;
    check_dataset_for(&loaded, &dataset, &args.data)?;
    if let Some(trained) = &loaded.input
        && trained.depth_range != dataset.depth_range()
    {
        crate::output::note!(
            "warning: the model was trained with depth range {:?}, {} uses {:?}",
            trained.depth_range,
            args.data.display(),
            dataset.depth_range()
        )?;
    }

    let bar = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(split.len() as u64) };
    bar.set_style(
        ProgressStyle::with_template("eval [{elapsed_precise}] {wide_bar} {pos}/{len} {msg}")
            .context("progress template")?,
    );
    let options = EvalOptions {
        scene_check: args.scene_check,
        batch_size: args.batch_size,
        ..EvalOptions::default()
    };
    let (mut done, mut successes) = (0, 0);
    let evaluation = evaluate_diffusion(planner, mode, &split, &options, &mut |result| {
        done += 1;
        successes += usize::from(result.success);
        bar.set_message(format!("{successes}/{done} succeeded"));
        bar.inc(1);
    })?;
    bar.finish_and_clear();

    let report = Report {
        model: args.model.clone(),
        method: planner.model().config.method.to_string(),
        inference_steps: planner.model().config.inference_steps,
        solver: Some(planner.model().config.solver),
        start_time: Some(planner.model().config.time_grid.start()),
        decoded_start: planner.model().config.decoded_start,
        retrieval: match mode {
            RetrievalMode::Image => "image".into(),
            RetrievalMode::NearestToTruth { rank } => format!("truth-neighbour-{rank}"),
        },
        database: None,
        reference_seed: None,
        data: args.data.clone(),
        retrieve_from: args.retrieve_from.clone(),
        scene_check: args.scene_check,
        batch_size: args.batch_size,
        evaluation,
    };
    finish(&args, &report)
}

/// Prints the report and writes its JSON.
fn finish(args: &Args, report: &Report) -> anyhow::Result<ExitCode> {
    crate::output::text(&summary(report))?;
    if let Some(path) = &args.json {
        let mut json = serde_json::to_vec_pretty(report)?;
        json.push(b'\n');
        write_atomic(path, &json)?;
        crate::output::note!("report: {}", path.display())?;
    }
    Ok(ExitCode::SUCCESS)
}

/// Evaluates a reference planner over `--database`'s demonstrations.
fn run_reference(
    args: &Args,
    kind: ReferenceKind,
    dataset: &Dataset,
    split: &TestSplit<'_>,
) -> anyhow::Result<ExitCode> {
    let database = args.database.as_deref().context("--reference needs --database DIR")?;
    let training = Dataset::open(database).with_context(|| {
        format!("--reference: cannot open the training dataset {}", database.display())
    })?;
    let set = TrainingSet::from_dataset(&training)
        .with_context(|| format!("--reference: {}", database.display()))?;
    let planner = ReferencePlanner::new(kind, &set, args.reference_seed)
        .with_context(|| format!("--reference {kind} over {}", database.display()))?;
    if planner.image_size() != split.image_size() || planner.horizon() != dataset.horizon() {
        bail!(
            "{}: {}x{} images and {}-pose motions, the reference's training set {} has {}x{} \
             and {}",
            args.data.display(),
            split.image_size()[0],
            split.image_size()[1],
            dataset.horizon(),
            database.display(),
            planner.image_size()[0],
            planner.image_size()[1],
            planner.horizon()
        );
    }
    if training.depth_range() != dataset.depth_range() {
        crate::output::note!(
            "warning: the training data has depth range {:?}, {} uses {:?}",
            training.depth_range(),
            args.data.display(),
            dataset.depth_range()
        )?;
    }
    let bar = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(split.len() as u64) };
    let options = EvalOptions {
        scene_check: args.scene_check,
        batch_size: args.batch_size,
        ..EvalOptions::default()
    };
    let evaluation = evaluate(&planner, split, &options, &mut |_| bar.inc(1))?;
    bar.finish_and_clear();
    let report = Report {
        model: None,
        method: format!("reference-{kind}"),
        inference_steps: 0,
        solver: None,
        start_time: None,
        decoded_start: false,
        retrieval: kind.to_string(),
        database: Some(database.to_path_buf()),
        reference_seed: (kind == ReferenceKind::Random).then_some(args.reference_seed),
        data: args.data.clone(),
        retrieve_from: None,
        scene_check: args.scene_check,
        batch_size: args.batch_size,
        evaluation,
    };
    finish(args, &report)
}

/// The human-readable report.
fn summary(r: &Report) -> String {
    let e = &r.evaluation;
    let what = match (&r.model, &r.database) {
        (Some(model), _) => model.display().to_string(),
        (None, Some(db)) => format!("reference over {}", db.display()),
        (None, None) => "-".into(),
    };
    let mut start = match r.start_time {
        Some(t) if t != 1.0 => format!(", start time {t}"),
        _ => String::new(),
    };
    if r.decoded_start {
        start.push_str(", decoded start");
    }
    let header = format!(
        "{} ({}, N = {}{start}, retrieval {}) on {} {} episodes of {}\n",
        what,
        r.method,
        r.inference_steps,
        r.retrieval,
        e.episodes,
        e.task,
        r.data.display()
    );
    header + &e.summary()
}
