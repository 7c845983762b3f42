//! The self-supervised image embedding of the VINN baseline, trained with BYOL.

use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

use crate::config::{ReverseNetConfig, Validate};
use crate::error::Result;
use crate::layers::{Activation, Mlp};
use crate::unet::ImageEncoder;

/// BYOL's online network on READ's image encoder (Grill et al., 2020).
///
/// - representation `y = mean_{pixels} Enc^I(I)` (`[B, C]`): what VINN's nearest-neighbour
///   search compares (the authors take a ResNet-50's average-pooled output; here READ's
///   ConvNeXt UNet, so that the baseline differs from READ in its objective, not in its
///   backbone);
/// - projection `z = g(y)` (MLP `C -> 4C -> C`, GELU);
/// - prediction `p = q(z)` (MLP `C -> 4C -> C`, GELU), the online branch's extra head.
///
/// The target branch is the same network with slowly averaged weights (the planner's
/// trainer keeps that average); it uses `y` and `z` only. Weights under `image_encoder`,
/// `projector`, `predictor`.
#[derive(Debug, Clone)]
pub struct ByolNet {
    cfg: ReverseNetConfig,
    image_encoder: ImageEncoder,
    projector: Mlp,
    predictor: Mlp,
}

impl ByolNet {
    /// Builds the network (validating `cfg`; of its fields only `image` is used).
    pub fn new(cfg: &ReverseNetConfig, vb: VarBuilder<'_>) -> Result<Self> {
        cfg.validate()?;
        let c = cfg.image.out_channels;
        Ok(ByolNet {
            cfg: cfg.clone(),
            image_encoder: ImageEncoder::new(&cfg.image, vb.pp("image_encoder"))?,
            projector: Mlp::new(&[c, 4 * c, c], Activation::Gelu, vb.pp("projector"))?,
            predictor: Mlp::new(&[c, 4 * c, c], Activation::Gelu, vb.pp("predictor"))?,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &ReverseNetConfig {
        &self.cfg
    }

    /// Enc^I: `images [B, H, W, 4]` -> `[B, H, W, C]` (its pixel mean is the representation).
    pub fn encode_image(&self, images: &Tensor) -> Result<Tensor> {
        self.image_encoder.encode(images)
    }

    /// The representation `y`: `images [B, H, W, 4]` -> `[B, C]`.
    pub fn represent(&self, images: &Tensor) -> Result<Tensor> {
        Ok(self.encode_image(images)?.mean(2)?.mean(1)?)
    }

    /// The projection `z = g(y)`: `[B, C]` (the target branch's output).
    pub fn project(&self, images: &Tensor) -> Result<Tensor> {
        Ok(self.projector.forward(&self.represent(images)?)?)
    }

    /// The online branch's prediction `p = q(g(y))`: `[B, C]`.
    pub fn predict(&self, images: &Tensor) -> Result<Tensor> {
        Ok(self.predictor.forward(&self.project(images)?)?)
    }
}

/// BYOL's loss between online predictions `p [B, C]` and target projections `z [B, C]`:
/// `mean_b (2 - 2 cos(p_b, z_b))` (the target is detached here: no gradient reaches it).
pub fn byol_loss(prediction: &Tensor, target: &Tensor) -> Result<Tensor> {
    let target = target.detach();
    let norm = |x: &Tensor| -> candle_core::Result<Tensor> {
        x.broadcast_div(&(x.sqr()?.sum_keepdim(1)?.sqrt()? + 1e-6)?)
    };
    let cosine = (norm(prediction)? * norm(&target)?)?.sum(1)?;
    Ok(cosine.affine(-2.0, 2.0)?.mean_all()?)
}
