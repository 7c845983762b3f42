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

/// How episodes are checked, planned and executed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalOptions {
    /// How each re-created scene is checked against the stored episode.
    pub scene_check: SceneCheck,
    /// How plans are executed.
    pub execute: ExecuteConfig,
    /// Episodes planned per batch of network calls, in split order. 1 (the default) plans
    /// one at a time; a larger batch is faster, and its plans can differ from single ones
    /// in the last bits (batched matrix products round differently), so an evaluation is
    /// reproducible given its batch size.
    pub batch_size: usize,
}

impl Default for EvalOptions {
    /// The rendered check, read-sim's standard execution, one episode at a time.
    fn default() -> Self {
        EvalOptions {
            scene_check: SceneCheck::Render,
            execute: ExecuteConfig::standard(),
            batch_size: 1,
        }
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
    evaluate_with(
        split,
        options,
        &mut |observations, _| planner.plan_batch(observations),
        on_episode,
    )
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
            &mut |observations, experts| planner.plan_with(observations, mode, experts),
            on_episode,
        ),
    }
}

/// A way of planning a batch: the episodes' observations and expert motions to one plan
/// each, in order.
pub type PlanBatch<'a> =
    dyn FnMut(&[Observation], &[Motion]) -> std::result::Result<Vec<Plan>, PlannerError> + 'a;

/// Evaluates any way of planning: `plan` maps a batch of episodes' observations and their
/// expert motions (for plans that start from the truth; a fair planner ignores them) to one
/// plan each, in order.
///
/// Episodes are planned in split order, [`EvalOptions::batch_size`] at a time (one by
/// default: a batched plan can differ from a single one in the last bits, and an
/// evaluation must not depend on a batch size it was not asked for); each plan is then
/// executed in its re-created scene.
pub fn evaluate_with(
    split: &TestSplit<'_>,
    options: &EvalOptions,
    plan: &mut PlanBatch<'_>,
    on_episode: &mut dyn FnMut(&EpisodeResult),
) -> Result<Evaluation> {
    if options.batch_size == 0 {
        return Err(EvalError::ZeroBatch);
    }
    let dataset = split.dataset;
    let at = |index: usize, seed: u64, step: Step| {
        move |e: EvalError| EvalError::Episode { episode: index, seed, step, source: Box::new(e) }
    };
    let mut results = Vec::with_capacity(split.count);
    let indices: Vec<usize> = (0..split.count).collect();
    for chunk in indices.chunks(options.batch_size) {
        let mut scenes = Vec::with_capacity(chunk.len());
        let mut observations = Vec::with_capacity(chunk.len());
        let mut experts = Vec::with_capacity(chunk.len());
        for &index in chunk {
            let episode = dataset.episode(index)?;
            let seed = episode.record.seed;
            let scene = Scene::sample(split.task, seed, split.resolution)
                .map_err(EvalError::from)
                .and_then(|scene| {
                    check_scene(&scene, dataset.camera(), &episode, options.scene_check)?;
                    Ok(scene)
                })
                .map_err(at(index, seed, Step::Scene))?;
            observations.push(Observation::from_episode(&episode)?);
            let flat: Vec<f32> = episode.motion.iter().copied().collect();
            experts.push(
                Motion::from_flat(&flat, episode.motion.nrows())
                    .map_err(|e| at(index, seed, Step::ExpertMotion)(e.into()))?,
            );
            scenes.push((index, seed, scene));
        }
        let (first, first_seed) = (scenes[0].0, scenes[0].1);
        let plans = plan(&observations, &experts)
            .map_err(|e| at(first, first_seed, Step::Planning)(e.into()))?;
        if plans.len() != scenes.len() {
            let e = PlannerError::InvalidData(format!(
                "the planner returned {} plans for {} observations",
                plans.len(),
                scenes.len()
            ));
            return Err(at(first, first_seed, Step::Planning)(e.into()));
        }
        for (((index, seed, scene), expert), plan) in scenes.into_iter().zip(&experts).zip(plans) {
            let started = Instant::now();
            let outcome = execute(&scene, &plan.motion, &options.execute)
                .map_err(|e| at(index, seed, Step::Executing)(e.into()))?;
            let execute_ms = started.elapsed().as_secs_f64() * 1e3;
            let distance = |m: &Motion| {
                motion_distance(m, expert, dataset.camera())
                    .map_err(|e| at(index, seed, Step::MotionDistance)(e.into()))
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
    }
    Ok(Evaluation::from_results(split.task.name(), results))
}
