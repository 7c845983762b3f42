//! The hot element-wise and normalisation operations, in one place so that the networks
//! can use fused custom ops while tests compare them with the primitive formulas.
//!
//! [`primitive`] holds the reference formulas built from candle primitives (whose
//! gradients candle derives); the functions at the top level are what the layers call.
//! They use the fused CPU kernels of [`crate::fused`] (hand-written backward passes) for
//! f32 CPU tensors when the kernel is enabled in [`set_fused_ops`], and the primitive
//! formulas otherwise. The switch is process-wide and exists to measure what each
//! kernel buys (`cargo xtask bench nets`); all kernels are on by default.

use std::sync::atomic::{AtomicU32, Ordering};

use candle_core::{D, Result, Tensor};

use crate::fused::{
    self, Attention, BiasAdd, BiasGelu, Gelu, Im2Col3x3, MatMulConstLhs, RowNorm, SoftmaxLast,
    UnpatchifySample,
};

/// A set of fused kernels (a bit set).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FusedOps(u32);

impl FusedOps {
    /// No fused kernel: primitives only.
    pub const NONE: FusedOps = FusedOps(0);
    /// Layer norm over the last dimension.
    pub const LAYER_NORM: FusedOps = FusedOps(1);
    /// `GroupNorm(1, C)` on channels-last maps.
    pub const GROUP_NORM: FusedOps = FusedOps(2);
    /// Exact GELU.
    pub const GELU: FusedOps = FusedOps(4);
    /// Softmax over the last dimension (attention).
    pub const SOFTMAX: FusedOps = FusedOps(8);
    /// im2col / col2im of the 3x3 convolution.
    pub const IM2COL: FusedOps = FusedOps(16);
    /// Scaled dot-product attention (scores, softmax and weighted sum in one kernel).
    pub const ATTENTION: FusedOps = FusedOps(32);
    /// Bias addition with a contiguous bias-gradient reduction.
    pub const BIAS: FusedOps = FusedOps(64);
    /// The last transposed convolution of the image encoder evaluated only at the STE
    /// sample taps (no full-resolution map).
    pub const UPSAMPLE_SAMPLE: FusedOps = FusedOps(128);
    /// Every fused kernel.
    pub const ALL: FusedOps = FusedOps(255);

    /// Both sets.
    pub fn union(self, other: FusedOps) -> FusedOps {
        FusedOps(self.0 | other.0)
    }

    /// `self` without the kernels of `other`.
    pub fn without(self, other: FusedOps) -> FusedOps {
        FusedOps(self.0 & !other.0)
    }

    /// Whether every kernel of `other` is in `self`.
    pub fn contains(self, other: FusedOps) -> bool {
        self.0 & other.0 == other.0
    }
}

static FUSED: AtomicU32 = AtomicU32::new(FusedOps::ALL.0);

/// Chooses the fused kernels used from now on, process-wide.
pub fn set_fused_ops(ops: FusedOps) {
    FUSED.store(ops.0, Ordering::Relaxed);
}

/// The fused kernels in use.
pub fn fused_ops() -> FusedOps {
    FusedOps(FUSED.load(Ordering::Relaxed))
}

fn use_fused(kind: FusedOps, t: &Tensor) -> bool {
    fused_ops().contains(kind) && fused::supported(t)
}

/// Reference implementations made of candle primitives only.
pub mod primitive {
    use super::*;

    /// Exact GELU `x * Phi(x)`.
    pub fn gelu(x: &Tensor) -> Result<Tensor> {
        x.gelu_erf()
    }

    /// Layer normalisation over the last dimension.
    pub fn layer_norm(x: &Tensor, weight: &Tensor, bias: &Tensor, eps: f64) -> Result<Tensor> {
        let mean = x.mean_keepdim(D::Minus1)?;
        let centred = x.broadcast_sub(&mean)?;
        let var = centred.sqr()?.mean_keepdim(D::Minus1)?;
        centred.broadcast_div(&(var + eps)?.sqrt()?)?.broadcast_mul(weight)?.broadcast_add(bias)
    }

    /// `GroupNorm(1, C)` on channels-last `[B, ..., C]`.
    pub fn group_norm1(x: &Tensor, weight: &Tensor, bias: &Tensor, eps: f64) -> Result<Tensor> {
        let dims = x.dims().to_vec();
        let flat = x.reshape((dims[0], ()))?;
        let mean = flat.mean_keepdim(D::Minus1)?;
        let centred = flat.broadcast_sub(&mean)?;
        let var = centred.sqr()?.mean_keepdim(D::Minus1)?;
        centred
            .broadcast_div(&(var + eps)?.sqrt()?)?
            .reshape(dims)?
            .broadcast_mul(weight)?
            .broadcast_add(bias)
    }

    /// Softmax over the last dimension.
    pub fn softmax_last(x: &Tensor) -> Result<Tensor> {
        candle_nn::ops::softmax(x, D::Minus1)
    }

    /// Scaled dot-product attention `softmax(q k^T / sqrt(dh)) v` on `[N, T, dh]` slices.
    pub fn attention(q: &Tensor, k: &Tensor, v: &Tensor) -> Result<Tensor> {
        let dh = q.dim(D::Minus1)?;
        let scores = (q.matmul(&k.t()?)? * (1.0 / (dh as f64).sqrt()))?;
        super::softmax_last(&scores)?.matmul(v)
    }

    /// Multi-head attention of `q [B, T, d]` to `k, v [B, M, d]`: heads split off the
    /// last dimension (`d / heads` each), attended separately, concatenated back.
    pub fn multi_head_attention(
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        heads: usize,
    ) -> Result<Tensor> {
        let (b, t, d) = q.dims3()?;
        let m = k.dim(1)?;
        let dh = d / heads;
        let split = |x: &Tensor, n: usize| {
            x.reshape((b, n, heads, dh))?.transpose(1, 2)?.contiguous()?.reshape((b * heads, n, dh))
        };
        let (q, k, v) = (split(q, t)?, split(k, m)?, split(v, m)?);
        attention(&q, &k, &v)?.reshape((b, heads, t, dh))?.transpose(1, 2)?.reshape((b, t, d))
    }

    /// Self-attention on a packed `qkv [B, T, 3 d]` (q, k, v side by side).
    pub fn self_attention(qkv: &Tensor, heads: usize) -> Result<Tensor> {
        let d = qkv.dim(D::Minus1)? / 3;
        let (q, k, v) = (qkv.narrow(2, 0, d)?, qkv.narrow(2, d, d)?, qkv.narrow(2, 2 * d, d)?);
        multi_head_attention(&q, &k, &v, heads)
    }

    /// Cross-attention of `q [B, T, d]` to a packed `kv [B, M, 2 d]`.
    pub fn cross_attention(q: &Tensor, kv: &Tensor, heads: usize) -> Result<Tensor> {
        let d = q.dim(D::Minus1)?;
        multi_head_attention(q, &kv.narrow(2, 0, d)?, &kv.narrow(2, d, d)?, heads)
    }

    /// A `k x k`, stride-k transposed convolution on channels-last `x [B, h, w, c]` with
    /// `weight [c, k, k, out]`: every input pixel becomes a `k x k` patch.
    pub fn unpatchify(x: &Tensor, weight: &Tensor, bias: &Tensor, k: usize) -> Result<Tensor> {
        let (b, h, w, c) = x.dims4()?;
        let out_ch = bias.dim(0)?;
        x.reshape((b * h * w, c))?
            .matmul(&weight.reshape((c, k * k * out_ch))?)?
            .reshape((b * h * w * k * k, out_ch))
            .and_then(|y| super::add_bias(&y, bias))?
            .reshape((b, h, w, k, k, out_ch))?
            .permute((0, 1, 3, 2, 4, 5))?
            .reshape((b, h * k, w * k, out_ch))
    }

    /// im2col for a 3x3, padding-1 convolution of a channels-last map `[B, H, W, C]`:
    /// returns `[B, H, W, 9 C]`, tap-major (`(dy, dx, c)`).
    pub fn im2col3x3(x: &Tensor) -> Result<Tensor> {
        let (_, h, w, _) = x.dims4()?;
        let padded = x.pad_with_zeros(1, 1, 1)?.pad_with_zeros(2, 1, 1)?;
        let mut taps = Vec::with_capacity(9);
        for dy in 0..3 {
            for dx in 0..3 {
                taps.push(padded.narrow(1, dy, h)?.narrow(2, dx, w)?);
            }
        }
        Tensor::cat(&taps, 3)
    }
}

/// Exact GELU.
pub fn gelu(x: &Tensor) -> Result<Tensor> {
    if use_fused(FusedOps::GELU, x) {
        return x.contiguous()?.apply_op1(Gelu);
    }
    primitive::gelu(x)
}

/// Layer normalisation over the last dimension.
pub fn layer_norm(x: &Tensor, weight: &Tensor, bias: &Tensor, eps: f64) -> Result<Tensor> {
    if use_fused(FusedOps::LAYER_NORM, x) {
        let d = x.dim(D::Minus1)?;
        let op = RowNorm { row_len: d, channels: d, eps: eps as f32 };
        return x.contiguous()?.apply_op3(&weight.contiguous()?, &bias.contiguous()?, op);
    }
    primitive::layer_norm(x, weight, bias, eps)
}

/// `GroupNorm(1, C)` on a channels-last map `[B, ..., C]`: each sample normalised over all
/// its values, then a per-channel affine map.
pub fn group_norm1(x: &Tensor, weight: &Tensor, bias: &Tensor, eps: f64) -> Result<Tensor> {
    if use_fused(FusedOps::GROUP_NORM, x) {
        let b = x.dim(0)?;
        let op = RowNorm {
            row_len: x.elem_count() / b.max(1),
            channels: weight.dim(0)?,
            eps: eps as f32,
        };
        return x.contiguous()?.apply_op3(&weight.contiguous()?, &bias.contiguous()?, op);
    }
    primitive::group_norm1(x, weight, bias, eps)
}

/// Softmax over the last dimension (attention weights).
pub fn softmax_last(x: &Tensor) -> Result<Tensor> {
    if use_fused(FusedOps::SOFTMAX, x) {
        return x.contiguous()?.apply_op1(SoftmaxLast);
    }
    primitive::softmax_last(x)
}

/// Scaled dot-product attention of `q [N, T, dh]`, `k, v [N, M, dh]` (N = batch x
/// heads): `softmax(q k^T / sqrt(dh)) v`.
pub fn attention(q: &Tensor, k: &Tensor, v: &Tensor) -> Result<Tensor> {
    if use_fused(FusedOps::ATTENTION, q) {
        let op = Attention { heads: 1, scale: head_scale(q.dim(D::Minus1)?) };
        return q.contiguous()?.apply_op3(&k.contiguous()?, &v.contiguous()?, op);
    }
    primitive::attention(q, k, v)
}

fn head_scale(dh: usize) -> f32 {
    (1.0 / (dh as f64).sqrt()) as f32
}

fn heads_op(d: usize, heads: usize) -> Result<Attention> {
    if heads == 0 || !d.is_multiple_of(heads) {
        candle_core::bail!("attention: width {d} does not split into {heads} heads");
    }
    Ok(Attention { heads, scale: head_scale(d / heads) })
}

/// Multi-head attention of `q [B, T, d]` to `k, v [B, M, d]` (`d / heads` per head);
/// returns `[B, T, d]`.
pub fn multi_head_attention(q: &Tensor, k: &Tensor, v: &Tensor, heads: usize) -> Result<Tensor> {
    if use_fused(FusedOps::ATTENTION, q) {
        let op = heads_op(q.dim(D::Minus1)?, heads)?;
        return q.contiguous()?.apply_op3(&k.contiguous()?, &v.contiguous()?, op);
    }
    primitive::multi_head_attention(q, k, v, heads)
}

/// Self-attention on a packed `qkv [B, T, 3 d]` (the output of one projection); returns
/// `[B, T, d]`. The fused kernel reads the heads in place and returns the packed gradient.
pub fn self_attention(qkv: &Tensor, heads: usize) -> Result<Tensor> {
    if use_fused(FusedOps::ATTENTION, qkv) {
        let op = heads_op(qkv.dim(D::Minus1)? / 3, heads)?;
        return qkv.contiguous()?.apply_op1(op);
    }
    primitive::self_attention(qkv, heads)
}

/// Cross-attention of `q [B, T, d]` to a packed `kv [B, M, 2 d]`; returns `[B, T, d]`.
pub fn cross_attention(q: &Tensor, kv: &Tensor, heads: usize) -> Result<Tensor> {
    if use_fused(FusedOps::ATTENTION, q) {
        let op = heads_op(q.dim(D::Minus1)?, heads)?;
        return q.contiguous()?.apply_op2(&kv.contiguous()?, op);
    }
    primitive::cross_attention(q, kv, heads)
}

/// `x + bias`, the bias broadcast over every leading dimension of `x`.
pub fn add_bias(x: &Tensor, bias: &Tensor) -> Result<Tensor> {
    if use_fused(FusedOps::BIAS, x) {
        return x.contiguous()?.apply_op2(&bias.contiguous()?, BiasAdd);
    }
    x.broadcast_add(bias)
}

/// The output of a `k x k`, stride-k transposed convolution `x [B, h, w, c]` ->
/// `[B, h k, w k, out]` (`weight [c, k, k, out]`, `bias [out]`) sampled bilinearly at
/// `uv [B, S, 2]` like [`crate::sample_bilinear`]; returns `[B, S, out]`. The fused kernel
/// evaluates the convolution only at the sample taps.
pub fn unpatchify_sample(
    x: &Tensor,
    weight: &Tensor,
    bias: &Tensor,
    k: usize,
    uv: &Tensor,
) -> crate::Result<Tensor> {
    let (b, h, w, _) = x.dims4()?;
    if use_fused(FusedOps::UPSAMPLE_SAMPLE, x) {
        let (index, tap_weight) = crate::ste::sample_taps(uv, b, h * k, w * k)?;
        let op = UnpatchifySample { k, index, weight: tap_weight };
        return Ok(x.contiguous()?.apply_op3(&weight.contiguous()?, &bias.contiguous()?, op)?);
    }
    crate::sample_bilinear(&primitive::unpatchify(x, weight, bias, k)?, uv)
}

/// `lhs [N, K] x rhs [K, M]`. When `lhs` needs no gradient (it depends on no variable),
/// the fused path skips candle's left-operand gradient (part of the [`FusedOps::IM2COL`]
/// set: it serves the stem convolution's image columns).
pub fn matmul(lhs: &Tensor, rhs: &Tensor) -> Result<Tensor> {
    if !lhs.track_op() && use_fused(FusedOps::IM2COL, lhs) && lhs.rank() == 2 {
        return lhs.contiguous()?.apply_op2(&rhs.contiguous()?, MatMulConstLhs);
    }
    lhs.matmul(rhs)
}

/// `gelu(x + bias)`, the bias broadcast over every leading dimension of `x` (fused when
/// both the bias-add and the GELU kernels are on).
pub fn bias_gelu(x: &Tensor, bias: &Tensor) -> Result<Tensor> {
    if use_fused(FusedOps::BIAS.union(FusedOps::GELU), x) {
        return x.contiguous()?.apply_op2(&bias.contiguous()?, BiasGelu);
    }
    gelu(&add_bias(x, bias)?)
}

/// im2col for a 3x3 padding-1 convolution, channels-last.
pub fn im2col3x3(x: &Tensor) -> Result<Tensor> {
    if use_fused(FusedOps::IM2COL, x) {
        return x.contiguous()?.apply_op1(Im2Col3x3);
    }
    primitive::im2col3x3(x)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};
    use proptest::prelude::*;

    fn random(shape: &[usize], seed: u64) -> Tensor {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        crate::rng::standard_normal(shape, &mut rng, &Device::Cpu).unwrap()
    }

    fn values(t: &Tensor) -> Vec<f32> {
        t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
    }

    fn assert_close(a: &[f32], b: &[f32], tol: f32, what: &str) {
        assert_eq!(a.len(), b.len(), "{what}: lengths");
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            assert!(
                (x - y).abs() <= tol * (1.0 + y.abs()),
                "{what}[{i}]: fused {x} vs primitive {y}"
            );
        }
    }

    /// Runs `f` on fresh variables, backpropagates `sum(f(..) * probe)` and returns the
    /// output and every input's gradient.
    fn run(
        inputs: &[Tensor],
        probe: &Tensor,
        f: impl Fn(&[Tensor]) -> Tensor,
    ) -> (Vec<f32>, Vec<Vec<f32>>) {
        let vars: Vec<Var> = inputs.iter().map(|t| Var::from_tensor(t).unwrap()).collect();
        let ts: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
        let out = f(&ts);
        let grads = out.mul(probe).unwrap().sum_all().unwrap().backward().unwrap();
        let g = vars.iter().map(|v| values(grads.get(v).expect("gradient"))).collect();
        (values(&out), g)
    }

    fn compare(
        inputs: &[Tensor],
        fused: impl Fn(&[Tensor]) -> Tensor,
        prim: impl Fn(&[Tensor]) -> Tensor,
        what: &str,
    ) {
        let out_shape = prim(inputs).dims().to_vec();
        let probe = random(&out_shape, 99);
        let (fv, fg) = run(inputs, &probe, fused);
        let (pv, pg) = run(inputs, &probe, prim);
        assert_close(&fv, &pv, 1e-4, &format!("{what} value"));
        for (i, (a, b)) in fg.iter().zip(&pg).enumerate() {
            assert_close(a, b, 2e-3, &format!("{what} grad of input {i}"));
        }
    }

    #[test]
    fn fused_layer_norm_matches_primitive() {
        // Large enough for the parallel path, and small.
        for (rows, d, seed) in [(3, 16, 1), (600, 64, 2)] {
            let inputs =
                [random(&[rows, d], seed), random(&[d], seed + 10), random(&[d], seed + 20)];
            compare(
                &inputs,
                |t| {
                    t[0].apply_op3(&t[1], &t[2], RowNorm { row_len: d, channels: d, eps: 1e-5 })
                        .unwrap()
                },
                |t| primitive::layer_norm(&t[0], &t[1], &t[2], 1e-5).unwrap(),
                "layer_norm",
            );
        }
    }

    #[test]
    fn fused_group_norm_matches_primitive() {
        for (shape, seed) in [([2usize, 4, 4, 8], 3u64), ([3, 16, 16, 32], 4)] {
            let c = shape[3];
            let inputs = [random(&shape, seed), random(&[c], seed + 10), random(&[c], seed + 20)];
            let row_len = shape[1] * shape[2] * c;
            compare(
                &inputs,
                |t| {
                    t[0].apply_op3(&t[1], &t[2], RowNorm { row_len, channels: c, eps: 1e-5 })
                        .unwrap()
                },
                |t| primitive::group_norm1(&t[0], &t[1], &t[2], 1e-5).unwrap(),
                "group_norm",
            );
        }
    }

    #[test]
    fn fused_gelu_matches_primitive() {
        for (n, seed) in [(50usize, 5u64), (40_000, 6)] {
            let inputs = [(random(&[n], seed) * 3.0).unwrap()];
            compare(
                &inputs,
                |t| t[0].apply_op1(Gelu).unwrap(),
                |t| primitive::gelu(&t[0]).unwrap(),
                "gelu",
            );
        }
    }

    #[test]
    fn fused_softmax_matches_primitive() {
        for (shape, seed) in [(vec![2usize, 3, 7], 7u64), (vec![8, 4, 203, 40], 8)] {
            let inputs = [(random(&shape, seed) * 4.0).unwrap()];
            compare(
                &inputs,
                |t| t[0].apply_op1(SoftmaxLast).unwrap(),
                |t| primitive::softmax_last(&t[0]).unwrap(),
                "softmax",
            );
        }
    }

    #[test]
    fn fused_im2col_matches_primitive() {
        for (shape, seed) in [([1usize, 3, 4, 2], 9u64), ([2, 16, 16, 8], 10)] {
            let inputs = [random(&shape, seed)];
            compare(
                &inputs,
                |t| t[0].apply_op1(Im2Col3x3).unwrap(),
                |t| primitive::im2col3x3(&t[0]).unwrap(),
                "im2col",
            );
        }
    }

    #[test]
    fn fused_attention_matches_primitive() {
        // Single-head slices; T and M off the block and lane multiples, dh 4, 8 and 12.
        for (n, t, m, dh, seed) in [
            (2usize, 5usize, 7usize, 4usize, 11u64),
            (8, 40, 40, 8, 12),
            (3, 6, 1, 4, 13),
            (2, 17, 23, 12, 16),
        ] {
            let inputs = [
                random(&[n, t, dh], seed),
                random(&[n, m, dh], seed + 1),
                random(&[n, m, dh], seed + 2),
            ];
            compare(
                &inputs,
                |x| {
                    let op = Attention { heads: 1, scale: 1.0 / (dh as f32).sqrt() };
                    x[0].apply_op3(&x[1], &x[2], op).unwrap()
                },
                |x| {
                    let s = (x[0].matmul(&x[1].t().unwrap()).unwrap() * (1.0 / (dh as f64).sqrt()))
                        .unwrap();
                    primitive::softmax_last(&s).unwrap().matmul(&x[2]).unwrap()
                },
                "attention",
            );
        }
    }

    /// The three packed layouts of the multi-head kernel against the primitive head split
    /// (itself built on candle matmuls and candle's softmax here).
    #[test]
    fn fused_multi_head_attention_matches_primitive() {
        let reference = |q: &Tensor, k: &Tensor, v: &Tensor, heads: usize| {
            let (b, t, d) = q.dims3().unwrap();
            let m = k.dim(1).unwrap();
            let dh = d / heads;
            let split = |x: &Tensor, n: usize| {
                x.reshape((b, n, heads, dh))
                    .unwrap()
                    .transpose(1, 2)
                    .unwrap()
                    .contiguous()
                    .unwrap()
                    .reshape((b * heads, n, dh))
                    .unwrap()
            };
            let (q, k, v) = (split(q, t), split(k, m), split(v, m));
            let s = (q.matmul(&k.t().unwrap()).unwrap() * (1.0 / (dh as f64).sqrt())).unwrap();
            candle_nn::ops::softmax(&s, D::Minus1)
                .unwrap()
                .matmul(&v)
                .unwrap()
                .reshape((b, heads, t, dh))
                .unwrap()
                .transpose(1, 2)
                .unwrap()
                .reshape((b, t, d))
                .unwrap()
        };
        for (b, t, m, d, heads, seed) in [
            (2usize, 11usize, 1usize, 16usize, 2usize, 20u64),
            (3, 21, 9, 24, 4, 21),
            (1, 9, 9, 32, 4, 22),
        ] {
            let scale = 1.0 / ((d / heads) as f32).sqrt();
            let op = Attention { heads, scale };
            // Self-attention on packed qkv.
            compare(
                &[random(&[b, t, 3 * d], seed)],
                |x| x[0].apply_op1(op).unwrap(),
                |x| {
                    let n = |i: usize| x[0].narrow(2, i * d, d).unwrap();
                    reference(&n(0), &n(1), &n(2), heads)
                },
                "self-attention",
            );
            // Cross-attention with packed kv.
            compare(
                &[random(&[b, t, d], seed + 1), random(&[b, m, 2 * d], seed + 2)],
                |x| x[0].apply_op2(&x[1], op).unwrap(),
                |x| {
                    let n = |i: usize| x[1].narrow(2, i * d, d).unwrap();
                    reference(&x[0], &n(0), &n(1), heads)
                },
                "cross-attention",
            );
            // Separate q, k, v.
            compare(
                &[
                    random(&[b, t, d], seed + 3),
                    random(&[b, m, d], seed + 4),
                    random(&[b, m, d], seed + 5),
                ],
                |x| x[0].apply_op3(&x[1], &x[2], op).unwrap(),
                |x| reference(&x[0], &x[1], &x[2], heads),
                "multi-head attention",
            );
        }
    }

    #[test]
    fn attention_rejects_bad_shapes() {
        let op = Attention { heads: 3, scale: 1.0 };
        assert!(random(&[1, 4, 3 * 8], 30).apply_op1(op).is_err(), "8 into 3 heads");
        let op = Attention { heads: 2, scale: 1.0 };
        assert!(random(&[1, 4, 10], 31).apply_op1(op).is_err(), "qkv width not 3 d");
        let q = random(&[1, 4, 8], 32);
        assert!(q.apply_op2(&random(&[1, 3, 8], 33), op).is_err(), "kv width not 2 d");
        assert!(q.apply_op2(&random(&[2, 3, 16], 34), op).is_err(), "batch mismatch");
    }

    #[test]
    fn fused_unpatchify_sample_matches_primitive() {
        // uv partly outside [-1, 1] (border clamp), k 2 and 4, several batches.
        for (b, h, w, c, out, k, s, seed) in [
            (2usize, 3usize, 4usize, 5usize, 6usize, 2usize, 7usize, 40u64),
            (3, 4, 4, 16, 8, 4, 11, 41),
        ] {
            let uv = (random(&[b, s, 2], seed) * 0.8).unwrap();
            let (index, tap_weight) = crate::ste::sample_taps(&uv, b, h * k, w * k).unwrap();
            let op = UnpatchifySample { k, index, weight: tap_weight };
            let inputs = [
                random(&[b, h, w, c], seed + 1),
                random(&[c, k, k, out], seed + 2),
                random(&[out], seed + 3),
            ];
            compare(
                &inputs,
                |t| t[0].apply_op3(&t[1], &t[2], op.clone()).unwrap(),
                |t| {
                    let map = primitive::unpatchify(&t[0], &t[1], &t[2], k).unwrap();
                    crate::sample_bilinear(&map, &uv).unwrap()
                },
                "unpatchify-sample",
            );
        }
    }

    #[test]
    fn constant_lhs_matmul_matches_primitive() {
        let lhs = random(&[37, 9], 50);
        let rhs = Var::from_tensor(&random(&[9, 5], 51)).unwrap();
        let probe = random(&[37, 5], 52);
        let grad_of = |out: Tensor| {
            let grads = out.mul(&probe).unwrap().sum_all().unwrap().backward().unwrap();
            (values(&out), values(grads.get(&rhs).unwrap()))
        };
        let (fv, fg) = grad_of(lhs.apply_op2(rhs.as_tensor(), MatMulConstLhs).unwrap());
        let (pv, pg) = grad_of(lhs.matmul(rhs.as_tensor()).unwrap());
        assert_close(&fv, &pv, 1e-5, "const-lhs matmul value");
        assert_close(&fg, &pg, 1e-5, "const-lhs matmul rhs grad");
        // The wrapper only takes the fused path for a left operand without gradient.
        let tracked = Var::from_tensor(&lhs).unwrap();
        let y = matmul(tracked.as_tensor(), rhs.as_tensor()).unwrap();
        let grads = y.sum_all().unwrap().backward().unwrap();
        assert!(grads.get(&tracked).is_some(), "a variable lhs keeps its gradient");
    }

    #[test]
    fn fused_bias_gelu_matches_primitive() {
        for (rows, c, seed) in [(5usize, 3usize, 60u64), (3000, 16, 61)] {
            let inputs = [(random(&[rows, c], seed) * 2.0).unwrap(), random(&[c], seed + 1)];
            compare(
                &inputs,
                |t| t[0].apply_op2(&t[1], BiasGelu).unwrap(),
                |t| primitive::gelu(&t[0].broadcast_add(&t[1]).unwrap()).unwrap(),
                "bias + GELU",
            );
        }
    }

    #[test]
    fn fused_bias_add_matches_primitive() {
        for (rows, c, seed) in [(5usize, 3usize, 14u64), (3000, 16, 15)] {
            let inputs = [random(&[rows, c], seed), random(&[c], seed + 1)];
            compare(
                &inputs,
                |t| t[0].apply_op2(&t[1], BiasAdd).unwrap(),
                |t| t[0].broadcast_add(&t[1]).unwrap(),
                "bias",
            );
        }
    }

    #[test]
    fn fused_ops_switch() {
        assert!(FusedOps::ALL.contains(FusedOps::GELU));
        assert!(!FusedOps::NONE.contains(FusedOps::GELU));
        assert_eq!(FusedOps::GELU.union(FusedOps::SOFTMAX).0, 12);
        assert!(!FusedOps::ALL.without(FusedOps::GELU).contains(FusedOps::GELU));
        assert!(FusedOps::ALL.without(FusedOps::GELU).contains(FusedOps::SOFTMAX));
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn softmax_rows_are_distributions(rows in 1usize..5, n in 1usize..40, seed in 0u64..1000, scale in 0.1f64..30.0) {
            let x = (random(&[rows, n], seed) * scale).unwrap();
            let y = x.apply_op1(SoftmaxLast).unwrap().to_vec2::<f32>().unwrap();
            for row in y {
                let s: f32 = row.iter().sum();
                prop_assert!((s - 1.0).abs() < 1e-5);
                prop_assert!(row.iter().all(|v| *v >= 0.0 && v.is_finite()));
            }
        }

        #[test]
        fn layer_norm_rows_are_standardised(rows in 1usize..6, d in 2usize..50, seed in 0u64..1000, shift in -100f64..100.0) {
            let x = ((random(&[rows, d], seed) * 3.0).unwrap() + shift).unwrap();
            let ones = Tensor::ones(d, candle_core::DType::F32, &Device::Cpu).unwrap();
            let zeros = Tensor::zeros(d, candle_core::DType::F32, &Device::Cpu).unwrap();
            let y = x.apply_op3(&ones, &zeros, RowNorm { row_len: d, channels: d, eps: 1e-5 }).unwrap();
            for row in y.to_vec2::<f32>().unwrap() {
                let mean: f32 = row.iter().sum::<f32>() / d as f32;
                let var: f32 = row.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / d as f32;
                prop_assert!(mean.abs() < 1e-3);
                prop_assert!((var - 1.0).abs() < 1e-2);
            }
        }
    }
}
