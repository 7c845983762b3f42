//! `cargo xtask datasets`: builds the benchmark's train and test datasets from the
//! simulator's scripted experts.
//!
//! Per task, seeds are tried in increasing order (train from `--train-seed`, test from
//! `--test-seed`, far apart so the splits never share a scene); a seed whose expert
//! fails on every attempt is skipped and counted. Seeds are processed in parallel in fixed
//! blocks and written in seed order, so the result does not depend on the thread count.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use indicatif::{ProgressBar, ProgressStyle};
use ndarray::{Array2, Array3};
use rayon::prelude::*;
use read_dataset::{
    DatasetHeader, DatasetWriter, DepthRange, Episode, ExistingFiles, Split, WriterOptions,
};
use read_sim::{ExpertConfig, RenderConfig, Scene, Task, demonstrate, render_scene};

/// Options of `cargo xtask datasets`.
#[derive(clap::Args)]
pub struct Args {
    /// Comma-separated task codes (RT, PB, PC, PR, RW, OD, SB, SL, CB, TT, PK, IP).
    #[arg(long, default_value = "RT,PB,PC,PR,RW,OD,SB,SL,CB,TT,PK,IP")]
    pub tasks: String,
    /// Training episodes per task.
    #[arg(long, default_value_t = 1000)]
    pub train: usize,
    /// Test episodes per task.
    #[arg(long, default_value_t = 100)]
    pub test: usize,
    /// Validation episodes per task (for model selection; 0: none).
    #[arg(long, default_value_t = 100)]
    pub validation: usize,
    /// Square image resolution (64, 128 or 256).
    #[arg(long, default_value_t = 128)]
    pub resolution: u32,
    /// Output directory: one dataset per task and split, `OUT/<code>/{train,test}`.
    #[arg(long)]
    pub out: PathBuf,
    /// First training seed.
    #[arg(long, default_value_t = 0)]
    pub train_seed: u64,
    /// First test seed (kept far from the training seeds).
    #[arg(long, default_value_t = TEST_SEED)]
    pub test_seed: u64,
    /// First validation seed (kept far from the training and test seeds).
    #[arg(long, default_value_t = VALIDATION_SEED)]
    pub validation_seed: u64,
    /// Replace datasets already in the output directory: each new split is built beside
    /// the old one and swapped in when complete, so an interrupted build keeps the old one.
    #[arg(long)]
    pub replace: bool,
}

/// First seed of the test splits, far from the training seeds.
pub(crate) const TEST_SEED: u64 = 1_000_000_000;
/// First seed of the validation splits, far from the training and the test seeds.
pub(crate) const VALIDATION_SEED: u64 = 2_000_000_000;

/// Most seeds processed in parallel before their episodes are written in order.
const BLOCK: u64 = 64;
/// Near end of the depth range given to the networks (metres); the far end is the
/// renderer's background depth.
const DEPTH_NEAR: f32 = read_sim::render::NETWORK_NEAR_DEPTH;

pub(crate) struct SplitReport {
    pub(crate) episodes: usize,
    pub(crate) seeds_tried: u64,
    pub(crate) seconds: f64,
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    let tasks: Vec<Task> = args
        .tasks
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.parse::<Task>().with_context(|| format!("in --tasks {}", args.tasks)))
        .collect::<anyhow::Result<_>>()?;
    if tasks.is_empty() {
        bail!("--tasks names no task");
    }
    if ![64, 128, 256].contains(&args.resolution) {
        bail!("--resolution must be 64, 128 or 256, not {}", args.resolution);
    }
    // Seeds whose expert fails are skipped, so a split of n episodes may use more than n
    // seeds: 4n is far beyond the worst measured expert failure rate.
    let splits = [
        (Split::Train, args.train, args.train_seed),
        (Split::Validation, args.validation, args.validation_seed),
        (Split::Test, args.test, args.test_seed),
    ];
    for (i, &(a, count_a, seed_a)) in splits.iter().enumerate() {
        for &(b, count_b, seed_b) in &splits[i + 1..] {
            let (end_a, end_b) = (
                seed_a.saturating_add(count_a as u64 * 4),
                seed_b.saturating_add(count_b as u64 * 4),
            );
            if count_a > 0 && count_b > 0 && seed_b < end_a && seed_a < end_b {
                bail!("{a} seeds from {seed_a} and {b} seeds from {seed_b} may overlap");
            }
        }
    }
    println!(
        "building {} task(s) x (train {}, validation {}, test {}) at {r}x{r} into {}",
        tasks.len(),
        args.train,
        args.validation,
        args.test,
        args.out.display(),
        r = args.resolution
    );
    let started = Instant::now();
    let mut total_episodes = 0;
    for task in tasks {
        let mut line = format!("{task} ({})", task.name());
        for (split, count, first_seed) in splits {
            if count == 0 {
                continue;
            }
            let report = build_split(task, split, count, first_seed, &args)?;
            total_episodes += report.episodes;
            line.push_str(&format!(
                "  {split}: {} episodes, expert success {:.1}% ({}/{} seeds), {:.1}s ({:.1} ep/s)",
                report.episodes,
                100.0 * report.episodes as f64 / report.seeds_tried as f64,
                report.episodes,
                report.seeds_tried,
                report.seconds,
                report.episodes as f64 / report.seconds
            ));
        }
        println!("{line}");
    }
    let seconds = started.elapsed().as_secs_f64();
    println!(
        "done: {total_episodes} episodes in {seconds:.1}s ({:.1} episodes/s on {} threads)",
        total_episodes as f64 / seconds,
        rayon::current_num_threads()
    );
    Ok(())
}

/// Builds (replacing) one task's split of `count` episodes into `out/<code>/<split>`
/// from seeds `first_seed..`.
pub(crate) fn replace_split(
    task: Task,
    split: Split,
    count: usize,
    first_seed: u64,
    out: &std::path::Path,
    resolution: u32,
) -> anyhow::Result<SplitReport> {
    let args = Args {
        tasks: task.code().into(),
        train: 0,
        test: 0,
        validation: 0,
        resolution,
        out: out.to_path_buf(),
        train_seed: 0,
        test_seed: TEST_SEED,
        validation_seed: VALIDATION_SEED,
        replace: true,
    };
    build_split(task, split, count, first_seed, &args)
}

/// Builds one task's split into `args.out/<code>/<split>` from seeds `first_seed..`.
fn build_split(
    task: Task,
    split: Split,
    count: usize,
    first_seed: u64,
    args: &Args,
) -> anyhow::Result<SplitReport> {
    let started = Instant::now();
    let dir = args.out.join(task.code()).join(split.to_string());
    let camera = read_sim::front_camera(args.resolution)?;
    let render = RenderConfig::standard();
    let header = DatasetHeader {
        task: task.name().to_string(),
        split,
        camera,
        depth_range: DepthRange { near: DEPTH_NEAR, far: render.far_depth },
        horizon: read_motion::DEFAULT_HORIZON,
    };
    let mut options = WriterOptions::with_shard_bytes(&header, 64 << 20);
    if args.replace {
        // The writer builds beside the old split and swaps at `finish`: a build killed
        // half-way leaves the old split complete.
        options.existing = ExistingFiles::Replace;
    } else if std::fs::read_dir(&dir).is_ok_and(|mut entries| entries.next().is_some()) {
        bail!(
            "{} is not empty: pass --replace to rebuild it (the old dataset stays until the new one is complete)",
            dir.display()
        );
    }
    let mut writer = DatasetWriter::create(&dir, header, options)
        .with_context(|| format!("cannot create {}", dir.display()))?;
    let progress = ProgressBar::new(count as u64);
    progress.set_style(
        ProgressStyle::with_template(
            "{prefix:>9} [{bar:40}] {pos}/{len} {elapsed_precise} eta {eta}",
        )
        .context("progress template")?
        .progress_chars("=> "),
    );
    progress.set_prefix(format!("{task} {split}"));
    let expert = ExpertConfig::standard();
    let mut next_seed = first_seed;
    let mut seeds_tried = 0;
    while writer.len() < count {
        // A block a little larger than what is missing (experts fail rarely), at most BLOCK.
        let missing = (count - writer.len()) as u64;
        let size = (missing + missing / 16 + 2).min(BLOCK);
        let block: Vec<u64> = (next_seed..next_seed + size).collect();
        next_seed += size;
        let results: Vec<(u64, anyhow::Result<Option<Episode>>)> = block
            .par_iter()
            .map(|&seed| (seed, make_episode(task, seed, args.resolution, &render, &expert)))
            .collect();
        for (seed, result) in results {
            if writer.len() >= count {
                break;
            }
            seeds_tried += 1;
            if let Some(episode) = result.with_context(|| format!("{task} seed {seed}"))? {
                writer.push(&episode).with_context(|| format!("writing {task} seed {seed}"))?;
                progress.inc(1);
            }
        }
        if seeds_tried > 4 * count as u64 + BLOCK {
            bail!(
                "{task}: the expert failed on too many seeds ({} episodes from {seeds_tried} seeds)",
                writer.len()
            );
        }
    }
    let episodes = writer.len();
    writer.finish().with_context(|| format!("finishing {}", dir.display()))?;
    progress.finish_and_clear();
    Ok(SplitReport { episodes, seeds_tried, seconds: started.elapsed().as_secs_f64() })
}

/// One episode for a seed, or `None` when the expert fails on every attempt.
fn make_episode(
    task: Task,
    seed: u64,
    resolution: u32,
    render: &RenderConfig,
    expert: &ExpertConfig,
) -> anyhow::Result<Option<Episode>> {
    let scene = Scene::sample(task, seed, resolution)?;
    let demo = match demonstrate(&scene, expert) {
        Ok(d) => d,
        Err(read_sim::SimError::ExpertFailed { .. }) => return Ok(None),
        Err(e) => return Err(e.into()),
    };
    let obs = render_scene(&scene, render);
    let (h, w) = (obs.height as usize, obs.width as usize);
    let rgb = Array3::from_shape_vec((h, w, 3), obs.rgb).context("rgb shape")?;
    let depth = Array2::from_shape_vec((h, w), obs.depth).context("depth shape")?;
    let mut description = scene.describe();
    if !demo.variant.is_empty() {
        description.push_str(&format!(" expert: {}", demo.variant));
    }
    let episode =
        Episode::from_world_motion(&scene.camera, rgb, depth, &demo.motion, seed, description)?;
    Ok(Some(episode))
}
