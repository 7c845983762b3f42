//! The observation: a dataset episode or an RGB + depth PNG pair, as the network input.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use image::{DynamicImage, Rgb, RgbImage};
use read_dataset::{Dataset, DepthRange, write_network_image};
use read_planner::{IMAGE_CHANNELS, Model, ModelInput, Observation};
use serde::Serialize;

use super::Args;
use super::load::check_size;

/// The observation and the plain RGB image (for the overlay).
pub struct Input {
    pub observation: Observation,
    pub rgb: RgbImage,
    pub source: Source,
}

/// Where the observation came from (printed in the JSON).
#[derive(Debug, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    Dataset { dir: PathBuf, episode: usize, seed: u64 },
    Image { image: PathBuf, depth: PathBuf, depth_near: f32, depth_far: f32 },
}

pub fn dataset_input(
    model: &Model,
    trained: Option<&ModelInput>,
    dir: &Path,
    episode: usize,
) -> anyhow::Result<Input> {
    let dataset =
        Dataset::open(dir).with_context(|| format!("cannot open dataset {}", dir.display()))?;
    let what = format!("--data {}", dir.display());
    crate::warnings::other_data(trained, &dataset.manifest().task, dataset.camera(), &what)?;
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

/// The channels-last `[H, W, 4]` network image of an RGB image and a depth map in metres
/// of the same size: read-dataset's normalisation (`write_network_image`).
pub fn network_image(rgb: &RgbImage, depth: &[f32], range: DepthRange) -> Vec<f32> {
    let mut out = vec![0.0; depth.len() * IMAGE_CHANNELS];
    write_network_image(rgb.as_raw(), depth, range, &mut out);
    out
}

pub fn image_input(
    model: &Model,
    trained: Option<&ModelInput>,
    args: &Args,
    image_path: &Path,
    depth_path: &Path,
) -> anyhow::Result<Input> {
    let trained = trained.map(|t| t.depth_range);
    let (near, far) = match (
        args.depth_near.or(trained.map(|r| r.near)),
        args.depth_far.or(trained.map(|r| r.far)),
    ) {
        (Some(near), Some(far)) => (near, far),
        _ => bail!(
            "the model does not record the depth range it was trained with: give --depth-near and --depth-far"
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
    if let Some(why) = crate::warnings::implausible_depth(&depth) {
        crate::output::note!("warning: --depth {}: {why}", depth_path.display())?;
    }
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


#[cfg(test)]
mod tests {
    use super::*;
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

}
