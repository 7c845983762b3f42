//! Branch-free `exp` and `erf` in f32, so that the loops over slices vectorise.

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
