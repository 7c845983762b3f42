//! Seeded random tensors (candle's own CPU generator cannot be seeded reproducibly).

use candle_core::{Device, Shape, Tensor};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::error::Result;

/// A tensor of independent standard normal f32 values drawn from `rng`.
pub fn standard_normal(
    shape: impl Into<Shape>,
    rng: &mut impl Rng,
    device: &Device,
) -> Result<Tensor> {
    let shape = shape.into();
    let values: Vec<f32> = (0..shape.elem_count()).map(|_| StandardNormal.sample(rng)).collect();
    Ok(Tensor::from_vec(values, shape, device)?)
}

/// A tensor of independent uniform f32 values in `[lo, hi)` drawn from `rng`.
pub fn uniform(
    shape: impl Into<Shape>,
    lo: f32,
    hi: f32,
    rng: &mut impl Rng,
    device: &Device,
) -> Result<Tensor> {
    let shape = shape.into();
    let values: Vec<f32> = (0..shape.elem_count()).map(|_| rng.random_range(lo..hi)).collect();
    Ok(Tensor::from_vec(values, shape, device)?)
}
