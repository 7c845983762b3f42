//! Evaluating on a small reach_target split made by read-sim's expert: the expert's own
//! motions succeed, a training-free planner is evaluated through `&dyn Planner`, and a
//! split whose scenes do not match its seeds is refused.

use ndarray::{Array2, Array3};
use read_dataset::{
    Dataset, DatasetHeader, DatasetWriter, DepthRange, Episode, Split, WriterOptions,
};
use read_eval::{EvalError, EvalOptions, SceneCheck, TestSplit, evaluate, evaluate_with};
use read_motion::Motion;
use read_planner::{Observation, Plan, PlanTiming, Planner, PlannerError, Retrieved};
use read_sim::{ExpertConfig, RenderConfig, Scene, Task, demonstrate, render_scene};

const RESOLUTION: u32 = 32;

/// Writes the first `count` seeds from `first_seed` whose expert succeeds; with
/// `shift_seeds`, each episode records the next seed instead of its own.
fn write_split(dir: &std::path::Path, count: usize, shift_seeds: bool) {
    let render = RenderConfig::standard();
    let header = DatasetHeader {
        task: Task::RT.name().into(),
        split: Split::Test,
        camera: read_sim::front_camera(RESOLUTION).unwrap(),
        depth_range: DepthRange { near: 0.3, far: render.far_depth },
        horizon: read_motion::DEFAULT_HORIZON,
    };
    let options = WriterOptions::with_shard_bytes(&header, 64 << 20);
    let mut writer = DatasetWriter::create(dir, header, options).unwrap();
    let mut seed = 1000;
    while writer.len() < count {
        seed += 1;
        let scene = Scene::sample(Task::RT, seed, RESOLUTION).unwrap();
        let Ok(demo) = demonstrate(&scene, &ExpertConfig::standard()) else { continue };
        let obs = render_scene(&scene, &render);
        let (h, w) = (obs.height as usize, obs.width as usize);
        let rgb = Array3::from_shape_vec((h, w, 3), obs.rgb).unwrap();
        let depth = Array2::from_shape_vec((h, w), obs.depth).unwrap();
        let recorded = if shift_seeds { seed + 1 } else { seed };
        let episode = Episode::from_world_motion(
            &scene.camera,
            rgb,
            depth,
            &demo.motion,
            recorded,
            String::new(),
        )
        .unwrap();
        writer.push(&episode).unwrap();
    }
    writer.finish().unwrap();
}

/// Proposes the same motion whatever it sees: a planner that was never trained.
struct Constant(Motion);

impl Planner for Constant {
    fn plan_batch(&self, observations: &[Observation]) -> Result<Vec<Plan>, PlannerError> {
        let plan = Plan {
            motion: self.0.clone(),
            retrieved: Retrieved { index: 0, motion: self.0.clone(), score: 0.0 },
            timing: PlanTiming::default(),
        };
        Ok(vec![plan; observations.len()])
    }
}

fn expert_plan(expert: &Motion) -> Plan {
    Plan {
        motion: expert.clone(),
        retrieved: Retrieved { index: 7, motion: expert.clone(), score: 0.5 },
        timing: PlanTiming::default(),
    }
}

#[test]
fn the_experts_motions_succeed_and_a_motionless_planner_fails() {
    let dir = tempfile::tempdir().unwrap();
    write_split(dir.path(), 3, false);
    let dataset = Dataset::open(dir.path()).unwrap();
    let split = TestSplit::new(&dataset, None).unwrap();
    assert_eq!((split.len(), split.task()), (3, Task::RT));
    let options = EvalOptions::default();

    let mut seen = Vec::new();
    let expert =
        evaluate_with(&split, &options, &mut expert_plans, &mut |r| seen.push(r.episode)).unwrap();
    assert_eq!(seen, [0, 1, 2], "the progress callback sees every episode in order");
    assert_eq!(expert.successes, 3, "{}", expert.summary());
    assert!(expert.failures.is_empty());
    assert_eq!(expert.plan_distance.max, 0.0, "the plan is the expert motion");
    assert!(expert.results.iter().all(|r| r.retrieved_index == 7 && r.retrieved_score == 0.5));

    // Staying at the first pose of the first demonstration reaches no target.
    let first = dataset.episode(0).unwrap().camera_motion().unwrap();
    let still = Motion::new(vec![first.poses()[0]; first.len()]).unwrap();
    let planner: &dyn Planner = &Constant(still);
    let limited = TestSplit::new(&dataset, Some(2)).unwrap();
    let idle = evaluate(planner, &limited, &options, &mut |_| {}).unwrap();
    assert_eq!((idle.episodes, idle.successes), (2, 0), "{}", idle.summary());
    assert_eq!(idle.failures.values().sum::<usize>(), 2);
    assert!(idle.plan_distance.median > 0.0);
    assert!(idle.wilson95[0] < 1e-9 && idle.wilson95[1] > 0.0);
}

/// The expert's own motion for each episode of a batch.
fn expert_plans(_: &[Observation], experts: &[Motion]) -> Result<Vec<Plan>, PlannerError> {
    Ok(experts.iter().map(expert_plan).collect())
}

#[test]
fn batches_plan_in_split_order_and_a_planner_must_answer_each_observation() {
    let dir = tempfile::tempdir().unwrap();
    write_split(dir.path(), 3, false);
    let dataset = Dataset::open(dir.path()).unwrap();
    let split = TestSplit::new(&dataset, None).unwrap();
    let one =
        evaluate_with(&split, &EvalOptions::default(), &mut expert_plans, &mut |_| {}).unwrap();
    let mut batches = Vec::new();
    let options = EvalOptions { batch_size: 2, ..EvalOptions::default() };
    let mut plan = |o: &[Observation], e: &[Motion]| {
        batches.push(o.len());
        expert_plans(o, e)
    };
    let mut seen = Vec::new();
    let two = evaluate_with(&split, &options, &mut plan, &mut |r| seen.push(r.episode)).unwrap();
    assert_eq!(batches, [2, 1]);
    assert_eq!(seen, [0, 1, 2]);
    let outcomes = |e: &read_eval::Evaluation| -> Vec<(usize, bool, f64)> {
        e.results.iter().map(|r| (r.episode, r.success, r.plan_distance)).collect()
    };
    assert_eq!(
        outcomes(&one),
        outcomes(&two),
        "the same plans, batched or not, give the same results"
    );

    let zero = EvalOptions { batch_size: 0, ..EvalOptions::default() };
    let e = evaluate_with(&split, &zero, &mut expert_plans, &mut |_| {}).unwrap_err();
    assert!(matches!(e, EvalError::ZeroBatch), "{e}");
    let mut short = |o: &[Observation], e: &[Motion]| expert_plans(&o[1..], &e[1..]);
    let e = evaluate_with(&split, &options, &mut short, &mut |_| {}).unwrap_err();
    assert!(e.to_string().starts_with("episode 0 "), "the batch's first episode: {e}");
}

#[test]
fn scenes_that_do_not_match_their_seeds_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    write_split(dir.path(), 1, true);
    let dataset = Dataset::open(dir.path()).unwrap();
    let split = TestSplit::new(&dataset, None).unwrap();
    let plan = &mut expert_plans;
    let e = evaluate_with(&split, &EvalOptions::default(), plan, &mut |_| {}).unwrap_err();
    let EvalError::Episode { episode: 0, source, .. } = &e else { panic!("{e}") };
    assert!(matches!(**source, EvalError::SceneMismatch { .. }), "{e}");
    // Checking the camera alone accepts it.
    let camera_only = EvalOptions { scene_check: SceneCheck::Camera, ..EvalOptions::default() };
    assert!(evaluate_with(&split, &camera_only, plan, &mut |_| {}).is_ok());
    assert!(TestSplit::new(&dataset, Some(0)).is_err());
}
