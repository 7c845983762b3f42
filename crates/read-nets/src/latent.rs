//! READ-L's reverse network over motion-VAE latents.

use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

use crate::config::{LatentReverseConfig, Validate};
use crate::encoding::{TimeEmbedding, positional_encoding};
use crate::error::Result;
use crate::layers::{Activation, Mlp};
use crate::reverse::{check_finite, check_shape};
use crate::transformer::TransformerEncoder;
use crate::unet::ImageEncoder;

/// Average-pools features `[B, H, W, C]` to a `grid x grid` map and flattens it into image
/// tokens `[B, grid^2, C]` (row-major). `grid` must divide H and W.
pub fn pool_image_tokens(features: &Tensor, grid: usize) -> Result<Tensor> {
    let (b, h, w, c) = features.dims4()?;
    if grid == 0 || !h.is_multiple_of(grid) || !w.is_multiple_of(grid) {
        return Err(crate::error::invalid(
            "pool_grid",
            format!("{grid} does not divide the {h}x{w} feature map"),
        ));
    }
    let (ph, pw) = (h / grid, w / grid);
    let pooled = features.reshape((b, grid, ph, grid, pw, c))?.mean(4)?.mean(2)?;
    Ok(pooled.reshape((b, grid * grid, c))?)
}

/// The READ-L reverse network: predicts the clean latent `z^0` from a noisy latent `z(t)`,
/// t and pooled image tokens (no STE: a latent has no image coordinates).
///
/// Tokens: `[latent token, time token]` (+ PE(0), PE(1)) followed by the `G^2` image
/// tokens (+ PE(0..G^2)), as in the authors' `Latent_Transformer_Predictor`; the latent
/// token is `MLP(z)` (`z -> z -> d`, GELU after both layers); the output MLP
/// `d -> h -> h -> latent` on the first output token is added to the input latent.
#[derive(Debug, Clone)]
pub struct LatentReverseNet {
    cfg: LatentReverseConfig,
    image_encoder: ImageEncoder,
    latent_embed: Mlp,
    time_embed: TimeEmbedding,
    encoder: TransformerEncoder,
    head: Mlp,
    positions: Tensor,
}

impl LatentReverseNet {
    /// Builds the network (validating `cfg`).
    pub fn new(cfg: &LatentReverseConfig, vb: VarBuilder<'_>) -> Result<Self> {
        cfg.validate()?;
        let d = cfg.transformer.d_model;
        let z = cfg.latent_dim;
        let tokens = (cfg.pool_grid * cfg.pool_grid).max(2);
        Ok(LatentReverseNet {
            cfg: cfg.clone(),
            image_encoder: ImageEncoder::new(&cfg.image, vb.pp("image_encoder"))?,
            latent_embed: Mlp::new_activated(&[z, z, d], Activation::Gelu, vb.pp("latent_embed"))?,
            time_embed: TimeEmbedding::new(d, cfg.time_scale, vb.pp("time_embed"))?,
            encoder: TransformerEncoder::new(&cfg.transformer, vb.pp("transformer"))?,
            head: Mlp::new(
                &[d, cfg.head_hidden, cfg.head_hidden, z],
                Activation::Gelu,
                vb.pp("head"),
            )?,
            positions: positional_encoding(tokens, d, vb.device())?.to_dtype(vb.dtype())?,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &LatentReverseConfig {
        &self.cfg
    }

    /// Image tokens for `images [B, H, W, 4]`: `[B, G^2, d]` (without PE). Compute once
    /// per image and reuse across diffusion steps.
    pub fn image_tokens(&self, images: &Tensor) -> Result<Tensor> {
        let features = self.image_encoder.encode(images)?;
        pool_image_tokens(&features, self.cfg.pool_grid)
    }

    /// `images [B, H, W, 4]`, `latents [B, z]`, `t [B]` -> predicted clean latents `[B, z]`.
    pub fn forward(&self, images: &Tensor, latents: &Tensor, t: &Tensor) -> Result<Tensor> {
        let tokens = self.image_tokens(images)?;
        self.forward_with_tokens(&tokens, latents, t)
    }

    /// As [`LatentReverseNet::forward`], from precomputed image tokens `[B, G^2, d]`.
    pub fn forward_with_tokens(
        &self,
        image_tokens: &Tensor,
        latents: &Tensor,
        t: &Tensor,
    ) -> Result<Tensor> {
        let d = self.cfg.transformer.d_model;
        let g2 = self.cfg.pool_grid * self.cfg.pool_grid;
        let b = image_tokens.dims().first().copied().unwrap_or(0);
        check_shape("image_tokens", image_tokens, &[b, g2, d], format!("[B, {g2}, {d}]"))?;
        let z = self.cfg.latent_dim;
        check_shape("latents", latents, &[b, z], format!("[{b}, {z}]"))?;
        check_shape("t", t, &[b], format!("[{b}]"))?;
        check_finite("latents", latents)?;
        check_finite("t", t)?;
        let latent_token = self.latent_embed.forward(latents)?.reshape((b, 1, d))?;
        let time_token = self.time_embed.forward(t)?.reshape((b, 1, d))?;
        let head_tokens = Tensor::cat(&[&latent_token, &time_token], 1)?
            .broadcast_add(&self.positions.narrow(0, 0, 2)?)?;
        let image = image_tokens.broadcast_add(&self.positions.narrow(0, 0, g2)?)?;
        let first =
            self.encoder.forward_first(&Tensor::cat(&[&head_tokens, &image], 1)?, 1)?.squeeze(1)?;
        Ok((latents + self.head.forward(&first)?)?)
    }
}
