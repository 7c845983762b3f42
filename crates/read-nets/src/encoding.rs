//! Sinusoidal encodings: the transformer's positional encoding and the diffusion-time
//! embedding.

use candle_core::{DType, Device, Module, Result, Tensor};
use candle_nn::VarBuilder;

use crate::layers::{Activation, Mlp};

/// The positional-encoding table of "Attention is all you need" (`[len, dim]`, row p):
/// `pe[p, 2i] = sin(p / 10000^(2i/dim))`, `pe[p, 2i+1] = cos(p / 10000^(2i/dim))`.
///
/// `dim` must be even (checked by every config's validation).
pub fn positional_table(len: usize, dim: usize) -> Vec<f32> {
    let mut table = vec![0f32; len * dim];
    for p in 0..len {
        for i in 0..dim / 2 {
            let freq = (-(2.0 * i as f64) * (10000f64).ln() / dim as f64).exp();
            let angle = p as f64 * freq;
            table[p * dim + 2 * i] = angle.sin() as f32;
            table[p * dim + 2 * i + 1] = angle.cos() as f32;
        }
    }
    table
}

/// [`positional_table`] as a tensor `[len, dim]`.
pub fn positional_encoding(len: usize, dim: usize, device: &Device) -> Result<Tensor> {
    Tensor::from_vec(positional_table(len, dim), (len, dim), device)
}

/// Sinusoidal features of scalar times `t [B]` -> `[B, dim]`:
/// `[sin(s t f_k), cos(s t f_k)]` with `f_k = exp(-k ln(5000) / (dim/2 - 1))`,
/// `k = 0..dim/2` and s = `scale` (the authors' `StepEncoding`, with the scale added).
pub fn time_features(t: &Tensor, dim: usize, scale: f64) -> Result<Tensor> {
    let half = dim / 2;
    let step = if half > 1 { (5000f64).ln() / (half - 1) as f64 } else { 0.0 };
    let freqs: Vec<f32> = (0..half).map(|k| (-(k as f64) * step).exp() as f32).collect();
    let freqs = Tensor::from_vec(freqs, (1, half), t.device())?;
    let t = (t.to_dtype(DType::F32)?.reshape(((), 1))? * scale)?;
    let angles = t.broadcast_mul(&freqs)?;
    Tensor::cat(&[angles.sin()?, angles.cos()?], 1)
}

/// Enc^t: sinusoidal features of `time_scale * t` followed by an MLP `d -> d -> 2d -> d`
/// (GELU), as in the authors' `StepEncoding`.
#[derive(Debug, Clone)]
pub struct TimeEmbedding {
    mlp: Mlp,
    dim: usize,
    scale: f64,
}

impl TimeEmbedding {
    /// An embedding into `dim` features; weights under `mlp.*`.
    pub fn new(dim: usize, scale: f64, vb: VarBuilder<'_>) -> Result<Self> {
        let mlp = Mlp::new(&[dim, dim, 2 * dim, dim], Activation::Gelu, vb.pp("mlp"))?;
        Ok(TimeEmbedding { mlp, dim, scale })
    }

    /// `t [B]` -> `[B, dim]`.
    pub fn forward(&self, t: &Tensor) -> Result<Tensor> {
        self.mlp.forward(&time_features(t, self.dim, self.scale)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positional_table_golden_values() {
        let t = positional_table(3, 4);
        // p = 0: sin 0, cos 0 for both frequencies.
        assert_eq!(&t[0..4], &[0.0, 1.0, 0.0, 1.0]);
        // p = 2, i = 1: frequency 10000^(-2/4) = 0.01.
        assert!((t[8] - 2f32.sin()).abs() < 1e-6);
        assert!((t[10] - 0.02f32.sin()).abs() < 1e-6);
        assert!((t[11] - 0.02f32.cos()).abs() < 1e-6);
    }

    #[test]
    fn time_features_golden_values() {
        let t = Tensor::new(&[0.0f32, 0.5], &Device::Cpu).unwrap();
        let f = time_features(&t, 4, 1000.0).unwrap().to_vec2::<f32>().unwrap();
        assert_eq!(f[0], vec![0.0, 0.0, 1.0, 1.0]);
        // k = 1: f = exp(-ln 5000) = 1/5000; angle = 500 / 5000 = 0.1.
        assert!((f[1][0] - 500f32.sin()).abs() < 1e-4);
        assert!((f[1][1] - 0.1f32.sin()).abs() < 1e-6);
        assert!((f[1][3] - 0.1f32.cos()).abs() < 1e-6);
    }
}
