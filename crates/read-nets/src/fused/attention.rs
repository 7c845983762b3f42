//! Multi-head scaled dot-product attention as one custom op, forward and backward.
//!
//! Heads are read straight from the projection outputs (`qkv [B, T, 3d]` for
//! self-attention, `q [B, T, d]` + `kv [B, M, 2d]` for cross-attention, or three separate
//! `[B, *, d]` tensors), so the network needs no narrow / head-split copies and candle no
//! backward pass through them: the op returns the gradient of the packed tensor itself.
//!
//! Per (batch, head) the queries are processed in blocks of [`BLOCK`] rows, flash-attention
//! style: the block's `BLOCK x M` scores, softmax weights and (backward) their gradients
//! stay in L1 and are recomputed in the backward pass rather than stored (for `small`,
//! storing them would write and re-read 21 MB per layer). Head dimensions and key counts
//! are zero-padded to multiples of [`LANES`], so every inner loop is a fixed-width
//! multiply-add on `[f32; LANES]` that compiles to one AVX2 FMA; padded keys are masked
//! out of the softmax and padded queries have zero output gradient, so padding never
//! changes a result.

use candle_core::{
    CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor, bail,
};
use rayon::prelude::*;

use super::{fast_exp, slice_of, with_data};

/// Vector width of the inner loops (one AVX2 register of f32).
const LANES: usize = 8;
/// Query rows per block.
const BLOCK: usize = 8;

fn round_up(n: usize, to: usize) -> usize {
    n.div_ceil(to) * to
}

/// Multiply-add, fused (one rounding, for code compiled with FMA) or plain.
trait MulAdd {
    fn mul_add(a: f32, b: f32, c: f32) -> f32;
}

/// `a.mul_add(b, c)`: only used inside functions compiled with the `fma` target feature,
/// where it is one instruction (elsewhere it would be a libm call).
#[cfg(target_arch = "x86_64")]
struct Fused;

#[cfg(target_arch = "x86_64")]
impl MulAdd for Fused {
    #[inline(always)]
    fn mul_add(a: f32, b: f32, c: f32) -> f32 {
        a.mul_add(b, c)
    }
}

/// `a * b + c`, two roundings.
struct Plain;

impl MulAdd for Plain {
    #[inline(always)]
    fn mul_add(a: f32, b: f32, c: f32) -> f32 {
        a * b + c
    }
}

#[inline(always)]
fn lanes(x: &[f32], at: usize) -> [f32; LANES] {
    x[at..at + LANES].try_into().expect("LANES values")
}

/// `s[r, j] = scale * x[r, :] . yt[:, j]` for a block: `x [BLOCK, dp]`, `yt [dp, mp]`
/// (transposed, padded), `s [BLOCK, mp]`.
#[inline(always)]
fn block_scores<A: MulAdd>(x: &[f32], yt: &[f32], s: &mut [f32], dp: usize, scale: f32) {
    let mp = yt.len() / dp;
    for jb in (0..mp).step_by(LANES) {
        let mut acc = [[0f32; LANES]; BLOCK];
        for d in 0..dp {
            let y = lanes(yt, d * mp + jb);
            for (r, a) in acc.iter_mut().enumerate() {
                let xv = x[r * dp + d];
                for l in 0..LANES {
                    a[l] = A::mul_add(xv, y[l], a[l]);
                }
            }
        }
        for (r, a) in acc.iter().enumerate() {
            for l in 0..LANES {
                s[r * mp + jb + l] = a[l] * scale;
            }
        }
    }
}

/// `out[r, :] = sum_j w[r, j] y[j, :]`: `w [BLOCK, mp]`, `y [m, dp]`, `out [BLOCK, dp]`.
#[inline(always)]
fn block_weighted_sum<A: MulAdd>(w: &[f32], y: &[f32], out: &mut [f32], dp: usize) {
    let mp = w.len() / BLOCK;
    let m = y.len() / dp;
    for c in (0..dp).step_by(LANES) {
        let mut acc = [[0f32; LANES]; BLOCK];
        for j in 0..m {
            let yv = lanes(y, j * dp + c);
            for (r, a) in acc.iter_mut().enumerate() {
                let wv = w[r * mp + j];
                for l in 0..LANES {
                    a[l] = A::mul_add(wv, yv[l], a[l]);
                }
            }
        }
        for (r, a) in acc.iter().enumerate() {
            out[r * dp + c..r * dp + c + LANES].copy_from_slice(a);
        }
    }
}

/// `out[j, :] += sum_r w[r, j] x[r, :]`: `w [BLOCK, mp]`, `x [BLOCK, dp]`, `out [m, dp]`.
#[inline(always)]
fn block_accumulate_transposed<A: MulAdd>(w: &[f32], x: &[f32], out: &mut [f32], dp: usize) {
    let mp = w.len() / BLOCK;
    let m = out.len() / dp;
    for c in (0..dp).step_by(LANES) {
        let xs: [[f32; LANES]; BLOCK] = std::array::from_fn(|r| lanes(x, r * dp + c));
        for j in 0..m {
            let mut acc = lanes(out, j * dp + c);
            for (r, xr) in xs.iter().enumerate() {
                let wv = w[r * mp + j];
                for l in 0..LANES {
                    acc[l] = A::mul_add(wv, xr[l], acc[l]);
                }
            }
            out[j * dp + c..j * dp + c + LANES].copy_from_slice(&acc);
        }
    }
}

#[inline(always)]
fn lane_max(x: &[f32]) -> f32 {
    let mut acc = [f32::NEG_INFINITY; LANES];
    for chunk in x.chunks_exact(LANES) {
        for l in 0..LANES {
            acc[l] = if chunk[l] > acc[l] { chunk[l] } else { acc[l] };
        }
    }
    acc.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b))
}

#[inline(always)]
fn lane_dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0f32; LANES];
    for (x, y) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
        for l in 0..LANES {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum()
}

#[inline(always)]
fn lane_sum(x: &[f32]) -> f32 {
    let mut acc = [0f32; LANES];
    for chunk in x.chunks_exact(LANES) {
        for l in 0..LANES {
            acc[l] += chunk[l];
        }
    }
    acc.iter().sum()
}

/// Softmax of each row of `s [BLOCK, mp]` over its first `m` entries; the padded tail
/// becomes 0.
#[inline(always)]
fn block_softmax(s: &mut [f32], m: usize) {
    let mp = s.len() / BLOCK;
    for row in s.chunks_exact_mut(mp) {
        row[m..].fill(f32::NEG_INFINITY);
        let max = lane_max(row);
        row.iter_mut().for_each(|v| *v = fast_exp(*v - max));
        row[m..].fill(0.0);
        let inv = 1.0 / lane_sum(row);
        row.iter_mut().for_each(|v| *v *= inv);
    }
}

/// Where one operand's rows live: row `i` of batch `b`, head `h` is
/// `data[(b * rows + i) * stride + offset + h * dh..][..dh]`.
#[derive(Debug, Clone, Copy)]
struct Operand<'a> {
    data: &'a [f32],
    rows: usize,
    stride: usize,
    offset: usize,
}

impl Operand<'_> {
    fn row(&self, b: usize, i: usize, h: usize, dh: usize) -> &[f32] {
        let at = (b * self.rows + i) * self.stride + self.offset + h * dh;
        &self.data[at..at + dh]
    }
}

/// The shapes of one attention call.
#[derive(Debug, Clone, Copy)]
struct Dims {
    batch: usize,
    t: usize,
    m: usize,
    heads: usize,
    dh: usize,
}

impl Dims {
    fn padded_dh(&self) -> usize {
        round_up(self.dh, LANES)
    }
    fn padded_m(&self) -> usize {
        round_up(self.m, LANES)
    }
    fn padded_t(&self) -> usize {
        round_up(self.t, BLOCK)
    }
}

/// One head's operands, copied into padded layouts: `rows [rows_p, dp]` (natural) and,
/// for keys and values, `[dp, mp]` (transposed).
fn gather(op: &Operand<'_>, dims: &Dims, b: usize, h: usize, n: usize, rows_p: usize) -> Vec<f32> {
    let dp = dims.padded_dh();
    let mut out = vec![0f32; rows_p * dp];
    for i in 0..n {
        out[i * dp..i * dp + dims.dh].copy_from_slice(op.row(b, i, h, dims.dh));
    }
    out
}

fn transpose_padded(x: &[f32], rows: usize, dp: usize, rows_p: usize) -> Vec<f32> {
    let mut t = vec![0f32; dp * rows_p];
    for i in 0..rows {
        for d in 0..dp {
            t[d * rows_p + i] = x[i * dp + d];
        }
    }
    t
}

/// Gradients of one head: `dq [t_p, dp]`, `dk, dv [m, dp]` (padded head dimension).
struct HeadGrads {
    dq: Vec<f32>,
    dk: Vec<f32>,
    dv: Vec<f32>,
}

/// Multi-head scaled dot-product attention `softmax(q k^T * scale) v` per head, without
/// materialising the `T x M` weights.
///
/// Apply it as [`CustomOp1`] to a packed `qkv [B, T, 3 d]` (self-attention), as
/// [`CustomOp2`] to `q [B, T, d]` and a packed `kv [B, M, 2 d]` (cross-attention), or as
/// [`CustomOp3`] to `q [B, T, d]`, `k, v [B, M, d]`; the output is `[B, T, d]` with head
/// `h` in columns `h dh..(h + 1) dh`, and the gradients come back in the inputs' layouts.
#[derive(Debug, Clone, Copy)]
pub struct Attention {
    /// Number of heads (`d` must be a multiple).
    pub heads: usize,
    /// Multiplier of the scores (`1 / sqrt(dh)`).
    pub scale: f32,
}

impl Attention {
    fn head_dim(&self, d: usize, what: &str) -> Result<usize> {
        if self.heads == 0 || d == 0 || !d.is_multiple_of(self.heads) {
            bail!("attention: {what} width {d} does not split into {} heads", self.heads);
        }
        Ok(d / self.heads)
    }

    #[inline(always)]
    fn forward_head<A: MulAdd>(
        &self,
        q: &Operand<'_>,
        k: &Operand<'_>,
        v: &Operand<'_>,
        dims: &Dims,
        b: usize,
        h: usize,
    ) -> Vec<f32> {
        let (dp, mp, tp) = (dims.padded_dh(), dims.padded_m(), dims.padded_t());
        let qp = gather(q, dims, b, h, dims.t, tp);
        let kt = transpose_padded(&gather(k, dims, b, h, dims.m, dims.m), dims.m, dp, mp);
        let vn = gather(v, dims, b, h, dims.m, dims.m);
        let mut out = vec![0f32; tp * dp];
        let mut s = vec![0f32; BLOCK * mp];
        for (qb, ob) in qp.chunks_exact(BLOCK * dp).zip(out.chunks_exact_mut(BLOCK * dp)) {
            block_scores::<A>(qb, &kt, &mut s, dp, self.scale);
            block_softmax(&mut s, dims.m);
            block_weighted_sum::<A>(&s, &vn, ob, dp);
        }
        out
    }

    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn backward_head<A: MulAdd>(
        &self,
        q: &Operand<'_>,
        k: &Operand<'_>,
        v: &Operand<'_>,
        grad: &Operand<'_>,
        dims: &Dims,
        b: usize,
        h: usize,
    ) -> HeadGrads {
        let (dp, mp, tp) = (dims.padded_dh(), dims.padded_m(), dims.padded_t());
        let qp = gather(q, dims, b, h, dims.t, tp);
        let gp = gather(grad, dims, b, h, dims.t, tp);
        let kn = gather(k, dims, b, h, dims.m, dims.m);
        let vn = gather(v, dims, b, h, dims.m, dims.m);
        let kt = transpose_padded(&kn, dims.m, dp, mp);
        let vt = transpose_padded(&vn, dims.m, dp, mp);
        let mut g = HeadGrads {
            dq: vec![0f32; tp * dp],
            dk: vec![0f32; dims.m * dp],
            dv: vec![0f32; dims.m * dp],
        };
        let (mut p, mut ds) = (vec![0f32; BLOCK * mp], vec![0f32; BLOCK * mp]);
        let blocks = qp.chunks_exact(BLOCK * dp).zip(gp.chunks_exact(BLOCK * dp));
        for ((qb, gb), dqb) in blocks.zip(g.dq.chunks_exact_mut(BLOCK * dp)) {
            block_scores::<A>(qb, &kt, &mut p, dp, self.scale);
            block_softmax(&mut p, dims.m);
            // dP = dO V^T, then dS = P (dP - rowsum(P dP)) * scale.
            block_scores::<A>(gb, &vt, &mut ds, dp, 1.0);
            for (pr, dr) in p.chunks_exact(mp).zip(ds.chunks_exact_mut(mp)) {
                let pdp = lane_dot(pr, dr);
                dr.iter_mut().zip(pr).for_each(|(d, &pj)| *d = pj * (*d - pdp) * self.scale);
            }
            block_weighted_sum::<A>(&ds, &kn, dqb, dp);
            // Padded query rows have zero output gradient, hence zero dS: no contribution.
            block_accumulate_transposed::<A>(&ds, qb, &mut g.dk, dp);
            block_accumulate_transposed::<A>(&p, gb, &mut g.dv, dp);
        }
        g
    }

    fn forward_head_dispatch(
        &self,
        ops: &[Operand<'_>; 3],
        dims: &Dims,
        b: usize,
        h: usize,
    ) -> Vec<f32> {
        #[cfg(target_arch = "x86_64")]
        if has_avx2_fma() {
            // SAFETY: AVX2 and FMA support was checked at run time.
            return unsafe { self.forward_head_avx2(ops, dims, b, h) };
        }
        self.forward_head::<Plain>(&ops[0], &ops[1], &ops[2], dims, b, h)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn forward_head_avx2(
        &self,
        ops: &[Operand<'_>; 3],
        dims: &Dims,
        b: usize,
        h: usize,
    ) -> Vec<f32> {
        self.forward_head::<Fused>(&ops[0], &ops[1], &ops[2], dims, b, h)
    }

    fn backward_head_dispatch(
        &self,
        ops: &[Operand<'_>; 4],
        dims: &Dims,
        b: usize,
        h: usize,
    ) -> HeadGrads {
        #[cfg(target_arch = "x86_64")]
        if has_avx2_fma() {
            // SAFETY: AVX2 and FMA support was checked at run time.
            return unsafe { self.backward_head_avx2(ops, dims, b, h) };
        }
        self.backward_head::<Plain>(&ops[0], &ops[1], &ops[2], &ops[3], dims, b, h)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn backward_head_avx2(
        &self,
        ops: &[Operand<'_>; 4],
        dims: &Dims,
        b: usize,
        h: usize,
    ) -> HeadGrads {
        self.backward_head::<Fused>(&ops[0], &ops[1], &ops[2], &ops[3], dims, b, h)
    }

    /// Output `[B, T, heads dh]` from the three operands.
    fn forward(&self, ops: [Operand<'_>; 3], dims: Dims) -> Vec<f32> {
        let (heads, dh, dp) = (dims.heads, dims.dh, dims.padded_dh());
        let per_head: Vec<Vec<f32>> = (0..dims.batch * heads)
            .into_par_iter()
            .map(|i| self.forward_head_dispatch(&ops, &dims, i / heads, i % heads))
            .collect();
        let d = heads * dh;
        let mut out = vec![0f32; dims.batch * dims.t * d];
        for (i, head) in per_head.iter().enumerate() {
            let (b, h) = (i / heads, i % heads);
            for r in 0..dims.t {
                let at = (b * dims.t + r) * d + h * dh;
                out[at..at + dh].copy_from_slice(&head[r * dp..r * dp + dh]);
            }
        }
        out
    }

    /// Per-head gradients of the operands given the output gradient `[B, T, heads dh]`.
    fn backward(&self, ops: [Operand<'_>; 3], grad: &[f32], dims: Dims) -> Vec<HeadGrads> {
        let g = Operand { data: grad, rows: dims.t, stride: dims.heads * dims.dh, offset: 0 };
        let ops = [ops[0], ops[1], ops[2], g];
        (0..dims.batch * dims.heads)
            .into_par_iter()
            .map(|i| self.backward_head_dispatch(&ops, &dims, i / dims.heads, i % dims.heads))
            .collect()
    }
}

/// Writes one kind of per-head gradient (`pick`: dq, dk or dv, rows `[n, dp]`) into a
/// `[B, n, stride]` buffer at column `offset`.
fn scatter(
    dst: &mut [f32],
    stride: usize,
    offset: usize,
    n: usize,
    dims: &Dims,
    grads: &[HeadGrads],
    pick: impl Fn(&HeadGrads) -> &[f32],
) {
    let (heads, dh, dp) = (dims.heads, dims.dh, dims.padded_dh());
    for (i, g) in grads.iter().enumerate() {
        let (b, h) = (i / heads, i % heads);
        let src = pick(g);
        for r in 0..n {
            let at = (b * n + r) * stride + offset + h * dh;
            dst[at..at + dh].copy_from_slice(&src[r * dp..r * dp + dh]);
        }
    }
}

/// Whether AVX2 and FMA are available (checked once).
#[cfg(target_arch = "x86_64")]
fn has_avx2_fma() -> bool {
    static FEATURES: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *FEATURES.get_or_init(|| {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    })
}

/// Self-attention on a packed `qkv [B, T, 3 d]`.
impl CustomOp1 for Attention {
    fn name(&self) -> &'static str {
        "read-self-attention"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let qkv = slice_of(s, l)?;
        let (batch, t, w) = l.shape().dims3()?;
        if !w.is_multiple_of(3) {
            bail!("self-attention: packed qkv width {w} is not a multiple of 3");
        }
        let d = w / 3;
        let dims = Dims { batch, t, m: t, heads: self.heads, dh: self.head_dim(d, "qkv")? };
        let op = |offset| Operand { data: qkv, rows: t, stride: w, offset };
        let out = self.forward([op(0), op(d), op(2 * d)], dims);
        Ok((CpuStorage::F32(out), Shape::from((batch, t, d))))
    }

    fn bwd(&self, qkv: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let (batch, t, w) = qkv.dims3()?;
        let d = w / 3;
        let dims = Dims { batch, t, m: t, heads: self.heads, dh: self.head_dim(d, "qkv")? };
        let dqkv = with_data(qkv, |x| {
            with_data(grad, |g| {
                let op = |offset| Operand { data: x, rows: t, stride: w, offset };
                let grads = self.backward([op(0), op(d), op(2 * d)], g, dims);
                let mut dqkv = vec![0f32; x.len()];
                scatter(&mut dqkv, w, 0, t, &dims, &grads, |g| &g.dq);
                scatter(&mut dqkv, w, d, t, &dims, &grads, |g| &g.dk);
                scatter(&mut dqkv, w, 2 * d, t, &dims, &grads, |g| &g.dv);
                Ok(dqkv)
            })
        })?;
        Ok(Some(Tensor::from_vec(dqkv, qkv.shape(), qkv.device())?))
    }
}

/// Cross-attention of `q [B, T, d]` to a packed `kv [B, M, 2 d]`.
impl CustomOp2 for Attention {
    fn name(&self) -> &'static str {
        "read-cross-attention"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (q, kv) = (slice_of(s1, l1)?, slice_of(s2, l2)?);
        let (batch, t, d) = l1.shape().dims3()?;
        let (kb, m, w) = l2.shape().dims3()?;
        if kb != batch || w != 2 * d {
            bail!("cross-attention: kv {:?} does not pair with q {:?}", l2.dims(), l1.dims());
        }
        let dims = Dims { batch, t, m, heads: self.heads, dh: self.head_dim(d, "q")? };
        let qo = Operand { data: q, rows: t, stride: d, offset: 0 };
        let kvo = |offset| Operand { data: kv, rows: m, stride: w, offset };
        let out = self.forward([qo, kvo(0), kvo(d)], dims);
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        q: &Tensor,
        kv: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (batch, t, d) = q.dims3()?;
        let (_, m, w) = kv.dims3()?;
        let dims = Dims { batch, t, m, heads: self.heads, dh: self.head_dim(d, "q")? };
        let (dq, dkv) = with_data(q, |qd| {
            with_data(kv, |kvd| {
                with_data(grad, |g| {
                    let qo = Operand { data: qd, rows: t, stride: d, offset: 0 };
                    let kvo = |offset| Operand { data: kvd, rows: m, stride: w, offset };
                    let grads = self.backward([qo, kvo(0), kvo(d)], g, dims);
                    let mut dq = vec![0f32; qd.len()];
                    let mut dkv = vec![0f32; kvd.len()];
                    scatter(&mut dq, d, 0, t, &dims, &grads, |g| &g.dq);
                    scatter(&mut dkv, w, 0, m, &dims, &grads, |g| &g.dk);
                    scatter(&mut dkv, w, d, m, &dims, &grads, |g| &g.dv);
                    Ok((dq, dkv))
                })
            })
        })?;
        let dev = q.device();
        Ok((
            Some(Tensor::from_vec(dq, q.shape(), dev)?),
            Some(Tensor::from_vec(dkv, kv.shape(), dev)?),
        ))
    }
}

/// Attention of `q [B, T, d]` to separate `k, v [B, M, d]`.
impl CustomOp3 for Attention {
    fn name(&self) -> &'static str {
        "read-attention"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (q, k, v) = (slice_of(s1, l1)?, slice_of(s2, l2)?, slice_of(s3, l3)?);
        let (batch, t, d) = l1.shape().dims3()?;
        let (kb, m, kd) = l2.shape().dims3()?;
        if kb != batch || kd != d || l3.dims() != l2.dims() {
            bail!("attention: q {:?}, k {:?}, v {:?} do not pair", l1.dims(), l2.dims(), l3.dims());
        }
        let dims = Dims { batch, t, m, heads: self.heads, dh: self.head_dim(d, "q")? };
        let op = |data, rows| Operand { data, rows, stride: d, offset: 0 };
        let out = self.forward([op(q, t), op(k, m), op(v, m)], dims);
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (batch, t, d) = q.dims3()?;
        let m = k.dim(1)?;
        let dims = Dims { batch, t, m, heads: self.heads, dh: self.head_dim(d, "q")? };
        let (dq, dk, dv) = with_data(q, |qd| {
            with_data(k, |kd| {
                with_data(v, |vd| {
                    with_data(grad, |g| {
                        let op = |data, rows| Operand { data, rows, stride: d, offset: 0 };
                        let grads = self.backward([op(qd, t), op(kd, m), op(vd, m)], g, dims);
                        let mut dq = vec![0f32; qd.len()];
                        let mut dk = vec![0f32; kd.len()];
                        let mut dv = vec![0f32; vd.len()];
                        scatter(&mut dq, d, 0, t, &dims, &grads, |g| &g.dq);
                        scatter(&mut dk, d, 0, m, &dims, &grads, |g| &g.dk);
                        scatter(&mut dv, d, 0, m, &dims, &grads, |g| &g.dv);
                        Ok((dq, dk, dv))
                    })
                })
            })
        })?;
        let dev = q.device();
        Ok((
            Some(Tensor::from_vec(dq, q.shape(), dev)?),
            Some(Tensor::from_vec(dk, k.shape(), dev)?),
            Some(Tensor::from_vec(dv, v.shape(), dev)?),
        ))
    }
}
