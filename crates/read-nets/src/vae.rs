//! The motion VAE (Enc^M, Dec^M), single class: the authors' ACTOR-style transformer.

use candle_core::{D, Module, Tensor};
use candle_nn::{Init, VarBuilder};

use crate::config::{MotionVaeConfig, POSE_DIM, PoseKey, Validate};
use crate::encoding::positional_encoding;
use crate::error::Result;
use crate::layers::{Activation, Dense, Mlp, PRelu};
use crate::reverse::{check_finite, check_shape};
use crate::transformer::{TransformerDecoder, TransformerEncoder};

#[derive(Debug, Clone)]
struct VaeHead {
    hidden: Dense,
    act: PRelu,
    out: Dense,
}

impl VaeHead {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        self.out.forward(&self.act.forward(&self.hidden.forward(x)?)?)
    }
}

/// The loss terms of one VAE training step (the total keeps its graph for backward).
#[derive(Debug, Clone)]
pub struct VaeLoss {
    /// `MSE(rot) + uv_weight MSE(uv) + depth_weight MSE(z) + MSE(g) + kl_weight KL` (scalar
    /// tensor).
    pub total: Tensor,
    /// Reconstruction MSE of every key, in [`PoseKey::ALL`] order.
    pub mse: [f32; 4],
    /// KL divergence to N(0, I): per-sample sum over latent dims, batch mean.
    pub kl: f32,
}

/// The motion VAE, the authors' ACTOR-style transformer.
///
/// Encoder: per-pose MLP `10 -> d -> 2d -> d` (GELU, the authors' `Query_emb_model`);
/// prepend the learned mu-token and sigma-token; add PE(0..S+2); transformer encoder;
/// `mu = out[0]`, `logvar = out[1]`.
/// Decoder: `z + bias` is the one memory token; the S queries are PE(0..S); transformer
/// decoder; per-key heads `Linear(d -> h), PReLU, Linear(h -> dim)`.
///
/// With a single memory token the decoder's cross-attention weights are always 1, so its
/// query projections (`cross_attn.q`) never receive a gradient, exactly as in the
/// authors' PyTorch model; they are kept so that the layer matches
/// `nn.TransformerDecoderLayer` parameter for parameter.
#[derive(Debug, Clone)]
pub struct MotionVae {
    cfg: MotionVaeConfig,
    pose_embed: Mlp,
    mu_token: Tensor,
    sigma_token: Tensor,
    encoder: TransformerEncoder,
    latent_bias: Tensor,
    decoder: TransformerDecoder,
    heads: Vec<VaeHead>,
    positions: Tensor,
}

/// What [`MotionVae::decode_from`] reuses: the transformer decoder's first self-attention
/// block over its positional queries, `[1, S, d]`.
#[derive(Debug, Clone)]
pub struct DecoderQueries(Tensor);

impl DecoderQueries {
    /// The queries without their graph (they depend on the weights alone).
    pub fn detach(&self) -> Self {
        DecoderQueries(self.0.detach())
    }

    /// The query block's tensor, `[1, S, d]`.
    pub fn tensor(&self) -> &Tensor {
        &self.0
    }
}

impl MotionVae {
    /// Builds the VAE (validating `cfg`); weights under `encoder.*` and `decoder.*`.
    pub fn new(cfg: &MotionVaeConfig, vb: VarBuilder<'_>) -> Result<Self> {
        cfg.validate()?;
        let enc = vb.pp("encoder");
        let dec = vb.pp("decoder");
        let d = cfg.latent_dim;
        let tcfg = cfg.transformer();
        let normal = Init::Randn { mean: 0.0, stdev: 1.0 };
        // The heads are created first: creation order fixes the initial weights' draws.
        let heads = PoseKey::ALL
            .iter()
            .map(|k| {
                let vb = dec.pp(format!("heads.{}", k.name()));
                Ok(VaeHead {
                    hidden: Dense::new(d, cfg.head_hidden, vb.pp("hidden"))?,
                    act: PRelu::new(vb.pp("prelu"))?,
                    out: Dense::new(cfg.head_hidden, k.dim(), vb.pp("out"))?,
                })
            })
            .collect::<candle_core::Result<Vec<_>>>()?;
        Ok(MotionVae {
            cfg: cfg.clone(),
            pose_embed: Mlp::new(&[POSE_DIM, d, 2 * d, d], Activation::Gelu, enc.pp("pose_embed"))?,
            mu_token: enc.get_with_hints(d, "mu_token", normal)?,
            sigma_token: enc.get_with_hints(d, "sigma_token", normal)?,
            encoder: TransformerEncoder::new(&tcfg, enc.pp("transformer"))?,
            latent_bias: dec.get_with_hints(d, "latent_bias", normal)?,
            decoder: TransformerDecoder::new(&tcfg, dec.pp("transformer"))?,
            heads,
            positions: positional_encoding(cfg.horizon + 2, d, enc.device())?
                .to_dtype(enc.dtype())?,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &MotionVaeConfig {
        &self.cfg
    }

    fn check_motions(&self, motions: &Tensor) -> Result<usize> {
        let b = motions.dims().first().copied().unwrap_or(0);
        let s = self.cfg.horizon;
        check_shape("motions", motions, &[b, s, POSE_DIM], format!("[B, {s}, {POSE_DIM}]"))?;
        check_finite("motions", motions)?;
        Ok(b)
    }

    /// The posterior: `motions [B, S, 10]` -> `(mu [B, d], logvar [B, d])`.
    pub fn encode_distribution(&self, motions: &Tensor) -> Result<(Tensor, Tensor)> {
        let b = self.check_motions(motions)?;
        let (s, d) = (self.cfg.horizon, self.cfg.latent_dim);
        let poses = self.pose_embed.forward(motions)?;
        let tokens = Tensor::stack(&[&self.mu_token, &self.sigma_token], 0)?
            .unsqueeze(0)?
            .broadcast_as((b, 2, d))?;
        let seq = Tensor::cat(&[&tokens, &poses], 1)?.broadcast_add(&self.positions.narrow(
            0,
            0,
            s + 2,
        )?)?;
        let out = self.encoder.forward_first(&seq, 2)?;
        Ok((out.narrow(1, 0, 1)?.squeeze(1)?, out.narrow(1, 1, 1)?.squeeze(1)?))
    }

    /// Enc^M: the posterior mean (deterministic), `[B, d]`.
    pub fn encode(&self, motions: &Tensor) -> Result<Tensor> {
        Ok(self.encode_distribution(motions)?.0)
    }

    /// Dec^M: `z [B, d]` -> motions `[B, S, 10]`.
    pub fn decode(&self, z: &Tensor) -> Result<Tensor> {
        self.decode_from(&self.decoder_queries()?, z)
    }

    /// What every decode with these weights computes first and reads no latent of: the
    /// transformer decoder's first self-attention block over its positional queries. One
    /// computation serves every [`MotionVae::decode_from`] made with the same weights.
    pub fn decoder_queries(&self) -> Result<DecoderQueries> {
        let queries = self.positions.narrow(0, 0, self.cfg.horizon)?.unsqueeze(0)?;
        Ok(DecoderQueries(self.decoder.first_self_attention(&queries)?))
    }

    /// Dec^M from [`MotionVae::decoder_queries`] computed with these weights:
    /// `z [B, d]` -> motions `[B, S, 10]`.
    pub fn decode_from(&self, queries: &DecoderQueries, z: &Tensor) -> Result<Tensor> {
        let (s, d) = (self.cfg.horizon, self.cfg.latent_dim);
        let b = z.dims().first().copied().unwrap_or(0);
        check_shape("z", z, &[b, d], format!("[B, {d}]"))?;
        check_shape("queries", queries.tensor(), &[1, s, d], format!("[1, {s}, {d}]"))?;
        let memory = z.broadcast_add(&self.latent_bias)?.unsqueeze(1)?;
        let out = self.decoder.forward_after_first_self_attention(queries.tensor(), &memory)?;
        let parts =
            self.heads.iter().map(|h| h.forward(&out)).collect::<candle_core::Result<Vec<_>>>()?;
        Ok(Tensor::cat(&parts, 2)?)
    }

    /// `Dec^M(Enc^M(motions))`.
    pub fn reconstruct(&self, motions: &Tensor) -> Result<Tensor> {
        self.decode(&self.encode(motions)?)
    }

    /// The training loss with the reparameterisation `z = mu + exp(logvar / 2) * noise`;
    /// `noise [B, d]` is standard normal (see [`crate::standard_normal`]).
    pub fn loss(&self, motions: &Tensor, noise: &Tensor) -> Result<VaeLoss> {
        let (mu, logvar) = self.encode_distribution(motions)?;
        check_shape("noise", noise, mu.dims(), format!("{:?}", mu.dims()))?;
        let z = (&mu + (logvar.clone() * 0.5)?.exp()?.mul(noise)?)?;
        let recon = self.decode(&z)?;
        let mut mse = [0f32; 4];
        let mut total = None::<Tensor>;
        for (i, key) in PoseKey::ALL.iter().enumerate() {
            let r = key.range();
            let diff =
                (recon.narrow(2, r.start, r.len())? - motions.narrow(2, r.start, r.len())?)?;
            let term = diff.sqr()?.mean_all()?;
            mse[i] = term.to_scalar::<f32>()?;
            let weight = match key {
                PoseKey::Uv => self.cfg.uv_weight,
                PoseKey::Z => self.cfg.depth_weight,
                PoseKey::Rot | PoseKey::Grip => 1.0,
            };
            let term = (term * weight)?;
            total = Some(match total {
                Some(t) => (t + term)?,
                None => term,
            });
        }
        // KL(N(mu, sigma) || N(0, 1)) = -0.5 sum(1 + logvar - mu^2 - exp(logvar)).
        let kl_terms = ((logvar.exp()? + mu.sqr()?)? - logvar)?.affine(0.5, -0.5)?;
        let kl = kl_terms.sum(D::Minus1)?.mean_all()?;
        let kl_value = kl.to_scalar::<f32>()?;
        let total = (total.expect("four keys") + (kl * self.cfg.kl_weight)?)?;
        Ok(VaeLoss { total, mse, kl: kl_value })
    }
}
