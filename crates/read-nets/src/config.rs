//! Serde configuration structs, their validation and the named size presets.
//!
//! Three presets exist for every network:
//! - [`Preset::Tiny`]: a few thousand parameters, for tests (runs in milliseconds).
//! - [`Preset::Small`]: sized for training on a 2-core CPU (see `docs/performance.md`).
//! - [`Preset::Paper`]: the authors' sizes, exactly as in `ALGORITHMS.md`.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::error::{NetsError, Result, invalid};

/// Number of values in one pose: `u, v, z, r6 (6), g` (read-motion's flat layout).
pub use read_motion::POSE_DIM;

/// A named group of values inside a pose; every group gets its own output head.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PoseKey {
    /// Normalised image coordinates `u, v` (align-corners, in [-1, 1]).
    Uv,
    /// Depth in the camera frame (metres).
    Z,
    /// 6D rotation (first two rows of the rotation matrix).
    Rot,
    /// Gripper opening in [0, 1].
    Grip,
}

impl PoseKey {
    /// All keys in layout order.
    pub const ALL: [PoseKey; 4] = [PoseKey::Uv, PoseKey::Z, PoseKey::Rot, PoseKey::Grip];

    /// The key's columns in the flat pose layout (read-motion's).
    pub fn range(self) -> std::ops::Range<usize> {
        match self {
            PoseKey::Uv => read_motion::POSE_UV,
            PoseKey::Z => read_motion::POSE_Z,
            PoseKey::Rot => read_motion::POSE_ROT6D,
            PoseKey::Grip => read_motion::POSE_GRIP,
        }
    }

    /// Number of values of this key.
    pub fn dim(self) -> usize {
        self.range().len()
    }

    /// The name used for the key's weights (`heads.<name>`).
    pub fn name(self) -> &'static str {
        match self {
            PoseKey::Uv => "uv",
            PoseKey::Z => "z",
            PoseKey::Rot => "rot",
            PoseKey::Grip => "grip",
        }
    }
}

/// A named network size.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// Minimal sizes for unit tests.
    Tiny,
    /// Sized for CPU training on this project's 2-core machine.
    Small,
    /// The sizes of the paper and the authors' code.
    Paper,
}

impl Preset {
    /// All presets.
    pub const ALL: [Preset; 3] = [Preset::Tiny, Preset::Small, Preset::Paper];

    /// The preset's name as used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Tiny => "tiny",
            Preset::Small => "small",
            Preset::Paper => "paper",
        }
    }

    /// What the preset is for, in a few words (command-line help).
    pub fn summary(self) -> &'static str {
        match self {
            Preset::Tiny => "Minimal networks and a few steps (tests)",
            Preset::Small => "Sized for CPU training",
            Preset::Paper => "The paper's sizes and schedule",
        }
    }
}

impl fmt::Display for Preset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Preset {
    type Err = NetsError;
    fn from_str(s: &str) -> Result<Self> {
        Preset::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| invalid("preset", format!("unknown preset `{s}` (tiny, small, paper)")))
    }
}

/// Something that can check its own consistency.
pub trait Validate {
    /// Returns an error naming the first inconsistent field.
    fn validate(&self) -> Result<()>;
}

/// The largest width (channels, token width, hidden size) a config may ask for.
pub const MAX_WIDTH: usize = 1 << 16;
/// The largest count (layers, blocks per stage, poses, pixels per side) a config may ask for.
pub const MAX_COUNT: usize = 1 << 16;
/// The most parameters one network may have: 2^30 (4 GiB of f32), far above the paper's
/// networks, so that a corrupt or mistyped config is an error before anything is allocated.
pub const MAX_PARAMETERS: u128 = 1 << 30;

fn positive(field: &str, value: usize) -> Result<()> {
    if value == 0 {
        return Err(invalid(field, "must be positive"));
    }
    if value > MAX_COUNT.max(MAX_WIDTH) {
        return Err(invalid(
            field,
            format!("{value} is above the limit of {}", MAX_COUNT.max(MAX_WIDTH)),
        ));
    }
    Ok(())
}

fn parameter_limit(field: &str, estimate: u128) -> Result<()> {
    if estimate > MAX_PARAMETERS {
        return Err(invalid(
            field,
            format!(
                "these sizes give about {estimate} parameters, above the limit of {MAX_PARAMETERS} (4 GiB of f32)"
            ),
        ));
    }
    Ok(())
}

fn finite_positive(field: &str, value: f64) -> Result<()> {
    if !(value.is_finite() && value > 0.0) {
        return Err(invalid(field, format!("must be finite and positive, got {value}")));
    }
    Ok(())
}

/// The UNet image encoder Enc^I (ConvNeXt-style stages with the authors' bottleneck blocks).
///
/// Images are channels-last `[B, H, W, in_channels]`; the output is `[B, H, W, out_channels]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageEncoderConfig {
    /// Input channels (RGB + depth = 4).
    pub in_channels: usize,
    /// Image height and width in pixels.
    pub image_size: [usize; 2],
    /// Channels of each encoder stage (the first stage runs at 1/4 resolution, each
    /// further stage halves it).
    pub dims: Vec<usize>,
    /// Residual blocks per encoder stage.
    pub encoder_depths: Vec<usize>,
    /// Residual blocks per decoder level (one level fewer than encoder stages).
    pub decoder_depths: Vec<usize>,
    /// Channels of the output feature map (C).
    pub out_channels: usize,
    /// Initial value of the per-channel layer scale of every residual block.
    pub layer_scale_init: f64,
}

impl ImageEncoderConfig {
    /// The preset's encoder with `out_channels` output channels.
    pub fn preset(preset: Preset, out_channels: usize) -> Self {
        let (size, dims, enc, dec) = match preset {
            Preset::Tiny => (16, vec![8, 16], vec![1, 1], vec![1]),
            Preset::Small => (64, vec![16, 32, 64, 128], vec![1, 1, 1, 1], vec![1, 1, 1]),
            Preset::Paper => (256, vec![96, 192, 384, 768], vec![3, 3, 9, 3], vec![3, 3, 3]),
        };
        ImageEncoderConfig {
            in_channels: 4,
            image_size: [size, size],
            dims,
            encoder_depths: enc,
            decoder_depths: dec,
            out_channels,
            layer_scale_init: 1e-6,
        }
    }

    /// The factor by which the deepest stage is smaller than the image.
    pub fn total_stride(&self) -> usize {
        4 << (self.dims.len().saturating_sub(1))
    }
}

impl Validate for ImageEncoderConfig {
    fn validate(&self) -> Result<()> {
        positive("image.in_channels", self.in_channels)?;
        positive("image.out_channels", self.out_channels)?;
        if self.dims.is_empty() {
            return Err(invalid("image.dims", "needs at least one stage"));
        }
        if self.encoder_depths.len() != self.dims.len() {
            return Err(invalid(
                "image.encoder_depths",
                format!("has {} entries, dims has {}", self.encoder_depths.len(), self.dims.len()),
            ));
        }
        if self.decoder_depths.len() + 1 != self.dims.len() {
            return Err(invalid(
                "image.decoder_depths",
                format!("needs {} entries (one fewer than dims)", self.dims.len() - 1),
            ));
        }
        if self.dims.len() > 16 {
            return Err(invalid(
                "image.dims",
                format!("{} stages, above the limit of 16", self.dims.len()),
            ));
        }
        for (i, &depth) in self.encoder_depths.iter().chain(&self.decoder_depths).enumerate() {
            if depth > MAX_COUNT {
                return Err(invalid(
                    "image.encoder_depths/decoder_depths",
                    format!("entry {i} is {depth}, above the limit of {MAX_COUNT}"),
                ));
            }
        }
        for (i, &d) in self.dims.iter().enumerate() {
            if d > MAX_WIDTH {
                return Err(invalid(
                    format!("image.dims[{i}]"),
                    format!("{d} is above the limit of {MAX_WIDTH}"),
                ));
            }
            if d < 4 || !d.is_multiple_of(4) {
                return Err(invalid(
                    format!("image.dims[{i}]"),
                    format!("{d} must be a positive multiple of 4 (blocks reduce to dim/4)"),
                ));
            }
        }
        // Each block holds a few dim x dim matrices (bottleneck, projections): 4 d^2 bounds it.
        let blocks = self
            .encoder_depths
            .iter()
            .zip(&self.dims)
            .chain(self.decoder_depths.iter().zip(&self.dims));
        parameter_limit("image", blocks.map(|(&n, &d)| 4 * n as u128 * (d as u128).pow(2)).sum())?;
        let stride = self.total_stride();
        for (axis, &n) in self.image_size.iter().enumerate() {
            if n > MAX_COUNT {
                return Err(invalid(
                    format!("image.image_size[{axis}]"),
                    format!("{n} is above the limit of {MAX_COUNT}"),
                ));
            }
            if n == 0 || !n.is_multiple_of(stride) {
                return Err(invalid(
                    format!("image.image_size[{axis}]"),
                    format!("{n} must be a positive multiple of {stride} (4 * 2^(stages-1))"),
                ));
            }
        }
        finite_positive("image.layer_scale_init", self.layer_scale_init)
    }
}

/// A stack of post-norm transformer layers (PyTorch's `TransformerEncoderLayer` defaults:
/// GELU feed-forward, dropout 0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TransformerConfig {
    /// Token width d.
    pub d_model: usize,
    /// Attention heads (must divide `d_model`).
    pub heads: usize,
    /// Number of layers.
    pub layers: usize,
    /// Hidden width of the feed-forward block.
    pub ff_dim: usize,
}

impl TransformerConfig {
    fn validate_at(&self, prefix: &str) -> Result<()> {
        positive(&format!("{prefix}.d_model"), self.d_model)?;
        positive(&format!("{prefix}.heads"), self.heads)?;
        positive(&format!("{prefix}.layers"), self.layers)?;
        positive(&format!("{prefix}.ff_dim"), self.ff_dim)?;
        // Per layer: four d x d attention matrices and the two d x ff feed-forward ones.
        let (d, ff) = (self.d_model as u128, self.ff_dim as u128);
        parameter_limit(prefix, self.layers as u128 * (4 * d * d + 2 * d * ff))?;
        if !self.d_model.is_multiple_of(self.heads) {
            return Err(invalid(
                format!("{prefix}.heads"),
                format!("{} heads do not divide d_model {}", self.heads, self.d_model),
            ));
        }
        if !self.d_model.is_multiple_of(2) || self.d_model < 4 {
            return Err(invalid(
                format!("{prefix}.d_model"),
                "must be even and at least 4 (sinusoidal encodings)",
            ));
        }
        Ok(())
    }
}

impl Validate for TransformerConfig {
    fn validate(&self) -> Result<()> {
        self.validate_at("transformer")
    }
}

/// The reverse network of Alg. 4: `Reverse(I, M(t), t) -> M^(0)` in task space.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReverseNetConfig {
    /// Poses per motion (S).
    pub horizon: usize,
    /// The image encoder; its `out_channels` must equal `transformer.d_model`.
    pub image: ImageEncoderConfig,
    /// The transformer over `[S pose, 1 time, S image]` tokens.
    pub transformer: TransformerConfig,
    /// Hidden width of each per-key output MLP (`d -> h -> h -> dim`).
    pub head_hidden: usize,
    /// The diffusion time t in [0, 1] is multiplied by this before the sinusoidal
    /// embedding (the authors embed raw t, for which the sinusoid barely varies).
    pub time_scale: f64,
}

impl ReverseNetConfig {
    /// The named preset.
    pub fn preset(preset: Preset) -> Self {
        let (horizon, transformer, head_hidden) = match preset {
            Preset::Tiny => {
                (8, TransformerConfig { d_model: 16, heads: 2, layers: 1, ff_dim: 32 }, 8)
            }
            Preset::Small => {
                (101, TransformerConfig { d_model: 32, heads: 4, layers: 2, ff_dim: 128 }, 16)
            }
            Preset::Paper => {
                (101, TransformerConfig { d_model: 128, heads: 4, layers: 8, ff_dim: 1024 }, 64)
            }
        };
        ReverseNetConfig {
            horizon,
            image: ImageEncoderConfig::preset(preset, transformer.d_model),
            transformer,
            head_hidden,
            time_scale: 1000.0,
        }
    }
}

impl Validate for ReverseNetConfig {
    fn validate(&self) -> Result<()> {
        positive("horizon", self.horizon)?;
        positive("head_hidden", self.head_hidden)?;
        self.image.validate()?;
        self.transformer.validate()?;
        if self.image.out_channels != self.transformer.d_model {
            return Err(invalid(
                "image.out_channels",
                format!(
                    "{} must equal transformer.d_model {} (image features become tokens)",
                    self.image.out_channels, self.transformer.d_model
                ),
            ));
        }
        finite_positive("time_scale", self.time_scale)
    }
}

/// The ACTOR-style transformer motion VAE (Enc^M, Dec^M).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionVaeConfig {
    /// Poses per motion (S).
    pub horizon: usize,
    /// Latent size, equal to the transformer width d.
    pub latent_dim: usize,
    /// Attention heads.
    pub heads: usize,
    /// Layers of the encoder and of the decoder.
    pub layers: usize,
    /// Feed-forward width.
    pub ff_dim: usize,
    /// Hidden width of the per-key heads (`Linear(d -> h), PReLU, Linear(h -> dim)`).
    pub head_hidden: usize,
    /// Weight w of the KL term.
    pub kl_weight: f64,
    /// Weight of the uv reconstruction term (10 in the authors' code).
    pub uv_weight: f64,
    /// Weight of the depth reconstruction term (1 in the authors' code, where depth is in
    /// metres and `u, v` in normalised image units, so a centimetre of depth costs about 40
    /// times less than a centimetre across the image at read-sim's 1.25 m).
    #[serde(default = "unit_weight")]
    pub depth_weight: f64,
}

fn unit_weight() -> f64 {
    1.0
}

impl MotionVaeConfig {
    /// The named preset.
    pub fn preset(preset: Preset) -> Self {
        let (horizon, latent_dim, heads, layers, ff_dim, head_hidden) = match preset {
            Preset::Tiny => (8, 16, 2, 1, 64, 8),
            Preset::Small => (101, 32, 4, 2, 256, 16),
            Preset::Paper => (101, 32, 4, 4, 1024, 16),
        };
        MotionVaeConfig {
            horizon,
            latent_dim,
            heads,
            layers,
            ff_dim,
            head_hidden,
            kl_weight: 0.01,
            uv_weight: 10.0,
            depth_weight: 1.0,
        }
    }

    /// The encoder/decoder transformer shape.
    pub fn transformer(&self) -> TransformerConfig {
        TransformerConfig {
            d_model: self.latent_dim,
            heads: self.heads,
            layers: self.layers,
            ff_dim: self.ff_dim,
        }
    }
}

impl Validate for MotionVaeConfig {
    fn validate(&self) -> Result<()> {
        positive("horizon", self.horizon)?;
        positive("head_hidden", self.head_hidden)?;
        self.transformer().validate_at("vae")?;
        if !(self.kl_weight.is_finite() && self.kl_weight >= 0.0) {
            return Err(invalid(
                "kl_weight",
                format!("must be finite and >= 0, got {}", self.kl_weight),
            ));
        }
        finite_positive("uv_weight", self.uv_weight)?;
        finite_positive("depth_weight", self.depth_weight)
    }
}

/// READ-L's reverse network over VAE latents: predicts the clean latent from a noisy one,
/// t and pooled image tokens.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatentReverseConfig {
    /// Size of the motion VAE's latent.
    pub latent_dim: usize,
    /// The image encoder; its `out_channels` must equal `transformer.d_model`.
    pub image: ImageEncoderConfig,
    /// The feature map is average-pooled to `pool_grid x pool_grid` image tokens.
    pub pool_grid: usize,
    /// The transformer over `[1 latent, 1 time, G^2 image]` tokens.
    pub transformer: TransformerConfig,
    /// Hidden width of the output MLP (`d -> h -> h -> latent_dim`).
    pub head_hidden: usize,
    /// Multiplier of t before the sinusoidal embedding (see [`ReverseNetConfig::time_scale`]).
    pub time_scale: f64,
}

impl LatentReverseConfig {
    /// The named preset.
    pub fn preset(preset: Preset) -> Self {
        let reverse = ReverseNetConfig::preset(preset);
        let vae = MotionVaeConfig::preset(preset);
        let pool_grid = match preset {
            Preset::Tiny => 4,
            Preset::Small => 8,
            Preset::Paper => 16,
        };
        LatentReverseConfig {
            latent_dim: vae.latent_dim,
            image: reverse.image,
            pool_grid,
            transformer: reverse.transformer,
            head_hidden: reverse.head_hidden,
            time_scale: reverse.time_scale,
        }
    }
}

impl Validate for LatentReverseConfig {
    fn validate(&self) -> Result<()> {
        positive("latent_dim", self.latent_dim)?;
        positive("pool_grid", self.pool_grid)?;
        positive("head_hidden", self.head_hidden)?;
        self.image.validate()?;
        self.transformer.validate()?;
        if self.image.out_channels != self.transformer.d_model {
            return Err(invalid(
                "image.out_channels",
                format!(
                    "{} must equal transformer.d_model {}",
                    self.image.out_channels, self.transformer.d_model
                ),
            ));
        }
        for (axis, &n) in self.image.image_size.iter().enumerate() {
            if !n.is_multiple_of(self.pool_grid) {
                return Err(invalid(
                    "pool_grid",
                    format!("{} does not divide image_size[{axis}] = {n}", self.pool_grid),
                ));
            }
        }
        finite_positive("time_scale", self.time_scale)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_validates() {
        for p in Preset::ALL {
            ReverseNetConfig::preset(p).validate().unwrap();
            MotionVaeConfig::preset(p).validate().unwrap();
            LatentReverseConfig::preset(p).validate().unwrap();
        }
    }

    #[test]
    fn paper_preset_matches_algorithms_md() {
        let r = ReverseNetConfig::preset(Preset::Paper);
        assert_eq!(r.horizon, 101);
        assert_eq!(r.image.image_size, [256, 256]);
        assert_eq!(r.image.dims, vec![96, 192, 384, 768]);
        assert_eq!(r.image.encoder_depths, vec![3, 3, 9, 3]);
        assert_eq!(r.image.decoder_depths.len(), 3);
        assert_eq!(r.image.out_channels, 128);
        assert_eq!(
            r.transformer,
            TransformerConfig { d_model: 128, heads: 4, layers: 8, ff_dim: 1024 }
        );
        assert_eq!(r.head_hidden, 64);
        let v = MotionVaeConfig::preset(Preset::Paper);
        assert_eq!((v.latent_dim, v.layers, v.heads, v.ff_dim), (32, 4, 4, 1024));
        assert_eq!((v.kl_weight, v.uv_weight), (0.01, 10.0));
        assert_eq!(LatentReverseConfig::preset(Preset::Paper).pool_grid, 16);
    }

    #[test]
    fn validation_names_the_field() {
        let mut c = ReverseNetConfig::preset(Preset::Tiny);
        c.transformer.heads = 3;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("transformer.heads"), "{e}");
        let mut c = ReverseNetConfig::preset(Preset::Tiny);
        c.image.image_size = [18, 16];
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("image.image_size[0]"), "{e}");
        let mut c = ReverseNetConfig::preset(Preset::Tiny);
        c.image.out_channels = 12;
        assert!(c.validate().unwrap_err().to_string().contains("image.out_channels"));
        let mut c = LatentReverseConfig::preset(Preset::Tiny);
        c.pool_grid = 3;
        assert!(c.validate().unwrap_err().to_string().contains("pool_grid"));
    }

    #[test]
    fn presets_round_trip_through_json_and_names() {
        for p in Preset::ALL {
            let c = ReverseNetConfig::preset(p);
            let back: ReverseNetConfig =
                serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
            assert_eq!(back, c);
            assert_eq!(p.name().parse::<Preset>().unwrap(), p);
        }
        assert!("huge".parse::<Preset>().is_err());
    }

    #[test]
    fn pose_keys_cover_the_layout_once() {
        let mut seen = [0; POSE_DIM];
        for k in PoseKey::ALL {
            for i in k.range() {
                seen[i] += 1;
            }
        }
        assert_eq!(seen, [1; POSE_DIM]);
    }
}
