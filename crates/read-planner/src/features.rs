//! Image features of a trained model: computed once per image, shared by retrieval and by
//! every refinement step.

use candle_core::{CpuStorage, Storage, Tensor};
use read_nets::sample_bilinear;

use crate::error::{PlannerError, Result};
use crate::model::Weights;

/// The encoder output of a batch of images.
#[derive(Debug, Clone)]
pub enum ImageFeatures {
    /// Enc^I's full-resolution map `[B, H, W, C]` (READ, READ-O and every baseline but
    /// READ-L; VINN's pixel mean of it is its BYOL representation).
    Map(Tensor),
    /// READ-L's pooled image tokens `[B, G^2, C]` on a `G x G` grid.
    Tokens {
        /// The tokens, row-major over the grid.
        tokens: Tensor,
        /// Grid side G.
        grid: usize,
    },
}

impl ImageFeatures {
    /// Encodes `images [B, H, W, 4]` with the model's image encoder (detached from the
    /// weights' autograd graph: features are for planning and retrieval, not training).
    pub fn encode(weights: &Weights, images: &Tensor) -> Result<Self> {
        Ok(match Self::encode_tracked(weights, images)? {
            ImageFeatures::Map(map) => ImageFeatures::Map(map.detach()),
            ImageFeatures::Tokens { tokens, grid } => {
                ImageFeatures::Tokens { tokens: tokens.detach(), grid }
            }
        })
    }

    fn encode_tracked(weights: &Weights, images: &Tensor) -> Result<Self> {
        if let Some(reverse) = weights.reverse() {
            return Ok(ImageFeatures::Map(reverse.encode_image(images)?));
        }
        if let Some(energy) = weights.energy() {
            return Ok(ImageFeatures::Map(energy.encode_image(images)?));
        }
        if let Some(byol) = weights.byol() {
            return Ok(ImageFeatures::Map(byol.encode_image(images)?));
        }
        let latent = weights
            .latent()
            .ok_or_else(|| PlannerError::InvalidData("the model has no image encoder".into()))?;
        Ok(ImageFeatures::Tokens {
            tokens: latent.image_tokens(images)?,
            grid: latent.config().pool_grid,
        })
    }

    /// The features as a spatial map `[B, h, w, C]` (READ-L's tokens reshaped to their
    /// grid), for trajectory-aligned sampling.
    pub fn spatial(&self) -> Result<Tensor> {
        match self {
            ImageFeatures::Map(map) => Ok(map.clone()),
            ImageFeatures::Tokens { tokens, grid } => {
                let (b, _, c) = tokens.dims3()?;
                Ok(tokens.reshape((b, *grid, *grid, c))?)
            }
        }
    }

    /// Rows `start..start + len` of the batch.
    pub fn narrow(&self, start: usize, len: usize) -> Result<Self> {
        Ok(match self {
            ImageFeatures::Map(map) => ImageFeatures::Map(map.narrow(0, start, len)?),
            ImageFeatures::Tokens { tokens, grid } => {
                ImageFeatures::Tokens { tokens: tokens.narrow(0, start, len)?, grid: *grid }
            }
        })
    }

    /// The batch repeated `times` times along its first axis (`[B, ..]` -> `[times * B,
    /// ..]`, row `i` of every copy the batch's row `i`).
    pub fn repeat(&self, times: usize) -> Result<Self> {
        Ok(match self {
            ImageFeatures::Map(map) => ImageFeatures::Map(map.repeat((times, 1, 1, 1))?),
            ImageFeatures::Tokens { tokens, grid } => {
                ImageFeatures::Tokens { tokens: tokens.repeat((times, 1, 1))?, grid: *grid }
            }
        })
    }

    /// Features sampled along uv trajectories: `uv [B, S, 2]` -> `[B, S, C]`.
    pub fn along(&self, uv: &Tensor) -> Result<Tensor> {
        Ok(sample_bilinear(&self.spatial()?, uv)?)
    }

    /// The global embedding: the mean of the spatial map over its pixels, `[B, C]`.
    pub fn global_embedding(&self) -> Result<Tensor> {
        pixel_mean(&self.spatial()?)
    }
}

/// `map.mean(2)?.mean(1)?` of a map `[B, H, W, C]`, bit for bit, computed on the f32 slice
/// of a contiguous CPU map: the same sums in the same order (each row's pixels, then the
/// rows, each scaled as candle's `mean` scales), without candle's strided reduction over
/// the middle axes, which was a plan's largest cost outside the networks.
fn pixel_mean(map: &Tensor) -> Result<Tensor> {
    let (b, h, w, c) = map.dims4()?;
    let (storage, layout) = map.storage_and_layout();
    let values = match (&*storage, layout.contiguous_offsets()) {
        (Storage::Cpu(CpuStorage::F32(data)), Some((start, end))) => &data[start..end],
        _ => {
            drop(storage);
            return Ok(map.mean(2)?.mean(1)?);
        }
    };
    let (row_scale, column_scale) = ((1.0 / w as f64) as f32, (1.0 / h as f64) as f32);
    let mut out = Vec::with_capacity(b * c);
    let mut row = vec![0f32; c];
    for image in values.chunks_exact(h * w * c) {
        let mut total = vec![0f32; c];
        for pixels in image.chunks_exact(w * c) {
            row.fill(0.0);
            for pixel in pixels.chunks_exact(c) {
                row.iter_mut().zip(pixel).for_each(|(r, p)| *r += p);
            }
            // candle's `mean` multiplies by the reciprocal and adds 0 (its affine map).
            total.iter_mut().zip(&row).for_each(|(t, r)| *t += r * row_scale + 0.0);
        }
        out.extend(total.iter().map(|t| t * column_scale + 0.0));
    }
    Ok(Tensor::from_vec(out, (b, c), map.device())?)
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Var};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;

    fn bits(x: &Tensor) -> Vec<u32> {
        x.flatten_all().unwrap().to_vec1::<f32>().unwrap().iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn the_pixel_mean_is_candles_mean_over_rows_and_columns_bit_for_bit() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let map = read_nets::standard_normal((3, 7, 11, 5), &mut rng, &Device::Cpu).unwrap();
        let expected = map.mean(2).unwrap().mean(1).unwrap();
        let fast = pixel_mean(&map).unwrap();
        assert_eq!(fast.dims(), &[3, 5]);
        assert_eq!(bits(&fast), bits(&expected));
        // A strided map takes candle's path, with the same result.
        let strided = Var::from_tensor(&map).unwrap().as_tensor().transpose(1, 2).unwrap();
        let strided_mean = pixel_mean(&strided).unwrap();
        assert_eq!(bits(&strided_mean), bits(&strided.mean(2).unwrap().mean(1).unwrap()));
    }
}
