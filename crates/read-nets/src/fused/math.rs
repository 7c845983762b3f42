//! Branch-free `exp` and `erf` in f32, so that the loops over slices vectorise.

/// Multiply-add, fused (one rounding) or plain (two): the kernels are compiled twice, and
/// only the copy compiled with the `fma` target feature may use the fused form (elsewhere
/// `f32::mul_add` is a libm call).
pub(crate) trait MulAdd {
    /// `a * b + c`.
    fn mul_add(a: f32, b: f32, c: f32) -> f32;
}

/// `a.mul_add(b, c)`: one instruction inside functions compiled with the `fma` feature.
#[cfg(target_arch = "x86_64")]
pub(crate) struct Fused;

#[cfg(target_arch = "x86_64")]
impl MulAdd for Fused {
    #[inline(always)]
    fn mul_add(a: f32, b: f32, c: f32) -> f32 {
        a.mul_add(b, c)
    }
}

/// `a * b + c`, two roundings.
pub(crate) struct Plain;

impl MulAdd for Plain {
    #[inline(always)]
    fn mul_add(a: f32, b: f32, c: f32) -> f32 {
        a * b + c
    }
}

/// `e^x` in f32 without branches, so that loops over slices vectorise: range reduction
/// `x = k ln 2 + r`, `|r| <= ln 2 / 2`, a degree-6 Taylor polynomial for `e^r` and the
/// exponent bits for `2^k`. Relative error below 3e-7 for `x` in [-87, 88]; smaller
/// inputs give 0 (or a tiny denormal-free value), larger ones saturate near `f32::MAX`.
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    fast_exp_with::<Plain>(x)
}

/// [`fast_exp`] with its reduction and polynomial evaluated by `A`'s multiply-adds
/// ([`Plain`] gives `fast_exp`'s bits). GELU's AVX2 copy uses [`Fused`]; the attention
/// kernel keeps `fast_exp`, because with `Fused` LLVM no longer vectorised its softmax
/// lanes cleanly.
#[inline(always)]
pub(crate) fn fast_exp_with<A: MulAdd>(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // Round to nearest with the 1.5 * 2^23 trick (f32::round is a libm call on baseline
    // x86-64 and would stop the loop from vectorising).
    const SHIFT: f32 = 12_582_912.0;
    let shifted = x * std::f32::consts::LOG2_E + SHIFT;
    let k = shifted - SHIFT;
    // Two-step ln 2 for an exact-enough reduction.
    let r = A::mul_add(-k, 1.428_606_8e-6, A::mul_add(-k, 0.693_145_75, x));
    let p = A::mul_add(r, 1.0 / 720.0, 1.0 / 120.0);
    let p = A::mul_add(r, p, 1.0 / 24.0);
    let p = A::mul_add(r, p, 1.0 / 6.0);
    let p = A::mul_add(r, p, 0.5);
    let p = A::mul_add(r, A::mul_add(r, p, 1.0), 1.0);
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
    fast_erf_with::<Plain>(x)
}

/// [`fast_erf`] with its polynomials evaluated by `A`'s multiply-adds ([`Plain`] gives
/// `fast_erf`'s bits).
#[inline(always)]
pub(crate) fn fast_erf_with<A: MulAdd>(x: f32) -> f32 {
    let a = x.abs();
    let t = 1.0 / A::mul_add(0.327_591_1, a, 1.0);
    let poly = A::mul_add(t, 1.061_405_4, -1.453_152);
    let poly = A::mul_add(t, poly, 1.421_413_7);
    let poly = A::mul_add(t, poly, -0.284_496_74);
    let poly = A::mul_add(t, poly, 0.254_829_6);
    let y = A::mul_add(-(t * poly), fast_exp_with::<A>(-a * a), 1.0);
    y.copysign(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The worst relative error of `exp` against f64 over [-87, 88].
    fn worst_exp_error(exp: impl Fn(f32) -> f32) -> f64 {
        let mut worst = 0f64;
        let mut x = -87.0f32;
        while x < 88.0 {
            let exact = (x as f64).exp();
            worst = worst.max(((exp(x) as f64 - exact) / exact).abs());
            x += 0.0137;
        }
        worst
    }

    /// The worst absolute error of `erf` against candle's over [-6, 6].
    fn worst_erf_error(erf: impl Fn(f32) -> f32) -> f32 {
        let mut worst = 0f32;
        let mut x = -6.0f32;
        while x < 6.0 {
            worst = worst.max((erf(x) - candle_core::cpu::erf::erf_f32(x)).abs());
            x += 0.001;
        }
        worst
    }

    #[test]
    fn fast_exp_is_accurate() {
        let worst = worst_exp_error(fast_exp);
        assert!(worst < 3e-7, "worst relative error {worst}");
        assert_eq!(fast_exp(-1000.0), fast_exp(-87.0));
        assert!(fast_exp(0.0) == 1.0);
    }

    #[test]
    fn fast_erf_is_accurate() {
        let worst = worst_erf_error(fast_erf);
        assert!(worst < 1e-6, "worst absolute error {worst}");
        assert!(fast_erf(0.0).abs() < 1e-7);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "fma")]
    fn fused_exp(x: f32) -> f32 {
        fast_exp_with::<Fused>(x)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "fma")]
    fn fused_erf(x: f32) -> f32 {
        fast_erf_with::<Fused>(x)
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_fused_multiply_add_forms_are_as_accurate() {
        if !std::is_x86_feature_detected!("fma") {
            return;
        }
        // SAFETY: FMA support was checked above.
        let (exp, erf) = (|x| unsafe { fused_exp(x) }, |x| unsafe { fused_erf(x) });
        let worst = worst_exp_error(exp);
        assert!(worst < 3e-7, "worst relative error {worst}");
        assert!(exp(0.0) == 1.0, "the softmax of one key must be exactly 1");
        let worst = worst_erf_error(erf);
        assert!(worst < 1e-6, "worst absolute error {worst}");
    }
}
