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
    ///
    /// Over a single memory token (`M = 1`) every softmax weight is exactly 1, so the
    /// result is that token's value for every query: it is computed once per sample and
    /// broadcast, without the query projection or the attention kernel.
    pub fn forward(&self, x: &Tensor, memory: Option<&Tensor>) -> Result<Tensor> {
        let attended = match (&self.projection, memory) {
            (Projection::SelfAttention { qkv }, _) => {
                ops::self_attention(&qkv.forward(x)?, self.heads)?
            }
            (Projection::Cross { kv, .. }, Some(mem)) if mem.dim(1)? == 1 => {
                let d = x.dim(2)?;
                let value = kv.forward(mem)?.narrow(2, d, d)?;
                return self.out.forward(&value)?.broadcast_as(x.shape());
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

    /// Self-attention of `x [B, T, d]` for the queries of its first `keep` tokens only
    /// (every token is still a key and a value); returns `[B, keep, d]`, equal to the
    /// first `keep` rows of [`MultiHeadAttention::forward`]'s.
    pub fn forward_first(&self, x: &Tensor, keep: usize) -> Result<Tensor> {
        let Projection::SelfAttention { qkv } = &self.projection else {
            candle_core::bail!("forward_first is self-attention's")
        };
        if keep == x.dim(1)? {
            return self.forward(x, None);
        }
        let packed = qkv.forward(x)?;
        let d = x.dim(2)?;
        let queries = packed.narrow(1, 0, keep)?.narrow(2, 0, d)?;
        let attended = ops::cross_attention(&queries, &packed.narrow(2, d, 2 * d)?, self.heads)?;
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

    /// The layer's output for the first `keep` tokens of `x [B, T, d]` only, `[B, keep, d]`:
    /// every token is still attended to, but only the kept ones are queries and go through
    /// the feed-forward block (the rest of the layer is per token).
    pub fn forward_first(&self, x: &Tensor, keep: usize) -> Result<Tensor> {
        let residual = x.narrow(1, 0, keep)?;
        let x = self.norm1.forward(&(residual + self.attn.forward_first(x, keep)?)?)?;
        self.norm2.forward(&(&x + self.ff.forward(&x)?)?)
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

    /// The output `[B, keep, d]` for the first `keep` tokens of `x [B, T, d]`, equal to the
    /// first `keep` rows of the full forward. Only the last layer can skip work: it computes
    /// the attention and feed-forward of the kept tokens alone.
    pub fn forward_first(&self, x: &Tensor, keep: usize) -> Result<Tensor> {
        let tokens = x.dim(1)?;
        if keep == 0 || keep > tokens {
            candle_core::bail!("forward_first keeps 1 to {tokens} tokens, not {keep}")
        }
        let Some((last, rest)) = self.layers.split_last() else {
            return x.narrow(1, 0, keep);
        };
        let mut h = x.clone();
        for layer in rest {
            h = layer.forward(&h)?;
        }
        last.forward_first(&h, keep)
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
        self.forward_after_self_attention(&self.self_attention_block(x)?, memory)
    }

    /// The self-attention block `norm1(x + SA(x))`, which does not read the memory.
    pub fn self_attention_block(&self, x: &Tensor) -> Result<Tensor> {
        self.norm1.forward(&(x + self.self_attn.forward(x, None)?)?)
    }

    /// The rest of the layer after [`DecoderLayer::self_attention_block`]: `x [B, T, d]`,
    /// or `[1, T, d]` shared by every sample of `memory [B, M, d]`.
    pub fn forward_after_self_attention(&self, x: &Tensor, memory: &Tensor) -> Result<Tensor> {
        let (b, t, d) = (memory.dim(0)?, x.dim(1)?, x.dim(2)?);
        let x = if x.dim(0)? == b { x.clone() } else { x.broadcast_as((b, t, d))?.contiguous()? };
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
        self.forward_after_first_self_attention(&self.first_self_attention(x)?, memory)
    }

    /// The first layer's [`DecoderLayer::self_attention_block`] of `x [B, T, d]` (`x`
    /// itself without layers). It does not read the memory: where the queries are the
    /// same for every sample, one computation at batch 1 serves them all.
    pub fn first_self_attention(&self, x: &Tensor) -> Result<Tensor> {
        match self.layers.first() {
            Some(first) => first.self_attention_block(x),
            None => Ok(x.clone()),
        }
    }

    /// The rest of the stack after [`TransformerDecoder::first_self_attention`]: `h` is
    /// `[B, T, d]`, or `[1, T, d]` shared by every sample of `memory [B, M, d]`.
    pub fn forward_after_first_self_attention(
        &self,
        h: &Tensor,
        memory: &Tensor,
    ) -> Result<Tensor> {
        let Some((first, rest)) = self.layers.split_first() else {
            let (b, t, d) = (memory.dim(0)?, h.dim(1)?, h.dim(2)?);
            return h.broadcast_as((b, t, d))?.contiguous();
        };
        let mut h = first.forward_after_self_attention(h, memory)?;
        for layer in rest {
            h = layer.forward(&h, memory)?;
        }
        Ok(h)
    }
}

#[cfg(test)]
mod tests {
    use candle_core::{DType, Device, Tensor};
    use candle_nn::{VarBuilder, VarMap};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::standard_normal;

    const CFG: TransformerConfig =
        TransformerConfig { d_model: 16, heads: 2, layers: 2, ff_dim: 32 };

    fn normal(shape: &[usize], seed: u64) -> Tensor {
        standard_normal(shape, &mut ChaCha8Rng::seed_from_u64(seed), &Device::Cpu).unwrap()
    }

    fn max_abs_diff(a: &Tensor, b: &Tensor) -> f32 {
        (a - b).unwrap().abs().unwrap().flatten_all().unwrap().max(0).unwrap().to_scalar().unwrap()
    }

    fn sum_of_squares(x: &Tensor) -> Tensor {
        x.sqr().unwrap().sum_all().unwrap()
    }

    #[test]
    fn forward_first_is_the_first_rows_of_the_full_forward_values_and_gradients() {
        let varmap = VarMap::new();
        let vb = VarBuilder::from_varmap(&varmap, DType::F32, &Device::Cpu);
        let encoder = TransformerEncoder::new(&CFG, vb).unwrap();
        let x = normal(&[3, 11, 16], 1);
        let full = encoder.forward(&x).unwrap();
        for keep in [1, 4, 11] {
            let first = encoder.forward_first(&x, keep).unwrap();
            assert_eq!(first.dims(), &[3, keep, 16]);
            let diff = max_abs_diff(&first, &full.narrow(1, 0, keep).unwrap());
            assert!(diff < 1e-5, "keep {keep}: values differ by {diff}");
            let pruned = sum_of_squares(&first).backward().unwrap();
            let reference = sum_of_squares(&full.narrow(1, 0, keep).unwrap()).backward().unwrap();
            for (name, var) in varmap.data().lock().unwrap().iter() {
                let (g, r) = (pruned.get(var.as_tensor()), reference.get(var.as_tensor()));
                let (g, r) = (g.expect(name), r.expect(name));
                let scale = r.abs().unwrap().flatten_all().unwrap().max(0).unwrap();
                let scale: f32 = scale.to_scalar().unwrap();
                let diff = max_abs_diff(g, r);
                assert!(diff <= 1e-4 * scale.max(1.0), "keep {keep}: `{name}` differs by {diff}");
            }
        }
        assert!(encoder.forward_first(&x, 0).is_err());
        assert!(encoder.forward_first(&x, 12).is_err());
    }

    #[test]
    fn cross_attention_over_one_memory_token_is_the_attention_kernels_result() {
        let vb = VarBuilder::from_varmap(&VarMap::new(), DType::F32, &Device::Cpu);
        let attention = MultiHeadAttention::new(16, 2, AttentionKind::Cross, vb).unwrap();
        let (x, memory) = (normal(&[2, 7, 16], 2), normal(&[2, 1, 16], 3));
        let Projection::Cross { q, kv } = &attention.projection else { unreachable!() };
        let attended =
            ops::cross_attention(&q.forward(&x).unwrap(), &kv.forward(&memory).unwrap(), 2)
                .unwrap();
        let reference = attention.out.forward(&attended).unwrap();
        let shortcut = attention.forward(&x, Some(&memory)).unwrap();
        assert_eq!(shortcut.dims(), &[2, 7, 16]);
        let diff = max_abs_diff(&shortcut, &reference);
        assert!(diff < 1e-6, "differs by {diff}");
    }
}
