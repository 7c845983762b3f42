//! The hot element-wise and normalisation operations, in one place so that the networks
//! can use fused custom ops while tests compare them with the primitive formulas.
//!
//! [`primitive`] holds the reference formulas built from candle primitives (whose
//! gradients candle derives); the functions at the top level are what the layers call.
//! They use the fused CPU kernels of [`crate::fused`] (hand-written backward passes) for
//! f32 CPU tensors when the kernel is enabled for the calling thread ([`with_fused_ops`]),
//! and the primitive formulas otherwise. The choice belongs to the thread that builds the
//! graph (a forward pass), not to the process, so tests that compare kernels can run in
//! parallel; it exists to measure what each kernel buys (`cargo xtask bench nets`) and to
//! test the hand-written backward passes. All kernels are on by default.
//! [`fused_dispatches`] counts the fused kernels a thread has dispatched, so a comparison
//! can check that its two sides really ran different code.

use std::cell::Cell;

use candle_core::{CpuStorage, D, Result, Tensor};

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

thread_local! {
    /// The kernels this thread's forward passes may use.
    static FUSED: Cell<FusedOps> = const { Cell::new(FusedOps::ALL) };
    /// How many fused kernels this thread has dispatched.
    static DISPATCHES: Cell<u64> = const { Cell::new(0) };
}

/// Runs `f` with only the fused kernels `ops` enabled on the calling thread, then restores
/// the previous choice (also when `f` panics). Other threads are not affected; the choice
/// is made when an op enters the graph, so the backward pass of a graph built inside `f`
/// uses the kernels chosen here.
pub fn with_fused_ops<R>(ops: FusedOps, f: impl FnOnce() -> R) -> R {
    struct Restore(FusedOps);
    impl Drop for Restore {
        fn drop(&mut self) {
            FUSED.with(|c| c.set(self.0));
        }
    }
    let _restore = Restore(FUSED.with(|c| c.replace(ops)));
    f()
}

/// The fused kernels enabled on the calling thread.
pub fn fused_ops() -> FusedOps {
    FUSED.with(Cell::get)
}

/// The number of fused kernels the calling thread has dispatched so far (a counter that
/// only grows): a test compares it before and after a forward pass to learn whether the
/// pass ran any fused kernel.
pub fn fused_dispatches() -> u64 {
    DISPATCHES.with(Cell::get)
}

fn use_fused(kind: FusedOps, t: &Tensor) -> bool {
    let fused = fused_ops().contains(kind) && fused::supported(t);
    if fused {
        DISPATCHES.with(|c| c.set(c.get() + 1));
    }
    fused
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

/// The mean of a channels-last map `[B, H, W, C]` over its pixels, `[B, C]`:
/// `map.mean(2)?.mean(1)?`, bit for bit. A contiguous f32 CPU map that needs no gradient
/// (planning's and retrieval's features) is summed on its slice in candle's order (each
/// row's pixels, then the rows, each scaled as candle's `mean` scales), without candle's
/// strided reduction over the middle axes; any other map goes through candle, so a
/// gradient still flows where one is needed.
pub fn pixel_mean(map: &Tensor) -> Result<Tensor> {
    let (b, h, w, c) = map.dims4()?;
    if map.track_op() {
        return map.mean(2)?.mean(1);
    }
    let (storage, layout) = map.storage_and_layout();
    let values = match (&*storage, layout.contiguous_offsets()) {
        (candle_core::Storage::Cpu(CpuStorage::F32(data)), Some((start, end))) => &data[start..end],
        _ => {
            drop(storage);
            return map.mean(2)?.mean(1);
        }
    };
    let (row_scale, column_scale) = ((1.0 / w as f64) as f32, (1.0 / h as f64) as f32);
    let mut out = Vec::with_capacity(b * c);
    let mut row = vec![0f32; c];
    for image in values.chunks_exact(h * w * c) {
        let mut total = vec![0f32; c];
        for pixels in image.chunks_exact(w * c) {
            row.fill(0.0);
            for pixel in pixels.chunks_exact(c) {
                row.iter_mut().zip(pixel).for_each(|(r, p)| *r += p);
            }
            // candle's `mean` multiplies by the reciprocal and adds 0 (its affine map).
            total.iter_mut().zip(&row).for_each(|(t, r)| *t += r * row_scale + 0.0);
        }
        out.extend(total.iter().map(|t| t * column_scale + 0.0));
    }
    Tensor::from_vec(out, (b, c), map.device())
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    fn random(shape: &[usize], seed: u64) -> Tensor {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        crate::rng::standard_normal(shape, &mut rng, &Device::Cpu).unwrap()
    }

    #[test]
    fn the_pixel_mean_is_candles_mean_over_rows_and_columns_bit_for_bit() {
        use rand::SeedableRng;
        let bits = |x: &Tensor| -> Vec<u32> {
            x.flatten_all().unwrap().to_vec1::<f32>().unwrap().iter().map(|x| x.to_bits()).collect()
        };
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let map =
            crate::standard_normal((3, 7, 11, 5), &mut rng, &candle_core::Device::Cpu).unwrap();
        let expected = map.mean(2).unwrap().mean(1).unwrap();
        let fast = pixel_mean(&map).unwrap();
        assert_eq!(fast.dims(), &[3, 5]);
        assert_eq!(bits(&fast), bits(&expected));
        // A strided map takes candle's path, with the same result.
        let tracked = candle_core::Var::from_tensor(&map).unwrap();
        let strided = tracked.as_tensor().transpose(1, 2).unwrap();
        let strided_mean = pixel_mean(&strided).unwrap();
        assert_eq!(bits(&strided_mean), bits(&strided.mean(2).unwrap().mean(1).unwrap()));
        // A map that needs a gradient keeps it.
        let mean = pixel_mean(tracked.as_tensor()).unwrap();
        assert!(mean.track_op());
        assert_eq!(bits(&mean), bits(&expected));
    }

    #[test]
    fn fused_ops_choice_is_scoped_to_the_thread() {
        assert_eq!(fused_ops(), FusedOps::ALL);
        let x = random(&[4, 8], 3);
        let before = fused_dispatches();
        with_fused_ops(FusedOps::NONE, || {
            assert_eq!(fused_ops(), FusedOps::NONE);
            // Another thread still sees its own default.
            assert_eq!(std::thread::spawn(fused_ops).join().unwrap(), FusedOps::ALL);
            gelu(&x).unwrap();
        });
        assert_eq!(fused_dispatches(), before, "the primitive GELU dispatched a kernel");
        assert_eq!(fused_ops(), FusedOps::ALL, "the choice was not restored");
        gelu(&x).unwrap();
        assert_eq!(fused_dispatches(), before + 1);
        let caught = std::panic::catch_unwind(|| with_fused_ops(FusedOps::GELU, || panic!("x")));
        assert!(caught.is_err());
        assert_eq!(fused_ops(), FusedOps::ALL, "a panic left the choice changed");
    }

    #[test]
    fn fused_ops_switch() {
        assert!(FusedOps::ALL.contains(FusedOps::GELU));
        assert!(!FusedOps::NONE.contains(FusedOps::GELU));
        assert_eq!(FusedOps::GELU.union(FusedOps::SOFTMAX).0, 12);
        assert!(!FusedOps::ALL.without(FusedOps::GELU).contains(FusedOps::GELU));
        assert!(FusedOps::ALL.without(FusedOps::GELU).contains(FusedOps::SOFTMAX));
    }
}
