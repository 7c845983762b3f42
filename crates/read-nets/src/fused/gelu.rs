//! Exact GELU with its derivative, dispatched to AVX2 and FMA at run time.

use super::math::{MulAdd, Plain, fast_erf_with, fast_exp_with};
use super::*;
#[cfg(target_arch = "x86_64")]
use super::{has_avx2_fma, math::Fused};

pub(super) const FRAC_1_SQRT_2PI: f32 = 0.398_942_3;

#[inline(always)]
fn phi_cdf_with<A: MulAdd>(x: f32) -> f32 {
    0.5 * (1.0 + fast_erf_with::<A>(x * std::f32::consts::FRAC_1_SQRT_2))
}

/// Exact GELU `x Phi(x)` with derivative `Phi(x) + x phi(x)`.
#[derive(Debug, Clone, Copy)]
pub struct Gelu;

#[inline(always)]
fn gelu_value<A: MulAdd>(v: f32) -> f32 {
    v * phi_cdf_with::<A>(v)
}

#[inline(always)]
fn gelu_grad<A: MulAdd>(v: f32, g: f32) -> f32 {
    let pdf = FRAC_1_SQRT_2PI * fast_exp_with::<A>(-0.5 * v * v);
    g * A::mul_add(v, pdf, phi_cdf_with::<A>(v))
}

#[inline(always)]
fn gelu_forward_generic<A: MulAdd>(x: &[f32], y: &mut [f32]) {
    // Index loops over equal-length slices, not iterator adaptors: `Zip::fold` can stay
    // out of line and would then miss the caller's AVX2 target feature.
    let n = x.len().min(y.len());
    let (x, y) = (&x[..n], &mut y[..n]);
    for i in 0..n {
        y[i] = gelu_value::<A>(x[i]);
    }
}

#[inline(always)]
fn gelu_backward_generic<A: MulAdd>(x: &[f32], g: &[f32], dx: &mut [f32]) {
    let n = x.len().min(g.len()).min(dx.len());
    let (x, g, dx) = (&x[..n], &g[..n], &mut dx[..n]);
    for i in 0..n {
        dx[i] = gelu_grad::<A>(x[i], g[i]);
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn gelu_forward_avx2(x: &[f32], y: &mut [f32]) {
    gelu_forward_generic::<Fused>(x, y)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn gelu_backward_avx2(x: &[f32], g: &[f32], dx: &mut [f32]) {
    gelu_backward_generic::<Fused>(x, g, dx)
}

pub(super) fn gelu_forward_block(x: &[f32], y: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2_fma() {
        // SAFETY: AVX2 and FMA support was checked at run time.
        return unsafe { gelu_forward_avx2(x, y) };
    }
    gelu_forward_generic::<Plain>(x, y)
}

pub(super) fn gelu_backward_block(x: &[f32], g: &[f32], dx: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2_fma() {
        // SAFETY: AVX2 and FMA support was checked at run time.
        return unsafe { gelu_backward_avx2(x, g, dx) };
    }
    gelu_backward_generic::<Plain>(x, g, dx)
}

impl CustomOp1 for Gelu {
    fn name(&self) -> &'static str {
        "read-gelu"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = slice_of(storage, layout)?;
        let mut y = vec![0f32; x.len()];
        if parallel(x.len()) {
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
                if parallel(x.len()) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fused::testing::*;
    use crate::ops::primitive;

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
}
