//! Enc^I: the UNet image encoder (ConvNeXt-style macro design, the authors' bottleneck
//! residual blocks), channels-last.
//!
//! Encoder: stem `3x3 conv + GELU` at full resolution; a `4x4 / 4` patchify + norm;
//! stage 0 blocks; then per further stage `norm + 2x2 / 2 patchify` and that stage's
//! blocks. Decoder, deepest first: `norm + 2x2 / 2 transposed conv` to half the channels,
//! concatenate the encoder's skip, `1x1` fuse conv, blocks; finally a `4x4 / 4`
//! transposed conv to `out_channels` at the input's resolution.
//!
//! Block (the authors' `ConvBlock`, their default `layers=['conv', ...]`):
//! `x + gamma * conv1x1(gelu(norm(conv3x3(gelu(norm(conv1x1(x)))))))`, bottleneck width
//! dim/4, per-channel layer scale gamma. Stochastic depth (drop path 0.1 in the
//! authors' code) is not implemented: training here is deterministic.

use candle_core::{Module, Result, Tensor};
use candle_nn::{Init, VarBuilder};

use crate::config::ImageEncoderConfig;
use crate::error::NetsError;
use crate::layers::{Activation, Conv3x3, Dense, GroupNorm1, Patchify, Unpatchify};

/// The authors' bottleneck residual block.
#[derive(Debug, Clone)]
pub struct BottleneckBlock {
    reduce: Dense,
    norm1: GroupNorm1,
    conv: Conv3x3,
    norm2: GroupNorm1,
    expand: Dense,
    gamma: Tensor,
}

impl BottleneckBlock {
    /// A block on `dim` channels.
    pub fn new(dim: usize, layer_scale_init: f64, vb: VarBuilder<'_>) -> Result<Self> {
        let inner = dim / 4;
        Ok(BottleneckBlock {
            reduce: Dense::new(dim, inner, vb.pp("reduce"))?,
            norm1: GroupNorm1::new(inner, vb.pp("norm1"))?,
            conv: Conv3x3::new(inner, inner, vb.pp("conv"))?,
            norm2: GroupNorm1::new(inner, vb.pp("norm2"))?,
            expand: Dense::new(inner, dim, vb.pp("expand"))?,
            gamma: vb.get_with_hints(dim, "gamma", Init::Const(layer_scale_init))?,
        })
    }
}

impl Module for BottleneckBlock {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let gelu = Activation::Gelu;
        let h = gelu.apply(&self.norm1.forward(&self.reduce.forward(x)?)?)?;
        let h = gelu.apply(&self.norm2.forward(&self.conv.forward(&h)?)?)?;
        let h = self.expand.forward(&h)?.broadcast_mul(&self.gamma)?;
        x + h
    }
}

fn blocks(
    dim: usize,
    depth: usize,
    scale: f64,
    vb: VarBuilder<'_>,
) -> Result<Vec<BottleneckBlock>> {
    (0..depth).map(|j| BottleneckBlock::new(dim, scale, vb.pp(format!("blocks.{j}")))).collect()
}

fn run(blocks: &[BottleneckBlock], x: Tensor) -> Result<Tensor> {
    blocks.iter().try_fold(x, |h, b| b.forward(&h))
}

#[derive(Debug, Clone)]
struct EncoderStage {
    pre_norm: Option<GroupNorm1>,
    down: Patchify,
    post_norm: Option<GroupNorm1>,
    blocks: Vec<BottleneckBlock>,
}

#[derive(Debug, Clone)]
struct DecoderLevel {
    norm: GroupNorm1,
    up: Unpatchify,
    fuse: Dense,
    blocks: Vec<BottleneckBlock>,
}

/// Enc^I: images `[B, H, W, in]` -> features `[B, H, W, C]`.
#[derive(Debug, Clone)]
pub struct ImageEncoder {
    cfg: ImageEncoderConfig,
    stem: Conv3x3,
    stages: Vec<EncoderStage>,
    levels: Vec<DecoderLevel>,
    last: Unpatchify,
}

impl ImageEncoder {
    /// Builds the encoder; weights under `stem`, `stages.<i>`, `levels.<i>`, `last`.
    /// The config must be valid ([`crate::Validate`]).
    pub fn new(cfg: &ImageEncoderConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let dims = &cfg.dims;
        let scale = cfg.layer_scale_init;
        let stem = Conv3x3::new(cfg.in_channels, dims[0], vb.pp("stem"))?;
        let mut stages = Vec::with_capacity(dims.len());
        for (i, (&dim, &depth)) in dims.iter().zip(&cfg.encoder_depths).enumerate() {
            let vb = vb.pp(format!("stages.{i}"));
            let stage = if i == 0 {
                EncoderStage {
                    pre_norm: None,
                    down: Patchify::new(dim, dim, 4, vb.pp("down"))?,
                    post_norm: Some(GroupNorm1::new(dim, vb.pp("norm"))?),
                    blocks: blocks(dim, depth, scale, vb.clone())?,
                }
            } else {
                EncoderStage {
                    pre_norm: Some(GroupNorm1::new(dims[i - 1], vb.pp("norm"))?),
                    down: Patchify::new(dims[i - 1], dim, 2, vb.pp("down"))?,
                    post_norm: None,
                    blocks: blocks(dim, depth, scale, vb.clone())?,
                }
            };
            stages.push(stage);
        }
        let mut levels = Vec::with_capacity(cfg.decoder_depths.len());
        for (i, &depth) in cfg.decoder_depths.iter().enumerate() {
            let vb = vb.pp(format!("levels.{i}"));
            let deep = dims[i + 1];
            levels.push(DecoderLevel {
                norm: GroupNorm1::new(deep, vb.pp("norm"))?,
                up: Unpatchify::new(deep, deep / 2, 2, vb.pp("up"))?,
                fuse: Dense::new(deep / 2 + dims[i], dims[i], vb.pp("fuse"))?,
                blocks: blocks(dims[i], depth, scale, vb.clone())?,
            });
        }
        let last = Unpatchify::new(dims[0], cfg.out_channels, 4, vb.pp("last"))?;
        Ok(ImageEncoder { cfg: cfg.clone(), stem, stages, levels, last })
    }

    /// The configuration.
    pub fn config(&self) -> &ImageEncoderConfig {
        &self.cfg
    }

    /// Checks that `images` is `[B, H, W, in_channels]` for the configured size.
    pub fn check_input(&self, images: &Tensor) -> crate::Result<()> {
        let [h, w] = self.cfg.image_size;
        let dims = images.dims();
        if dims.len() != 4
            || dims[1] != h
            || dims[2] != w
            || dims[3] != self.cfg.in_channels
            || dims[0] == 0
        {
            return Err(NetsError::InputShape {
                name: "images",
                expected: format!("[B, {h}, {w}, {}] (channels-last)", self.cfg.in_channels),
                actual: dims.to_vec(),
            });
        }
        Ok(())
    }

    /// `images [B, H, W, in]` -> `[B, H, W, C]`, with the input shape checked.
    pub fn encode(&self, images: &Tensor) -> crate::Result<Tensor> {
        self.check_input(images)?;
        Ok(self.forward(images)?)
    }

    /// The features of [`ImageEncoder::encode`] sampled bilinearly at `uv [B, S, 2]`
    /// (like [`crate::sample_bilinear`]): `[B, S, C]`. The last up-sampling is evaluated
    /// only at the sample taps, so the full-resolution map is never built.
    pub fn encode_sampled(&self, images: &Tensor, uv: &Tensor) -> crate::Result<Tensor> {
        self.check_input(images)?;
        self.last.forward_sampled(&self.forward_coarse(images)?, uv)
    }

    /// Everything but the last up-sampling: `[B, H / 4, W / 4, dims[0]]`.
    fn forward_coarse(&self, images: &Tensor) -> Result<Tensor> {
        let mut x = self.stem.forward_activated(images, Activation::Gelu)?;
        let mut skips = Vec::with_capacity(self.stages.len());
        for stage in &self.stages {
            if let Some(n) = &stage.pre_norm {
                x = n.forward(&x)?;
            }
            x = stage.down.forward(&x)?;
            if let Some(n) = &stage.post_norm {
                x = n.forward(&x)?;
            }
            x = run(&stage.blocks, x)?;
            skips.push(x.clone());
        }
        let mut feature = skips.pop().expect("at least one stage");
        for (i, level) in self.levels.iter().enumerate().rev() {
            let up = level.up.forward(&level.norm.forward(&feature)?)?;
            let cat = Tensor::cat(&[&up, &skips[i]], 3)?;
            feature = run(&level.blocks, level.fuse.forward(&cat)?)?;
        }
        Ok(feature)
    }
}

impl Module for ImageEncoder {
    fn forward(&self, images: &Tensor) -> Result<Tensor> {
        self.last.forward(&self.forward_coarse(images)?)
    }
}
