//! Runs the scripted expert on many seeds per task and prints the success rate and the
//! failure reasons: `cargo run -p read-sim --release --example expert_survey -- 200 [TASKS]`.

use std::collections::BTreeMap;
use std::time::Instant;

use read_sim::execute::execute_world;
use read_sim::expert::{ExpertConfig, expert_rng, propose};
use read_sim::scene::Scene;
use read_sim::task::Task;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let seeds: u64 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(50);
    let tasks: Vec<Task> = match args.get(2) {
        Some(list) => list.split(',').filter_map(|t| t.parse().ok()).collect(),
        None => Task::ALL.to_vec(),
    };
    let cfg = ExpertConfig::standard();
    for task in tasks {
        let started = Instant::now();
        let mut ok = 0;
        let mut reasons: BTreeMap<String, usize> = BTreeMap::new();
        for seed in 0..seeds {
            let scene = Scene::sample(task, seed, 64).expect("scene");
            let mut rng = expert_rng(&scene);
            // First attempt only: the raw success rate of one scripted try.
            // A scene the expert finds no plan for counts as a failure of the first attempt.
            let (poses, variant) = match propose(&scene, &mut rng, cfg.horizon) {
                Ok(proposal) => proposal,
                Err(e) => {
                    *reasons.entry("no plan".into()).or_default() += 1;
                    if seeds <= 30 {
                        println!("  {task} seed {seed}: {e}");
                    }
                    continue;
                }
            };
            let outcome = execute_world(&scene, &poses, &cfg.execute).expect("execute");
            if outcome.is_success() {
                ok += 1;
            } else {
                let key = format!("{} {}", outcome.reason(), variant);
                let key = key.split('(').next().unwrap_or("").to_string()
                    + if let read_sim::execute::Verdict::Collision { part, obstacle, .. } =
                        &outcome.verdict
                    {
                        format!(" {part}/{obstacle}")
                    } else {
                        String::new()
                    }
                    .as_str();
                *reasons.entry(key).or_default() += 1;
                if seeds <= 30 {
                    println!(
                        "  {task} seed {seed}: {} invalid={} {:?}",
                        outcome.reason(),
                        outcome.invalid_poses,
                        outcome.invalid_details.first()
                    );
                }
            }
        }
        println!(
            "{task}: first-attempt success {ok}/{seeds} ({:.1}%) in {:.2}s; failures {reasons:?}",
            100.0 * ok as f64 / seeds as f64,
            started.elapsed().as_secs_f64()
        );
    }
}
