//! Multi-head scaled dot-product attention as one custom op, forward and backward.
//!
//! Heads are read straight from the projection outputs (`qkv [B, T, 3d]` for
//! self-attention, `q [B, T, d]` + `kv [B, M, 2d]` for cross-attention, or three separate
//! `[B, *, d]` tensors), so the network needs no narrow / head-split copies and candle no
//! backward pass through them: the op returns the gradient of the packed tensor itself.
//!
//! Per (batch, head) the queries are processed in blocks of [`BLOCK`] rows, flash-attention
//! style: the block's `M x BLOCK` scores, softmax weights and (backward) their gradients
//! stay in L1 and are recomputed in the backward pass rather than stored (for `small`,
//! storing them would write and re-read 21 MB per layer). The block is held with one
//! vector lane per query row, so the softmax is lane-wise (no horizontal reductions) and
//! every inner loop is a fixed-width multiply-add on `[f32; 8]` that compiles to one AVX2
//! FMA. Head dimensions are zero-padded to multiples of [`LANES`] and queries to whole
//! blocks; padded queries have zero output gradient, so padding never changes a result.

use candle_core::{
    CpuStorage, CustomOp1, CustomOp2, CustomOp3, Layout, Result, Shape, Tensor, bail,
};
use rayon::prelude::*;

use super::math::{MulAdd, Plain};
use super::{fast_exp, multithreaded, slice_of, with_data};
#[cfg(target_arch = "x86_64")]
use super::{has_avx2_fma, math::Fused};

/// Vector width of the inner loops (one AVX2 register of f32).
const LANES: usize = 8;
/// Query rows per block.
const BLOCK: usize = 8;

fn round_up(n: usize, to: usize) -> usize {
    n.div_ceil(to) * to
}

#[inline(always)]
fn lanes(x: &[f32], at: usize) -> [f32; LANES] {
    x[at..at + LANES].try_into().expect("LANES values")
}

#[inline(always)]
fn rows(x: &[f32], at: usize) -> [f32; BLOCK] {
    x[at..at + BLOCK].try_into().expect("BLOCK values")
}

/// Scores of a query block, one lane per query row: `s[j, r] = y[j, :] . xt[:, r]` with
/// `xt [dp, BLOCK]` (the block transposed, scale folded in), `y [m, dp]`, `s [m, BLOCK]`.
#[inline(always)]
fn block_scores<A: MulAdd>(xt: &[f32], y: &[f32], s: &mut [f32], dp: usize) {
    for c in (0..dp).step_by(LANES) {
        let xs: [[f32; BLOCK]; LANES] = std::array::from_fn(|d| rows(xt, (c + d) * BLOCK));
        for (j, sj) in s.chunks_exact_mut(BLOCK).enumerate() {
            let yr = lanes(y, j * dp + c);
            // Two accumulators halve the dependency chain.
            let mut even: [f32; BLOCK] = if c == 0 { [0.0; BLOCK] } else { rows(sj, 0) };
            let mut odd = [0f32; BLOCK];
            for d in (0..LANES).step_by(2) {
                for r in 0..BLOCK {
                    even[r] = A::mul_add(yr[d], xs[d][r], even[r]);
                    odd[r] = A::mul_add(yr[d + 1], xs[d + 1][r], odd[r]);
                }
            }
            let sj: &mut [f32; BLOCK] = sj.try_into().expect("BLOCK values");
            for r in 0..BLOCK {
                sj[r] = even[r] + odd[r];
            }
        }
    }
}

/// `out_t[d, r] = sum_j w[j, r] y[j, d]`: `w [m, BLOCK]`, `y [m, dp]`, `out_t [dp, BLOCK]`
/// (the block's output rows, transposed).
#[inline(always)]
fn block_weighted_sum<A: MulAdd>(w: &[f32], y: &[f32], out_t: &mut [f32], dp: usize) {
    for c in (0..dp).step_by(LANES) {
        let mut acc = [[0f32; BLOCK]; LANES];
        for (j, wj) in w.chunks_exact(BLOCK).enumerate() {
            let (wj, yr) = (rows(wj, 0), lanes(y, j * dp + c));
            for (d, a) in acc.iter_mut().enumerate() {
                for r in 0..BLOCK {
                    a[r] = A::mul_add(yr[d], wj[r], a[r]);
                }
            }
        }
        for (d, a) in acc.iter().enumerate() {
            out_t[(c + d) * BLOCK..(c + d + 1) * BLOCK].copy_from_slice(a);
        }
    }
}

/// `out[j, :] += sum_r w[j, r] x[r, :]`: `w [m, BLOCK]`, `x [BLOCK, dp]`, `out [m, dp]`.
#[inline(always)]
fn block_accumulate<A: MulAdd>(w: &[f32], x: &[f32], out: &mut [f32], dp: usize) {
    for c in (0..dp).step_by(LANES) {
        let xs: [[f32; LANES]; BLOCK] = std::array::from_fn(|r| lanes(x, r * dp + c));
        for (wj, oj) in w.chunks_exact(BLOCK).zip(out.chunks_exact_mut(dp)) {
            let wj = rows(wj, 0);
            let mut even = lanes(oj, c);
            let mut odd = [0f32; LANES];
            for r in (0..BLOCK).step_by(2) {
                for l in 0..LANES {
                    even[l] = A::mul_add(wj[r], xs[r][l], even[l]);
                    odd[l] = A::mul_add(wj[r + 1], xs[r + 1][l], odd[l]);
                }
            }
            let oj: &mut [f32; LANES] = (&mut oj[c..c + LANES]).try_into().expect("LANES values");
            for l in 0..LANES {
                oj[l] = even[l] + odd[l];
            }
        }
    }
}

/// Softmax over keys of every query lane of `s [m, BLOCK]`, in place.
#[inline(always)]
fn block_softmax(s: &mut [f32]) {
    let mut max = [f32::NEG_INFINITY; BLOCK];
    for sj in s.chunks_exact(BLOCK) {
        let sj = rows(sj, 0);
        for r in 0..BLOCK {
            max[r] = if sj[r] > max[r] { sj[r] } else { max[r] };
        }
    }
    let mut sum = [0f32; BLOCK];
    for sj in s.chunks_exact_mut(BLOCK) {
        let sj: &mut [f32; BLOCK] = sj.try_into().expect("BLOCK values");
        for r in 0..BLOCK {
            sj[r] = fast_exp(sj[r] - max[r]);
            sum[r] += sj[r];
        }
    }
    let inv: [f32; BLOCK] = std::array::from_fn(|r| 1.0 / sum[r]);
    for sj in s.chunks_exact_mut(BLOCK) {
        let sj: &mut [f32; BLOCK] = sj.try_into().expect("BLOCK values");
        for r in 0..BLOCK {
            sj[r] *= inv[r];
        }
    }
}

/// `[dp, BLOCK]` -> `[BLOCK, dp]`.
#[inline(always)]
fn transpose_block_back(xt: &[f32], x: &mut [f32], dp: usize) {
    for r in 0..BLOCK {
        for d in 0..dp {
            x[r * dp + d] = xt[d * BLOCK + r];
        }
    }
}

/// `[BLOCK, dp]` -> `[dp, BLOCK]`, times `scale`.
#[inline(always)]
fn transpose_block(x: &[f32], xt: &mut [f32], dp: usize, scale: f32) {
    for r in 0..BLOCK {
        for d in 0..dp {
            xt[d * BLOCK + r] = x[r * dp + d] * scale;
        }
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
    fn padded_t(&self) -> usize {
        round_up(self.t, BLOCK)
    }
}

/// One head's operand rows `0..n`, copied into `[rows_p, dp]` (zero padding).
fn gather(op: &Operand<'_>, dims: &Dims, b: usize, h: usize, n: usize, rows_p: usize) -> Vec<f32> {
    let dp = dims.padded_dh();
    let mut out = vec![0f32; rows_p * dp];
    for i in 0..n {
        out[i * dp..i * dp + dims.dh].copy_from_slice(op.row(b, i, h, dims.dh));
    }
    out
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
        let (dp, tp, m) = (dims.padded_dh(), dims.padded_t(), dims.m);
        let qp = gather(q, dims, b, h, dims.t, tp);
        let kn = gather(k, dims, b, h, m, m);
        let vn = gather(v, dims, b, h, m, m);
        let mut out = vec![0f32; tp * dp];
        let (mut qt, mut ot) = (vec![0f32; dp * BLOCK], vec![0f32; dp * BLOCK]);
        let mut s = vec![0f32; m * BLOCK];
        for (qb, ob) in qp.chunks_exact(BLOCK * dp).zip(out.chunks_exact_mut(BLOCK * dp)) {
            transpose_block(qb, &mut qt, dp, self.scale);
            block_scores::<A>(&qt, &kn, &mut s, dp);
            block_softmax(&mut s);
            block_weighted_sum::<A>(&s, &vn, &mut ot, dp);
            transpose_block_back(&ot, ob, dp);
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
        let (dp, tp, m) = (dims.padded_dh(), dims.padded_t(), dims.m);
        let qp = gather(q, dims, b, h, dims.t, tp);
        let gp = gather(grad, dims, b, h, dims.t, tp);
        let kn = gather(k, dims, b, h, m, m);
        let vn = gather(v, dims, b, h, m, m);
        let mut g =
            HeadGrads { dq: vec![0f32; tp * dp], dk: vec![0f32; m * dp], dv: vec![0f32; m * dp] };
        let (mut qt, mut gt, mut dqt) =
            (vec![0f32; dp * BLOCK], vec![0f32; dp * BLOCK], vec![0f32; dp * BLOCK]);
        let (mut p, mut ds) = (vec![0f32; m * BLOCK], vec![0f32; m * BLOCK]);
        let blocks = qp.chunks_exact(BLOCK * dp).zip(gp.chunks_exact(BLOCK * dp));
        for ((qb, gb), dqb) in blocks.zip(g.dq.chunks_exact_mut(BLOCK * dp)) {
            transpose_block(qb, &mut qt, dp, self.scale);
            transpose_block(gb, &mut gt, dp, 1.0);
            block_scores::<A>(&qt, &kn, &mut p, dp);
            block_softmax(&mut p);
            // dP = dO V^T, then dS = P (dP - rowsum(P dP)) * scale, per query lane.
            block_scores::<A>(&gt, &vn, &mut ds, dp);
            let mut pdp = [0f32; BLOCK];
            for (pj, dj) in p.chunks_exact(BLOCK).zip(ds.chunks_exact(BLOCK)) {
                let (pj, dj) = (rows(pj, 0), rows(dj, 0));
                for r in 0..BLOCK {
                    pdp[r] += pj[r] * dj[r];
                }
            }
            for (pj, dj) in p.chunks_exact(BLOCK).zip(ds.chunks_exact_mut(BLOCK)) {
                let (pj, dj): (_, &mut [f32; BLOCK]) =
                    (rows(pj, 0), dj.try_into().expect("BLOCK values"));
                for r in 0..BLOCK {
                    dj[r] = pj[r] * (dj[r] - pdp[r]) * self.scale;
                }
            }
            block_weighted_sum::<A>(&ds, &kn, &mut dqt, dp);
            transpose_block_back(&dqt, dqb, dp);
            // Padded query rows have zero output gradient, hence zero dS: no contribution.
            block_accumulate::<A>(&ds, qb, &mut g.dk, dp);
            block_accumulate::<A>(&p, gb, &mut g.dv, dp);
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
        let head = |i: usize| self.forward_head_dispatch(&ops, &dims, i / heads, i % heads);
        let per_head: Vec<Vec<f32>> = if multithreaded() {
            (0..dims.batch * heads).into_par_iter().map(head).collect()
        } else {
            (0..dims.batch * heads).map(head).collect()
        };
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
        let head =
            |i: usize| self.backward_head_dispatch(&ops, &dims, i / dims.heads, i % dims.heads);
        if multithreaded() {
            (0..dims.batch * dims.heads).into_par_iter().map(head).collect()
        } else {
            (0..dims.batch * dims.heads).map(head).collect()
        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::*;
    use crate::ops::primitive;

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
    fn attention_rejects_bad_shapes() {
        let op = Attention { heads: 3, scale: 1.0 };
        assert!(random(&[1, 4, 3 * 8], 30).apply_op1(op).is_err(), "8 into 3 heads");
        let op = Attention { heads: 2, scale: 1.0 };
        assert!(random(&[1, 4, 10], 31).apply_op1(op).is_err(), "qkv width not 3 d");
        let q = random(&[1, 4, 8], 32);
        assert!(q.apply_op2(&random(&[1, 3, 8], 33), op).is_err(), "kv width not 2 d");
        assert!(q.apply_op2(&random(&[2, 3, 16], 34), op).is_err(), "batch mismatch");
    }
}
