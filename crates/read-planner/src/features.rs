//! Image features of a trained model: computed once per image, shared by retrieval and by
//! every refinement step.

use candle_core::Tensor;
use read_nets::{ops::pixel_mean, sample_bilinear};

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
        Ok(pixel_mean(&self.spatial()?)?)
    }
}
