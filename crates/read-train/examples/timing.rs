//! Measures training throughput and plan latency on the synthetic reaching task.
//!
//! `cargo run -p read-train --example timing -- [tiny|small] [steps]`
//! prints, per method, denoiser training steps per second and the median plan latency for
//! N = 0, 1 and 10 (a baseline: at its own N), with the network calls of the plan (one plan
//! at a time, a 64-entry database).

use std::time::Instant;

use read_nets::Preset;
use read_planner::{
    DiffusionPlanner, Method, Observation, Planner, PlannerConfig, RetrievalDatabase, synthetic,
};
use read_train::{Progress, TrainConfig, Trainer};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let preset: Preset = args.get(1).map_or("tiny", String::as_str).parse()?;
    let steps: u64 = args.get(2).map_or(Ok(20), |s| s.parse())?;
    let (size, horizon) = match preset {
        Preset::Tiny => ([16, 16], 8),
        _ => ([64, 64], 101),
    };
    let set = synthetic::reaching_set(64, size, horizon, 0)?;
    for method in Method::ALL {
        let config = PlannerConfig::new(method, preset);
        let schedule =
            TrainConfig { vae_steps: 2, steps: steps + 2, ..TrainConfig::preset(preset) };
        let mut trainer = Trainer::new(&set, &config, &schedule)?;
        // VAE steps and two warm-up steps, then the timed denoiser steps.
        let warm = trainer.total_steps() - steps;
        trainer.run(warm, None, Progress::Hidden)?;
        let started = Instant::now();
        trainer.run(u64::MAX, None, Progress::Hidden)?;
        let rate = steps as f64 / started.elapsed().as_secs_f64();
        let model = trainer.finish()?;
        let database = RetrievalDatabase::build(&model.weights, &set, &config.retrieval)?;
        let mut planner = DiffusionPlanner::new(model, database)?;
        let observation = Observation::new(set.image(3).to_vec(), size)?;
        let mut line =
            format!("{preset} {method}: {rate:.2} train steps/s (batch {})", schedule.batch_size);
        // A baseline's N is fixed by its sampler: time it at its own.
        let ns = if method.is_baseline() { vec![config.inference_steps] } else { vec![0, 1, 10] };
        for n in ns {
            planner.set_inference_steps(n)?;
            let mut calls = 0;
            let mut times: Vec<f64> = (0..7)
                .map(|_| {
                    let started = Instant::now();
                    planner.plan(&observation).map(|plan| {
                        calls = plan.timing.network_calls;
                        started.elapsed().as_secs_f64() * 1e3
                    })
                })
                .collect::<Result<_, _>>()?;
            times.sort_by(f64::total_cmp);
            line += &format!(", plan N={n} {:.1} ms ({calls} calls)", times[times.len() / 2]);
        }
        println!("{line}");
    }
    Ok(())
}
