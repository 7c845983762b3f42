//! The reverse network with a retrieved-motion condition: the VPSDE+CG baseline's network.

use candle_core::{Module, Tensor};
use candle_nn::VarBuilder;

use crate::config::{POSE_DIM, ReverseNetConfig};
use crate::error::Result;
use crate::layers::{Activation, Mlp};
use crate::reverse::{ReverseNet, check_finite, check_shape};

/// Which token streams follow the pose and time tokens.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Conditioning {
    /// The image tokens (STE) and the retrieved-motion tokens.
    ImageAndRetrieval,
    /// The image tokens alone (the retrieval condition dropped).
    Image,
    /// The retrieved-motion tokens alone (no image).
    Retrieval,
}

/// [`ReverseNet`] with a third token stream: the retrieved motion MR, each pose embedded by
/// an MLP `10 -> d -> 2d -> d` (GELU, weights `retrieval_embed`) plus PE(l). The authors'
/// VPSDE+CG network: trained with the stream dropped from a fraction of the batches, and
/// guided at sampling time by combining a retrieval-conditioned and an image-conditioned
/// prediction. The other weights are [`ReverseNet`]'s, under the same names.
#[derive(Debug, Clone)]
pub struct GuidedReverseNet {
    reverse: ReverseNet,
    retrieval_embed: Mlp,
}

impl GuidedReverseNet {
    /// Builds the network (validating `cfg`).
    pub fn new(cfg: &ReverseNetConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let reverse = ReverseNet::new(cfg, vb.clone())?;
        let d = cfg.transformer.d_model;
        let retrieval_embed =
            Mlp::new(&[POSE_DIM, d, 2 * d, d], Activation::Gelu, vb.pp("retrieval_embed"))?;
        Ok(GuidedReverseNet { reverse, retrieval_embed })
    }

    /// The reverse network inside (its image encoder serves retrieval).
    pub fn reverse(&self) -> &ReverseNet {
        &self.reverse
    }

    fn streams(
        &self,
        image: Option<Tensor>,
        retrieved: &Tensor,
        poses: &Tensor,
        t: &Tensor,
    ) -> Result<Tensor> {
        let b = poses.dim(0)?;
        let s = self.reverse.config().horizon;
        check_shape("retrieved", retrieved, &[b, s, POSE_DIM], format!("[{b}, {s}, {POSE_DIM}]"))?;
        check_finite("retrieved", retrieved)?;
        let condition = self.retrieval_embed.forward(retrieved)?;
        let mut streams: Vec<&Tensor> = Vec::with_capacity(2);
        if let Some(image) = &image {
            streams.push(image);
        }
        streams.push(&condition);
        self.reverse.forward_streams(&streams, poses, t)
    }

    /// `images [B, H, W, 4]`, `poses [B, S, 10]`, `t [B]`, `retrieved [B, S, 10]` ->
    /// `[B, S, 10]` (the heads' output plus the input poses, as [`ReverseNet::forward`]).
    pub fn forward(
        &self,
        images: &Tensor,
        poses: &Tensor,
        t: &Tensor,
        retrieved: &Tensor,
        conditioning: Conditioning,
    ) -> Result<Tensor> {
        let sampled = self.reverse.sample_images(images, poses, t)?;
        self.forward_conditioned(sampled, poses, t, retrieved, conditioning)
    }

    /// As [`GuidedReverseNet::forward`], from precomputed image features `[B, H, W, d]`.
    pub fn forward_with_features(
        &self,
        features: &Tensor,
        poses: &Tensor,
        t: &Tensor,
        retrieved: &Tensor,
        conditioning: Conditioning,
    ) -> Result<Tensor> {
        let sampled = self.reverse.sample_features(features, poses, t)?;
        self.forward_conditioned(sampled, poses, t, retrieved, conditioning)
    }

    fn forward_conditioned(
        &self,
        sampled: Tensor,
        poses: &Tensor,
        t: &Tensor,
        retrieved: &Tensor,
        conditioning: Conditioning,
    ) -> Result<Tensor> {
        match conditioning {
            Conditioning::ImageAndRetrieval => self.streams(Some(sampled), retrieved, poses, t),
            Conditioning::Retrieval => self.streams(None, retrieved, poses, t),
            Conditioning::Image => self.reverse.forward_streams(&[&sampled], poses, t),
        }
    }
}
