//! Executes the motions of a `read-cli plan` file again, as planned, smoothed over time or
//! averaged over draws: does a test-time change, without training, rescue the plans?
//!
//! `cargo run --release --example replay_plans -- PLANS.jsonl TASK [SIGMAS] [DRAWS]`
//! - `PLANS.jsonl`: written by `read-cli plan` on a read-sim dataset (each line's `seed`
//!   is the scene's); with `--samples K`, the K draws of each episode are its lines.
//! - `SIGMAS`: comma-separated widths, in poses, of a Gaussian over time applied to every
//!   pose value but the grip (truncated at 3 sigma, renormalised at the ends); 0 is the
//!   plan as planned. Default `0`.
//! - `DRAWS`: how many of each episode's draws to average, pose value by pose value,
//!   before smoothing (at most the draws in the file). Default 1.
//!
//! Prints, per width: successes of the averaged plan, the mean successes of the single
//! draws (smoothed alike), and the episodes where at least one draw succeeds.

use std::collections::BTreeMap;
use std::process::ExitCode;

use read_motion::{Motion, POSE_DIM};
use read_sim::execute::{ExecuteConfig, execute};
use read_sim::scene::Scene;
use read_sim::task::Task;

/// Index of the grip in a pose's values (left as planned: smoothing would move the switch).
const GRIP: usize = POSE_DIM - 1;

/// Gaussian smoothing over time of every pose value but the grip.
fn smooth(flat: &[f32], horizon: usize, sigma: f64) -> Vec<f32> {
    if sigma <= 0.0 {
        return flat.to_vec();
    }
    let reach = (3.0 * sigma).ceil() as isize;
    let weight = |k: isize| (-((k * k) as f64) / (2.0 * sigma * sigma)).exp();
    let mut out = flat.to_vec();
    for i in 0..horizon as isize {
        let window = (i - reach).max(0)..=(i + reach).min(horizon as isize - 1);
        let norm: f64 = window.clone().map(|j| weight(j - i)).sum();
        for value in 0..GRIP {
            let sum: f64 = window
                .clone()
                .map(|j| weight(j - i) * f64::from(flat[j as usize * POSE_DIM + value]))
                .sum();
            out[i as usize * POSE_DIM + value] = (sum / norm) as f32;
        }
    }
    out
}

/// Each scene seed's draws: flat `[S x 10]` motions, in file order.
type Draws = BTreeMap<u64, Vec<Vec<f32>>>;

/// The plans of a file, and their horizon.
fn read_plans(path: &str) -> Result<(Draws, usize), String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("cannot read {path}: {e}"))?;
    let mut episodes = Draws::new();
    let mut horizon = None;
    for (number, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let at = || format!("{path} line {}", number + 1);
        let value: serde_json::Value =
            serde_json::from_str(line).map_err(|e| format!("{}: not JSON: {e}", at()))?;
        let seed = value["seed"].as_u64().ok_or_else(|| format!("{}: no scene seed", at()))?;
        let rows = value["motion"]["camera"]
            .as_array()
            .ok_or_else(|| format!("{}: no motion.camera poses", at()))?;
        let flat: Vec<f32> = rows
            .iter()
            .flat_map(|row| row.as_array().map_or(&[][..], Vec::as_slice))
            .map(|x| x.as_f64().map(|x| x as f32))
            .collect::<Option<_>>()
            .ok_or_else(|| format!("{}: a pose value is not a number", at()))?;
        if flat.len() != rows.len() * POSE_DIM {
            return Err(format!("{}: every pose needs {POSE_DIM} values", at()));
        }
        if *horizon.get_or_insert(rows.len()) != rows.len() {
            return Err(format!(
                "{}: {} poses where earlier lines have {horizon:?}",
                at(),
                rows.len()
            ));
        }
        episodes.entry(seed).or_default().push(flat);
    }
    let horizon = horizon.ok_or_else(|| format!("{path} holds no plans"))?;
    Ok((episodes, horizon))
}

fn succeeds(scene: &Scene, flat: &[f32], horizon: usize) -> Result<bool, String> {
    let motion = Motion::from_flat(flat, horizon).map_err(|e| format!("invalid motion: {e}"))?;
    let outcome = execute(scene, &motion, &ExecuteConfig::standard())
        .map_err(|e| format!("cannot execute: {e}"))?;
    Ok(outcome.is_success())
}

fn run(args: &[String]) -> Result<(), String> {
    let [path, task, rest @ ..] = args else {
        return Err("usage: replay_plans PLANS.jsonl TASK [SIGMAS] [DRAWS]".into());
    };
    let task: Task = task.parse().map_err(|e| format!("{e}"))?;
    let sigmas: Vec<f64> = rest
        .first()
        .map_or("0", String::as_str)
        .split(',')
        .map(|s| s.trim().parse::<f64>().ok().filter(|s| s.is_finite() && *s >= 0.0))
        .collect::<Option<_>>()
        .ok_or("SIGMAS must be comma-separated widths of 0 or more")?;
    let draws: usize = match rest.get(1) {
        Some(k) => k.parse().ok().filter(|&k| k >= 1).ok_or("DRAWS must be 1 or more")?,
        None => 1,
    };
    let (episodes, horizon) = read_plans(path)?;
    for sigma in sigmas {
        let (mut averaged, mut single, mut any) = (0, 0.0, 0);
        for (&seed, plans) in &episodes {
            let scene = Scene::sample(task, seed, 64).map_err(|e| format!("scene {seed}: {e}"))?;
            let plans = &plans[..draws.min(plans.len())];
            let wins = plans
                .iter()
                .map(|p| succeeds(&scene, &smooth(p, horizon, sigma), horizon))
                .collect::<Result<Vec<bool>, String>>()?;
            // The mean of one draw is that draw: no second execution.
            averaged += usize::from(if plans.len() == 1 {
                wins[0]
            } else {
                let n = plans.len() as f32;
                let mean: Vec<f32> = (0..plans[0].len())
                    .map(|i| plans.iter().map(|p| p[i]).sum::<f32>() / n)
                    .collect();
                succeeds(&scene, &smooth(&mean, horizon, sigma), horizon)?
            });
            single += wins.iter().filter(|&&w| w).count() as f64 / wins.len() as f64;
            any += usize::from(wins.contains(&true));
        }
        println!(
            "{task} sigma {sigma}: averaged over {draws} draws {averaged}/{n}; single draws {single:.1}/{n}; some draw succeeds {any}/{n}",
            n = episodes.len()
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("replay_plans: {message}");
            ExitCode::FAILURE
        }
    }
}
