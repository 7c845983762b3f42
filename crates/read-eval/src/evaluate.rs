//! Planning every episode of a test split and executing the plans in read-sim.

use std::time::Instant;

use read_dataset::Dataset;
use read_motion::Motion;
use read_motion::distance::motion_distance;
use read_planner::{DiffusionPlanner, Observation, Plan, Planner, PlannerError, RetrievalMode};
use read_sim::{ExecuteConfig, Scene, Task, execute};

use crate::error::{EvalError, Result, Step};
use crate::report::{EpisodeResult, Evaluation};
use crate::scene::{SceneCheck, check_scene};

/// The first episodes of a dataset of a read-sim task, each of whose scenes read-sim can
/// re-create from the episode's seed.
#[derive(Debug, Clone, Copy)]
pub struct TestSplit<'a> {
    dataset: &'a Dataset,
    task: Task,
    resolution: u32,
    count: usize,
}

impl<'a> TestSplit<'a> {
    /// The first `limit` episodes of `dataset` (all of them for `None`). Fails unless the
    /// manifest's task is a read-sim task, the images are square (what read-sim renders)
    /// and there is at least one episode.
    pub fn new(dataset: &'a Dataset, limit: Option<usize>) -> Result<Self> {
        let dir = dataset.dir().to_path_buf();
        let name = &dataset.manifest().task;
        let task: Task = name.parse().map_err(|source| EvalError::NotASimTask {
            dir: dir.clone(),
            task: name.clone(),
            source,
        })?;
        let size = dataset.image_size();
        let resolution = u32::try_from(size.width).ok().filter(|_| size.width == size.height);
        let Some(resolution) = resolution else {
            return Err(EvalError::NotSquare { dir, width: size.width, height: size.height });
        };
        let count = limit.map_or(dataset.len(), |l| l.min(dataset.len()));
        if count == 0 {
            return Err(EvalError::NoEpisodes { dir });
        }
        Ok(TestSplit { dataset, task, resolution, count })
    }

    /// The dataset.
    pub fn dataset(&self) -> &'a Dataset {
        self.dataset
    }

    /// The task.
    pub fn task(&self) -> Task {
        self.task
    }

    /// Episodes evaluated.
    pub fn len(&self) -> usize {
        self.count
    }

    /// Never true: a split has at least one episode.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// `[H, W]` of the images.
    pub fn image_size(&self) -> [usize; 2] {
        let size = self.dataset.image_size();
        [size.height, size.width]
    }
}

/// How episodes are checked and executed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalOptions {
    /// How each re-created scene is checked against the stored episode.
    pub scene_check: SceneCheck,
    /// How plans are executed.
    pub execute: ExecuteConfig,
}

impl Default for EvalOptions {
    /// The rendered check and read-sim's standard execution.
    fn default() -> Self {
        EvalOptions { scene_check: SceneCheck::Render, execute: ExecuteConfig::standard() }
    }
}

/// Evaluates `planner` on `split`: every episode planned from its stored image.
/// `on_episode` sees each result as it is made (for progress).
pub fn evaluate(
    planner: &dyn Planner,
    split: &TestSplit<'_>,
    options: &EvalOptions,
    on_episode: &mut dyn FnMut(&EpisodeResult),
) -> Result<Evaluation> {
    evaluate_with(split, options, &mut |observation, _| planner.plan(observation), on_episode)
}

/// Evaluates a diffusion planner whose plans start from the motion `mode` selects: image
/// retrieval (the same as [`evaluate`]), or the `rank`-th nearest database motion to each
/// episode's expert motion (the paper's Table 2a; rank 1 with N = 0 is Table 2b's "Cheat").
pub fn evaluate_diffusion(
    planner: &DiffusionPlanner,
    mode: RetrievalMode,
    split: &TestSplit<'_>,
    options: &EvalOptions,
    on_episode: &mut dyn FnMut(&EpisodeResult),
) -> Result<Evaluation> {
    match mode {
        RetrievalMode::Image => evaluate(planner, split, options, on_episode),
        RetrievalMode::NearestToTruth { rank: 0 } => Err(EvalError::ZeroRank),
        RetrievalMode::NearestToTruth { .. } => evaluate_with(
            split,
            options,
            &mut |observation, expert| {
                let mut plans = planner.plan_with(
                    std::slice::from_ref(observation),
                    mode,
                    std::slice::from_ref(expert),
                )?;
                plans
                    .pop()
                    .ok_or_else(|| PlannerError::InvalidData("the planner returned no plan".into()))
            },
            on_episode,
        ),
    }
}

/// Evaluates any way of planning: `plan` maps an episode's observation and its expert
/// motion (for plans that start from the truth; a fair planner ignores it) to a plan.
///
/// Episodes are planned one at a time, in split order: a batched plan can differ from a
/// single one in the last bits (batched matrix products round differently), and an
/// evaluation must not depend on a batch size.
pub fn evaluate_with(
    split: &TestSplit<'_>,
    options: &EvalOptions,
    plan: &mut dyn FnMut(&Observation, &Motion) -> std::result::Result<Plan, PlannerError>,
    on_episode: &mut dyn FnMut(&EpisodeResult),
) -> Result<Evaluation> {
    let dataset = split.dataset;
    let mut results = Vec::with_capacity(split.count);
    for index in 0..split.count {
        let episode = dataset.episode(index)?;
        let seed = episode.record.seed;
        let at = |step: Step| {
            move |e: EvalError| EvalError::Episode {
                episode: index,
                seed,
                step,
                source: Box::new(e),
            }
        };
        let scene = Scene::sample(split.task, seed, split.resolution)
            .map_err(EvalError::from)
            .and_then(|scene| {
                check_scene(&scene, dataset.camera(), &episode, options.scene_check)?;
                Ok(scene)
            })
            .map_err(at(Step::Scene))?;
        let observation = Observation::from_episode(&episode)?;
        let flat: Vec<f32> = episode.motion.iter().copied().collect();
        let expert = Motion::from_flat(&flat, episode.motion.nrows())
            .map_err(|e| at(Step::ExpertMotion)(e.into()))?;
        let plan = plan(&observation, &expert).map_err(|e| at(Step::Planning)(e.into()))?;
        let started = Instant::now();
        let outcome = execute(&scene, &plan.motion, &options.execute)
            .map_err(|e| at(Step::Executing)(e.into()))?;
        let execute_ms = started.elapsed().as_secs_f64() * 1e3;
        let distance = |m: &Motion| {
            motion_distance(m, &expert, dataset.camera())
                .map_err(|e| at(Step::MotionDistance)(e.into()))
        };
        let result = EpisodeResult {
            episode: index,
            seed,
            success: outcome.is_success(),
            reason: outcome.reason(),
            verdict: outcome.verdict.clone(),
            invalid_poses: outcome.invalid_poses,
            retrieved_index: plan.retrieved.index,
            retrieved_score: plan.retrieved.score,
            plan_distance: distance(&plan.motion)?,
            retrieved_distance: distance(&plan.retrieved.motion)?,
            plan_ms: plan.timing.total().as_secs_f64() * 1e3,
            network_calls: plan.timing.network_calls,
            execute_ms,
        };
        on_episode(&result);
        results.push(result);
    }
    Ok(Evaluation::from_results(split.task.name(), results))
}
