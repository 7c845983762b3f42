//! `read-cli eval`: plan every test episode, execute the plans in read-sim, report.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use read_dataset::{Dataset, DepthRange, EpisodeView};
use read_motion::{Camera, Motion};
use read_planner::{
    Observation, Plan, Planner, ReferenceKind, ReferencePlanner, RetrievalMode, TrainingSet,
};
use read_sim::{
    ExecuteConfig, RenderConfig, Scene, SuccessRate, Task, Verdict, execute, render_scene,
};
use serde::Serialize;

use super::infer::{LoadedModel, check_size, load_model};
use super::train::{SolverArg, TrainingData};

/// How each test episode's scene, re-created from its seed, is checked against the dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SceneCheck {
    /// The camera, and the re-rendered RGB-D image against the stored one.
    Render,
    /// The camera only (for datasets rendered with other settings).
    Camera,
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
    #[arg(long, required_unless_present = "database")]
    model: Option<PathBuf>,
    /// Evaluate a reference planner that learns nothing instead of the model; its
    /// demonstrations are the model's training set (the `dir` of its `training_data.json`)
    /// or `--database`.
    #[arg(long, value_enum, conflicts_with_all = ["steps", "retrieve_from", "truth_neighbour", "solver"])]
    reference: Option<ReferenceArg>,
    /// The training dataset `--reference` answers from, without any model.
    #[arg(long, requires = "reference", conflicts_with = "model")]
    database: Option<PathBuf>,
    /// Seed of `--reference random`.
    #[arg(long, default_value_t = 0)]
    reference_seed: u64,
    /// The test dataset directory (a read-sim task, e.g. from `cargo xtask datasets`).
    #[arg(long)]
    data: PathBuf,
    /// N: reverse-network calls per plan [default: the model's].
    #[arg(long)]
    steps: Option<usize>,
    /// Retrieve from this dataset's demonstrations instead of the model's own database.
    #[arg(long)]
    retrieve_from: Option<PathBuf>,
    /// Start each plan from the RANK-th nearest database motion to the episode's expert
    /// motion (motion space) instead of image retrieval: the paper's Table 2a (ranks 1, 3,
    /// 10); rank 1 with `--steps 0` is the "Cheat" upper bound of Table 2b.
    #[arg(long, value_name = "RANK")]
    truth_neighbour: Option<usize>,
    /// READ-O's reverse solver [default: the model's]; changing it does not change N.
    #[arg(long, value_enum)]
    solver: Option<SolverArg>,
    /// Evaluate only the first this many episodes.
    #[arg(long)]
    limit: Option<usize>,
    /// How the re-created scenes are checked against the dataset.
    #[arg(long, value_enum, default_value = "render")]
    scene_check: SceneCheck,
    /// Also write the report, with every episode's result, as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// No progress bar.
    #[arg(long, short = 'q')]
    quiet: bool,
}

/// The median of `values` (mean of the two middle ones for an even count); 0 for none.
pub fn median(values: &[f64]) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    match sorted.len() {
        0 => 0.0,
        n if !n.is_multiple_of(2) => sorted[n / 2],
        n => 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]),
    }
}

/// The failure category of a verdict (`None` for a success).
fn failure_kind(verdict: &Verdict) -> Option<String> {
    match verdict {
        Verdict::Success { .. } => None,
        Verdict::Collision { part, obstacle, .. } => {
            Some(format!("collision ({part} with {obstacle})"))
        }
        Verdict::OutOfControl { .. } => Some("out of control".into()),
        Verdict::ConditionNotMet => Some("condition not met".into()),
    }
}

/// One episode's result.
#[derive(Debug, Serialize)]
struct EpisodeResult {
    episode: usize,
    seed: u64,
    success: bool,
    reason: String,
    verdict: Verdict,
    invalid_poses: usize,
    retrieved_index: usize,
    retrieved_score: f32,
    /// Motion distance (read_motion::distance) from the plan to the expert motion.
    plan_distance: f64,
    /// The same for the retrieved motion the plan started from.
    retrieved_distance: f64,
    plan_ms: f64,
    execute_ms: f64,
}

/// Median, mean and maximum of a set of values (durations, distances).
#[derive(Debug, Serialize)]
struct Summary {
    median: f64,
    mean: f64,
    max: f64,
}

impl Summary {
    fn of(values: &[f64]) -> Summary {
        Summary {
            median: median(values),
            mean: values.iter().sum::<f64>() / values.len().max(1) as f64,
            max: values.iter().copied().fold(0.0, f64::max),
        }
    }
}

/// The report `--json` writes.
#[derive(Debug, Serialize)]
struct Report {
    /// The model (absent for a reference planner given `--database`).
    model: Option<PathBuf>,
    /// `read`, `read-o`, `read-l`, or `reference-<kind>` for a reference planner.
    method: String,
    inference_steps: usize,
    /// READ-O's reverse solver, or the fixed one of READ and READ-L; none for a reference.
    solver: Option<read_planner::ReverseSolver>,
    /// `image`, or `truth-neighbour-R` for the R-th motion-space neighbour of the truth;
    /// for a reference planner its kind (`mean`, `random`, `pixel`).
    retrieval: String,
    /// A reference planner's demonstrations (the training dataset).
    database: Option<PathBuf>,
    /// The seed of `--reference random`.
    reference_seed: Option<u64>,
    data: PathBuf,
    task: String,
    retrieve_from: Option<PathBuf>,
    scene_check: SceneCheck,
    episodes: usize,
    successes: usize,
    success_rate: f64,
    wilson95: [f64; 2],
    failures: BTreeMap<String, usize>,
    plan_time_ms: Summary,
    /// Motion distance from the plans to the expert motions.
    plan_distance: Summary,
    /// Motion distance from the retrieved motions to the expert motions.
    retrieved_distance: Summary,
    execute_time_ms: Summary,
    results: Vec<EpisodeResult>,
}

/// Whether two cameras agree to rounding (the manifest stores a camera through JSON).
fn same_camera(a: &Camera, b: &Camera) -> bool {
    let (ka, kb) = (a.intrinsics, b.intrinsics);
    let close = |x: f64, y: f64| (x - y).abs() <= 1e-9 * (1.0 + x.abs().max(y.abs()));
    ka.width == kb.width
        && ka.height == kb.height
        && [(ka.fx, kb.fx), (ka.fy, kb.fy), (ka.cx, kb.cx), (ka.cy, kb.cy)]
            .iter()
            .all(|&(x, y)| close(x, y))
        && a.world_from_camera
            .to_homogeneous()
            .iter()
            .zip(b.world_from_camera.to_homogeneous().iter())
            .all(|(&x, &y)| close(x, y))
}

/// Checks the re-created scene against the stored episode.
fn check_scene(
    scene: &Scene,
    dataset_camera: &Camera,
    episode: &EpisodeView<'_>,
    check: SceneCheck,
) -> anyhow::Result<()> {
    let at = format!("episode {} (seed {})", episode.index, episode.record.seed);
    if !same_camera(&scene.camera, dataset_camera) {
        bail!("{at}: the dataset's camera is not read-sim's front camera at this resolution");
    }
    if check == SceneCheck::Camera {
        return Ok(());
    }
    let rendered = render_scene(scene, &RenderConfig::standard());
    let rgb_diff = rendered
        .rgb
        .iter()
        .zip(episode.rgb.iter())
        .map(|(&a, &b)| a.abs_diff(b))
        .max()
        .unwrap_or(0);
    let depth_diff = rendered
        .depth
        .iter()
        .zip(episode.depth.iter())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    // Rendering is deterministic; the slack only absorbs last-bit differences in shading.
    if rgb_diff > 1 || depth_diff > 1e-4 {
        bail!(
            "{at}: the scene re-created from the seed does not look like the stored image \
             (colour differs by up to {rgb_diff}/255, depth by up to {depth_diff:.4} m): the \
             dataset was not made by this read-sim from these seeds (--scene-check camera \
             skips this test)"
        );
    }
    Ok(())
}

/// Writes `bytes` to a temporary name beside `path` and renames it into place.
fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    std::fs::write(&tmp, bytes).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), path.display()))
}

/// What is evaluated.
enum Evaluated {
    Model(LoadedModel),
    Reference { planner: ReferencePlanner, database: PathBuf, depth_range: DepthRange },
}

impl Evaluated {
    /// The model, or a reference planner over `--database` or the model's training set.
    fn load(args: &Args) -> anyhow::Result<Evaluated> {
        let Some(kind) = args.reference.map(ReferenceKind::from) else {
            let model = args.model.as_deref().context("give --model (or --reference)")?;
            let mut loaded = load_model(model, args.retrieve_from.as_deref(), args.steps)?;
            if let Some(solver) = args.solver {
                loaded.planner.set_solver(solver.into());
            }
            return Ok(Evaluated::Model(loaded));
        };
        let database = match (&args.database, &args.model) {
            (Some(dir), _) => dir.clone(),
            (None, Some(model)) => {
                TrainingData::load(model)?
                    .with_context(|| {
                        format!(
                            "--reference: the model {} has no training_data.json naming its \
                             training set; give --database DIR",
                            model.display()
                        )
                    })?
                    .dir
            }
            (None, None) => bail!("--reference needs --model or --database"),
        };
        let dataset = Dataset::open(&database).with_context(|| {
            format!("--reference: cannot open the training dataset {}", database.display())
        })?;
        let set = TrainingSet::from_dataset(&dataset)
            .with_context(|| format!("--reference: {}", database.display()))?;
        let planner = ReferencePlanner::new(kind, &set, args.reference_seed)
            .with_context(|| format!("--reference {kind} over {}", database.display()))?;
        Ok(Evaluated::Reference { planner, database, depth_range: dataset.depth_range() })
    }

    fn plan(
        &self,
        observation: &Observation,
        mode: RetrievalMode,
        truth: &[Motion],
    ) -> anyhow::Result<Plan> {
        match self {
            Evaluated::Model(loaded) => loaded
                .planner
                .plan_with(std::slice::from_ref(observation), mode, truth)?
                .pop()
                .context("the planner returned no plan"),
            Evaluated::Reference { planner, .. } => Ok(planner.plan(observation)?),
        }
    }
}

/// Runs the evaluation.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let dataset = Dataset::open(&args.data)
        .with_context(|| format!("cannot open dataset {}", args.data.display()))?;
    let manifest = dataset.manifest();
    let task: Task = manifest.task.parse().with_context(|| {
        format!("{}: task `{}` is not a read-sim task", args.data.display(), manifest.task)
    })?;
    let size = dataset.image_size();
    if size.width != size.height {
        bail!(
            "{}: read-sim renders square images, this dataset's are {}x{}",
            args.data.display(),
            size.width,
            size.height
        );
    }
    let resolution = u32::try_from(size.width).context("image width")?;
    let evaluated = Evaluated::load(&args)?;
    let mode = match args.truth_neighbour {
        None => RetrievalMode::Image,
        Some(0) => bail!("--truth-neighbour counts from 1 (the nearest motion)"),
        Some(rank) => RetrievalMode::NearestToTruth { rank },
    };
    let trained_depth = match &evaluated {
        Evaluated::Model(loaded) => {
            let model = loaded.planner.model();
            check_size(model, [size.height, size.width], &args.data.display().to_string())?;
            loaded.training_data.as_ref().map(|t| t.depth_range)
        }
        Evaluated::Reference { planner, database, depth_range } => {
            if planner.image_size() != [size.height, size.width]
                || planner.horizon() != dataset.horizon()
            {
                bail!(
                    "{}: {}x{} images and {}-pose motions, the reference's training set {} has \
                     {}x{} and {}",
                    args.data.display(),
                    size.height,
                    size.width,
                    dataset.horizon(),
                    database.display(),
                    planner.image_size()[0],
                    planner.image_size()[1],
                    planner.horizon()
                );
            }
            Some(*depth_range)
        }
    };
    if let Some(trained) = trained_depth
        && trained != dataset.depth_range()
    {
        eprintln!(
            "warning: the training data has depth range {trained:?}, {} uses {:?}",
            args.data.display(),
            dataset.depth_range()
        );
    }
    let count = args.limit.map_or(dataset.len(), |l| l.min(dataset.len()));
    if count == 0 {
        bail!("{}: no episodes to evaluate", args.data.display());
    }
    let execute_config = ExecuteConfig::standard();

    let bar = if args.quiet { ProgressBar::hidden() } else { ProgressBar::new(count as u64) };
    bar.set_style(
        ProgressStyle::with_template("eval [{elapsed_precise}] {wide_bar} {pos}/{len} {msg}")
            .context("progress template")?,
    );
    let mut results = Vec::with_capacity(count);
    let mut successes = 0;
    for index in 0..count {
        let episode = dataset.episode(index)?;
        let seed = episode.record.seed;
        let scene = Scene::sample(task, seed, resolution)?;
        check_scene(&scene, dataset.camera(), &episode, args.scene_check)?;
        let observation = Observation::from_episode(&episode)?;
        let flat: Vec<f32> = episode.motion.iter().copied().collect();
        let expert = Motion::from_flat(&flat, episode.motion.nrows())
            .with_context(|| format!("episode {index} (seed {seed}): its expert motion"))?;
        let truth = match mode {
            RetrievalMode::Image => Vec::new(),
            RetrievalMode::NearestToTruth { .. } => vec![expert.clone()],
        };
        let plan = evaluated
            .plan(&observation, mode, &truth)
            .with_context(|| format!("planning episode {index} (seed {seed})"))?;
        let started = Instant::now();
        let outcome = execute(&scene, &plan.motion, &execute_config)
            .with_context(|| format!("executing episode {index} (seed {seed})"))?;
        let execute_ms = started.elapsed().as_secs_f64() * 1e3;
        let distance = |m: &Motion| {
            read_motion::distance::motion_distance(m, &expert, dataset.camera())
                .with_context(|| format!("episode {index} (seed {seed}): motion distance"))
        };
        let (plan_distance, retrieved_distance) =
            (distance(&plan.motion)?, distance(&plan.retrieved.motion)?);
        successes += usize::from(outcome.is_success());
        results.push(EpisodeResult {
            episode: index,
            seed,
            success: outcome.is_success(),
            reason: outcome.reason(),
            verdict: outcome.verdict.clone(),
            invalid_poses: outcome.invalid_poses,
            retrieved_index: plan.retrieved.index,
            retrieved_score: plan.retrieved.score,
            plan_distance,
            retrieved_distance,
            plan_ms: plan.timing.total().as_secs_f64() * 1e3,
            execute_ms,
        });
        bar.set_message(format!("{successes}/{} succeeded", index + 1));
        bar.inc(1);
    }
    bar.finish_and_clear();

    let mut failures = BTreeMap::new();
    for r in &results {
        if let Some(kind) = failure_kind(&r.verdict) {
            *failures.entry(kind).or_insert(0) += 1;
        }
    }
    let plan_times: Vec<f64> = results.iter().map(|r| r.plan_ms).collect();
    let execute_times: Vec<f64> = results.iter().map(|r| r.execute_ms).collect();
    let plan_distances: Vec<f64> = results.iter().map(|r| r.plan_distance).collect();
    let retrieved_distances: Vec<f64> = results.iter().map(|r| r.retrieved_distance).collect();
    let (method, inference_steps, solver, retrieval, database) = match &evaluated {
        Evaluated::Model(loaded) => {
            let config = &loaded.planner.model().config;
            let retrieval = match mode {
                RetrievalMode::Image => "image".into(),
                RetrievalMode::NearestToTruth { rank } => format!("truth-neighbour-{rank}"),
            };
            (config.method.to_string(), config.inference_steps, Some(config.solver), retrieval, None)
        }
        Evaluated::Reference { planner, database, .. } => {
            let kind = planner.kind();
            (kind.method_name(), 0, None, kind.name().to_string(), Some(database.clone()))
        }
    };
    let reference_seed =
        matches!(args.reference, Some(ReferenceArg::Random)).then_some(args.reference_seed);
    let report = Report {
        model: args.model.clone(),
        method,
        inference_steps,
        solver,
        retrieval,
        database,
        reference_seed,
        data: args.data.clone(),
        task: task.name().into(),
        retrieve_from: args.retrieve_from.clone(),
        scene_check: args.scene_check,
        episodes: count,
        successes,
        success_rate: successes as f64 / count as f64,
        wilson95: SuccessRate { successes, trials: count }.wilson95(),
        failures,
        plan_time_ms: Summary::of(&plan_times),
        plan_distance: Summary::of(&plan_distances),
        retrieved_distance: Summary::of(&retrieved_distances),
        execute_time_ms: Summary::of(&execute_times),
        results,
    };
    print!("{}", summary(&report));
    std::io::stdout().flush().context("cannot write to stdout")?;
    if let Some(path) = &args.json {
        let mut json = serde_json::to_vec_pretty(&report)?;
        json.push(b'\n');
        write_atomic(path, &json)?;
        eprintln!("report: {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// The human-readable report.
fn summary(r: &Report) -> String {
    let planner = match (&r.model, &r.database) {
        (_, Some(database)) => format!("training set {}", database.display()),
        (Some(model), None) => model.display().to_string(),
        (None, None) => String::new(),
    };
    let mut out = format!(
        "{planner} ({}, N = {}, retrieval {}) on {} {} episodes of {}\n",
        r.method,
        r.inference_steps,
        r.retrieval,
        r.episodes,
        r.task,
        r.data.display()
    );
    out += &format!(
        "success    {}/{} = {:.1}%  (95% Wilson interval {:.1}% .. {:.1}%)\n",
        r.successes,
        r.episodes,
        100.0 * r.success_rate,
        100.0 * r.wilson95[0],
        100.0 * r.wilson95[1]
    );
    for (kind, n) in &r.failures {
        out += &format!("failure    {n:>4}  {kind}\n");
    }
    out += &format!(
        "plan time  median {:.1} ms, mean {:.1} ms, max {:.1} ms per episode\n",
        r.plan_time_ms.median, r.plan_time_ms.mean, r.plan_time_ms.max
    );
    out +=
        &format!("execution  median {:.1} ms per episode (simulation)\n", r.execute_time_ms.median);
    out += &format!(
        "distance   median {:.3} from the plan to the expert motion, {:.3} from the retrieved one\n",
        r.plan_distance.median, r.retrieved_distance.median
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
        assert_eq!(median(&[]), 0.0);
    }

    #[test]
    fn failures_are_grouped_by_kind() {
        assert_eq!(failure_kind(&Verdict::Success { pose: None }), None);
        let collision =
            Verdict::Collision { pose: 3, part: "hand".into(), obstacle: "wall".into() };
        assert_eq!(failure_kind(&collision).unwrap(), "collision (hand with wall)");
        assert_eq!(failure_kind(&Verdict::OutOfControl { invalid: 11 }).unwrap(), "out of control");
    }

    #[test]
    fn cameras_compare_to_rounding() {
        let a = read_sim::front_camera(32).unwrap();
        let mut b = a;
        assert!(same_camera(&a, &b));
        b.intrinsics.fx += 1e-12;
        assert!(same_camera(&a, &b));
        b.intrinsics.fx += 1e-3;
        assert!(!same_camera(&a, &b));
        assert!(!same_camera(&a, &read_sim::front_camera(64).unwrap()));
    }
}
