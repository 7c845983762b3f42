//! The linear motion VAE's closed-form fit: probabilistic PCA in its noise-free limit.
//!
//! The authors' transformer VAE, trained by gradient descent at this project's budgets,
//! reconstructs read-sim's motions no better than their first four principal components do
//! (docs/results/README.md, "What the VAE's floor is made of"). Probabilistic PCA is the
//! linear-Gaussian VAE whose maximum-likelihood solution is known in closed form; as its
//! observation noise goes to zero, its posterior mean is the projection on the leading
//! principal components, which is the linear map of least reconstruction error. The fit
//! below computes it in the metric of the VAE's own loss (each key's squared error weighed
//! as [`crate::MotionVae::loss`] weighs it), and whitens the components so that the
//! training motions' latents have the prior's zero mean and unit variance.

use candle_core::{Device, Tensor};
use nalgebra::DMatrix;

use crate::config::{MotionVaeConfig, POSE_DIM, PoseKey, VaeCodec};
use crate::error::{NetsError, Result, invalid};

/// A component whose spread is below this fraction of the largest one's carries no
/// motion: it gets no latent (its encoder row and decoder column are zero).
const DEGENERATE_SPREAD: f64 = 1e-9;

/// The values of a linear VAE's two affine maps ([`VaeCodec::Linear`]).
#[derive(Debug, Clone)]
pub struct LinearVaeWeights {
    /// `encoder.linear.weight`, `[d, S * 10]`.
    pub encoder_weight: Tensor,
    /// `encoder.linear.bias`, `[d]`.
    pub encoder_bias: Tensor,
    /// `decoder.linear.weight`, `[S * 10, d]`.
    pub decoder_weight: Tensor,
    /// `decoder.linear.bias`, `[S * 10]`: the mean training motion.
    pub decoder_bias: Tensor,
}

impl LinearVaeWeights {
    /// Each tensor with the name of the [`crate::MotionVae`] weight it is.
    pub fn named(&self) -> [(&'static str, &Tensor); 4] {
        [
            ("encoder.linear.weight", &self.encoder_weight),
            ("encoder.linear.bias", &self.encoder_bias),
            ("decoder.linear.weight", &self.decoder_weight),
            ("decoder.linear.bias", &self.decoder_bias),
        ]
    }
}

/// Fits the linear VAE of `cfg` to `motions` (flat, `n * S * 10` values in read-motion's
/// pose layout): `Enc(M) = diag(1 / s) V^T W (M - mean)`, `Dec(z) = mean + W^-1 V diag(s) z`,
/// where `W` weighs every value as the VAE's loss does and `V`, `s` are the leading
/// `latent_dim` right singular vectors and spreads of the weighed, centred motions.
pub fn fit_linear_vae(
    cfg: &MotionVaeConfig,
    motions: &[f32],
    device: &Device,
) -> Result<LinearVaeWeights> {
    if cfg.codec != VaeCodec::Linear {
        return Err(invalid(
            "codec",
            format!("fitting a linear VAE needs the linear codec, got {}", cfg.codec),
        ));
    }
    let flat = cfg.horizon * POSE_DIM;
    if motions.is_empty() || !motions.len().is_multiple_of(flat) {
        return Err(NetsError::InputShape {
            name: "motions",
            expected: format!(
                "a positive multiple of {flat} values (S = {}, 10 per pose)",
                cfg.horizon
            ),
            actual: vec![motions.len()],
        });
    }
    if let Some(index) = motions.iter().position(|v| !v.is_finite()) {
        return Err(NetsError::NonFinite { name: "motions", index });
    }
    let n = motions.len() / flat;
    let weights = value_weights(cfg);
    let mut mean = vec![0f64; flat];
    for motion in motions.chunks_exact(flat) {
        for (m, &v) in mean.iter_mut().zip(motion) {
            *m += f64::from(v);
        }
    }
    mean.iter_mut().for_each(|m| *m /= n as f64);
    let centred = DMatrix::from_fn(n, flat, |i, e| {
        (f64::from(motions[i * flat + e]) - mean[e]) * weights[e % POSE_DIM]
    });
    let svd = centred.svd(false, true);
    let v_t = svd.v_t.ok_or_else(|| invalid("motions", "the SVD did not converge"))?;
    let mut order: Vec<usize> = (0..svd.singular_values.len()).collect();
    order.sort_by(|&a, &b| svd.singular_values[b].total_cmp(&svd.singular_values[a]));
    let k = cfg.latent_dim;
    let largest = order.first().map_or(0.0, |&j| svd.singular_values[j]);
    let spreads: Vec<f64> = (0..k)
        .map(|j| {
            order.get(j).map_or(0.0, |&c| {
                let sigma = svd.singular_values[c];
                if sigma > DEGENERATE_SPREAD * largest { sigma / (n as f64).sqrt() } else { 0.0 }
            })
        })
        .collect();
    let mut encoder = vec![0f32; k * flat];
    let mut decoder = vec![0f32; flat * k];
    for (j, &spread) in spreads.iter().enumerate() {
        if spread == 0.0 {
            continue;
        }
        let row = order[j];
        for e in 0..flat {
            let (direction, w) = (v_t[(row, e)], weights[e % POSE_DIM]);
            encoder[j * flat + e] = (direction * w / spread) as f32;
            decoder[e * k + j] = (direction * spread / w) as f32;
        }
    }
    let encoder_bias: Vec<f32> = (0..k)
        .map(|j| -(0..flat).map(|e| f64::from(encoder[j * flat + e]) * mean[e]).sum::<f64>() as f32)
        .collect();
    let mean: Vec<f32> = mean.iter().map(|&m| m as f32).collect();
    Ok(LinearVaeWeights {
        encoder_weight: Tensor::from_vec(encoder, (k, flat), device)?,
        encoder_bias: Tensor::from_vec(encoder_bias, k, device)?,
        decoder_weight: Tensor::from_vec(decoder, (flat, k), device)?,
        decoder_bias: Tensor::from_vec(mean, flat, device)?,
    })
}

/// The square root of the weight the VAE's loss gives one value of each pose column: the
/// key's weight over its number of values (each key's term is a mean over them).
fn value_weights(cfg: &MotionVaeConfig) -> [f64; POSE_DIM] {
    let mut weights = [0f64; POSE_DIM];
    for key in PoseKey::ALL {
        let weight = match key {
            PoseKey::Uv => cfg.uv_weight,
            PoseKey::Z => cfg.depth_weight,
            PoseKey::Rot | PoseKey::Grip => 1.0,
        };
        for column in key.range() {
            weights[column] = (weight / key.dim() as f64).sqrt();
        }
    }
    weights
}
