//! Fused CPU kernels with hand-written backward passes (`CustomOp1` / `CustomOp3`).
//!
//! Each op has a forward kernel over contiguous f32 rows and a backward kernel; the
//! wrappers in [`crate::ops`] fall back to the primitive formulas for other dtypes and
//! devices. Tests compare values and gradients with the primitive versions.

use candle_core::{
    CpuStorage, CustomOp1, CustomOp2, CustomOp3, DType, Layout, Result, Shape, Storage, Tensor,
    bail,
};
use rayon::prelude::*;

/// Work below this many elements runs on the calling thread (spawning costs more).
const PARALLEL_MIN: usize = 1 << 14;

fn slice_of<'a>(storage: &'a CpuStorage, layout: &Layout) -> Result<&'a [f32]> {
    let data = storage.as_slice::<f32>()?;
    match layout.contiguous_offsets() {
        Some((start, end)) => Ok(&data[start..end]),
        None => bail!("fused op needs a contiguous input"),
    }
}

/// Runs `f` on the contiguous f32 data of `t` (copying first if `t` is strided).
fn with_data<R>(t: &Tensor, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
    let t = t.contiguous()?;
    let (storage, layout) = t.storage_and_layout();
    match &*storage {
        Storage::Cpu(cpu) => f(slice_of(cpu, layout)?),
        _ => bail!("fused op: CPU tensors only"),
    }
}

fn rows_per_task(row_len: usize) -> usize {
    (PARALLEL_MIN / row_len.max(1)).max(1)
}

// ---------------------------------------------------------------- row normalisation

/// Normalises rows of length `row_len` (mean 0, variance 1, biased) and applies a
/// per-channel affine map, channel = flat index mod `channels`. Layer norm is
/// `row_len == channels`; `GroupNorm(1, C)` on channels-last maps is `row_len = H W C`.
#[derive(Debug, Clone, Copy)]
pub struct RowNorm {
    /// Values per normalised row.
    pub row_len: usize,
    /// Length of the weight and bias vectors.
    pub channels: usize,
    /// Added to the variance.
    pub eps: f32,
}

/// Sum with eight independent accumulators (vectorisable, unlike a sequential sum).
#[inline(always)]
fn lane_sum(x: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut acc = [0f32; 8];
    let chunks = x.chunks_exact(8);
    let tail: f32 = chunks.remainder().iter().map(|&v| f(v)).sum();
    for chunk in chunks {
        for l in 0..8 {
            acc[l] += f(chunk[l]);
        }
    }
    acc.iter().sum::<f32>() + tail
}

impl RowNorm {
    fn stats(&self, row: &[f32]) -> (f32, f32) {
        let n = row.len() as f32;
        let mean = lane_sum(row, |v| v) / n;
        let var = lane_sum(row, |v| (v - mean) * (v - mean)) / n;
        (mean, 1.0 / (var + self.eps).sqrt())
    }

    fn forward_rows(&self, x: &[f32], w: &[f32], b: &[f32], y: &mut [f32]) {
        let c = self.channels;
        let (w, b) = (&w[..c], &b[..c]);
        for (xr, yr) in x.chunks(self.row_len).zip(y.chunks_mut(self.row_len)) {
            let (mean, rstd) = self.stats(xr);
            // Rows are whole multiples of the channel count: one pass per pixel.
            for (xc, yc) in xr.chunks_exact(c).zip(yr.chunks_exact_mut(c)) {
                for ch in 0..c {
                    yc[ch] = (xc[ch] - mean) * rstd * w[ch] + b[ch];
                }
            }
        }
    }

    /// Returns dx and accumulates dw, db for a block of rows.
    fn backward_rows(
        &self,
        x: &[f32],
        w: &[f32],
        dy: &[f32],
        dx: &mut [f32],
        dw: &mut [f32],
        db: &mut [f32],
    ) {
        let c = self.channels;
        let n = self.row_len as f32;
        let (w, dw, db) = (&w[..c], &mut dw[..c], &mut db[..c]);
        // Per-channel partial sums of g w and g w xhat (vectorisable across channels).
        let (mut acc_g, mut acc_gx) = (vec![0f32; c], vec![0f32; c]);
        for ((xr, dyr), dxr) in
            x.chunks(self.row_len).zip(dy.chunks(self.row_len)).zip(dx.chunks_mut(self.row_len))
        {
            let (mean, rstd) = self.stats(xr);
            acc_g.fill(0.0);
            acc_gx.fill(0.0);
            for (xc, gc) in xr.chunks_exact(c).zip(dyr.chunks_exact(c)) {
                for ch in 0..c {
                    let xhat = (xc[ch] - mean) * rstd;
                    let gh = gc[ch] * w[ch];
                    acc_g[ch] += gh;
                    acc_gx[ch] += gh * xhat;
                    dw[ch] += gc[ch] * xhat;
                    db[ch] += gc[ch];
                }
            }
            let mg = lane_sum(&acc_g, |v| v) / n;
            let mgx = lane_sum(&acc_gx, |v| v) / n;
            for ((xc, gc), dc) in
                xr.chunks_exact(c).zip(dyr.chunks_exact(c)).zip(dxr.chunks_exact_mut(c))
            {
                for ch in 0..c {
                    let xhat = (xc[ch] - mean) * rstd;
                    dc[ch] = rstd * (gc[ch] * w[ch] - mg - xhat * mgx);
                }
            }
        }
    }
}

impl CustomOp3 for RowNorm {
    fn name(&self) -> &'static str {
        "read-row-norm"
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
        let (x, w, b) = (slice_of(s1, l1)?, slice_of(s2, l2)?, slice_of(s3, l3)?);
        let c = self.channels;
        if c == 0
            || !self.row_len.is_multiple_of(c)
            || !x.len().is_multiple_of(self.row_len)
            || w.len() != c
            || b.len() != c
        {
            bail!(
                "row norm: {} values, rows of {}, {c} channels, weight {} / bias {}",
                x.len(),
                self.row_len,
                w.len(),
                b.len()
            );
        }
        let mut y = vec![0f32; x.len()];
        let chunk = rows_per_task(self.row_len) * self.row_len;
        if x.len() >= PARALLEL_MIN {
            x.par_chunks(chunk)
                .zip(y.par_chunks_mut(chunk))
                .for_each(|(xc, yc)| self.forward_rows(xc, w, b, yc));
        } else {
            self.forward_rows(x, w, b, &mut y);
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let c = self.channels;
        let (dx, dw, db) = with_data(x, |x| {
            with_data(w, |w| {
                with_data(grad, |dy| {
                    let mut dx = vec![0f32; x.len()];
                    let chunk = rows_per_task(self.row_len) * self.row_len;
                    let (dw, db) = if x.len() >= PARALLEL_MIN {
                        x.par_chunks(chunk)
                            .zip(dy.par_chunks(chunk))
                            .zip(dx.par_chunks_mut(chunk))
                            .map(|((xc, gc), dc)| {
                                let (mut dw, mut db) = (vec![0f32; c], vec![0f32; c]);
                                self.backward_rows(xc, w, gc, dc, &mut dw, &mut db);
                                (dw, db)
                            })
                            .reduce(
                                || (vec![0f32; c], vec![0f32; c]),
                                |(mut a, mut b), (x, y)| {
                                    a.iter_mut().zip(x).for_each(|(p, q)| *p += q);
                                    b.iter_mut().zip(y).for_each(|(p, q)| *p += q);
                                    (a, b)
                                },
                            )
                    } else {
                        let (mut dw, mut db) = (vec![0f32; c], vec![0f32; c]);
                        self.backward_rows(x, w, dy, &mut dx, &mut dw, &mut db);
                        (dw, db)
                    };
                    Ok((dx, dw, db))
                })
            })
        })?;
        let device = x.device();
        Ok((
            Some(Tensor::from_vec(dx, x.shape(), device)?),
            Some(Tensor::from_vec(dw, c, device)?),
            Some(Tensor::from_vec(db, c, device)?),
        ))
    }
}

// ---------------------------------------------------------------- exp and erf

/// `e^x` in f32 without branches, so that loops over slices vectorise: range reduction
/// `x = k ln 2 + r`, `|r| <= ln 2 / 2`, a degree-6 Taylor polynomial for `e^r` and the
/// exponent bits for `2^k`. Relative error below 3e-7 for `x` in [-87, 88]; smaller
/// inputs give 0 (or a tiny denormal-free value), larger ones saturate near `f32::MAX`.
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // Round to nearest with the 1.5 * 2^23 trick (f32::round is a libm call on baseline
    // x86-64 and would stop the loop from vectorising).
    const SHIFT: f32 = 12_582_912.0;
    let shifted = x * std::f32::consts::LOG2_E + SHIFT;
    let k = shifted - SHIFT;
    // Two-step ln 2 for an exact-enough reduction.
    let r = x - k * 0.693_145_75 - k * 1.428_606_8e-6;
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0))))));
    // `shifted` lies in [2^23, 2^24), where the ulp is 1: its low mantissa bits are
    // `k + 2^22`. Reading k from the bits keeps the loop in vector integer ops (`k as i32`
    // is a saturating cast that LLVM compiles lane by lane).
    let bits = shifted.to_bits().wrapping_sub(SHIFT.to_bits()).wrapping_add(127) << 23;
    p * f32::from_bits(bits)
}

/// The error function, Abramowitz & Stegun 7.1.26 (absolute error below 1e-6 in f32,
/// 1.5e-7 for the formula itself), branch-free apart from the sign so that it vectorises.
#[inline(always)]
pub fn fast_erf(x: f32) -> f32 {
    let a = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let poly = t
        * (0.254_829_6
            + t * (-0.284_496_74 + t * (1.421_413_7 + t * (-1.453_152 + t * 1.061_405_4))));
    let y = 1.0 - poly * fast_exp(-a * a);
    y.copysign(x)
}

// ---------------------------------------------------------------- GELU

const FRAC_1_SQRT_2PI: f32 = 0.398_942_3;

#[inline(always)]
fn phi_cdf(x: f32) -> f32 {
    0.5 * (1.0 + fast_erf(x * std::f32::consts::FRAC_1_SQRT_2))
}

/// Exact GELU `x Phi(x)` with derivative `Phi(x) + x phi(x)`.
#[derive(Debug, Clone, Copy)]
pub struct Gelu;

#[inline(always)]
fn gelu_value(v: f32) -> f32 {
    v * phi_cdf(v)
}

#[inline(always)]
fn gelu_grad(v: f32, g: f32) -> f32 {
    let pdf = FRAC_1_SQRT_2PI * fast_exp(-0.5 * v * v);
    g * (phi_cdf(v) + v * pdf)
}

#[inline(always)]
fn gelu_forward_generic(x: &[f32], y: &mut [f32]) {
    // Index loops over equal-length slices, not iterator adaptors: `Zip::fold` can stay
    // out of line and would then miss the caller's AVX2 target feature.
    let n = x.len().min(y.len());
    let (x, y) = (&x[..n], &mut y[..n]);
    for i in 0..n {
        y[i] = gelu_value(x[i]);
    }
}

#[inline(always)]
fn gelu_backward_generic(x: &[f32], g: &[f32], dx: &mut [f32]) {
    let n = x.len().min(g.len()).min(dx.len());
    let (x, g, dx) = (&x[..n], &g[..n], &mut dx[..n]);
    for i in 0..n {
        dx[i] = gelu_grad(x[i], g[i]);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn gelu_forward_avx2(x: &[f32], y: &mut [f32]) {
    gelu_forward_generic(x, y)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn gelu_backward_avx2(x: &[f32], g: &[f32], dx: &mut [f32]) {
    gelu_backward_generic(x, g, dx)
}

fn gelu_forward_block(x: &[f32], y: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: AVX2 support was checked at run time.
        return unsafe { gelu_forward_avx2(x, y) };
    }
    gelu_forward_generic(x, y)
}

fn gelu_backward_block(x: &[f32], g: &[f32], dx: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: AVX2 support was checked at run time.
        return unsafe { gelu_backward_avx2(x, g, dx) };
    }
    gelu_backward_generic(x, g, dx)
}

impl CustomOp1 for Gelu {
    fn name(&self) -> &'static str {
        "read-gelu"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = slice_of(storage, layout)?;
        let mut y = vec![0f32; x.len()];
        if x.len() >= PARALLEL_MIN {
            x.par_chunks(PARALLEL_MIN / 4)
                .zip(y.par_chunks_mut(PARALLEL_MIN / 4))
                .for_each(|(a, b)| gelu_forward_block(a, b));
        } else {
            gelu_forward_block(x, &mut y);
        }
        Ok((CpuStorage::F32(y), layout.shape().clone()))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let dx = with_data(arg, |x| {
            with_data(grad, |g| {
                let mut dx = vec![0f32; x.len()];
                if x.len() >= PARALLEL_MIN {
                    let n = PARALLEL_MIN / 4;
                    x.par_chunks(n)
                        .zip(g.par_chunks(n))
                        .zip(dx.par_chunks_mut(n))
                        .for_each(|((a, b), d)| gelu_backward_block(a, b, d));
                } else {
                    gelu_backward_block(x, g, &mut dx);
                }
                Ok(dx)
            })
        })?;
        Ok(Some(Tensor::from_vec(dx, arg.shape(), arg.device())?))
    }
}

// ---------------------------------------------------------------- softmax

/// Softmax over the last dimension, backward `y (g - sum(g y))`.
#[derive(Debug, Clone, Copy)]
pub struct SoftmaxLast;

fn softmax_rows(x: &[f32], y: &mut [f32], n: usize) {
    for (xr, yr) in x.chunks(n).zip(y.chunks_mut(n)) {
        let max = xr.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
        for (a, b) in xr.iter().zip(yr.iter_mut()) {
            *b = fast_exp(a - max);
        }
        let inv = 1.0 / yr.iter().sum::<f32>();
        yr.iter_mut().for_each(|v| *v *= inv);
    }
}

fn softmax_backward_rows(y: &[f32], g: &[f32], dx: &mut [f32], n: usize) {
    for ((yr, gr), dr) in y.chunks(n).zip(g.chunks(n)).zip(dx.chunks_mut(n)) {
        let dot: f32 = yr.iter().zip(gr).map(|(a, b)| a * b).sum();
        for ((a, b), d) in yr.iter().zip(gr).zip(dr.iter_mut()) {
            *d = a * (b - dot);
        }
    }
}

impl CustomOp1 for SoftmaxLast {
    fn name(&self) -> &'static str {
        "read-softmax-last"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = slice_of(storage, layout)?;
        let n = layout.shape().dims().last().copied().unwrap_or(1).max(1);
        let mut y = vec![0f32; x.len()];
        let chunk = rows_per_task(n) * n;
        if x.len() >= PARALLEL_MIN {
            x.par_chunks(chunk)
                .zip(y.par_chunks_mut(chunk))
                .for_each(|(a, b)| softmax_rows(a, b, n));
        } else {
            softmax_rows(x, &mut y, n);
        }
        Ok((CpuStorage::F32(y), layout.shape().clone()))
    }

    fn bwd(&self, arg: &Tensor, res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let n = arg.dims().last().copied().unwrap_or(1).max(1);
        let dx = with_data(res, |y| {
            with_data(grad, |g| {
                let mut dx = vec![0f32; y.len()];
                let chunk = rows_per_task(n) * n;
                if y.len() >= PARALLEL_MIN {
                    y.par_chunks(chunk)
                        .zip(g.par_chunks(chunk))
                        .zip(dx.par_chunks_mut(chunk))
                        .for_each(|((a, b), d)| softmax_backward_rows(a, b, d, n));
                } else {
                    softmax_backward_rows(y, g, &mut dx, n);
                }
                Ok(dx)
            })
        })?;
        Ok(Some(Tensor::from_vec(dx, arg.shape(), arg.device())?))
    }
}

// ---------------------------------------------------------------- im2col 3x3

/// im2col for a 3x3, padding-1 convolution on channels-last `[B, H, W, C]`, giving
/// `[B, H, W, 9 C]` (tap-major); backward is the matching col2im (sum of shifted taps).
#[derive(Debug, Clone, Copy)]
pub struct Im2Col3x3;

fn im2col_rows(x: &[f32], out: &mut [f32], row0: usize, h: usize, w: usize, c: usize) {
    // `out` holds whole output rows (b, y) starting at global row `row0`.
    for (r, orow) in out.chunks_mut(w * 9 * c).enumerate() {
        let gr = row0 + r;
        let (b, y) = (gr / h, gr % h);
        for xx in 0..w {
            let cell = &mut orow[xx * 9 * c..(xx + 1) * 9 * c];
            for dy in 0..3 {
                for dx in 0..3 {
                    let tap = &mut cell[(dy * 3 + dx) * c..(dy * 3 + dx + 1) * c];
                    let (sy, sx) = (y as isize + dy as isize - 1, xx as isize + dx as isize - 1);
                    if sy < 0 || sx < 0 || sy >= h as isize || sx >= w as isize {
                        tap.fill(0.0);
                    } else {
                        let src = ((b * h + sy as usize) * w + sx as usize) * c;
                        tap.copy_from_slice(&x[src..src + c]);
                    }
                }
            }
        }
    }
}

fn col2im_rows(g: &[f32], dx: &mut [f32], row0: usize, h: usize, w: usize, c: usize) {
    // `dx` holds whole input rows (b, y) starting at global row `row0`: gather every
    // output cell whose tap reads this input pixel.
    for (r, drow) in dx.chunks_mut(w * c).enumerate() {
        let gr = row0 + r;
        let (b, y) = (gr / h, gr % h);
        drow.fill(0.0);
        for dy in 0..3 {
            // Output row oy reads input row oy + dy - 1 = y.
            let oy = y as isize + 1 - dy as isize;
            if oy < 0 || oy >= h as isize {
                continue;
            }
            for dxk in 0..3 {
                let tap = dy * 3 + dxk;
                for xx in 0..w {
                    let ox = xx as isize + 1 - dxk as isize;
                    if ox < 0 || ox >= w as isize {
                        continue;
                    }
                    let src = ((b * h + oy as usize) * w + ox as usize) * 9 * c + tap * c;
                    let dst = &mut drow[xx * c..(xx + 1) * c];
                    dst.iter_mut().zip(&g[src..src + c]).for_each(|(d, s)| *d += s);
                }
            }
        }
    }
}

impl CustomOp1 for Im2Col3x3 {
    fn name(&self) -> &'static str {
        "read-im2col3x3"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = slice_of(storage, layout)?;
        let (b, h, w, c) = layout.shape().dims4()?;
        let row = w * 9 * c;
        let mut out = vec![0f32; b * h * row];
        let rows = rows_per_task(row);
        if out.len() >= PARALLEL_MIN {
            out.par_chunks_mut(rows * row)
                .enumerate()
                .for_each(|(i, o)| im2col_rows(x, o, i * rows, h, w, c));
        } else {
            im2col_rows(x, &mut out, 0, h, w, c);
        }
        Ok((CpuStorage::F32(out), Shape::from((b, h, w, 9 * c))))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        let (b, h, w, c) = arg.dims4()?;
        let dx = with_data(grad, |g| {
            let row = w * c;
            let mut dx = vec![0f32; b * h * row];
            let rows = rows_per_task(row * 9);
            if dx.len() * 9 >= PARALLEL_MIN {
                dx.par_chunks_mut(rows * row)
                    .enumerate()
                    .for_each(|(i, d)| col2im_rows(g, d, i * rows, h, w, c));
            } else {
                col2im_rows(g, &mut dx, 0, h, w, c);
            }
            Ok(dx)
        })?;
        Ok(Some(Tensor::from_vec(dx, arg.shape(), arg.device())?))
    }
}

// ---------------------------------------------------------------- attention

mod attention;
pub use attention::Attention;

/// Whether AVX2 is available (checked once): the hot kernels are compiled twice, for the
/// baseline target and with AVX2 enabled, and dispatched at run time.
#[cfg(target_arch = "x86_64")]
fn has_avx2() -> bool {
    static AVX2: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *AVX2.get_or_init(|| std::is_x86_feature_detected!("avx2"))
}

// ---------------------------------------------------------------- bias add

/// `x + b` with `b` broadcast over the rows of `x` (last dimension = `b`'s length). The
/// bias gradient is a contiguous column sum (candle's strided reduction over the leading
/// dimension is slow).
#[derive(Debug, Clone, Copy)]
pub struct BiasAdd;

impl CustomOp2 for BiasAdd {
    fn name(&self) -> &'static str {
        "read-bias-add"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, b) = (slice_of(s1, l1)?, slice_of(s2, l2)?);
        let c = b.len();
        if c == 0 || x.len() % c != 0 {
            bail!("bias add: {} values do not split into rows of {c}", x.len());
        }
        let mut y = x.to_vec();
        let add = |row: &mut [f32]| row.iter_mut().zip(b).for_each(|(v, bv)| *v += bv);
        if y.len() >= PARALLEL_MIN {
            y.par_chunks_mut(c).with_min_len(PARALLEL_MIN / c + 1).for_each(add);
        } else {
            y.chunks_mut(c).for_each(add);
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        _x: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let db = with_data(grad, |g| Ok(column_sums(g, b.elem_count())))?;
        Ok((Some(grad.clone()), Some(Tensor::from_vec(db, b.shape(), b.device())?)))
    }
}

/// Sums of the columns of a row-major `[rows, c]` slice (contiguous row additions).
fn column_sums(g: &[f32], c: usize) -> Vec<f32> {
    let sum_rows = |rows: &[f32]| {
        let mut acc = vec![0f32; c];
        for row in rows.chunks(c) {
            acc.iter_mut().zip(row).for_each(|(a, v)| *a += v);
        }
        acc
    };
    if g.len() >= PARALLEL_MIN {
        let chunk = rows_per_task(c) * c;
        g.par_chunks(chunk).map(sum_rows).reduce(
            || vec![0f32; c],
            |mut a, b| {
                a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                a
            },
        )
    } else {
        sum_rows(g)
    }
}

// ---------------------------------------------------------------- bias add + GELU

/// `gelu(x + b)` with `b` broadcast over the rows of `x` (a dense layer's bias and its
/// activation in one pass and one graph node); the backward recomputes `x + b`.
#[derive(Debug, Clone, Copy)]
pub struct BiasGelu;

impl CustomOp2 for BiasGelu {
    fn name(&self) -> &'static str {
        "read-bias-gelu"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, b) = (slice_of(s1, l1)?, slice_of(s2, l2)?);
        let c = b.len();
        if c == 0 || x.len() % c != 0 {
            bail!("bias + GELU: {} values do not split into rows of {c}", x.len());
        }
        let mut y = vec![0f32; x.len()];
        let rows = |(xc, yc): (&[f32], &mut [f32])| {
            let mut z = vec![0f32; c];
            for (xr, yr) in xc.chunks_exact(c).zip(yc.chunks_exact_mut(c)) {
                z.iter_mut().zip(xr.iter().zip(b)).for_each(|(z, (xv, bv))| *z = xv + bv);
                gelu_forward_block(&z, yr);
            }
        };
        if x.len() >= PARALLEL_MIN {
            let chunk = rows_per_task(c) * c;
            x.par_chunks(chunk).zip(y.par_chunks_mut(chunk)).for_each(rows);
        } else {
            rows((x, &mut y));
        }
        Ok((CpuStorage::F32(y), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let c = b.elem_count();
        let (dx, db) = with_data(x, |xd| {
            with_data(b, |bd| {
                with_data(grad, |g| {
                    let mut dx = vec![0f32; xd.len()];
                    let rows = |((xc, gc), dc): ((&[f32], &[f32]), &mut [f32])| {
                        let mut z = vec![0f32; c];
                        for ((xr, gr), dr) in
                            xc.chunks_exact(c).zip(gc.chunks_exact(c)).zip(dc.chunks_exact_mut(c))
                        {
                            z.iter_mut()
                                .zip(xr.iter().zip(bd))
                                .for_each(|(z, (xv, bv))| *z = xv + bv);
                            gelu_backward_block(&z, gr, dr);
                        }
                    };
                    if xd.len() >= PARALLEL_MIN {
                        let chunk = rows_per_task(c) * c;
                        xd.par_chunks(chunk)
                            .zip(g.par_chunks(chunk))
                            .zip(dx.par_chunks_mut(chunk))
                            .for_each(rows);
                    } else {
                        rows(((xd, g), &mut dx));
                    }
                    let db = column_sums(&dx, c);
                    Ok((dx, db))
                })
            })
        })?;
        Ok((
            Some(Tensor::from_vec(dx, x.shape(), x.device())?),
            Some(Tensor::from_vec(db, b.shape(), b.device())?),
        ))
    }
}

// ---------------------------------------------------------------- constant-lhs matmul

/// `lhs [N, K] x rhs [K, M]` for a left operand that needs no gradient (the im2col
/// columns of the input images): candle's matmul backward always computes the left
/// gradient (for the stem, a `[B 64 64, 36]` product, zero fill and add per step); this
/// op returns only `lhs^T grad`.
#[derive(Debug, Clone, Copy)]
pub struct MatMulConstLhs;

impl CustomOp2 for MatMulConstLhs {
    fn name(&self) -> &'static str {
        "read-matmul-const-lhs"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        use candle_core::backend::BackendStorage;
        let (n, k) = l1.shape().dims2()?;
        let (k2, m) = l2.shape().dims2()?;
        if k != k2 {
            bail!("matmul: lhs {:?} and rhs {:?} do not chain", l1.dims(), l2.dims());
        }
        Ok((s1.matmul(s2, (1, n, m, k), l1, l2)?, Shape::from((n, m))))
    }

    fn bwd(
        &self,
        lhs: &Tensor,
        _rhs: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        Ok((None, Some(lhs.t()?.matmul(grad)?)))
    }
}

// ---------------------------------------------------------------- upsample + sample

/// The output of a `k x k`, stride-k transposed convolution (`Unpatchify`) sampled
/// bilinearly at given full-resolution taps, without computing the full-resolution map:
/// `x [B, h, w, c]`, `weight [c, k, k, out]`, `bias [out]` -> `[B, S, out]`.
///
/// Sample `n` reads the full-resolution pixels `index[4 n..4 n + 4]` (flat over
/// `B x (h k) x (w k)`) with weights `weight[4 n..4 n + 4]`; each such pixel is one
/// `c x out` slice of the kernel applied to one input pixel. For the reverse network this
/// replaces a `[B, 64, 64, d]` map and its backward pass by `4 B S` small products.
#[derive(Debug, Clone)]
pub struct UnpatchifySample {
    /// Kernel size and stride.
    pub k: usize,
    /// Flat full-resolution pixel index of every tap.
    pub index: Vec<u32>,
    /// Bilinear weight of every tap.
    pub weight: Vec<f32>,
}

/// One tap resolved to the input pixel and the kernel position it reads.
struct UpsampleTap {
    pixel: usize,
    kernel: usize,
    weight: f32,
}

impl UnpatchifySample {
    fn resolve(&self, b: usize, h: usize, w: usize) -> Result<Vec<UpsampleTap>> {
        let (k, full_w) = (self.k, w * self.k);
        let full = b * h * k * full_w;
        if self.index.len() != self.weight.len() || !self.index.len().is_multiple_of(4 * b.max(1)) {
            bail!("upsample-sample: {} taps for batch {b}", self.index.len());
        }
        self.index
            .iter()
            .zip(&self.weight)
            .map(|(&i, &weight)| {
                let i = i as usize;
                if i >= full {
                    bail!("upsample-sample: tap {i} outside {b} x {} x {full_w}", h * k);
                }
                let (bi, rest) = (i / (h * k * full_w), i % (h * k * full_w));
                let (row, col) = (rest / full_w, rest % full_w);
                Ok(UpsampleTap {
                    pixel: (bi * h + row / k) * w + col / k,
                    kernel: (row % k) * k + col % k,
                    weight,
                })
            })
            .collect()
    }

    fn check(
        &self,
        x: &Shape,
        weight: &Shape,
        bias: &Shape,
    ) -> Result<(usize, usize, usize, usize, usize)> {
        let (b, h, w, c) = x.dims4()?;
        let (wc, k1, k2, out) = weight.dims4()?;
        if wc != c || k1 != self.k || k2 != self.k || bias.dims() != [out] {
            bail!(
                "upsample-sample: weight {:?} / bias {:?} do not fit x {:?} with k {}",
                weight.dims(),
                bias.dims(),
                x.dims(),
                self.k
            );
        }
        Ok((b, h, w, c, out))
    }
}

impl CustomOp3 for UnpatchifySample {
    fn name(&self) -> &'static str {
        "read-unpatchify-sample"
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
        let (x, wt, bias) = (slice_of(s1, l1)?, slice_of(s2, l2)?, slice_of(s3, l3)?);
        let (b, h, w, c, out) = self.check(l1.shape(), l2.shape(), l3.shape())?;
        let taps = self.resolve(b, h, w)?;
        let kk = self.k * self.k;
        let mut y = vec![0f32; taps.len() / 4 * out];
        for (yr, sample) in y.chunks_exact_mut(out).zip(taps.chunks_exact(4)) {
            for tap in sample {
                let xp = &x[tap.pixel * c..(tap.pixel + 1) * c];
                for (ci, &xv) in xp.iter().enumerate() {
                    let a = xv * tap.weight;
                    let row = (ci * kk + tap.kernel) * out;
                    yr.iter_mut().zip(&wt[row..row + out]).for_each(|(y, &wv)| *y += a * wv);
                }
                yr.iter_mut().zip(bias).for_each(|(y, &bv)| *y += tap.weight * bv);
            }
        }
        Ok((CpuStorage::F32(y), Shape::from((b, taps.len() / 4 / b.max(1), out))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        weight: &Tensor,
        bias: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (b, h, w, c, out) = self.check(x.shape(), weight.shape(), bias.shape())?;
        let taps = self.resolve(b, h, w)?;
        let kk = self.k * self.k;
        let (dx, dw, db) = with_data(x, |xd| {
            with_data(weight, |wt| {
                with_data(grad, |g| {
                    let mut dx = vec![0f32; xd.len()];
                    let mut dw = vec![0f32; wt.len()];
                    let mut db = vec![0f32; out];
                    for (gr, sample) in g.chunks_exact(out).zip(taps.chunks_exact(4)) {
                        for tap in sample {
                            let xp = &xd[tap.pixel * c..(tap.pixel + 1) * c];
                            let dxp = &mut dx[tap.pixel * c..(tap.pixel + 1) * c];
                            for ci in 0..c {
                                let row = (ci * kk + tap.kernel) * out;
                                let a = xp[ci] * tap.weight;
                                let mut dot = 0f32;
                                for ((dwv, &wv), &gv) in
                                    dw[row..row + out].iter_mut().zip(&wt[row..row + out]).zip(gr)
                                {
                                    *dwv += a * gv;
                                    dot += wv * gv;
                                }
                                dxp[ci] += tap.weight * dot;
                            }
                            db.iter_mut().zip(gr).for_each(|(d, &gv)| *d += tap.weight * gv);
                        }
                    }
                    Ok((dx, dw, db))
                })
            })
        })?;
        let dev = x.device();
        Ok((
            Some(Tensor::from_vec(dx, x.shape(), dev)?),
            Some(Tensor::from_vec(dw, weight.shape(), dev)?),
            Some(Tensor::from_vec(db, bias.shape(), dev)?),
        ))
    }
}

/// Whether the fused kernels can run on `t` (f32 on the CPU).
pub fn supported(t: &Tensor) -> bool {
    t.dtype() == DType::F32 && t.device().is_cpu()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_exp_is_accurate() {
        let mut worst = 0f64;
        let mut x = -87.0f32;
        while x < 88.0 {
            let exact = (x as f64).exp();
            let rel = ((fast_exp(x) as f64 - exact) / exact).abs();
            worst = worst.max(rel);
            x += 0.0137;
        }
        assert!(worst < 3e-7, "worst relative error {worst}");
        assert_eq!(fast_exp(-1000.0), fast_exp(-87.0));
        assert!(fast_exp(0.0) == 1.0);
    }

    #[test]
    fn fast_erf_is_accurate() {
        let mut worst = 0f32;
        let mut x = -6.0f32;
        while x < 6.0 {
            worst = worst.max((fast_erf(x) - candle_core::cpu::erf::erf_f32(x)).abs());
            x += 0.001;
        }
        assert!(worst < 1e-6, "worst absolute error {worst}");
        assert!(fast_erf(0.0).abs() < 1e-7);
    }
}
