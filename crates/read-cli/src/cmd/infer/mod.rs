//! `read-cli infer`: plan one motion with a trained model and print it.
//!
//! [`load`] opens the model directory, [`input`] turns a dataset episode or a PNG pair into
//! the network input, [`output`] prints the motions (JSON or CSV) and
//! [`overlay`](mod@overlay) draws them.

mod input;
mod load;
mod output;
mod overlay;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use read_planner::{Plan, Planner};

pub use load::{check_dataset_for, load_model, open_dataset_for};
pub use output::BothFrames;
use input::{dataset_input, image_input};
use output::{
    CAMERA_FIELDS, Fields, Report, RetrievedJson, SampleJson, TimingJson, WORLD_FIELDS, csv, millis,
};
use overlay::overlay;
pub use overlay::save_png;

/// How the motion is printed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// One JSON document: the refined and the retrieved motion in camera and world frame,
    /// the retrieval score and the timing.
    Json,
    /// One row per pose (retrieved, then refined), camera and world frame side by side.
    Csv,
}

/// Plan a motion for one RGB-D observation: retrieve the nearest demonstration, refine it.
///
/// The observation is a dataset episode (`--data DIR --episode K`) or an image pair
/// (`--image FILE.png --depth FILE.png`). The RGB image is any 8-bit PNG (RGB, RGBA or
/// grey) of the model's image size. The depth image is a single-channel 16-bit PNG of the
/// same size holding the camera-frame depth (z, not ray length) in millimetres; 0 means no
/// reading, as in read-dataset's depth arrays, and is treated the same way. Depth is mapped to the
/// network input with the near/far range the model was trained with (recorded by
/// `read-cli train`; `--depth-near`/`--depth-far` override it).
#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("input").args(["dataset", "image"])))]
pub struct Args {
    /// The model directory (written by `read-cli train`). With no model and no input,
    /// `infer` plans with the embedded default model (READ on reach_target) on its test image.
    #[arg(long)]
    model: Option<PathBuf>,
    /// A dataset directory to take the observation from (`--dataset` before).
    #[arg(long = "data", alias = "dataset", value_name = "DIR", conflicts_with_all = ["image", "depth"])]
    dataset: Option<PathBuf>,
    /// The episode of `--data`.
    #[arg(long, default_value_t = 0, requires = "dataset")]
    episode: usize,
    /// The RGB image (8-bit PNG).
    #[arg(long, requires = "depth")]
    image: Option<PathBuf>,
    /// The depth image (16-bit single-channel PNG, millimetres, 0 = no reading).
    ///
    /// Format: a single-channel 16-bit PNG of the same size as `--image`, each pixel the
    /// camera-frame depth (z along the optical axis, not the ray length) in millimetres;
    /// 0 means no reading, as in read-dataset's depth arrays. Depth is mapped to the network
    /// input with the near/far range the model was trained with (recorded in the model's
    /// `config.json` by `read-cli train`), or `--depth-near`/`--depth-far`.
    #[arg(long, requires = "image")]
    depth: Option<PathBuf>,
    /// Depth (metres) that maps to 0 in the network input [default: the model's training data].
    #[arg(long, requires = "image")]
    depth_near: Option<f32>,
    /// Depth (metres) that maps to 1 [default: the model's training data].
    #[arg(long, requires = "image")]
    depth_far: Option<f32>,
    /// Output format.
    #[arg(long, value_enum, default_value = "json")]
    format: Format,
    /// Also draw the retrieved (rings) and refined (dots) motions on the image, coloured by
    /// time from purple to yellow, into this PNG.
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// Integer upscaling of the overlay image.
    #[arg(long, default_value_t = 4)]
    scale: u32,
    /// N: reverse-network calls, 0 (the retrieved motion alone) to 10000 [default: the
    /// model's]. (`--steps` before.)
    #[arg(long = "inference-steps", short = 'n', alias = "steps", allow_hyphen_values = true,
          value_parser = crate::flags::inference_steps)]
    steps: Option<usize>,
    #[command(flatten)]
    start: crate::flags::ReverseStart,
    /// Retrieve from this dataset's demonstrations instead of the model's own database
    /// (a different task's demonstrations switch the task; the paper's section 4.3).
    #[arg(long)]
    retrieve_from: Option<PathBuf>,
    /// Seed of the inference noise: plans of one observation with different seeds are
    /// different draws of the diffusion [default: the model's, 0].
    #[arg(long)]
    seed: Option<u64>,
    /// K: draw this many plans of the observation, 1 to 1000; draw k is the plan of seed
    /// S + k (S: --seed, else the model's). JSON lists every draw under `samples` (and
    /// `motion` is draw 0); CSV names the rows refined_0, refined_1, ...; the overlay
    /// draws them all.
    #[arg(long, default_value_t = 1, value_parser = crate::flags::samples)]
    samples: usize,
}

/// Plans and prints.
pub fn run(mut args: Args) -> anyhow::Result<ExitCode> {
    if args.scale == 0 || args.scale > 32 {
        bail!("--scale must be between 1 and 32, not {}", args.scale);
    }
    let has_input = args.dataset.is_some() || args.image.is_some();
    // Kept alive until the plan is printed: the embedded files live in a temporary directory.
    let mut embedded = None;
    let model_dir = match (&args.model, has_input) {
        (Some(model), true) => model.clone(),
        (Some(_), false) => {
            bail!("give an observation: --data DIR [--episode K] or --image FILE.png --depth FILE.png")
        }
        (None, true) => bail!("--model is needed with --data or --image"),
        (None, false) => {
            let unpacked = crate::embedded::Unpacked::new()?;
            crate::output::note!(
                "no model or observation given: planning with {}",
                crate::embedded::DESCRIPTION
            )?;
            args.image = Some(unpacked.image());
            args.depth = Some(unpacked.depth());
            let dir = unpacked.model();
            embedded = Some(unpacked);
            dir
        }
    };
    let model_name = if embedded.is_some() {
        PathBuf::from("(embedded default model)")
    } else {
        model_dir.clone()
    };
    let mut loaded =
        load_model(&model_dir, args.retrieve_from.as_deref(), args.steps, args.seed)?;
    args.start.apply(&mut loaded.planner)?;
    let planner = &loaded.planner;
    let input = match (&args.dataset, &args.image, &args.depth) {
        (Some(dir), _, _) => {
            dataset_input(planner.model(), loaded.input.as_ref(), dir, args.episode)?
        }
        (None, Some(image), Some(depth)) => {
            image_input(planner.model(), loaded.input.as_ref(), &args, image, depth)?
        }
        _ => bail!("give --data DIR [--episode K] or --image FILE.png --depth FILE.png"),
    };
    let draws = if args.samples == 1 {
        vec![planner.plan(&input.observation).context("planning failed")?]
    } else {
        planner.plan_samples(&input.observation, args.samples).context("planning failed")?
    };
    let Plan { motion, retrieved, timing } = draws[0].clone();
    let camera = *planner.database().camera();
    let refined: Vec<BothFrames> = draws.iter().map(|d| BothFrames::new(&d.motion, &camera)).collect();
    let retrieved_frames = BothFrames::new(&retrieved.motion, &camera);
    let unconvertible: usize =
        refined.iter().map(|r| r.world.iter().filter(|w| w.is_none()).count()).sum();
    if unconvertible > 0 {
        crate::output::note!(
            "warning: {unconvertible} refined pose(s) have no world pose (degenerate rotation or \
             behind the camera)"
        )?;
    }
    if let Some(path) = &args.overlay {
        let motions: Vec<&read_motion::Motion> = draws.iter().map(|d| &d.motion).collect();
        let img = overlay(&input.rgb, &camera, &retrieved.motion, &motions, args.scale);
        save_png(&img, path)?;
        crate::output::note!("overlay: {} (rings: retrieved, dots: refined)", path.display())?;
    }
    let base_seed = planner.model().config.seed;
    let model = planner.model();
    let text = match args.format {
        Format::Json => {
            let report = Report {
                model: model_name,
                method: model.config.method.to_string(),
                inference_steps: model.config.inference_steps,
                start_time: model.config.time_grid.start(),
                decoded_start: model.config.decoded_start,
                input: input.source,
                fields: Fields { camera: CAMERA_FIELDS, world: WORLD_FIELDS },
                motion: BothFrames::new(&motion, &camera),
                retrieved: RetrievedJson {
                    index: retrieved.index,
                    score: retrieved.score,
                    database: args
                        .retrieve_from
                        .as_ref()
                        .map_or_else(|| "model".into(), |p| p.display().to_string()),
                    motion: retrieved_frames,
                },
                timing: TimingJson {
                    encode_ms: millis(timing.encode),
                    retrieval_ms: millis(timing.retrieval),
                    refinement_ms: millis(timing.refinement),
                    total_ms: millis(timing.total()),
                    network_calls: timing.network_calls,
                },
                samples: (args.samples > 1).then(|| {
                    refined
                        .into_iter()
                        .enumerate()
                        .map(|(k, motion)| SampleJson {
                            sample: k,
                            seed: base_seed.wrapping_add(k as u64),
                            motion,
                        })
                        .collect()
                }),
            };
            let mut s = serde_json::to_string_pretty(&report)?;
            s.push('\n');
            s
        }
        Format::Csv => csv(&retrieved_frames, &refined),
    };
    crate::output::text(&text)?;
    Ok(ExitCode::SUCCESS)
}

