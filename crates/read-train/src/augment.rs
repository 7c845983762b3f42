//! Random image shifts for training, with the motion's pixel coordinates shifted alike.
//!
//! A practitioner's first defence against a denoiser that memorises a few hundred scenes
//! is image augmentation; for pixel-aligned policies the standard one is a random shift of
//! a few pixels with the border replicated (DrQ, Diffusion Policy's random crop). READ's
//! reverse network reads image features *at the motion's pixel coordinates* (STE), so a
//! shifted image alone would teach it that the gripper path and the scene disagree; here
//! every task-space motion of a training sample moves with its image: a shift of the image
//! content by `(dx, dy)` pixels adds `2 dx / (W - 1)` to every pose's `u` and `2 dy / (H - 1)`
//! to its `v` (the align-corners convention of [`read_motion::Pose`]). The pair is what the
//! camera would have seen with its principal point moved by `(dx, dy)`: depth and
//! orientation are unchanged. Planning never shifts.

use candle_core::{Device, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use read_motion::{POSE_DIM, POSE_UV};

use crate::error::{PlannerError, Result};
use read_planner::IMAGE_CHANNELS;

/// The integer shift of one training image's content, in pixels: `dx` to the right, `dy`
/// down.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageShift {
    /// Columns to the right (negative: to the left).
    pub dx: i32,
    /// Rows down (negative: up).
    pub dy: i32,
}

impl ImageShift {
    /// Draws `n` shifts uniformly from `[-max, max]^2`; draws nothing when `max` is 0, so
    /// runs without augmentation keep their random streams.
    pub fn draw(max: u32, n: usize, rng: &mut ChaCha8Rng) -> Vec<ImageShift> {
        if max == 0 {
            return Vec::new();
        }
        let m = max as i32;
        (0..n)
            .map(|_| ImageShift { dx: rng.random_range(-m..=m), dy: rng.random_range(-m..=m) })
            .collect()
    }

    /// The change of the normalised image coordinates `(u, v)` on an `[h, w]` image.
    pub fn uv_offset(self, [h, w]: [usize; 2]) -> [f32; 2] {
        let step = |n: usize| if n > 1 { 2.0 / (n - 1) as f32 } else { 0.0 };
        [self.dx as f32 * step(w), self.dy as f32 * step(h)]
    }
}

/// Shifts the content of one channels-last `[h, w, c]` image by `shift`, replicating the
/// border: `out[r][col] = src[clamp(r - dy)][clamp(col - dx)]`.
pub fn shift_image(src: &[f32], dst: &mut [f32], [h, w]: [usize; 2], c: usize, shift: ImageShift) {
    debug_assert_eq!(src.len(), h * w * c);
    debug_assert_eq!(dst.len(), src.len());
    let clamp = |x: i64, n: usize| x.clamp(0, n as i64 - 1) as usize;
    for r in 0..h {
        let sr = clamp(r as i64 - i64::from(shift.dy), h);
        for col in 0..w {
            let sc = clamp(col as i64 - i64::from(shift.dx), w);
            let from = (sr * w + sc) * c;
            let to = (r * w + col) * c;
            dst[to..to + c].copy_from_slice(&src[from..from + c]);
        }
    }
}

/// Shifts a batch of channels-last images `[B, H, W, 4]`, row `i` by `shifts[i]`.
pub fn shift_images(images: &Tensor, shifts: &[ImageShift]) -> Result<Tensor> {
    let (b, h, w, c) = images.dims4()?;
    check_batch("images", b, shifts)?;
    if c != IMAGE_CHANNELS {
        return Err(PlannerError::InvalidInput {
            name: "images",
            reason: format!("{c} channels, expected {IMAGE_CHANNELS}"),
        });
    }
    let src = images.flatten_all()?.to_vec1::<f32>()?;
    let mut dst = vec![0.0f32; src.len()];
    let n = h * w * c;
    for ((s, d), &shift) in src.chunks_exact(n).zip(dst.chunks_exact_mut(n)).zip(shifts) {
        shift_image(s, d, [h, w], c, shift);
    }
    Ok(Tensor::from_vec(dst, (b, h, w, c), images.device())?)
}

/// Adds each row's `(u, v)` offset to every pose of a `[B, S, 10]` motion batch, so the
/// motions follow their images shifted by [`shift_images`].
pub fn shift_motions(
    motions: &Tensor,
    shifts: &[ImageShift],
    image_size: [usize; 2],
) -> Result<Tensor> {
    let (b, _, d) = motions.dims3()?;
    check_batch("motions", b, shifts)?;
    if d != POSE_DIM {
        return Err(PlannerError::InvalidInput {
            name: "motions",
            reason: format!("{d} numbers per pose, expected {POSE_DIM}"),
        });
    }
    let mut offsets = vec![0.0f32; b * POSE_DIM];
    for (row, &shift) in offsets.chunks_exact_mut(POSE_DIM).zip(shifts) {
        row[POSE_UV].copy_from_slice(&shift.uv_offset(image_size));
    }
    let offsets =
        Tensor::from_vec(offsets, (b, 1, POSE_DIM), &Device::Cpu)?.to_device(motions.device())?;
    Ok(motions.broadcast_add(&offsets)?)
}

fn check_batch(name: &'static str, rows: usize, shifts: &[ImageShift]) -> Result<()> {
    if rows != shifts.len() {
        return Err(PlannerError::InvalidInput {
            name,
            reason: format!("{rows} rows but {} shifts", shifts.len()),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use read_nets::sample_bilinear;

    use super::*;

    /// A 3x4 single-channel image numbered 0..12 row by row.
    fn numbered() -> Vec<f32> {
        (0..12).map(|v| v as f32).collect()
    }

    #[test]
    fn shifting_right_and_down_replicates_the_top_and_left_borders() {
        let mut out = vec![0.0; 12];
        shift_image(&numbered(), &mut out, [3, 4], 1, ImageShift { dx: 1, dy: 1 });
        #[rustfmt::skip]
        let expected = [
            0.0, 0.0, 1.0, 2.0,
            0.0, 0.0, 1.0, 2.0,
            4.0, 4.0, 5.0, 6.0,
        ];
        assert_eq!(out, expected);
    }

    #[test]
    fn shifting_left_and_up_replicates_the_bottom_and_right_borders() {
        let mut out = vec![0.0; 12];
        shift_image(&numbered(), &mut out, [3, 4], 1, ImageShift { dx: -2, dy: -1 });
        #[rustfmt::skip]
        let expected = [
            6.0, 7.0, 7.0, 7.0,
            10.0, 11.0, 11.0, 11.0,
            10.0, 11.0, 11.0, 11.0,
        ];
        assert_eq!(out, expected);
    }

    #[test]
    fn a_zero_shift_is_the_identity_and_no_augmentation_draws_nothing() {
        let mut out = vec![0.0; 12];
        shift_image(&numbered(), &mut out, [3, 4], 1, ImageShift { dx: 0, dy: 0 });
        assert_eq!(out, numbered());
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut untouched = rng.clone();
        assert!(ImageShift::draw(0, 8, &mut rng).is_empty());
        assert_eq!(rng.random::<u64>(), untouched.random::<u64>());
    }

    #[test]
    fn drawn_shifts_stay_within_the_bound_and_reach_both_ends() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let shifts = ImageShift::draw(2, 500, &mut rng);
        assert!(shifts.iter().all(|s| s.dx.abs() <= 2 && s.dy.abs() <= 2));
        for v in [-2, 2] {
            assert!(shifts.iter().any(|s| s.dx == v) && shifts.iter().any(|s| s.dy == v));
        }
    }

    /// The point of shifting the motion with its image: the STE reads the same features
    /// at the shifted pose as at the original one (away from the replicated border).
    #[test]
    fn the_ste_reads_the_same_features_at_the_shifted_pose_of_the_shifted_image() {
        let (h, w, c) = (8usize, 10usize, 4usize);
        let image: Vec<f32> = (0..h * w * c).map(|i| ((i * 37) % 101) as f32 / 101.0).collect();
        let images = Tensor::from_vec(image, (1, h, w, c), &Device::Cpu).unwrap();
        // Two poses well inside the image, off the pixel grid.
        let mut pose = vec![0.0f32; 2 * POSE_DIM];
        pose[0] = -0.21;
        pose[1] = 0.13;
        pose[POSE_DIM] = 0.05;
        pose[POSE_DIM + 1] = -0.3;
        let motions = Tensor::from_vec(pose, (1, 2, POSE_DIM), &Device::Cpu).unwrap();
        let shift = [ImageShift { dx: 2, dy: -1 }];
        let shifted_images = shift_images(&images, &shift).unwrap();
        let shifted_motions = shift_motions(&motions, &shift, [h, w]).unwrap();
        let read = |img: &Tensor, m: &Tensor| -> Vec<f32> {
            sample_bilinear(img, &m.narrow(2, 0, 2).unwrap())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap()
        };
        let before = read(&images, &motions);
        let after = read(&shifted_images, &shifted_motions);
        for (a, b) in before.iter().zip(&after) {
            assert!((a - b).abs() < 1e-5, "{before:?} against {after:?}");
        }
        // Only u and v moved.
        let delta = (shifted_motions - &motions).unwrap().flatten_all().unwrap();
        let delta: Vec<f32> = delta.to_vec1().unwrap();
        assert!((delta[0] - 4.0 / 9.0).abs() < 1e-6 && (delta[1] + 2.0 / 7.0).abs() < 1e-6);
        assert!(delta[2..POSE_DIM].iter().all(|&d| d == 0.0));
    }

    #[test]
    fn a_batch_with_the_wrong_number_of_shifts_is_an_error_naming_it() {
        let images =
            Tensor::zeros((2, 3, 3, IMAGE_CHANNELS), candle_core::DType::F32, &Device::Cpu)
                .unwrap();
        let err = shift_images(&images, &[ImageShift { dx: 1, dy: 0 }]).unwrap_err();
        assert!(err.to_string().contains("2 rows but 1 shifts"), "{err}");
    }
}
