//! The energy network of the DMO-EBM baseline: `E(I, M) -> scalar`, low for the motion
//! that fits the image.

use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

use crate::config::{POSE_DIM, ReverseNetConfig, Validate};
use crate::encoding::positional_encoding;
use crate::error::Result;
use crate::layers::{Activation, Dense, Mlp};
use crate::reverse::{check_finite, check_shape};
use crate::ste::sample_bilinear;
use crate::transformer::TransformerEncoder;
use crate::unet::ImageEncoder;

/// READ's backbone with an energy head: one scalar per (image, motion) pair.
///
/// 1. `F = Enc^I(I)` (`[B, H, W, d]`, the reverse network's ConvNeXt UNet);
/// 2. image tokens: `F` sampled at every pose's `(u, v)` (STE), plus PE(l);
/// 3. pose tokens: `Enc^p` (MLP `10 -> d -> 2d -> d`, GELU), plus PE(l);
/// 4. `[S pose, S image]` through the transformer encoder (no time token: the energy has
///    no diffusion time);
/// 5. the mean of the S pose outputs through the head MLP `d -> h -> h -> 1` (GELU; the
///    last layer without bias: a softmax over energies cannot tell an offset, so a bias
///    would never learn).
///
/// The authors' energy model pools its pose tokens and reads one scalar out the same way;
/// it concatenates each pose's embedding with its image sample into one token, where this
/// network keeps READ's two aligned streams. Weights under `image_encoder`, `pose_embed`,
/// `transformer`, `energy_head`.
#[derive(Debug, Clone)]
pub struct EnergyNet {
    cfg: ReverseNetConfig,
    image_encoder: ImageEncoder,
    pose_embed: Mlp,
    encoder: TransformerEncoder,
    head: Mlp,
    out: Dense,
    positions: Tensor,
}

impl EnergyNet {
    /// Builds the network (validating `cfg`; `time_scale` is unused).
    pub fn new(cfg: &ReverseNetConfig, vb: VarBuilder<'_>) -> Result<Self> {
        cfg.validate()?;
        let d = cfg.transformer.d_model;
        let h = cfg.head_hidden;
        Ok(EnergyNet {
            cfg: cfg.clone(),
            image_encoder: ImageEncoder::new(&cfg.image, vb.pp("image_encoder"))?,
            pose_embed: Mlp::new(&[POSE_DIM, d, 2 * d, d], Activation::Gelu, vb.pp("pose_embed"))?,
            encoder: TransformerEncoder::new(&cfg.transformer, vb.pp("transformer"))?,
            head: Mlp::new_activated(&[d, h, h], Activation::Gelu, vb.pp("energy_head"))?,
            out: Dense::without_bias(h, 1, vb.pp("energy_head").pp("out"))?,
            positions: positional_encoding(cfg.horizon, d, vb.device())?.to_dtype(vb.dtype())?,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ReverseNetConfig {
        &self.cfg
    }

    /// Enc^I alone: `images [B, H, W, 4]` -> `[B, H, W, d]`, computed once per image and
    /// shared by every candidate motion and every descent step.
    pub fn encode_image(&self, images: &Tensor) -> Result<Tensor> {
        self.image_encoder.encode(images)
    }

    /// `E(I, M)` for `Q` candidate motions per image: `images [B, H, W, 4]`, `motions
    /// [B, Q, S, 10]` -> `[B, Q]`.
    pub fn energy(&self, images: &Tensor, motions: &Tensor) -> Result<Tensor> {
        self.energy_with_features(&self.encode_image(images)?, motions)
    }

    /// As [`EnergyNet::energy`], from precomputed features `[B, H, W, d]`.
    pub fn energy_with_features(&self, features: &Tensor, motions: &Tensor) -> Result<Tensor> {
        let (b, d, s) = (features.dim(0)?, self.cfg.transformer.d_model, self.cfg.horizon);
        let [h, w] = self.cfg.image.image_size;
        check_shape("features", features, &[b, h, w, d], format!("[B, {h}, {w}, {d}]"))?;
        let q = match motions.dims() {
            [mb, q, ms, POSE_DIM] if *mb == b && *ms == s => *q,
            _ => {
                return Err(crate::NetsError::InputShape {
                    name: "motions",
                    expected: format!("[{b}, Q, {s}, {POSE_DIM}]"),
                    actual: motions.dims().to_vec(),
                });
            }
        };
        check_finite("motions", motions)?;
        // All candidates of an image sample the same map: one gather of Q * S points.
        let uv = motions.narrow(3, 0, 2)?.reshape((b, q * s, 2))?;
        let sampled = sample_bilinear(features, &uv)?.reshape((b * q, s, d))?;
        let poses = motions.reshape((b * q, s, POSE_DIM))?;
        let pose_tokens = self.pose_embed.forward(&poses)?.broadcast_add(&self.positions)?;
        let image_tokens = sampled.broadcast_add(&self.positions)?;
        let pooled = self
            .encoder
            .forward_first(&Tensor::cat(&[pose_tokens, image_tokens], 1)?, s)?
            .mean(1)?;
        Ok(self.out.forward(&self.head.forward(&pooled)?)?.reshape((b, q))?)
    }
}
