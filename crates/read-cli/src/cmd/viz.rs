//! `read-cli viz`: draw one episode of a dataset (its RGB and depth images with the motion
//! on top, like the paper's Figure 1) so a person can look at the data.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, bail};
use image::{Rgb, RgbImage};
use read_dataset::Dataset;

/// Draw an episode: the image with the motion's poses as dots coloured by time, ringed by
/// grip (white: open, black: closed), beside the depth image.
#[derive(clap::Args)]
pub struct Args {
    /// The dataset directory (holding manifest.json).
    #[arg(long, value_name = "DIR", required_unless_present = "dir", conflicts_with = "dir")]
    data: Option<PathBuf>,
    /// The dataset directory as a positional argument, the spelling before --data (kept
    /// for one release).
    #[arg(hide = true, value_name = "DIR")]
    dir: Option<PathBuf>,
    /// The episode index.
    #[arg(long, default_value_t = 0)]
    episode: usize,
    /// The PNG to write.
    #[arg(long)]
    out: PathBuf,
    /// Integer upscaling of the image (dots stay crisp).
    #[arg(long, default_value_t = 4)]
    scale: u32,
}

/// A perceptual purple -> teal -> yellow ramp (viridis stops) for time in [0, 1]; shared
/// by every command that draws a motion.
pub(crate) fn time_colour(t: f64) -> Rgb<u8> {
    const STOPS: [[f64; 3]; 5] = [
        [68.0, 1.0, 84.0],
        [59.0, 82.0, 139.0],
        [33.0, 145.0, 140.0],
        [94.0, 201.0, 98.0],
        [253.0, 231.0, 37.0],
    ];
    let x = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f64;
    let c: Vec<u8> =
        (0..3).map(|k| (STOPS[i][k] + (STOPS[i + 1][k] - STOPS[i][k]) * f).round() as u8).collect();
    Rgb([c[0], c[1], c[2]])
}

fn disc(img: &mut RgbImage, cx: f64, cy: f64, radius: f64, colour: Rgb<u8>) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let r = radius.ceil() as i64;
    for y in (cy as i64 - r)..=(cy as i64 + r) {
        for x in (cx as i64 - r)..=(cx as i64 + r) {
            let (dx, dy) = (x as f64 - cx, y as f64 - cy);
            if dx * dx + dy * dy <= radius * radius && (0..w).contains(&x) && (0..h).contains(&y) {
                img.put_pixel(x as u32, y as u32, colour);
            }
        }
    }
}

/// Writes the picture.
pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if args.scale == 0 || args.scale > 16 {
        bail!("--scale must be between 1 and 16, not {}", args.scale);
    }
    let Some(dir) = args.data.as_ref().or(args.dir.as_ref()) else {
        bail!("give the dataset: --data DIR");
    };
    let dataset =
        Dataset::open(dir).with_context(|| format!("cannot open dataset {}", dir.display()))?;
    if args.episode >= dataset.len() {
        bail!(
            "episode {} does not exist: the dataset has {} episodes",
            args.episode,
            dataset.len()
        );
    }
    let header = dataset.header();
    let episode = dataset.episode(args.episode)?;
    let (h, w) = episode.depth.dim();
    let s = args.scale;
    let mut img = RgbImage::new(2 * w as u32 * s, h as u32 * s);
    let range = episode.depth_range;
    for y in 0..h {
        for x in 0..w {
            let c = Rgb([episode.rgb[[y, x, 0]], episode.rgb[[y, x, 1]], episode.rgb[[y, x, 2]]]);
            // Near is bright, the background (far) black.
            let g = (255.0 * (1.0 - range.normalise(episode.depth[[y, x]]))).round() as u8;
            for dy in 0..s {
                for dx in 0..s {
                    img.put_pixel(x as u32 * s + dx, y as u32 * s + dy, c);
                    img.put_pixel(
                        (w as u32 + x as u32) * s + dx,
                        y as u32 * s + dy,
                        Rgb([g, g, g]),
                    );
                }
            }
        }
    }
    let intrinsics = header.camera.intrinsics;
    let poses = episode.motion.nrows();
    let radius = 1.2 * s as f64;
    for k in 0..poses {
        let (u, v, g) = (episode.motion[[k, 0]], episode.motion[[k, 1]], episode.motion[[k, 9]]);
        // Pixel index i covers [i, i + 1) in the upscaled image, its centre at i + 0.5.
        let px = (intrinsics.u_to_pixel(f64::from(u)) + 0.5) * s as f64;
        let py = (intrinsics.v_to_pixel(f64::from(v)) + 0.5) * s as f64;
        let t = k as f64 / (poses.max(2) - 1) as f64;
        let ring = if g < 0.5 { Rgb([0, 0, 0]) } else { Rgb([255, 255, 255]) };
        for offset in [0.0, w as f64 * s as f64] {
            disc(&mut img, px + offset, py, radius + 0.35 * s as f64, ring);
            disc(&mut img, px + offset, py, radius, time_colour(t));
        }
    }
    super::infer::save_png(&img, &args.out)?;
    crate::output::outln!(
        "{}: episode {} (seed {}) of {} {}, {} poses -> {}",
        dir.display(),
        args.episode,
        episode.record.seed,
        header.task,
        header.split,
        poses,
        args.out.display()
    )?;
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_ramp_runs_from_purple_to_yellow() {
        assert_eq!(time_colour(0.0), Rgb([68, 1, 84]));
        assert_eq!(time_colour(1.0), Rgb([253, 231, 37]));
        assert_eq!(time_colour(-1.0), time_colour(0.0));
        // Monotone in green.
        let greens: Vec<u8> = (0..=10).map(|i| time_colour(i as f64 / 10.0).0[1]).collect();
        assert!(greens.windows(2).all(|p| p[0] <= p[1]));
    }

    #[test]
    fn disc_stays_inside_the_image() {
        let mut img = RgbImage::new(10, 10);
        disc(&mut img, 0.0, 0.0, 3.0, Rgb([255, 0, 0]));
        assert_eq!(*img.get_pixel(0, 0), Rgb([255, 0, 0]));
        assert_eq!(*img.get_pixel(9, 9), Rgb([0, 0, 0]));
    }
}
