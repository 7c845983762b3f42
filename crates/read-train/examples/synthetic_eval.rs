//! Does refinement beat retrieval alone? Trains each method on the synthetic reaching task
//! and reports, on held-out episodes, the mean error of the planned motion against the
//! ground truth for retrieval alone (N = 0), N = 1, 10 and 100, and for refinement from the
//! "Cheat" retrieval (the training motion nearest the truth).
//!
//! `cargo run -p read-train --example synthetic_eval -- [steps] [seed]`

use read_motion::Motion;
use read_nets::Preset;
use read_planner::{
    DiffusionPlanner, Method, Observation, PlannerConfig, RetrievalDatabase, RetrievalMode,
    ReverseSolver, synthetic,
};
use read_train::{Progress, TrainConfig, train};

/// Mean over poses of the Euclidean error in (u, v, z).
fn error(a: &Motion, b: &Motion) -> f64 {
    let sum: f64 = a
        .poses()
        .iter()
        .zip(b.poses())
        .map(|(p, q)| ((p.u - q.u).powi(2) + (p.v - q.v).powi(2) + (p.z - q.z).powi(2)).sqrt())
        .sum();
    sum / a.len() as f64
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let steps: u64 = args.get(1).map_or(Ok(400), |s| s.parse())?;
    let seed: u64 = args.get(2).map_or(Ok(0), |s| s.parse())?;
    let (size, horizon) = ([16, 16], 8);
    let set = synthetic::reaching_set(64, size, horizon, seed)?;
    let test = synthetic::reaching_set(32, size, horizon, seed + 1000)?;
    let observations: Vec<Observation> = (0..test.len())
        .map(|i| Observation::new(test.image(i).to_vec(), size))
        .collect::<Result<_, _>>()?;
    let truths: Vec<Motion> = (0..test.len()).map(|i| test.motion(i)).collect::<Result<_, _>>()?;
    println!(
        "mean (u, v, z) error on {} held-out episodes, {steps} training steps per phase",
        test.len()
    );
    for method in Method::ALL {
        let config = PlannerConfig::new(method, Preset::Tiny);
        let schedule = TrainConfig {
            vae_steps: steps,
            steps,
            batch_size: 16,
            learning_rate: 1e-3,
            seed,
            ..TrainConfig::preset(Preset::Tiny)
        };
        let model = train(&set, &config, &schedule, None, Progress::Hidden)?;
        let database = RetrievalDatabase::build(&model.weights, &set, &config.retrieval)?;
        let mut planner = DiffusionPlanner::new(model, database)?;
        let solvers: &[ReverseSolver] = match method {
            Method::ReadO => &[ReverseSolver::EulerMaruyama, ReverseSolver::ColdDiffusion],
            _ => &[ReverseSolver::EulerMaruyama],
        };
        for &solver in solvers {
            if method == Method::ReadO {
                planner.set_solver(solver)?;
            }
            let label = if method == Method::ReadO {
                format!("{method} {solver:?}")
            } else {
                method.to_string()
            };
            let mut line = format!("{label:>20}:");
            for (label, mode) in [
                ("image", RetrievalMode::Image),
                ("cheat", RetrievalMode::NearestToTruth { rank: 1 }),
            ] {
                // A baseline's N is fixed by its sampler.
                let ns = if method.is_baseline() {
                    vec![config.inference_steps]
                } else {
                    vec![0, 1, 10, 100]
                };
                for n in ns {
                    planner.set_inference_steps(n)?;
                    let plans = planner.plan_with(&observations, mode, &truths)?;
                    let mean =
                        plans.iter().zip(&truths).map(|(p, t)| error(&p.motion, t)).sum::<f64>()
                            / plans.len() as f64;
                    line += &format!("  {label} N={n} {mean:.4}");
                }
            }
            println!("{line}");
        }
    }
    Ok(())
}
