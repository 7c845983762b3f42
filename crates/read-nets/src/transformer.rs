//! Transformer layers with PyTorch's semantics (`nn.TransformerEncoderLayer` /
//! `nn.TransformerDecoderLayer` with `norm_first=False`, GELU, dropout 0), batch-first.

use candle_core::{Module, Result, Tensor};
use candle_nn::{Init, VarBuilder};

use crate::config::TransformerConfig;
use crate::layers::{Activation, Dense, LayerNorm};
use crate::ops;

fn xavier(fan_in: usize, fan_out: usize) -> Init {
    let bound = (6.0 / (fan_in + fan_out) as f64).sqrt();
    Init::Uniform { lo: -bound, up: bound }
}

/// Multi-head scaled dot-product attention. Self-attention projects q, k, v with one
/// product (`qkv [3d, d]`); cross-attention uses `q [d, d]` and `kv [2d, d]`.
#[derive(Debug, Clone)]
pub struct MultiHeadAttention {
    projection: Projection,
    out: Dense,
    heads: usize,
}

#[derive(Debug, Clone)]
enum Projection {
    SelfAttention { qkv: Dense },
    Cross { q: Dense, kv: Dense },
}

/// Which tokens the keys and values come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AttentionKind {
    /// Queries, keys and values from the same sequence.
    SelfAttention,
    /// Keys and values from a memory sequence.
    Cross,
}

impl MultiHeadAttention {
    /// An attention block of width `d_model` with `heads` heads.
    pub fn new(
        d_model: usize,
        heads: usize,
        kind: AttentionKind,
        vb: VarBuilder<'_>,
    ) -> Result<Self> {
        let zero = Init::Const(0.0);
        let projection = match kind {
            AttentionKind::SelfAttention => Projection::SelfAttention {
                qkv: Dense::with_init(
                    d_model,
                    3 * d_model,
                    xavier(d_model, 3 * d_model),
                    zero,
                    vb.pp("qkv"),
                )?,
            },
            AttentionKind::Cross => Projection::Cross {
                q: Dense::with_init(d_model, d_model, xavier(d_model, d_model), zero, vb.pp("q"))?,
                kv: Dense::with_init(
                    d_model,
                    2 * d_model,
                    xavier(d_model, 2 * d_model),
                    zero,
                    vb.pp("kv"),
                )?,
            },
        };
        let bound = 1.0 / (d_model as f64).sqrt();
        let out = Dense::with_init(
            d_model,
            d_model,
            Init::Uniform { lo: -bound, up: bound },
            zero,
            vb.pp("out"),
        )?;
        Ok(MultiHeadAttention { projection, out, heads })
    }

    /// Attends from `x [B, T, d]` to itself (self-attention) or to `memory [B, M, d]`.
    pub fn forward(&self, x: &Tensor, memory: Option<&Tensor>) -> Result<Tensor> {
        let attended = match (&self.projection, memory) {
            (Projection::SelfAttention { qkv }, _) => {
                ops::self_attention(&qkv.forward(x)?, self.heads)?
            }
            (Projection::Cross { q, kv }, Some(mem)) => {
                ops::cross_attention(&q.forward(x)?, &kv.forward(mem)?, self.heads)?
            }
            (Projection::Cross { .. }, None) => {
                candle_core::bail!("cross-attention needs a memory sequence")
            }
        };
        self.out.forward(&attended)
    }
}

/// Scaled dot-product attention of `q [B, T, d]`, `k, v [B, M, d]` split into `heads`
/// heads; returns `[B, T, d]`.
pub fn attention(q: &Tensor, k: &Tensor, v: &Tensor, heads: usize) -> Result<Tensor> {
    ops::multi_head_attention(q, k, v, heads)
}

/// Feed-forward block `linear2(gelu(linear1(x)))`.
#[derive(Debug, Clone)]
struct FeedForward {
    linear1: Dense,
    linear2: Dense,
}

impl FeedForward {
    fn new(d: usize, ff: usize, vb: VarBuilder<'_>) -> Result<Self> {
        Ok(FeedForward {
            linear1: Dense::new(d, ff, vb.pp("linear1"))?,
            linear2: Dense::new(ff, d, vb.pp("linear2"))?,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.linear2.forward(&self.linear1.forward_activated(x, Activation::Gelu)?)
    }
}

/// A post-norm encoder layer: `x = norm1(x + SA(x)); x = norm2(x + FF(x))`.
#[derive(Debug, Clone)]
pub struct EncoderLayer {
    attn: MultiHeadAttention,
    norm1: LayerNorm,
    ff: FeedForward,
    norm2: LayerNorm,
}

impl EncoderLayer {
    /// A layer of the given shape; weights under `self_attn`, `norm1`, `ff`, `norm2`.
    pub fn new(cfg: &TransformerConfig, vb: VarBuilder<'_>) -> Result<Self> {
        Ok(EncoderLayer {
            attn: MultiHeadAttention::new(
                cfg.d_model,
                cfg.heads,
                AttentionKind::SelfAttention,
                vb.pp("self_attn"),
            )?,
            norm1: LayerNorm::new(cfg.d_model, vb.pp("norm1"))?,
            ff: FeedForward::new(cfg.d_model, cfg.ff_dim, vb.pp("ff"))?,
            norm2: LayerNorm::new(cfg.d_model, vb.pp("norm2"))?,
        })
    }
}

impl Module for EncoderLayer {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = self.norm1.forward(&(x + self.attn.forward(x, None)?)?)?;
        self.norm2.forward(&(&x + self.ff.forward(&x)?)?)
    }
}

/// A stack of [`EncoderLayer`]s (no final norm, like PyTorch's default), `layers.<i>`.
#[derive(Debug, Clone)]
pub struct TransformerEncoder {
    layers: Vec<EncoderLayer>,
}

impl TransformerEncoder {
    /// `cfg.layers` encoder layers.
    pub fn new(cfg: &TransformerConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let layers = (0..cfg.layers)
            .map(|i| EncoderLayer::new(cfg, vb.pp(format!("layers.{i}"))))
            .collect::<Result<Vec<_>>>()?;
        Ok(TransformerEncoder { layers })
    }
}

impl Module for TransformerEncoder {
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        for layer in &self.layers {
            h = layer.forward(&h)?;
        }
        Ok(h)
    }
}

/// A post-norm decoder layer:
/// `x = norm1(x + SA(x)); x = norm2(x + CA(x, memory)); x = norm3(x + FF(x))`.
#[derive(Debug, Clone)]
pub struct DecoderLayer {
    self_attn: MultiHeadAttention,
    norm1: LayerNorm,
    cross_attn: MultiHeadAttention,
    norm2: LayerNorm,
    ff: FeedForward,
    norm3: LayerNorm,
}

impl DecoderLayer {
    /// A layer of the given shape.
    pub fn new(cfg: &TransformerConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let d = cfg.d_model;
        Ok(DecoderLayer {
            self_attn: MultiHeadAttention::new(
                d,
                cfg.heads,
                AttentionKind::SelfAttention,
                vb.pp("self_attn"),
            )?,
            norm1: LayerNorm::new(d, vb.pp("norm1"))?,
            cross_attn: MultiHeadAttention::new(
                d,
                cfg.heads,
                AttentionKind::Cross,
                vb.pp("cross_attn"),
            )?,
            norm2: LayerNorm::new(d, vb.pp("norm2"))?,
            ff: FeedForward::new(d, cfg.ff_dim, vb.pp("ff"))?,
            norm3: LayerNorm::new(d, vb.pp("norm3"))?,
        })
    }

    /// `x [B, T, d]` attending to `memory [B, M, d]`.
    pub fn forward(&self, x: &Tensor, memory: &Tensor) -> Result<Tensor> {
        let x = self.norm1.forward(&(x + self.self_attn.forward(x, None)?)?)?;
        let x = self.norm2.forward(&(&x + self.cross_attn.forward(&x, Some(memory))?)?)?;
        self.norm3.forward(&(&x + self.ff.forward(&x)?)?)
    }
}

/// A stack of [`DecoderLayer`]s, `layers.<i>`.
#[derive(Debug, Clone)]
pub struct TransformerDecoder {
    layers: Vec<DecoderLayer>,
}

impl TransformerDecoder {
    /// `cfg.layers` decoder layers.
    pub fn new(cfg: &TransformerConfig, vb: VarBuilder<'_>) -> Result<Self> {
        let layers = (0..cfg.layers)
            .map(|i| DecoderLayer::new(cfg, vb.pp(format!("layers.{i}"))))
            .collect::<Result<Vec<_>>>()?;
        Ok(TransformerDecoder { layers })
    }

    /// `x [B, T, d]` attending to `memory [B, M, d]` through every layer.
    pub fn forward(&self, x: &Tensor, memory: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        for layer in &self.layers {
            h = layer.forward(&h, memory)?;
        }
        Ok(h)
    }
}
