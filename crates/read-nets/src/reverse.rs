//! The reverse network of Alg. 4: `Reverse(I, M(t), t) -> M^(0)`.

use candle_core::{DType, Module, Tensor};
use candle_nn::VarBuilder;

use crate::config::{POSE_DIM, PoseKey, ReverseNetConfig, Validate};
use crate::encoding::{TimeEmbedding, positional_encoding};
use crate::error::{NetsError, Result};
use crate::layers::{Activation, Mlp};
use crate::ste::sample_bilinear;
use crate::transformer::TransformerEncoder;
use crate::unet::ImageEncoder;

/// Dec^e: one MLP `d -> h -> h -> dim` (GELU) per pose key, weights `heads.<key>`.
#[derive(Debug, Clone)]
pub struct PoseHeads {
    heads: Vec<Mlp>,
}

impl PoseHeads {
    /// Heads from width `d` through `hidden`.
    pub fn new(d: usize, hidden: usize, vb: VarBuilder<'_>) -> candle_core::Result<Self> {
        let heads = PoseKey::ALL
            .iter()
            .map(|k| Mlp::new(&[d, hidden, hidden, k.dim()], Activation::Gelu, vb.pp(k.name())))
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(PoseHeads { heads })
    }
}

impl Module for PoseHeads {
    /// `[B, S, d]` -> `[B, S, 10]` in the flat pose layout.
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let parts =
            self.heads.iter().map(|h| h.forward(x)).collect::<candle_core::Result<Vec<_>>>()?;
        Tensor::cat(&parts, 2)
    }
}

pub(crate) fn check_shape(
    name: &'static str,
    t: &Tensor,
    expected: &[usize],
    words: String,
) -> Result<()> {
    if t.dims() != expected {
        return Err(NetsError::InputShape { name, expected: words, actual: t.dims().to_vec() });
    }
    Ok(())
}

pub(crate) fn check_finite(name: &'static str, t: &Tensor) -> Result<()> {
    let values = t.detach().to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
    if let Some(index) = values.iter().position(|x| !x.is_finite()) {
        return Err(NetsError::NonFinite { name, index });
    }
    Ok(())
}

/// The READ reverse network (Alg. 4).
///
/// 1. `F = Enc^I(I)` (`[B, H, W, d]`);
/// 2. image tokens: `F` sampled bilinearly at every input pose's `(u, v)` (STE), plus PE(l);
/// 3. pose tokens: `Enc^p` (MLP `10 -> d -> 2d -> d`, GELU) plus PE(l): the same index l
///    as the image token of that pose, which aligns the two streams;
/// 4. one time token: `Enc^t(time_scale * t)` plus PE(S);
/// 5. `[S pose, 1 time, S image]` through the post-norm transformer encoder;
/// 6. per-key heads on the first S outputs, added to the input poses (skip connection).
#[derive(Debug, Clone)]
pub struct ReverseNet {
    cfg: ReverseNetConfig,
    image_encoder: ImageEncoder,
    pose_embed: Mlp,
    time_embed: TimeEmbedding,
    encoder: TransformerEncoder,
    heads: PoseHeads,
    positions: Tensor,
}

impl ReverseNet {
    /// Builds the network (validating `cfg`); weights under `image_encoder`, `pose_embed`,
    /// `time_embed`, `transformer`, `heads`.
    pub fn new(cfg: &ReverseNetConfig, vb: VarBuilder<'_>) -> Result<Self> {
        cfg.validate()?;
        let d = cfg.transformer.d_model;
        Ok(ReverseNet {
            cfg: cfg.clone(),
            image_encoder: ImageEncoder::new(&cfg.image, vb.pp("image_encoder"))?,
            pose_embed: Mlp::new(&[POSE_DIM, d, 2 * d, d], Activation::Gelu, vb.pp("pose_embed"))?,
            time_embed: TimeEmbedding::new(d, cfg.time_scale, vb.pp("time_embed"))?,
            encoder: TransformerEncoder::new(&cfg.transformer, vb.pp("transformer"))?,
            heads: PoseHeads::new(d, cfg.head_hidden, vb.pp("heads"))?,
            positions: positional_encoding(cfg.horizon + 1, d, vb.device())?
                .to_dtype(vb.dtype())?,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ReverseNetConfig {
        &self.cfg
    }

    /// Enc^I alone: `images [B, H, W, 4]` -> features `[B, H, W, d]`. Compute once per
    /// image and reuse with [`ReverseNet::forward_with_features`] across diffusion steps.
    pub fn encode_image(&self, images: &Tensor) -> Result<Tensor> {
        self.image_encoder.encode(images)
    }

    /// `Reverse(I, M(t), t)`: `images [B, H, W, 4]`, `poses [B, S, 10]`, `t [B]` ->
    /// predicted clean motion `[B, S, 10]`. Equal to [`ReverseNet::forward_with_features`]
    /// of [`ReverseNet::encode_image`], but the image features are only computed where STE
    /// samples them.
    pub fn forward(&self, images: &Tensor, poses: &Tensor, t: &Tensor) -> Result<Tensor> {
        let sampled = self.sample_images(images, poses, t)?;
        self.forward_sampled(&sampled, poses, t)
    }

    /// As [`ReverseNet::forward`], from precomputed image features `[B, H, W, d]`.
    pub fn forward_with_features(
        &self,
        features: &Tensor,
        poses: &Tensor,
        t: &Tensor,
    ) -> Result<Tensor> {
        let sampled = self.sample_features(features, poses, t)?;
        self.forward_sampled(&sampled, poses, t)
    }

    /// As [`ReverseNet::forward`], and also Enc^I's features at `probe_uv [B, P, 2]` from
    /// the same encoder pass: `(prediction [B, S, 10], probed [B, P, d])`. A retrieval
    /// objective reads the image along other motions' trajectories this way without a
    /// second encoding.
    pub fn forward_probed(
        &self,
        images: &Tensor,
        poses: &Tensor,
        t: &Tensor,
        probe_uv: &Tensor,
    ) -> Result<(Tensor, Tensor)> {
        self.image_encoder.check_input(images)?;
        let b = images.dim(0)?;
        self.check_motion(b, poses, t)?;
        let p = probe_uv.dims().get(1).copied().unwrap_or(0);
        check_shape("probe_uv", probe_uv, &[b, p, 2], format!("[{b}, P, 2]"))?;
        let s = self.cfg.horizon;
        let uv = Tensor::cat(&[&poses.narrow(2, 0, 2)?, probe_uv], 1)?;
        let sampled = self.image_encoder.encode_sampled(images, &uv)?;
        let prediction = self.forward_sampled(&sampled.narrow(1, 0, s)?, poses, t)?;
        Ok((prediction, sampled.narrow(1, s, p)?))
    }

    /// Enc^I's features of `images [B, H, W, 4]` at `uv [B, P, 2]` (bilinear, as STE
    /// samples them): `[B, P, d]`, without building the full-resolution map.
    pub fn encode_image_at(&self, images: &Tensor, uv: &Tensor) -> Result<Tensor> {
        self.image_encoder.encode_sampled(images, uv)
    }

    fn check_motion(&self, b: usize, poses: &Tensor, t: &Tensor) -> Result<()> {
        let s = self.cfg.horizon;
        check_shape("poses", poses, &[b, s, POSE_DIM], format!("[{b}, {s}, {POSE_DIM}]"))?;
        check_shape("t", t, &[b], format!("[{b}]"))?;
        check_finite("poses", poses)?;
        check_finite("t", t)
    }

    /// Steps 2 to 6 from the STE samples `[B, S, d]` of the image features.
    fn forward_sampled(&self, sampled: &Tensor, poses: &Tensor, t: &Tensor) -> Result<Tensor> {
        self.forward_streams(&[sampled], poses, t)
    }

    /// Steps 2 to 6 with `streams` (each `[B, S, d]`: STE samples of the image features,
    /// or another per-pose condition, such as [`crate::GuidedReverseNet`]'s embedded
    /// retrieved motion) as the tokens after the time token, each plus PE(l).
    pub(crate) fn forward_streams(
        &self,
        streams: &[&Tensor],
        poses: &Tensor,
        t: &Tensor,
    ) -> Result<Tensor> {
        let (b, s, d) = (poses.dim(0)?, self.cfg.horizon, self.cfg.transformer.d_model);
        let pose_pe = self.positions.narrow(0, 0, s)?;
        let time_pe = self.positions.narrow(0, s, 1)?;
        let embedded = self.pose_embed.forward(poses)?;
        let pose_tokens = embedded.broadcast_add(&pose_pe)?;
        let time_token = self.time_embed.forward(t)?.reshape((b, 1, d))?.broadcast_add(&time_pe)?;
        let mut tokens = vec![pose_tokens, time_token];
        for stream in streams {
            tokens.push(stream.broadcast_add(&pose_pe)?);
        }
        let out = self.encoder.forward_first(&Tensor::cat(&tokens, 1)?, s)?;
        let correction = self.heads.forward(&out)?;
        Ok((poses + correction)?)
    }

    /// STE samples `[B, S, d]` of `images` under the poses' `(u, v)`, checking the inputs.
    pub(crate) fn sample_images(
        &self,
        images: &Tensor,
        poses: &Tensor,
        t: &Tensor,
    ) -> Result<Tensor> {
        self.image_encoder.check_input(images)?;
        self.check_motion(images.dim(0)?, poses, t)?;
        self.image_encoder.encode_sampled(images, &poses.narrow(2, 0, 2)?)
    }

    /// STE samples `[B, S, d]` of precomputed features under the poses' `(u, v)`, checking
    /// the inputs.
    pub(crate) fn sample_features(
        &self,
        features: &Tensor,
        poses: &Tensor,
        t: &Tensor,
    ) -> Result<Tensor> {
        let (b, d) = (features.dim(0)?, self.cfg.transformer.d_model);
        let [h, w] = self.cfg.image.image_size;
        check_shape("features", features, &[b, h, w, d], format!("[B, {h}, {w}, {d}]"))?;
        self.check_motion(b, poses, t)?;
        sample_bilinear(features, &poses.narrow(2, 0, 2)?)
    }
}
