//! `cargo xtask fixtures`: rebuilds the committed default model and observation that
//! `read-cli infer` runs on when given no arguments.
//!
//! A `small` READ model is trained on read-sim's reach_target task (100 expert
//! demonstrations at 64x64, the quick recipe) and written with its retrieval
//! database to `fixtures/default-model/`; the first test episode's RGB-D image goes to
//! `fixtures/default-observation/{rgb,depth}.png` as a user would give it (8-bit RGB, 16-bit
//! depth in millimetres). Everything is deterministic given the seeds, and the total is
//! kept to a few MB.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, bail, ensure};
use image::{ImageBuffer, Luma, Rgb, RgbImage};
use read_dataset::{Dataset, Split};
use read_sim::Task;

/// Options of `cargo xtask fixtures`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Scratch directory for the dataset and the staged model.
    #[arg(long, default_value = "targets/fixtures")]
    work: PathBuf,
    /// The fixtures directory to write.
    #[arg(long, default_value = "fixtures")]
    out: PathBuf,
}

/// The task, data size and schedule of the default model: the quick recipe, as `cargo xtask
/// ablate --quick` trains READ (read_train::Recipe), so the embedded model gets every
/// recipe change with it.
const TASK: Task = Task::RT;
const TRAIN_EPISODES: usize = 100;
const RESOLUTION: u32 = 64;
const TRAIN_FLAGS: [&str; 8] =
    ["--method", "read", "--preset", "small", "--recipe", "quick", "--seed", "0"];
/// The files of a READ model directory (read-planner's; the input normalisation is in
/// `config.json`).
pub const MODEL_FILES: [&str; 6] = [
    "config.json",
    "database.safetensors",
    "reverse.json",
    "reverse.safetensors",
    "vae.json",
    "vae.safetensors",
];
/// Most bytes the fixtures may take.
const MAX_BYTES: u64 = 6 << 20;

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    let data = args.work.join("data");
    for (split, count, first_seed) in
        [(Split::Train, TRAIN_EPISODES, 0), (Split::Test, 1, crate::datasets::TEST_SEED)]
    {
        crate::datasets::replace_split(TASK, split, count, first_seed, &data, RESOLUTION)?;
    }
    let read_cli = super::ablate::build_read_cli(false)?;
    let staged = args.work.join("default-model");
    let mut train = vec![
        "train".to_string(),
        "--data".into(),
        data.join(TASK.code()).join("train").display().to_string(),
        "--out".into(),
        staged.display().to_string(),
        // A killed earlier run's checkpoint is not resumed: the fixture is always made
        // from scratch, so it stays the same given the seeds.
        "--discard-checkpoint".into(),
    ];
    train.extend(TRAIN_FLAGS.iter().map(|s| s.to_string()));
    let status = Command::new(&read_cli)
        .args(&train)
        .env("RAYON_NUM_THREADS", "1")
        .status()
        .context("cannot run read-cli train")?;
    ensure!(status.success(), "read-cli train failed ({status})");

    let observation = args.out.join("default-observation");
    write_observation(&data.join(TASK.code()).join("test"), &observation)?;
    let model = args.out.join("default-model");
    replace_dir(&staged, &model)?;

    let total: u64 = MODEL_FILES
        .iter()
        .map(|f| model.join(f))
        .chain(["rgb.png", "depth.png"].map(|f| observation.join(f)))
        .map(|p| std::fs::metadata(&p).map(|m| m.len()).with_context(|| p.display().to_string()))
        .sum::<anyhow::Result<u64>>()?;
    if total > MAX_BYTES {
        bail!("the fixtures take {total} bytes, more than the {MAX_BYTES} allowed");
    }
    let check = Command::new(&read_cli)
        .args(["infer", "--model"])
        .arg(&model)
        .arg("--image")
        .arg(observation.join("rgb.png"))
        .arg("--depth")
        .arg(observation.join("depth.png"))
        .output()
        .context("cannot run read-cli infer")?;
    ensure!(
        check.status.success(),
        "read-cli infer on the new fixtures failed: {}",
        String::from_utf8_lossy(&check.stderr)
    );
    println!(
        "fixtures: {} and {} ({:.2} MB)",
        model.display(),
        observation.display(),
        total as f64 / 1e6
    );
    Ok(())
}

/// The first episode of `test` as `rgb.png` (8-bit RGB) and `depth.png` (16-bit, mm).
fn write_observation(test: &Path, out: &Path) -> anyhow::Result<()> {
    let dataset = Dataset::open(test).with_context(|| format!("cannot open {}", test.display()))?;
    let episode = dataset.episode(0)?;
    let (h, w) = episode.depth.dim();
    let rgb = RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let (x, y) = (x as usize, y as usize);
        Rgb([episode.rgb[[y, x, 0]], episode.rgb[[y, x, 1]], episode.rgb[[y, x, 2]]])
    });
    let depth: ImageBuffer<Luma<u16>, Vec<u16>> =
        ImageBuffer::from_fn(w as u32, h as u32, |x, y| {
            let metres = episode.depth[[y as usize, x as usize]];
            Luma([(metres * 1000.0).round().clamp(0.0, f32::from(u16::MAX)) as u16])
        });
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    for (name, bytes) in [("rgb.png", png(&rgb)?), ("depth.png", png(&depth)?)] {
        super::ablate::write_atomic(&out.join(name), &bytes)?;
    }
    Ok(())
}

fn png<P: image::PixelWithColorType>(
    img: &ImageBuffer<P, Vec<P::Subpixel>>,
) -> anyhow::Result<Vec<u8>>
where
    [P::Subpixel]: image::EncodableLayout,
{
    let mut bytes = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut bytes), image::ImageFormat::Png)
        .context("encoding a PNG")?;
    Ok(bytes)
}

/// Copies the model files of `from` into `to`, through a staging directory renamed into
/// place, so `to` is always either the old or the complete new model.
fn replace_dir(from: &Path, to: &Path) -> anyhow::Result<()> {
    read_planner::ModelDir::check_replaceable(to, &[])?;
    read_fs::replace_dir(to, |staging| -> anyhow::Result<()> {
        for file in MODEL_FILES {
            std::fs::copy(from.join(file), staging.join(file))
                .with_context(|| format!("cannot copy {}", from.join(file).display()))?;
        }
        Ok(())
    })
}
