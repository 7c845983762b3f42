//! VINN: a BYOL image embedding trained on the database images, then locally weighted
//! regression over the nearest demonstrations.

use candle_core::{Device, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use read_nets::{ByolNet, byol_loss};
use serde::{Deserialize, Serialize};

use crate::data::IMAGE_CHANNELS;
use crate::error::{PlannerError, Result, invalid};

/// VINN's settings: the regression and BYOL's augmentations (the authors' values where
/// their code has them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VinnSettings {
    /// Demonstrations the regression averages (k).
    pub neighbours: usize,
    /// Weights `softmax(-d / temperature)` of the mean squared embedding distances d.
    pub temperature: f64,
    /// BYOL's target network: the exponential moving average of the online weights with
    /// this decay (the trainer's weight average; `read-cli train --ema` overrides it).
    pub target_decay: f64,
    /// Random resized crop: the smallest fraction of the image area kept.
    pub crop_scale_min: f64,
    /// Probability of a colour jitter (brightness, contrast, saturation; RGB only).
    pub jitter_probability: f64,
    /// Jitter strength: each factor is drawn from `[1 - s, 1 + s]`.
    pub jitter_strength: f64,
    /// Probability of turning the RGB channels to grey.
    pub grayscale_probability: f64,
    /// Probability of a 3x3 Gaussian blur of the RGB channels (sigma drawn from [1, 2]).
    pub blur_probability: f64,
}

impl Default for VinnSettings {
    /// k = 5 with softmin weights (ALGORITHMS.md); the authors' BYOL augmentations:
    /// crop scale 0.6 to 1, colour jitter 0.8 with probability 0.3, greyscale 0.2, blur 0.2;
    /// target decay 0.99.
    fn default() -> Self {
        VinnSettings {
            neighbours: 5,
            temperature: 1.0,
            target_decay: 0.99,
            crop_scale_min: 0.6,
            jitter_probability: 0.3,
            jitter_strength: 0.8,
            grayscale_probability: 0.2,
            blur_probability: 0.2,
        }
    }
}

impl VinnSettings {
    pub(crate) fn validate(&self) -> Result<()> {
        if self.neighbours == 0 {
            return Err(invalid("baselines.vinn.neighbours", "must be at least 1"));
        }
        let positive = |name: &str, x: f64| {
            if x.is_finite() && x > 0.0 {
                Ok(())
            } else {
                Err(invalid(name, format!("must be finite and positive, got {x}")))
            }
        };
        positive("baselines.vinn.temperature", self.temperature)?;
        let unit = |name: &str, x: f64| {
            if x.is_finite() && (0.0..=1.0).contains(&x) {
                Ok(())
            } else {
                Err(invalid(name, format!("must be in [0, 1], got {x}")))
            }
        };
        unit("baselines.vinn.target_decay", self.target_decay)?;
        positive("baselines.vinn.crop_scale_min", self.crop_scale_min)?;
        unit("baselines.vinn.crop_scale_min", self.crop_scale_min)?;
        unit("baselines.vinn.jitter_probability", self.jitter_probability)?;
        unit("baselines.vinn.jitter_strength", self.jitter_strength)?;
        unit("baselines.vinn.grayscale_probability", self.grayscale_probability)?;
        unit("baselines.vinn.blur_probability", self.blur_probability)
    }
}

/// Locally weighted regression: the motions `motions[i]` (flat, equal lengths) averaged
/// with weights `softmax(-d_i / temperature)` of their distances `d_i`.
pub fn locally_weighted_mean(
    distances: &[f32],
    motions: &[&[f32]],
    temperature: f64,
) -> Result<Vec<f32>> {
    let Some(first) = motions.first() else {
        return Err(PlannerError::InvalidData("no neighbours to average".into()));
    };
    if distances.len() != motions.len() || motions.iter().any(|m| m.len() != first.len()) {
        return Err(PlannerError::InvalidData(format!(
            "{} distances for {} motions of unequal or mismatched lengths",
            distances.len(),
            motions.len()
        )));
    }
    let nearest = distances.iter().copied().fold(f32::INFINITY, f32::min);
    if !nearest.is_finite() {
        return Err(PlannerError::InvalidData("a neighbour's distance is not finite".into()));
    }
    // Shifted by the smallest distance: the same weights, no underflow.
    let raw: Vec<f64> =
        distances.iter().map(|&d| (-(f64::from(d - nearest)) / temperature).exp()).collect();
    let total: f64 = raw.iter().sum();
    let mut out = vec![0.0f64; first.len()];
    for (w, m) in raw.iter().zip(motions) {
        for (o, &x) in out.iter_mut().zip(m.iter()) {
            *o += w / total * f64::from(x);
        }
    }
    Ok(out.into_iter().map(|x| x as f32).collect())
}

/// One randomly augmented view of a channels-last `[h, w, 4]` image (RGB, depth): a random
/// resized crop of every channel, then on RGB a colour jitter, greyscale and blur, each
/// with its probability (BYOL's augmentations; depth is only cropped).
pub fn augmented_view(
    image: &[f32],
    [h, w]: [usize; 2],
    settings: &VinnSettings,
    rng: &mut ChaCha8Rng,
) -> Vec<f32> {
    let c = IMAGE_CHANNELS;
    // Random resized crop: area fraction and aspect ratio as torchvision draws them.
    let scale = rng.random_range(settings.crop_scale_min..=1.0);
    let log_ratio = rng.random_range((3.0f64 / 4.0).ln()..=(4.0f64 / 3.0).ln());
    let ratio = log_ratio.exp();
    let area = scale * (h * w) as f64;
    let cw = (area * ratio).sqrt().clamp(1.0, w as f64);
    let ch = (area / ratio).sqrt().clamp(1.0, h as f64);
    let top = rng.random_range(0.0..=(h as f64 - ch));
    let left = rng.random_range(0.0..=(w as f64 - cw));
    let mut out = vec![0.0f32; h * w * c];
    for r in 0..h {
        let y = (top + (r as f64 + 0.5) * ch / h as f64 - 0.5).clamp(0.0, (h - 1) as f64);
        let (y0, fy) = (y.floor() as usize, (y - y.floor()) as f32);
        let y1 = (y0 + 1).min(h - 1);
        for col in 0..w {
            let x = (left + (col as f64 + 0.5) * cw / w as f64 - 0.5).clamp(0.0, (w - 1) as f64);
            let (x0, fx) = (x.floor() as usize, (x - x.floor()) as f32);
            let x1 = (x0 + 1).min(w - 1);
            for k in 0..c {
                let at = |yy: usize, xx: usize| image[(yy * w + xx) * c + k];
                let top_row = at(y0, x0) * (1.0 - fx) + at(y0, x1) * fx;
                let bottom_row = at(y1, x0) * (1.0 - fx) + at(y1, x1) * fx;
                out[(r * w + col) * c + k] = top_row * (1.0 - fy) + bottom_row * fy;
            }
        }
    }
    let grey = |p: &[f32]| 0.299 * p[0] + 0.587 * p[1] + 0.114 * p[2];
    if rng.random_bool(settings.jitter_probability) {
        let s = settings.jitter_strength;
        let mut factor = || rng.random_range((1.0 - s).max(0.0)..=1.0 + s) as f32;
        let (brightness, contrast, saturation) = (factor(), factor(), factor());
        for p in out.chunks_exact_mut(c) {
            for v in &mut p[..3] {
                *v = (*v * brightness).clamp(0.0, 1.0);
            }
        }
        let mean = out.chunks_exact(c).map(grey).sum::<f32>() / (h * w) as f32;
        for p in out.chunks_exact_mut(c) {
            for v in &mut p[..3] {
                *v = ((*v - mean) * contrast + mean).clamp(0.0, 1.0);
            }
            let g = grey(p);
            for v in &mut p[..3] {
                *v = ((*v - g) * saturation + g).clamp(0.0, 1.0);
            }
        }
    }
    if rng.random_bool(settings.grayscale_probability) {
        for p in out.chunks_exact_mut(c) {
            let g = grey(p);
            p[..3].fill(g);
        }
    }
    if rng.random_bool(settings.blur_probability) {
        let sigma = rng.random_range(1.0f32..=2.0);
        let taps =
            [(-1.0 / (2.0 * sigma * sigma)).exp(), 1.0, (-1.0 / (2.0 * sigma * sigma)).exp()];
        let norm: f32 = taps.iter().sum();
        let src = out.clone();
        for r in 0..h {
            for col in 0..w {
                for k in 0..3 {
                    let mut acc = 0.0;
                    for (dy, wy) in taps.iter().enumerate() {
                        let yy = (r + dy).saturating_sub(1).min(h - 1);
                        for (dx, wx) in taps.iter().enumerate() {
                            let xx = (col + dx).saturating_sub(1).min(w - 1);
                            acc += wy * wx * src[(yy * w + xx) * c + k];
                        }
                    }
                    out[(r * w + col) * c + k] = acc / (norm * norm);
                }
            }
        }
    }
    out
}

/// Two augmented views of each image of `images` (flat `[B, h, w, 4]`), as two tensors.
pub fn two_views(
    images: &[f32],
    size: [usize; 2],
    settings: &VinnSettings,
    rng: &mut ChaCha8Rng,
    device: &Device,
) -> Result<(Tensor, Tensor)> {
    let per = size[0] * size[1] * IMAGE_CHANNELS;
    let b = images.len() / per;
    let (mut first, mut second) =
        (Vec::with_capacity(images.len()), Vec::with_capacity(images.len()));
    for image in images.chunks_exact(per) {
        first.extend(augmented_view(image, size, settings, rng));
        second.extend(augmented_view(image, size, settings, rng));
    }
    let shape = (b, size[0], size[1], IMAGE_CHANNELS);
    Ok((Tensor::from_vec(first, shape, device)?, Tensor::from_vec(second, shape, device)?))
}

/// BYOL's symmetric loss of the online network against the target on two views:
/// `L(q(g(y1)), g'(y2')) + L(q(g(y2)), g'(y1'))`.
pub fn byol_objective(
    online: &ByolNet,
    target: &ByolNet,
    first: &Tensor,
    second: &Tensor,
) -> Result<Tensor> {
    let one = byol_loss(&online.predict(first)?, &target.project(second)?)?;
    let two = byol_loss(&online.predict(second)?, &target.project(first)?)?;
    Ok((one + two)?)
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    #[test]
    fn the_regression_is_the_softmin_weighted_mean() {
        // d = 0, 1, 2 at temperature 1: weights e^0, e^-1, e^-2 over their sum.
        let motions: [&[f32]; 3] = [&[1.0, 0.0], &[0.0, 1.0], &[3.0, 3.0]];
        let got = locally_weighted_mean(&[0.5, 1.5, 2.5], &motions, 1.0).unwrap();
        let w = [1.0f64, (-1.0f64).exp(), (-2.0f64).exp()];
        let total: f64 = w.iter().sum();
        let want = [(w[0] + 3.0 * w[2]) / total, (w[1] + 3.0 * w[2]) / total];
        for (g, e) in got.iter().zip(want) {
            assert!((f64::from(*g) - e).abs() < 1e-6, "{got:?} vs {want:?}");
        }
        // A high temperature is the plain mean, a low one the nearest motion.
        let mean = locally_weighted_mean(&[0.5, 1.5, 2.5], &motions, 1e9).unwrap();
        assert!((mean[0] - 4.0 / 3.0).abs() < 1e-5);
        let nearest = locally_weighted_mean(&[0.5, 1.5, 2.5], &motions, 1e-3).unwrap();
        assert_eq!(nearest, vec![1.0, 0.0]);
        assert!(locally_weighted_mean(&[1.0], &motions, 1.0).is_err());
        assert!(locally_weighted_mean(&[f32::NAN, f32::NAN, f32::NAN], &motions, 1.0).is_err());
    }

    #[test]
    fn views_differ_keep_the_value_range_and_depth_is_only_cropped() {
        let size = [16, 16];
        let image: Vec<f32> = (0..16 * 16 * 4).map(|i| ((i * 37) % 101) as f32 / 100.0).collect();
        let settings = VinnSettings {
            jitter_probability: 1.0,
            grayscale_probability: 0.0,
            blur_probability: 1.0,
            ..VinnSettings::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let a = augmented_view(&image, size, &settings, &mut rng);
        let b = augmented_view(&image, size, &settings, &mut rng);
        assert_ne!(a, b);
        assert!(a.iter().all(|x| (0.0..=1.0).contains(x)));
        // Without any augmentation but a full-size crop, the view is the image.
        let none = VinnSettings {
            crop_scale_min: 1.0,
            jitter_probability: 0.0,
            grayscale_probability: 0.0,
            blur_probability: 0.0,
            ..VinnSettings::default()
        };
        // A constant image stays constant under any crop.
        let flat = vec![0.25f32; 16 * 16 * 4];
        for seed in 0..5 {
            let v = augmented_view(&flat, size, &none, &mut ChaCha8Rng::seed_from_u64(seed));
            assert!(v.iter().all(|x| (x - 0.25).abs() < 1e-6));
        }
        // Greyscale makes R = G = B and leaves depth alone.
        let grey = VinnSettings { grayscale_probability: 1.0, ..none };
        let v = augmented_view(&image, size, &grey, &mut ChaCha8Rng::seed_from_u64(1));
        let crop = augmented_view(&image, size, &none, &mut ChaCha8Rng::seed_from_u64(1));
        for (p, q) in v.chunks_exact(4).zip(crop.chunks_exact(4)) {
            assert!((p[0] - p[1]).abs() < 1e-6 && (p[1] - p[2]).abs() < 1e-6);
            assert_eq!(p[3], q[3]);
        }
    }
}
