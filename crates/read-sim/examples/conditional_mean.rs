//! What a planner trained with a mean squared error can reach on read-sim, without any
//! network: the expert's own motions of one scene, averaged.
//!
//! The scripted expert varies each demonstration at random (approach height, yaw, timing of
//! every segment, homotopy). A network that regresses the motion with a squared error
//! learns, at best, the mean of that variation given what it sees; a retrieved
//! demonstration is one real sample of it. For each scene this draws `K` successful
//! expert motions (the expert's own random stream, so the first is the dataset's
//! demonstration whenever the expert's first attempt succeeded) and executes:
//! - another demonstration of the same scene (a perfect retrieval);
//! - the pose-wise mean of the other `K - 1` in the network's representation (camera-frame
//!   `u, v, z`, 6D rotation, grip), what an ideal squared-error regressor would output if
//!   the image told it the scene exactly and nothing of the expert's random choices;
//! - the same mean over the others that share the first one's homotopy (tasks with
//!   several), as a start that has fixed the homotopy would condition it.
//!
//! It prints, per task, the success rates, the median motion distance (position part:
//! the L2 norm over every pose's camera-frame xyz, metres) to the first demonstration,
//! and how much higher the mean's lowest pose is than the demonstration's.
//!
//! `cargo run --release --example conditional_mean -- [SCENES] [K] [FIRST_SEED] [TASKS]`,
//! defaults 50 scenes, K = 16, the benchmark's validation seeds (2 000 000 000 on), the
//! six tasks. A scene where fewer than K of 4K proposals succeed is left out (the count
//! is printed).

use rayon::prelude::*;
use read_motion::distance::motion_features;
use read_motion::{Camera, Motion, WorldPose};
use read_sim::execute::{ExecuteConfig, execute, execute_world};
use read_sim::expert::{ExpertConfig, expert_rng, propose};
use read_sim::scene::Scene;
use read_sim::task::Task;

/// What one scene gave.
struct SceneResult {
    other_success: bool,
    /// Position part and whole motion distance to the first demonstration.
    other_distance: [f64; 2],
    mean_success: bool,
    mean_distance: [f64; 2],
    /// Lowest world height of the mean minus the first demonstration's, metres.
    mean_lowest_rise: f64,
    /// `None` where the task has one homotopy or no other sample shares the first's.
    variant_mean_success: Option<bool>,
}

/// The position part of the motion distance, and the whole of it (with `0.1 x` the 6D
/// rotations): L2 over the first `3 S` of `read_motion::distance::motion_features`, and over
/// all of them.
fn distances(a: &Motion, b: &Motion, camera: &Camera) -> [f64; 2] {
    let (fa, fb) = (motion_features(a, camera), motion_features(b, camera));
    let squares: Vec<f64> = fa.iter().zip(&fb).map(|(x, y)| f64::from(x - y).powi(2)).collect();
    let position = 3 * a.len();
    [squares[..position].iter().sum::<f64>().sqrt(), squares.iter().sum::<f64>().sqrt()]
}

/// The pose-wise mean of camera-frame motions, value by value.
fn mean_motion(motions: &[&Motion]) -> Option<Motion> {
    let flats: Vec<Vec<f32>> = motions.iter().map(|m| m.to_flat()).collect();
    let n = flats.len() as f64;
    let mean: Vec<f32> = (0..flats[0].len())
        .map(|i| (flats.iter().map(|f| f64::from(f[i])).sum::<f64>() / n) as f32)
        .collect();
    Motion::from_flat(&mean, motions[0].len()).ok()
}

fn lowest(motion: &Motion, camera: &Camera) -> f64 {
    motion
        .poses()
        .iter()
        .filter_map(|p| camera.world_from_pose(p).ok())
        .map(|w: WorldPose| w.position.z)
        .fold(f64::INFINITY, f64::min)
}

fn succeeds(scene: &Scene, motion: Option<&Motion>, cfg: &ExecuteConfig) -> bool {
    motion.is_some_and(|m| execute(scene, m, cfg).is_ok_and(|o| o.is_success()))
}

fn one_scene(task: Task, seed: u64, samples: usize) -> Option<SceneResult> {
    let cfg = ExpertConfig::standard();
    let scene = Scene::sample(task, seed, 64).ok()?;
    let mut rng = expert_rng(&scene);
    let mut demos: Vec<(Motion, &'static str)> = Vec::new();
    for _ in 0..4 * samples {
        if demos.len() == samples {
            break;
        }
        let Ok((poses, variant)) = propose(&scene, &mut rng, cfg.horizon) else { continue };
        if !execute_world(&scene, &poses, &cfg.execute).is_ok_and(|o| o.is_success()) {
            continue;
        }
        let motion = read_motion::WorldMotion::new(poses).to_camera(&scene.camera).ok()?;
        demos.push((motion, variant));
    }
    if demos.len() < samples {
        return None;
    }
    let camera = &scene.camera;
    let (first, first_variant) = (&demos[0].0, demos[0].1);
    let others: Vec<&Motion> = demos[1..].iter().map(|(m, _)| m).collect();
    let mean = mean_motion(&others);
    let same_variant: Vec<&Motion> =
        demos[1..].iter().filter(|(_, v)| *v == first_variant).map(|(m, _)| m).collect();
    let variant_mean_success = (!first_variant.is_empty() && !same_variant.is_empty())
        .then(|| succeeds(&scene, mean_motion(&same_variant).as_ref(), &cfg.execute));
    Some(SceneResult {
        other_success: succeeds(&scene, Some(others[0]), &cfg.execute),
        other_distance: distances(others[0], first, camera),
        mean_success: succeeds(&scene, mean.as_ref(), &cfg.execute),
        mean_distance: mean.as_ref().map_or([f64::NAN; 2], |m| distances(m, first, camera)),
        mean_lowest_rise: mean
            .as_ref()
            .map_or(f64::NAN, |m| lowest(m, camera) - lowest(first, camera)),
        variant_mean_success,
    })
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) }
}

fn parse_or<T: std::str::FromStr>(
    arg: Option<&String>,
    default: T,
    what: &str,
) -> Result<T, String> {
    arg.map_or(Ok(default), |a| a.parse().map_err(|_| format!("{what}: cannot read `{a}`")))
}

fn run(args: &[String]) -> Result<(), String> {
    let scenes: u64 = parse_or(args.first(), 50, "SCENES")?;
    let samples: usize = parse_or(args.get(1), 16, "K")?;
    if samples < 2 {
        return Err("K must be at least 2: one demonstration and the others' mean".into());
    }
    let first_seed: u64 = parse_or(args.get(2), 2_000_000_000, "FIRST_SEED")?;
    let tasks: Vec<Task> = args
        .get(3)
        .map_or("RT,PB,PC,PR,RW,OD", String::as_str)
        .split(',')
        .map(|t| t.parse().map_err(|e| format!("{e}")))
        .collect::<Result<_, String>>()?;
    println!(
        "| task | scenes | another demonstration: success / median distance (position, whole) | mean of {} others: success / median distance (position, whole) / lowest pose higher by (median) | mean of the others in the first's homotopy: success |",
        samples - 1
    );
    println!("|---|---|---|---|---|");
    for task in tasks {
        let results: Vec<SceneResult> = (first_seed..first_seed + scenes)
            .into_par_iter()
            .filter_map(|seed| one_scene(task, seed, samples))
            .collect();
        let n = results.len();
        let pct =
            |k: usize, of: usize| if of == 0 { f64::NAN } else { 100.0 * k as f64 / of as f64 };
        let count = |f: fn(&SceneResult) -> bool| results.iter().filter(|r| f(r)).count();
        let variant: Vec<bool> = results.iter().filter_map(|r| r.variant_mean_success).collect();
        let variant_cell = if variant.is_empty() {
            "-".to_owned()
        } else {
            format!(
                "{:.0} % of {}",
                pct(variant.iter().filter(|&&b| b).count(), variant.len()),
                variant.len()
            )
        };
        println!(
            "| {task} | {n} | {:.0} % / {:.3}, {:.3} | {:.0} % / {:.3}, {:.3} / {:.1} mm | {variant_cell} |",
            pct(count(|r| r.other_success), n),
            median(results.iter().map(|r| r.other_distance[0]).collect()),
            median(results.iter().map(|r| r.other_distance[1]).collect()),
            pct(count(|r| r.mean_success), n),
            median(results.iter().map(|r| r.mean_distance[0]).collect()),
            median(results.iter().map(|r| r.mean_distance[1]).collect()),
            1000.0 * median(results.iter().map(|r| r.mean_lowest_rise).collect()),
        );
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("conditional_mean: {message}");
            std::process::ExitCode::FAILURE
        }
    }
}
