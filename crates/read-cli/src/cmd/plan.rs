//! `read-cli plan`: plan every episode of a dataset with one model load, in batches, and
//! write the motions and timings as JSON lines that any simulator can replay.

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use read_planner::{Observation, Planner};
use serde::Serialize;

use super::infer::{BothFrames, load_model, open_dataset_for};
use crate::output::{note, outln};

/// Plan every episode of a dataset (any valid dataset, not only read-sim's) and write one
/// JSON line per episode (per draw, with --samples) to --out: the episode and its seed, the refined and the
/// retrieved motion in the camera frame (u, v, z, r6, grip) and the world (x, y, z, r6,
/// grip; null for a pose with no world counterpart), the retrieval and the timing.
///
/// The file is written under a temporary name and renamed when complete. `read-cli eval`
/// executes plans in read-sim; this command only plans.
#[derive(clap::Args)]
pub struct Args {
    /// The model directory (written by `read-cli train`).
    #[arg(long)]
    model: PathBuf,
    /// The dataset whose episodes are planned.
    #[arg(long, value_name = "DIR")]
    data: PathBuf,
    /// The JSON-lines file to write (replaced when complete).
    #[arg(long)]
    out: PathBuf,
    /// N: reverse-network calls per plan, 0 to 10000 [default: the model's].
    #[arg(long = "inference-steps", short = 'n', alias = "steps", allow_hyphen_values = true,
          value_parser = crate::flags::inference_steps)]
    steps: Option<usize>,
    /// Episodes per batch of network calls, 1 to 1024.
    #[arg(long, default_value_t = 16, value_parser = crate::flags::batch_size)]
    batch_size: usize,
    /// Plan only the first LIMIT episodes.
    #[arg(long)]
    limit: Option<usize>,
    /// Seed of the inference noise: plans of one observation with different seeds are
    /// different draws of the diffusion [default: the model's, 0].
    #[arg(long)]
    seed: Option<u64>,
    /// K: draw this many plans of each episode, 1 to 1000, one line each (`sample` 0 to
    /// K - 1, in order after one another); draw k is the plan of seed S + k (S: --seed,
    /// else the model's).
    #[arg(long, default_value_t = 1, value_parser = crate::flags::samples)]
    samples: usize,
}

#[derive(Serialize)]
struct Line {
    episode: usize,
    seed: u64,
    /// The draw, 0 to `--samples` - 1, and the seed of its inference noise.
    sample: usize,
    noise_seed: u64,
    motion: BothFrames,
    retrieved: Retrieved,
    timing_ms: f64,
}

#[derive(Serialize)]
struct Retrieved {
    index: usize,
    score: f32,
    #[serde(flatten)]
    motion: BothFrames,
}

/// Plans and writes.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut loaded = load_model(&args.model, None, args.steps, args.seed)?;
    let dataset = open_dataset_for(&loaded, &args.data)?;
    let planner = &mut loaded.planner;
    let base_seed = planner.model().config.seed;
    let count = args.limit.map_or(dataset.len(), |l| l.min(dataset.len()));
    if count == 0 {
        bail!("--data {} has no episodes to plan", args.data.display());
    }
    let camera = *planner.database().camera();
    let started = std::time::Instant::now();
    read_fs::write_atomic_with(&args.out, |tmp| -> anyhow::Result<()> {
        let file = std::fs::File::create_new(tmp)
            .with_context(|| format!("cannot create {}", tmp.display()))?;
        let mut file = std::io::BufWriter::new(file);
        let indices: Vec<usize> = (0..count).collect();
        for chunk in indices.chunks(args.batch_size) {
            let views =
                chunk.iter().map(|&i| dataset.episode(i)).collect::<Result<Vec<_>, _>>()?;
            let observations =
                views.iter().map(Observation::from_episode).collect::<Result<Vec<_>, _>>()?;
            // Draw-major: the draws of one seed as one batch; lines episode by episode.
            let mut draws = Vec::with_capacity(args.samples);
            for k in 0..args.samples as u64 {
                planner.set_noise_seed(base_seed.wrapping_add(k));
                draws.push(planner.plan_batch(&observations).context("planning failed")?);
            }
            let lines = (0..views.len()).flat_map(|i| draws.iter().enumerate().map(move |(k, d)| (i, k, &d[i])));
            for (i, sample, plan) in lines {
                let view = &views[i];
                let line = Line {
                    episode: view.index,
                    seed: view.record.seed,
                    sample,
                    noise_seed: base_seed.wrapping_add(sample as u64),
                    motion: BothFrames::new(&plan.motion, &camera),
                    retrieved: Retrieved {
                        index: plan.retrieved.index,
                        score: plan.retrieved.score,
                        motion: BothFrames::new(&plan.retrieved.motion, &camera),
                    },
                    timing_ms: plan.timing.total().as_secs_f64() * 1e3,
                };
                serde_json::to_writer(&mut file, &line)?;
                file.write_all(b"\n")?;
            }
            note!("planned {} of {count}", chunk.last().map_or(0, |i| i + 1))?;
        }
        file.flush().with_context(|| format!("cannot write {}", tmp.display()))?;
        Ok(())
    })
    .with_context(|| format!("cannot write {}", args.out.display()))?;
    outln!(
        "{}: {count} plans of {} ({} method, N = {}) in {:.1} s",
        args.out.display(),
        args.data.display(),
        planner.model().config.method,
        planner.model().config.inference_steps,
        started.elapsed().as_secs_f64()
    )?;
    Ok(ExitCode::SUCCESS)
}
