//! # read-nets: the networks of READ, in candle
//!
//! READ (Retrieval-Enhanced Asymmetric Diffusion, CVPR 2024) plans a robot motion from one
//! RGB-D image: it retrieves a similar demonstration, diffuses it in the latent space of a
//! motion VAE and denoises it in task space with an image-conditioned transformer. This
//! crate holds every network that method and its variants need, written for candle's CPU
//! backend and checked for correct gradients:
//!
//! - [`ImageEncoder`] (Enc^I): a ConvNeXt-style UNet that maps a channels-last RGB-D image
//!   `[B, H, W, 4]` to a feature map `[B, H, W, C]` at the input's resolution.
//! - [`sample_bilinear`]: STE sampling of that map at each pose's `(u, v)`
//!   (align-corners, border clamp, differentiable in the features).
//! - [`ReverseNet`]: Alg. 4's reverse network: tokens `[S pose, 1 time, S image]`, one
//!   shared positional index for a pose and its image token, per-key output heads and a
//!   skip connection from the input poses.
//! - [`GuidedReverseNet`]: the reverse network with the retrieved motion as a third token
//!   stream, droppable, for the VPSDE+CG baseline's classifier-free guidance.
//! - [`EnergyNet`]: the reverse network's backbone with a scalar energy head, `E(I, M)`,
//!   for the DMO-EBM baseline.
//! - [`ByolNet`] and [`byol_loss`]: the image encoder with BYOL's projector and predictor,
//!   the self-supervised embedding of the VINN baseline.
//! - [`MotionVae`]: the ACTOR-style transformer VAE (Enc^M, Dec^M) and its weighted loss.
//! - [`LatentReverseNet`]: READ-L's reverse network over VAE latents with pooled image
//!   tokens.
//! - Building blocks in candle-nn style ([`Dense`], [`LayerNorm`], [`Mlp`],
//!   [`TransformerEncoder`], [`TransformerDecoder`], [`TimeEmbedding`], ...).
//! - Configs with named presets ([`Preset`]: `tiny` for tests, `small` for a 2-core CPU,
//!   `paper` for the authors' sizes), and checkpoints ([`save_checkpoint`],
//!   [`load_checkpoint`]) that name any tensor that is missing or has the wrong shape.
//!
//! ## Why not candle-nn's layers
//!
//! Several fused candle 0.11 ops drop gradients without an error (`LayerNorm::forward` on
//! contiguous input, `softmax_last_dim`, `ops::layer_norm`), and candle has no
//! `grid_sample`. The layers here use primitives or this crate's custom ops ([`ops`]),
//! and the tests check that every parameter of every network receives a finite, non-zero
//! gradient. Image tensors are channels-last throughout, so 1x1 convolutions are plain
//! matrix products and STE sampling is a row gather.
//!
//! ## Speed and threads
//!
//! The hot paths (layer norm, `GroupNorm(1, C)`, GELU, softmax, attention, the 3x3
//! convolution's im2col and bias addition) are fused CPU kernels with hand-written
//! backward passes ([`fused`]), dispatched to AVX2 at run time, each tested against its
//! primitive formula; [`ops::with_fused_ops`] switches them off on one thread for comparison. Threads
//! follow `RAYON_NUM_THREADS` (candle and the kernels alike). Measurements against
//! PyTorch, and which thread count is faster here, are in `docs/performance.md`
//! (`cargo xtask bench nets`). Binaries that train or plan should call [`retain_freed_memory`] at start:
//! candle allocates every result afresh, and glibc would otherwise map and unmap the same
//! large blocks every step.
//!
//! The networks skip work that cannot reach their outputs: the last transformer layer
//! computes only the tokens that are read out ([`TransformerEncoder::forward_first`]),
//! cross-attention over one memory token is that token's value, and the VAE decoder's
//! first self-attention block, which reads no latent, is computed once per batch
//! ([`MotionVae::decoder_queries`]). For inference, [`Trainable::frozen`] builds a
//! network on its weights read as constants, so that a forward records no autograd graph.
//!
//! ## Example
//!
//! ```
//! use candle_core::{Device, Tensor};
//! use read_nets::{Preset, ReverseNet, ReverseNetConfig, Trainable};
//!
//! # fn main() -> Result<(), read_nets::NetsError> {
//! let cfg = ReverseNetConfig::preset(Preset::Tiny);
//! let device = Device::Cpu;
//! let net = Trainable::<ReverseNet>::new(&cfg, &device, 7)?.network;
//! let [h, w] = cfg.image.image_size;
//! let images = Tensor::zeros((2, h, w, 4), candle_core::DType::F32, &device)?;
//! let poses = Tensor::zeros((2, cfg.horizon, read_nets::POSE_DIM), candle_core::DType::F32, &device)?;
//! let t = Tensor::new(&[1.0f32, 0.5], &device)?;
//! let clean = net.forward(&images, &poses, &t)?;
//! assert_eq!(clean.dims(), &[2, cfg.horizon, 10]);
//! # Ok(())
//! # }
//! ```
#![deny(missing_docs)]

mod allocator;
mod byol;
mod checkpoint;
mod config;
mod encoding;
mod energy;
mod error;
pub mod fused;
mod guided;
mod init;
mod latent;
mod layers;
pub mod ops;
mod reverse;
mod rng;
mod ste;
mod transformer;
mod unet;
mod vae;

pub use allocator::retain_freed_memory;
pub use byol::{ByolNet, ProjectionMlp, byol_loss};
pub use checkpoint::{
    CHECKPOINT_FORMAT_VERSION, CheckpointPaths, Network, Trainable, load_checkpoint,
    load_weights_into, parameter_count, read_checkpoint_config, save_checkpoint,
};
pub use config::{
    ImageEncoderConfig, LatentReverseConfig, MotionVaeConfig, POSE_DIM, PoseKey, Preset,
    ReverseNetConfig, TransformerConfig, Validate,
};
pub use encoding::{TimeEmbedding, positional_encoding, positional_table, time_features};
pub use energy::EnergyNet;
pub use error::{NetsError, Result};
pub use guided::{Conditioning, GuidedReverseNet};
pub use init::seeded_var_builder;
pub use latent::{LatentReverseNet, pool_image_tokens};
pub use layers::{
    Activation, Conv3x3, Dense, GroupNorm1, LayerNorm, Mlp, PRelu, Patchify, Unpatchify,
};
pub use reverse::{PoseHeads, ReverseNet};
pub use rng::{standard_normal, uniform};
pub use ste::{BilinearTaps, bilinear_taps, sample_bilinear, sample_bilinear_slice};
pub use transformer::{
    AttentionKind, DecoderLayer, EncoderLayer, MultiHeadAttention, TransformerDecoder,
    TransformerEncoder, attention,
};
pub use unet::{BottleneckBlock, ImageEncoder};
pub use vae::{DecoderQueries, MotionVae, VaeLoss};
