//! `read-cli infer`: plan one motion with a trained model and print it.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use image::{DynamicImage, Rgb, RgbImage};
use read_dataset::{Dataset, DepthRange};
use read_motion::{Camera, Motion, POSE_DIM};
use super::viz::time_colour;
use read_planner::{
    DiffusionPlanner, IMAGE_CHANNELS, Model, ModelDir, Observation, Plan, Planner,
    RetrievalDatabase, TrainingSet,
};
use serde::Serialize;

use super::train::TrainingData;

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
/// The observation is a dataset episode (`--dataset DIR --episode K`) or an image pair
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
    /// A dataset directory to take the observation from.
    #[arg(long, conflicts_with_all = ["image", "depth"])]
    dataset: Option<PathBuf>,
    /// The episode of `--dataset`.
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
    /// input with the near/far range the model was trained with (`training_data.json`,
    /// written by `read-cli train`), or `--depth-near`/`--depth-far`.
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
    /// N: reverse-network calls (0: the retrieved motion alone) [default: the model's].
    #[arg(long)]
    steps: Option<usize>,
    /// Retrieve from this dataset's demonstrations instead of the model's own database
    /// (a different task's demonstrations switch the task; the paper's section 4.3).
    #[arg(long)]
    retrieve_from: Option<PathBuf>,
}

/// A loaded model and what it needs around it.
pub struct LoadedModel {
    /// The planner, with the database already swapped if asked.
    pub planner: DiffusionPlanner,
    /// `training_data.json`, when the model has one.
    pub training_data: Option<TrainingData>,
}

/// Loads the model at `dir`, optionally with another dataset's demonstrations as the
/// retrieval database (encoded with the model's image encoder) and another N.
pub fn load_model(
    dir: &Path,
    retrieve_from: Option<&Path>,
    steps: Option<usize>,
) -> anyhow::Result<LoadedModel> {
    if !dir.is_dir() {
        bail!("model directory {} does not exist", dir.display());
    }
    let (model, database) =
        ModelDir::load(dir).with_context(|| format!("cannot load the model {}", dir.display()))?;
    let training_data = TrainingData::load(dir)?;
    let database = match retrieve_from {
        None => database,
        Some(data) => database_from(&model, data)?,
    };
    let mut planner = DiffusionPlanner::new(model, database)?;
    if let Some(n) = steps {
        planner.set_inference_steps(n).with_context(|| format!("--steps {n}"))?;
    }
    Ok(LoadedModel { planner, training_data })
}

/// A retrieval database of `data`'s demonstrations, encoded with `model`'s image encoder.
fn database_from(model: &Model, data: &Path) -> anyhow::Result<RetrievalDatabase> {
    let dataset = Dataset::open(data)
        .with_context(|| format!("--retrieve-from: cannot open dataset {}", data.display()))?;
    let set = TrainingSet::from_dataset(&dataset)
        .with_context(|| format!("--retrieve-from {}", data.display()))?;
    check_size(model, set.image_size(), &format!("--retrieve-from {}", data.display()))?;
    if set.horizon() != model.networks.horizon() {
        bail!(
            "--retrieve-from {}: its motions have {} poses, the model plans {}",
            data.display(),
            set.horizon(),
            model.networks.horizon()
        );
    }
    let database = RetrievalDatabase::build(&model.weights, &set, &model.config.retrieval)
        .with_context(|| format!("cannot build a database from {}", data.display()))?;
    eprintln!(
        "retrieving from {} demonstrations of {} ({})",
        database.len(),
        dataset.manifest().task,
        data.display()
    );
    Ok(database)
}

/// Fails unless images of `size` (`[H, W]`) are what the model takes.
pub fn check_size(model: &Model, size: [usize; 2], what: &str) -> anyhow::Result<()> {
    let expected = model.networks.image_size();
    if size != expected {
        bail!(
            "{what}: the image is {}x{} (width x height) but the model takes {}x{}",
            size[1],
            size[0],
            expected[1],
            expected[0]
        );
    }
    Ok(())
}

/// The observation and the plain RGB image (for the overlay).
struct Input {
    observation: Observation,
    rgb: RgbImage,
    source: Source,
}

/// Where the observation came from (printed in the JSON).
#[derive(Debug, Serialize)]
#[serde(rename_all = "snake_case")]
enum Source {
    Dataset { dir: PathBuf, episode: usize, seed: u64 },
    Image { image: PathBuf, depth: PathBuf, depth_near: f32, depth_far: f32 },
}

fn dataset_input(model: &Model, dir: &Path, episode: usize) -> anyhow::Result<Input> {
    let dataset =
        Dataset::open(dir).with_context(|| format!("cannot open dataset {}", dir.display()))?;
    if episode >= dataset.len() {
        bail!(
            "--episode {episode} does not exist: {} has {} episodes (0..{})",
            dir.display(),
            dataset.len(),
            dataset.len()
        );
    }
    let view = dataset.episode(episode)?;
    let (h, w) = view.depth.dim();
    check_size(model, [h, w], &format!("{} episode {episode}", dir.display()))?;
    let observation = Observation::from_episode(&view)?;
    let rgb = RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let (x, y) = (x as usize, y as usize);
        Rgb([view.rgb[[y, x, 0]], view.rgb[[y, x, 1]], view.rgb[[y, x, 2]]])
    });
    let source = Source::Dataset { dir: dir.to_path_buf(), episode, seed: view.record.seed };
    Ok(Input { observation, rgb, source })
}

/// Reads a 16-bit single-channel PNG of millimetres as metres (0, no reading, stays 0 as in
/// read-dataset's depth arrays).
pub fn read_depth_png(path: &Path) -> anyhow::Result<(Vec<f32>, [usize; 2])> {
    let decoded = image::open(path)
        .with_context(|| format!("cannot read the depth image {}", path.display()))?;
    let DynamicImage::ImageLuma16(depth) = decoded else {
        bail!(
            "the depth image {} is {:?}: it must be a single-channel 16-bit PNG in millimetres",
            path.display(),
            decoded.color()
        );
    };
    let size = [depth.height() as usize, depth.width() as usize];
    let metres = depth.pixels().map(|p| f32::from(p.0[0]) / 1000.0).collect();
    Ok((metres, size))
}

/// The channels-last `[H, W, 4]` network image of an RGB image and a depth map in metres:
/// RGB / 255, then depth mapped by `range` (the same input as read-dataset's `network_input`).
pub fn network_image(rgb: &RgbImage, depth: &[f32], range: DepthRange) -> Vec<f32> {
    let mut out = Vec::with_capacity(depth.len() * IMAGE_CHANNELS);
    for (pixel, &d) in rgb.pixels().zip(depth) {
        out.extend(pixel.0.iter().map(|&c| f32::from(c) / 255.0));
        out.push(range.normalise(d));
    }
    out
}

fn image_input(
    model: &Model,
    training: Option<&TrainingData>,
    args: &Args,
    image_path: &Path,
    depth_path: &Path,
) -> anyhow::Result<Input> {
    let trained = training.map(|t| t.depth_range);
    let (near, far) = match (
        args.depth_near.or(trained.map(|r| r.near)),
        args.depth_far.or(trained.map(|r| r.far)),
    ) {
        (Some(near), Some(far)) => (near, far),
        _ => bail!(
            "the model has no training_data.json recording its depth range: give --depth-near and --depth-far"
        ),
    };
    let range = DepthRange { near, far };
    range.validate().map_err(|e| anyhow::anyhow!("--depth-near/--depth-far: {e}"))?;
    let rgb = image::open(image_path)
        .with_context(|| format!("cannot read the image {}", image_path.display()))?
        .to_rgb8();
    let size = [rgb.height() as usize, rgb.width() as usize];
    check_size(model, size, &format!("--image {}", image_path.display()))?;
    let (depth, depth_size) = read_depth_png(depth_path)?;
    if depth_size != size {
        bail!(
            "--depth {} is {}x{} but --image is {}x{} (width x height)",
            depth_path.display(),
            depth_size[1],
            depth_size[0],
            size[1],
            size[0]
        );
    }
    let observation = Observation::new(network_image(&rgb, &depth, range), size)?;
    let source = Source::Image {
        image: image_path.to_path_buf(),
        depth: depth_path.to_path_buf(),
        depth_near: near,
        depth_far: far,
    };
    Ok(Input { observation, rgb, source })
}

/// Names of the ten numbers of a camera-frame pose.
pub const CAMERA_FIELDS: [&str; POSE_DIM] =
    ["u", "v", "z", "r6_0", "r6_1", "r6_2", "r6_3", "r6_4", "r6_5", "grip"];
/// Names of the ten numbers of a world pose.
pub const WORLD_FIELDS: [&str; POSE_DIM] =
    ["x", "y", "z", "r6_0", "r6_1", "r6_2", "r6_3", "r6_4", "r6_5", "grip"];

/// A motion in both frames; a pose with no world counterpart (a degenerate rotation, say)
/// is `null` in `world`.
#[derive(Debug, Serialize)]
pub struct BothFrames {
    /// Camera frame, one row of [`CAMERA_FIELDS`] per pose.
    pub camera: Vec<[f64; POSE_DIM]>,
    /// World frame, one row of [`WORLD_FIELDS`] per pose.
    pub world: Vec<Option<[f64; POSE_DIM]>>,
}

impl BothFrames {
    /// The motion seen from `camera` and in the world.
    pub fn new(motion: &Motion, camera: &Camera) -> Self {
        let poses = motion.poses();
        BothFrames {
            camera: poses.iter().map(|p| p.to_array()).collect(),
            world: poses
                .iter()
                .map(|p| camera.world_from_pose(p).ok().map(|w| w.to_array()))
                .collect(),
        }
    }
}

#[derive(Debug, Serialize)]
struct Fields {
    camera: [&'static str; POSE_DIM],
    world: [&'static str; POSE_DIM],
}

#[derive(Debug, Serialize)]
struct RetrievedJson {
    index: usize,
    score: f32,
    database: String,
    #[serde(flatten)]
    motion: BothFrames,
}

#[derive(Debug, Serialize)]
struct TimingJson {
    encode_ms: f64,
    retrieval_ms: f64,
    refinement_ms: f64,
    total_ms: f64,
}

/// The JSON `infer` prints.
#[derive(Debug, Serialize)]
struct Report {
    model: PathBuf,
    method: String,
    inference_steps: usize,
    input: Source,
    fields: Fields,
    motion: BothFrames,
    retrieved: RetrievedJson,
    timing: TimingJson,
}

fn millis(d: std::time::Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

fn csv(retrieved: &BothFrames, refined: &BothFrames) -> String {
    let mut out = String::from("motion,pose");
    for f in CAMERA_FIELDS {
        out += &format!(",camera_{f}");
    }
    for f in WORLD_FIELDS {
        out += &format!(",world_{f}");
    }
    out.push('\n');
    for (name, motion) in [("retrieved", retrieved), ("refined", refined)] {
        for (k, (c, w)) in motion.camera.iter().zip(&motion.world).enumerate() {
            let _ = write!(out, "{name},{k}");
            for x in c {
                let _ = write!(out, ",{x}");
            }
            match w {
                Some(w) => w.iter().for_each(|x| {
                    let _ = write!(out, ",{x}");
                }),
                None => out += &",".repeat(POSE_DIM),
            }
            out.push('\n');
        }
    }
    out
}

fn annulus(img: &mut RgbImage, (cx, cy): (f64, f64), inner: f64, outer: f64, colour: Rgb<u8>) {
    if !(cx.is_finite() && cy.is_finite()) {
        return;
    }
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    let r = outer.ceil() as i64;
    let (x0, y0) = (cx.floor() as i64, cy.floor() as i64);
    for y in (y0 - r).max(0)..=(y0 + r + 1).min(h - 1) {
        for x in (x0 - r).max(0)..=(x0 + r + 1).min(w - 1) {
            let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
            let d2 = dx * dx + dy * dy;
            if d2 <= outer * outer && d2 >= inner * inner {
                img.put_pixel(x as u32, y as u32, colour);
            }
        }
    }
}

/// The image upscaled by `scale` with the retrieved motion as rings and the refined motion
/// as white-edged dots, both coloured by time.
pub fn overlay(
    rgb: &RgbImage,
    camera: &Camera,
    retrieved: &Motion,
    refined: &Motion,
    scale: u32,
) -> RgbImage {
    let s = f64::from(scale);
    let mut img = image::imageops::resize(
        rgb,
        rgb.width() * scale,
        rgb.height() * scale,
        image::imageops::FilterType::Nearest,
    );
    let k = camera.intrinsics;
    // Pixel index i covers [i, i + 1) of the original image, its centre at i + 0.5.
    let at = |u: f64, v: f64| ((k.u_to_pixel(u) + 0.5) * s, (k.v_to_pixel(v) + 0.5) * s);
    let radius = 1.2 * s.max(1.0);
    let n = retrieved.len().max(2) - 1;
    for (i, p) in retrieved.poses().iter().enumerate() {
        let c = at(p.u, p.v);
        annulus(&mut img, c, radius * 0.9, radius * 1.5, Rgb([0, 0, 0]));
        annulus(&mut img, c, radius, radius * 1.4, time_colour(i as f64 / n as f64));
    }
    let n = refined.len().max(2) - 1;
    for (i, p) in refined.poses().iter().enumerate() {
        let c = at(p.u, p.v);
        annulus(&mut img, c, 0.0, radius * 1.3, Rgb([255, 255, 255]));
        annulus(&mut img, c, 0.0, radius, time_colour(i as f64 / n as f64));
    }
    img
}

/// Writes a PNG through a temporary name in the same directory.
pub fn save_png(img: &RgbImage, path: &Path) -> anyhow::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    img.save_with_format(&tmp, image::ImageFormat::Png)
        .with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("cannot rename {} to {}", tmp.display(), path.display()))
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
            bail!("give an observation: --dataset DIR [--episode K] or --image FILE.png --depth FILE.png")
        }
        (None, true) => bail!("--model is needed with --dataset or --image"),
        (None, false) => {
            let unpacked = crate::embedded::Unpacked::new()?;
            eprintln!("no model or observation given: planning with {}", crate::embedded::DESCRIPTION);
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
    let loaded = load_model(&model_dir, args.retrieve_from.as_deref(), args.steps)?;
    let planner = &loaded.planner;
    let input = match (&args.dataset, &args.image, &args.depth) {
        (Some(dir), _, _) => dataset_input(planner.model(), dir, args.episode)?,
        (None, Some(image), Some(depth)) => {
            image_input(planner.model(), loaded.training_data.as_ref(), &args, image, depth)?
        }
        _ => bail!("give --dataset DIR [--episode K] or --image FILE.png --depth FILE.png"),
    };
    let Plan { motion, retrieved, timing } =
        planner.plan(&input.observation).context("planning failed")?;
    let camera = *planner.database().camera();
    let refined = BothFrames::new(&motion, &camera);
    let retrieved_frames = BothFrames::new(&retrieved.motion, &camera);
    let unconvertible = refined.world.iter().filter(|w| w.is_none()).count();
    if unconvertible > 0 {
        eprintln!(
            "warning: {unconvertible} refined pose(s) have no world pose (degenerate rotation or behind the camera)"
        );
    }
    if let Some(path) = &args.overlay {
        let img = overlay(&input.rgb, &camera, &retrieved.motion, &motion, args.scale);
        save_png(&img, path)?;
        eprintln!("overlay: {} (rings: retrieved, dots: refined)", path.display());
    }
    let model = planner.model();
    let text = match args.format {
        Format::Json => {
            let report = Report {
                model: model_name,
                method: model.config.method.to_string(),
                inference_steps: model.config.inference_steps,
                input: input.source,
                fields: Fields { camera: CAMERA_FIELDS, world: WORLD_FIELDS },
                motion: refined,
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
                },
            };
            let mut s = serde_json::to_string_pretty(&report)?;
            s.push('\n');
            s
        }
        Format::Csv => csv(&retrieved_frames, &refined),
    };
    std::io::stdout().lock().write_all(text.as_bytes()).context("cannot write to stdout")?;
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    fn camera() -> Camera {
        Camera::look_at(Point3::new(1.0, 0.0, 0.5), Point3::origin(), Vector3::z(), 50.0, 8, 6)
            .unwrap()
    }

    #[test]
    fn network_image_matches_the_datasets_normalisation() {
        let rgb = RgbImage::from_fn(2, 1, |x, _| Rgb([255, 51 * x as u8, 0]));
        let range = DepthRange { near: 0.5, far: 1.5 };
        let out = network_image(&rgb, &[1.0, 3.0], range);
        assert_eq!(out, vec![1.0, 0.0, 0.0, 0.5, 1.0, 0.2, 0.0, 1.0]);
    }

    #[test]
    fn depth_png_is_millimetres() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.png");
        let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(3, 2, |x, y| {
            image::Luma([(x + 3 * y) as u16 * 250])
        });
        img.save(&path).unwrap();
        let (depth, size) = read_depth_png(&path).unwrap();
        assert_eq!(size, [2, 3]);
        assert_eq!(depth, vec![0.0, 0.25, 0.5, 0.75, 1.0, 1.25]);
        // An 8-bit PNG cannot hold millimetres: refused with the reason.
        RgbImage::new(3, 2).save(&path).unwrap();
        let e = read_depth_png(&path).unwrap_err().to_string();
        assert!(e.contains("16-bit"), "{e}");
    }

    #[test]
    fn both_frames_round_trip_through_the_camera() {
        let camera = camera();
        let world = read_motion::WorldMotion::new(vec![read_motion::WorldPose::new(
            Point3::new(0.1, 0.2, 0.3),
            nalgebra::Rotation3::identity(),
            0.25,
        )]);
        let motion = world.to_camera(&camera).unwrap();
        let frames = BothFrames::new(&motion, &camera);
        let w = frames.world[0].unwrap();
        for (a, b) in w[..3].iter().zip([0.1, 0.2, 0.3]) {
            assert!((a - b).abs() < 1e-9, "{w:?}");
        }
        assert_eq!(w[9], 0.25);
        assert_eq!(frames.camera[0], motion.poses()[0].to_array());
        let text = csv(&frames, &frames);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(lines[0].split(',').count(), 2 + 2 * POSE_DIM);
        assert!(lines[1].starts_with("retrieved,0,") && lines[2].starts_with("refined,0,"));
    }

    #[test]
    fn overlay_marks_the_poses_pixels() {
        let camera = camera();
        // u = v = 0 is the image centre: pixel (3.5, 2.5) of 8 x 6, at scale 4 (16, 12).
        let pose = read_motion::Pose {
            u: 0.0,
            v: 0.0,
            z: 1.0,
            rot6d: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            grip: 1.0,
        };
        let motion = Motion::new(vec![pose]).unwrap();
        let img = overlay(&RgbImage::new(8, 6), &camera, &motion, &motion, 4);
        assert_eq!(img.dimensions(), (32, 24));
        assert_eq!(*img.get_pixel(16, 12), time_colour(0.0));
        assert_eq!(*img.get_pixel(0, 0), Rgb([0, 0, 0]));
    }
}
