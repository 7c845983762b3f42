//! Synthetic data and recall measurement for tests, benchmarks and `cargo xtask bench
//! retrieval`.
//!
//! Real image embeddings are clustered (scenes of one task look alike), and approximate
//! search behaves very differently on clustered than on uniform data, so benchmarks use a
//! Gaussian mixture: `clusters` centres drawn from N(0, I), points at a centre plus
//! N(0, spread^2 I) noise.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::search::Neighbour;

/// A seeded Gaussian mixture in `dim` dimensions.
#[derive(Debug, Clone)]
pub struct ClusteredGaussian {
    dim: usize,
    spread: f32,
    centres: Vec<f32>,
    seed: u64,
}

impl ClusteredGaussian {
    /// `clusters` centres (at least one) drawn with `seed`; points lie `spread` (per
    /// component standard deviation) around them.
    pub fn new(dim: usize, clusters: usize, spread: f32, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let centres =
            (0..clusters.max(1) * dim).map(|_| rng.sample::<f32, _>(StandardNormal)).collect();
        Self { dim, spread, centres, seed }
    }

    /// Vector dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// `n` points as a flat array of rows. Different `stream`s give independent points from
    /// the same mixture (e.g. a database and its queries); the same stream gives the same
    /// points.
    pub fn sample(&self, n: usize, stream: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(stream.wrapping_add(1));
        let clusters = self.centres.len() / self.dim.max(1);
        let mut out = Vec::with_capacity(n * self.dim);
        for _ in 0..n {
            let c = rng.random_range(0..clusters);
            let centre = &self.centres[c * self.dim..(c + 1) * self.dim];
            out.extend(
                centre.iter().map(|&x| x + self.spread * rng.sample::<f32, _>(StandardNormal)),
            );
        }
        out
    }
}

/// Mean recall@k of approximate results against exact ones: the fraction of each exact
/// top-k found in the approximate top-k, averaged over queries. Queries with an empty exact
/// list are skipped; no queries gives 1.
pub fn recall_at_k(approximate: &[Vec<Neighbour>], exact: &[Vec<Neighbour>], k: usize) -> f64 {
    let mut total = 0.0;
    let mut counted = 0usize;
    for (approx, truth) in approximate.iter().zip(exact) {
        let truth = &truth[..k.min(truth.len())];
        if truth.is_empty() {
            continue;
        }
        let approx = &approx[..k.min(approx.len())];
        let hits = truth.iter().filter(|t| approx.iter().any(|a| a.index == t.index)).count();
        total += hits as f64 / truth.len() as f64;
        counted += 1;
    }
    if counted == 0 { 1.0 } else { total / counted as f64 }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids(ids: &[usize]) -> Vec<Neighbour> {
        ids.iter().map(|&index| Neighbour { index, distance: 0.0 }).collect()
    }

    #[test]
    fn recall_golden_values() {
        let exact = vec![ids(&[1, 2, 3]), ids(&[4, 5, 6])];
        let approx = vec![ids(&[1, 3, 9]), ids(&[7, 8, 4])];
        assert_eq!(recall_at_k(&approx, &exact, 1), 0.5);
        assert!((recall_at_k(&approx, &exact, 3) - 0.5).abs() < 1e-12);
        assert_eq!(recall_at_k(&exact, &exact, 3), 1.0);
        assert_eq!(recall_at_k(&[], &[], 3), 1.0);
    }

    #[test]
    fn sampling_is_seeded_and_streams_differ() {
        let mixture = ClusteredGaussian::new(4, 3, 0.1, 7);
        let a = mixture.sample(10, 0);
        assert_eq!(a, ClusteredGaussian::new(4, 3, 0.1, 7).sample(10, 0));
        assert_ne!(a, mixture.sample(10, 1));
        assert_eq!(a.len(), 40);
        assert!(a.iter().all(|v| v.is_finite()));
    }
}
