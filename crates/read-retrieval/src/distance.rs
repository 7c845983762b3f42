//! Distances: the metric enum, a fast squared-L2 kernel and its hnsw_rs adaptor.
//!
//! Every search in this crate, exact or approximate, reduces to one kernel: the squared
//! Euclidean distance. Cosine distance is computed on unit vectors, where
//! `|a - b|^2 = 2 - 2 cos(a, b)`, so `1 - cos = |a - b|^2 / 2` and the same kernel (and the
//! same HNSW graph code) serves both metrics.
//!
//! The kernel sums into 32 independent partial sums (four AVX2 registers) without
//! reassociating floating point differently from the portable code: on x86-64 with AVX2 an
//! intrinsics version is picked at run time, elsewhere a plain loop with the same lane layout
//! and the same final reduction runs, so results are bit-identical with and without AVX2.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::error::{Result, RetrievalError};

/// The distance a database is searched under.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Metric {
    /// Euclidean distance `|a - b|`.
    L2,
    /// Cosine distance `1 - a.b / (|a| |b|)`, in [0, 2]. Vectors are normalised when they are
    /// added, so a zero vector is an error.
    Cosine,
}

impl Metric {
    /// Converts the squared L2 distance between two *prepared* vectors (normalised for cosine)
    /// into this metric's distance.
    #[inline]
    pub fn from_squared_l2(self, squared: f32) -> f32 {
        match self {
            Metric::L2 => squared.sqrt(),
            Metric::Cosine => 0.5 * squared,
        }
    }

    /// The distance between two raw (unprepared) vectors of equal length. A zero vector under
    /// [`Metric::Cosine`] has no direction and gives NaN; the indexes reject such vectors up
    /// front.
    pub fn distance(self, a: &[f32], b: &[f32]) -> f32 {
        match self {
            Metric::L2 => squared_l2(a, b).sqrt(),
            Metric::Cosine => {
                let (dot, na, nb) =
                    a.iter().zip(b).fold((0.0f64, 0.0f64, 0.0f64), |acc, (&x, &y)| {
                        let (x, y) = (f64::from(x), f64::from(y));
                        (acc.0 + x * y, acc.1 + x * x, acc.2 + y * y)
                    });
                (1.0 - dot / (na.sqrt() * nb.sqrt())) as f32
            }
        }
    }
}

impl fmt::Display for Metric {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Metric::L2 => "l2",
            Metric::Cosine => "cosine",
        })
    }
}

/// Number of independent partial sums in the kernel: four AVX2 registers of eight lanes.
const LANES: usize = 32;

/// Adds the partial sums in a fixed pairwise order shared by every copy of the kernel.
#[inline(always)]
fn reduce_lanes(mut acc: [f32; LANES]) -> f32 {
    let mut width = LANES / 2;
    while width > 0 {
        for lane in 0..width {
            acc[lane] += acc[lane + width];
        }
        width /= 2;
    }
    acc[0]
}

#[inline(always)]
fn squared_l2_tail(a: &[f32], b: &[f32]) -> f32 {
    let mut tail = 0.0f32;
    for (x, y) in a.iter().zip(b) {
        let d = x - y;
        tail += d * d;
    }
    tail
}

/// The portable kernel: partial sum `l` accumulates the components at positions `l mod 32`
/// of each full 32-component chunk, exactly as the AVX2 kernel's lanes do.
#[inline(always)]
pub(crate) fn squared_l2_portable(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let a_chunks = a.chunks_exact(LANES);
    let b_chunks = b.chunks_exact(LANES);
    let (a_tail, b_tail) = (a_chunks.remainder(), b_chunks.remainder());
    for (ca, cb) in a_chunks.zip(b_chunks) {
        for lane in 0..LANES {
            let d = ca[lane] - cb[lane];
            acc[lane] += d * d;
        }
    }
    reduce_lanes(acc) + squared_l2_tail(a_tail, b_tail)
}

/// The AVX2 kernel: explicit intrinsics, because LLVM's SLP vectoriser turns the portable
/// loop into 128-bit shuffles and spills (measured: no faster than scalar code).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
pub(crate) fn squared_l2_avx2(a: &[f32], b: &[f32]) -> f32 {
    use std::arch::x86_64::{
        __m256, _mm256_add_ps, _mm256_loadu_ps, _mm256_mul_ps, _mm256_setzero_ps, _mm256_storeu_ps,
        _mm256_sub_ps,
    };
    let mut acc: [__m256; 4] = [_mm256_setzero_ps(); 4];
    let a_chunks = a.chunks_exact(LANES);
    let b_chunks = b.chunks_exact(LANES);
    let (a_tail, b_tail) = (a_chunks.remainder(), b_chunks.remainder());
    for (ca, cb) in a_chunks.zip(b_chunks) {
        for (j, sum) in acc.iter_mut().enumerate() {
            // SAFETY: each chunk holds 32 floats, so 8 floats from offset 8 j (j < 4) are in
            // bounds; unaligned loads have no alignment requirement.
            let (x, y) = unsafe {
                (_mm256_loadu_ps(ca.as_ptr().add(8 * j)), _mm256_loadu_ps(cb.as_ptr().add(8 * j)))
            };
            let d = _mm256_sub_ps(x, y);
            *sum = _mm256_add_ps(*sum, _mm256_mul_ps(d, d));
        }
    }
    let mut lanes = [0.0f32; LANES];
    for (j, sum) in acc.iter().enumerate() {
        // SAFETY: `lanes` holds 32 floats; 8 are written from offset 8 j (j < 4).
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr().add(8 * j), *sum) };
    }
    reduce_lanes(lanes) + squared_l2_tail(a_tail, b_tail)
}

/// Whether the AVX2 copy of the kernels may run (detected once, then a cached atomic load).
#[inline]
pub(crate) fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Squared Euclidean distance `sum (a_i - b_i)^2` over the common length of `a` and `b`
/// (callers pass equal lengths).
#[inline]
pub fn squared_l2(a: &[f32], b: &[f32]) -> f32 {
    debug_assert_eq!(a.len(), b.len());
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { squared_l2_avx2(a, b) };
    }
    squared_l2_portable(a, b)
}

/// The hnsw_rs distance used by [`crate::HnswIndex`]: squared L2 through [`squared_l2`].
///
/// hnsw_rs only compares distances, so the square root is never needed inside the graph; the
/// index converts to the metric's distance on the way out. hnsw_rs's own `DistL2` is a scalar
/// loop; this kernel is several times faster (see `docs/performance.md`).
///
/// The type's path is recorded in saved indexes by hnsw_rs and checked on load, so it is part
/// of the on-disk format.
#[derive(Debug, Clone, Copy, Default)]
pub struct SquaredL2;

impl hnsw_rs::prelude::Distance<f32> for SquaredL2 {
    #[inline]
    fn eval(&self, va: &[f32], vb: &[f32]) -> f32 {
        squared_l2(va, vb)
    }
}

/// Checks a flat array of row vectors: positive dimension, whole rows, finite values; for
/// [`Metric::Cosine`] also a non-zero norm. Returns the number of rows.
pub(crate) fn validate_rows(
    what: &'static str,
    values: &[f32],
    dim: usize,
    metric: Metric,
) -> Result<usize> {
    if dim == 0 {
        return Err(RetrievalError::ZeroDimension { what });
    }
    if !values.len().is_multiple_of(dim) {
        return Err(RetrievalError::RaggedInput { what, len: values.len(), dim });
    }
    for (row, vector) in values.chunks_exact(dim).enumerate() {
        if let Some((component, &value)) = vector.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(RetrievalError::NonFinite { what, row, component, value });
        }
        if metric == Metric::Cosine && vector.iter().all(|&v| v == 0.0) {
            return Err(RetrievalError::ZeroNorm { what, row });
        }
    }
    Ok(values.len() / dim)
}

/// Checks one vector of the given dimension, as [`validate_rows`] does.
pub(crate) fn validate_vector(
    what: &'static str,
    vector: &[f32],
    dim: usize,
    metric: Metric,
) -> Result<()> {
    if vector.len() != dim {
        return Err(RetrievalError::ShapeMismatch { what, expected: dim, found: vector.len() });
    }
    validate_rows(what, vector, dim, metric).map(|_| ())
}

/// The form a vector is stored and searched in: itself for L2, unit length for cosine
/// (normalised in f64 so tiny or huge vectors do not under- or overflow).
pub(crate) fn prepare_in_place(vector: &mut [f32], metric: Metric) {
    if metric == Metric::Cosine {
        let norm = vector.iter().map(|&v| f64::from(v) * f64::from(v)).sum::<f64>().sqrt();
        for v in vector.iter_mut() {
            *v = (f64::from(*v) / norm) as f32;
        }
    }
}

/// Prepared copies of a flat array of rows (validated by the caller).
pub(crate) fn prepare_rows(values: &[f32], dim: usize, metric: Metric) -> Vec<f32> {
    let mut out = values.to_vec();
    if metric == Metric::Cosine {
        for row in out.chunks_exact_mut(dim) {
            prepare_in_place(row, metric);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn naive(a: &[f32], b: &[f32]) -> f64 {
        a.iter().zip(b).map(|(&x, &y)| (f64::from(x) - f64::from(y)).powi(2)).sum()
    }

    #[test]
    fn squared_l2_golden_values() {
        assert_eq!(squared_l2(&[], &[]), 0.0);
        assert_eq!(squared_l2(&[1.0, 2.0, 3.0], &[4.0, 6.0, 3.0]), 25.0);
        // 70 components: two full chunks of 32 and a tail of 6, each difference 1.
        let a = vec![1.0f32; 70];
        let b = vec![0.0f32; 70];
        assert_eq!(squared_l2(&a, &b), 70.0);
    }

    #[test]
    fn avx2_and_portable_kernels_agree_bit_for_bit() {
        let a: Vec<f32> = (0..301).map(|i| (i as f32 * 0.37).sin()).collect();
        let b: Vec<f32> = (0..301).map(|i| (i as f32 * 0.11).cos()).collect();
        let portable = squared_l2_portable(&a, &b);
        assert_eq!(squared_l2(&a, &b).to_bits(), portable.to_bits());
    }

    #[test]
    fn cosine_distance_golden_values() {
        assert!((Metric::Cosine.distance(&[1.0, 0.0], &[0.0, 3.0]) - 1.0).abs() < 1e-7);
        assert!((Metric::Cosine.distance(&[1.0, 1.0], &[2.0, 2.0])).abs() < 1e-7);
        assert!((Metric::Cosine.distance(&[1.0, 0.0], &[-5.0, 0.0]) - 2.0).abs() < 1e-7);
        // The prepared form gives the same value through the squared-L2 kernel.
        let mut a = [3.0f32, 4.0];
        let mut b = [4.0f32, -3.0];
        prepare_in_place(&mut a, Metric::Cosine);
        prepare_in_place(&mut b, Metric::Cosine);
        assert!((Metric::Cosine.from_squared_l2(squared_l2(&a, &b)) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn validation_names_the_bad_value() {
        let err = validate_rows("db", &[1.0, f32::NAN, 0.0, 0.0], 2, Metric::L2).unwrap_err();
        assert!(matches!(err, RetrievalError::NonFinite { row: 0, component: 1, .. }), "{err}");
        let err = validate_rows("db", &[1.0, 1.0, 0.0, 0.0], 2, Metric::Cosine).unwrap_err();
        assert!(matches!(err, RetrievalError::ZeroNorm { row: 1, .. }), "{err}");
        let err = validate_rows("db", &[1.0, 1.0, 0.0], 2, Metric::L2).unwrap_err();
        assert!(matches!(err, RetrievalError::RaggedInput { len: 3, dim: 2, .. }), "{err}");
        assert!(matches!(
            validate_rows("db", &[], 0, Metric::L2),
            Err(RetrievalError::ZeroDimension { .. })
        ));
    }

    proptest! {
        #[test]
        fn squared_l2_matches_f64_reference(
            pairs in proptest::collection::vec((-100.0f32..100.0, -100.0f32..100.0), 0..300)
        ) {
            let (a, b): (Vec<f32>, Vec<f32>) = pairs.into_iter().unzip();
            let reference = naive(&a, &b);
            let fast = f64::from(squared_l2(&a, &b));
            prop_assert!((fast - reference).abs() <= 1e-5 * reference.max(1.0));
        }

        #[test]
        fn cosine_via_prepared_vectors_matches_definition(
            pairs in proptest::collection::vec((-10.0f32..10.0, -10.0f32..10.0), 1..100)
        ) {
            let (mut a, mut b): (Vec<f32>, Vec<f32>) = pairs.into_iter().unzip();
            prop_assume!(a.iter().any(|&v| v.abs() > 1e-3) && b.iter().any(|&v| v.abs() > 1e-3));
            let direct = Metric::Cosine.distance(&a, &b);
            prepare_in_place(&mut a, Metric::Cosine);
            prepare_in_place(&mut b, Metric::Cosine);
            let via_kernel = Metric::Cosine.from_squared_l2(squared_l2(&a, &b));
            prop_assert!((direct - via_kernel).abs() < 1e-4, "{direct} vs {via_kernel}");
        }
    }
}
