//! The self-supervised image embedding of the VINN baseline, trained with BYOL.

use candle_core::{Module, Tensor};
use candle_nn::{Init, VarBuilder};

use crate::config::{ReverseNetConfig, Validate};
use crate::error::Result;
use crate::layers::{Activation, Dense};
use crate::unet::ImageEncoder;

/// BYOL's online network on READ's image encoder (Grill et al., 2020).
///
/// - representation `y = mean_{pixels} Enc^I(I)` (`[B, C]`): what VINN's nearest-neighbour
///   search compares (the authors take a ResNet-50's average-pooled output; here READ's
///   ConvNeXt UNet, so that the baseline differs from READ in its objective, not in its
///   backbone);
/// - projection `z = g(y)` (MLP `C -> 4C -> C` with batch normalisation, [`ProjectionMlp`]);
/// - prediction `p = q(z)` (the same shape of MLP), the online branch's extra head.
///
/// The target branch is the same network with slowly averaged weights (the planner's
/// trainer keeps that average); it uses `y` and `z` only. Weights under `image_encoder`,
/// `projector`, `predictor`.
#[derive(Debug, Clone)]
pub struct ByolNet {
    cfg: ReverseNetConfig,
    image_encoder: ImageEncoder,
    projector: ProjectionMlp,
    predictor: ProjectionMlp,
}

impl ByolNet {
    /// Builds the network (validating `cfg`; of its fields only `image` is used).
    pub fn new(cfg: &ReverseNetConfig, vb: VarBuilder<'_>) -> Result<Self> {
        cfg.validate()?;
        let c = cfg.image.out_channels;
        Ok(ByolNet {
            cfg: cfg.clone(),
            image_encoder: ImageEncoder::new(&cfg.image, vb.pp("image_encoder"))?,
            projector: ProjectionMlp::new([c, 4 * c, c], vb.pp("projector"))?,
            predictor: ProjectionMlp::new([c, 4 * c, c], vb.pp("predictor"))?,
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
        Ok(crate::ops::pixel_mean(&self.encode_image(images)?)?)
    }

    /// The projection `z = g(y)`: `[B, C]` (the target branch's output).
    pub fn project(&self, images: &Tensor) -> Result<Tensor> {
        self.projector.forward(&self.represent(images)?)
    }

    /// The online branch's prediction `p = q(g(y))`: `[B, C]`.
    pub fn predict(&self, images: &Tensor) -> Result<Tensor> {
        self.predictor.forward(&self.project(images)?)
    }
}

/// BYOL's projector and predictor: linear, batch normalisation, GELU, linear (Grill et al.'s
/// MLP, with GELU for ReLU as elsewhere in this crate).
///
/// The normalisation uses the batch's own statistics, in training and out (nothing but
/// training calls it: VINN's search compares the representation before the projector).
/// Those statistics are what keep BYOL from collapsing: without them every image soon maps
/// to one representation and the loss falls to zero (measured without them on PB: 5e-5
/// by step 240, 4e-6 by step 1200, and a validation retrieval 1.94 from the expert motions
/// in motion distance against READ's 1.15). The hidden
/// layer has no bias, which the normalisation would cancel. Weights `hidden.weight`,
/// `norm.weight`, `norm.bias`, `out.weight`, `out.bias`.
#[derive(Debug, Clone)]
pub struct ProjectionMlp {
    hidden: Dense,
    scale: Tensor,
    shift: Tensor,
    out: Dense,
}

impl ProjectionMlp {
    /// `dims = [in, hidden, out]`.
    pub fn new(dims: [usize; 3], vb: VarBuilder<'_>) -> Result<Self> {
        let [input, hidden, output] = dims;
        let norm = vb.pp("norm");
        Ok(ProjectionMlp {
            hidden: Dense::without_bias(input, hidden, vb.pp("hidden"))?,
            scale: norm.get_with_hints(hidden, "weight", Init::Const(1.0))?,
            shift: norm.get_with_hints(hidden, "bias", Init::Const(0.0))?,
            out: Dense::new(hidden, output, vb.pp("out"))?,
        })
    }

    /// `x [B, in]` -> `[B, out]`, normalising each hidden unit over the batch.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let h = self.hidden.forward(x)?;
        let centred = h.broadcast_sub(&h.mean_keepdim(0)?)?;
        let std = (centred.sqr()?.mean_keepdim(0)? + 1e-5)?.sqrt()?;
        let normed = centred.broadcast_div(&std)?.broadcast_mul(&self.scale)?;
        let activated = Activation::Gelu.apply(&normed.broadcast_add(&self.shift)?)?;
        Ok(self.out.forward(&activated)?)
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
