//! `read-cli dataset`: look at a dataset directory and check it.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use read_dataset::{Dataset, validate_dir};

/// Inspect and validate datasets.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: DatasetCommand,
}

#[derive(clap::Subcommand)]
enum DatasetCommand {
    /// Print the counts, shapes, camera and value ranges of a dataset.
    Inspect {
        /// The dataset directory (holding manifest.json).
        dir: PathBuf,
    },
    /// Check a dataset completely: structure, checksums and every value. Exits 0 when it
    /// is valid, 1 with the problems otherwise.
    Validate {
        /// The dataset directory (holding manifest.json).
        dir: PathBuf,
        /// Print at most this many problems (all are counted).
        #[arg(long, default_value_t = 50)]
        max_problems: usize,
    },
}

/// Runs one `dataset` subcommand.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    match args.command {
        DatasetCommand::Inspect { dir } => {
            let dataset = Dataset::open(&dir)
                .with_context(|| format!("cannot open dataset {}", dir.display()))?;
            crate::output::text(&inspect(&dataset))?;
            Ok(ExitCode::SUCCESS)
        }
        DatasetCommand::Validate { dir, max_problems } => {
            let report = validate_dir(&dir);
            if report.is_valid() {
                crate::output::outln!(
                    "{}: valid ({} episodes checked)",
                    report.dir.display(),
                    report.episodes_checked
                )?;
                return Ok(ExitCode::SUCCESS);
            }
            crate::output::note!("{}: INVALID, {} problem(s):", report.dir.display(), report.problems.len())?;
            for problem in report.problems.iter().take(max_problems) {
                crate::output::note!("  {}", crate::output::with_causes(problem))?;
            }
            if report.problems.len() > max_problems {
                crate::output::note!("  ... and {} more", report.problems.len() - max_problems)?;
            }
            Ok(ExitCode::FAILURE)
        }
    }
}

/// Minimum, maximum and mean of a stream of numbers.
#[derive(Clone, Copy)]
struct Range {
    min: f64,
    max: f64,
    sum: f64,
    count: u64,
}

impl Range {
    const EMPTY: Range = Range { min: f64::INFINITY, max: f64::NEG_INFINITY, sum: 0.0, count: 0 };

    fn add(&mut self, x: f64) {
        self.min = self.min.min(x);
        self.max = self.max.max(x);
        self.sum += x;
        self.count += 1;
    }

    fn line(&self, name: &str) -> String {
        let mean = self.sum / self.count.max(1) as f64;
        format!("  {name:<14} min {:>10.4}  max {:>10.4}  mean {:>10.4}\n", self.min, self.max, mean)
    }
}

const CAMERA_FIELDS: [&str; 10] = ["u", "v", "z", "r6[0]", "r6[1]", "r6[2]", "r6[3]", "r6[4]", "r6[5]", "grip"];
const WORLD_FIELDS: [&str; 10] = ["x", "y", "z", "r6[0]", "r6[1]", "r6[2]", "r6[3]", "r6[4]", "r6[5]", "grip"];

/// The report `inspect` prints.
fn inspect(dataset: &Dataset) -> String {
    let m = dataset.manifest();
    let (n, h, w, s) = (m.count, m.image.height, m.image.width, m.horizon);
    let k = &m.camera.intrinsics;
    let pose = &m.camera.world_from_camera;
    let eye = pose.translation.vector;
    let forward = pose.rotation * nalgebra::Vector3::z();
    let bytes: u64 = m.shards.iter().map(|s| s.bytes).sum();
    let seeds = m.episodes.iter().map(|e| e.seed);
    let (seed_min, seed_max) = (seeds.clone().min().unwrap_or(0), seeds.max().unwrap_or(0));

    let mut out = String::new();
    let _ = writeln!(out, "dataset    {}", dataset.dir().display());
    let _ = writeln!(out, "format     {} version {}", m.format, m.version);
    let _ = writeln!(out, "task       {} ({} split)", m.task, m.split);
    let _ = writeln!(out, "episodes   {n} in {} shard(s), {:.1} MiB", m.shards.len(), bytes as f64 / 1048576.0);
    let _ = writeln!(out, "seeds      {seed_min} ..= {seed_max}");
    let _ = writeln!(out, "image      {h} x {w} (height x width)");
    let _ = writeln!(out, "horizon    {s} poses");
    let _ = writeln!(out, "depth      near {} m, far {} m (network input 0..1)", m.depth.near, m.depth.far);
    let _ = writeln!(out, "camera     fx {:.3}  fy {:.3}  cx {:.3}  cy {:.3} (pixels)", k.fx, k.fy, k.cx, k.cy);
    let _ = writeln!(
        out,
        "           at ({:.3}, {:.3}, {:.3}) m, optical axis ({:.3}, {:.3}, {:.3})",
        eye.x, eye.y, eye.z, forward.x, forward.y, forward.z
    );
    let _ = writeln!(out, "tensors    rgb [{n}, {h}, {w}, 3] u8");
    let _ = writeln!(out, "           depth [{n}, {h}, {w}] f32 (metres)");
    let _ = writeln!(out, "           motion [{n}, {s}, 10] f32 (camera frame: u, v, z, r6, grip)");
    let _ = writeln!(out, "           motion_world [{n}, {s}, 10] f32 (world: x, y, z, r6, grip)");
    let _ = writeln!(out, "shards");
    for shard in &m.shards {
        let _ = writeln!(
            out,
            "  {}  episodes {}..{}  {} bytes  crc32 {:08x}",
            shard.file,
            shard.first_episode,
            shard.first_episode + shard.episodes,
            shard.bytes,
            shard.crc32
        );
    }
    if let Some(first) = m.episodes.first() {
        let _ = writeln!(out, "episode 0  seed {}: {}", first.seed, first.description);
    }

    let mut rgb = [Range::EMPTY; 3];
    let mut depth = Range::EMPTY;
    let mut motion = [Range::EMPTY; 10];
    let mut world = [Range::EMPTY; 10];
    for episode in dataset.episodes() {
        for px in episode.rgb.rows() {
            for (c, range) in rgb.iter_mut().enumerate() {
                range.add(f64::from(px[c]));
            }
        }
        episode.depth.iter().for_each(|&d| depth.add(f64::from(d)));
        for (array, ranges) in [(&episode.motion, &mut motion), (&episode.motion_world, &mut world)] {
            for row in array.rows() {
                for (range, &x) in ranges.iter_mut().zip(row.iter()) {
                    range.add(f64::from(x));
                }
            }
        }
    }
    let _ = writeln!(out, "value ranges over all episodes");
    for (name, range) in ["rgb red", "rgb green", "rgb blue"].iter().zip(&rgb) {
        out.push_str(&range.line(name));
    }
    out.push_str(&depth.line("depth (m)"));
    for (name, range) in CAMERA_FIELDS.iter().zip(&motion) {
        out.push_str(&range.line(&format!("motion {name}")));
    }
    for (name, range) in WORLD_FIELDS.iter().zip(&world) {
        out.push_str(&range.line(&format!("world {name}")));
    }
    out
}
