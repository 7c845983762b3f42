//! Synthetic data and recall measurement for tests, benchmarks and `cargo xtask bench
//! retrieval`.
//!
//! Real image embeddings are clustered (scenes of one task look alike), and approximate
//! search behaves very differently on clustered than on uniform data, so benchmarks use a
//! Gaussian mixture: `clusters` centres drawn from N(0, I), points at a centre plus
//! N(0, spread^2 I) noise.
//!
//! In many dimensions full-rank noise makes every member of a cluster about equally far
//! from a query (the distances concentrate), so the exact nearest neighbour is barely
//! nearer than hundreds of others. Learned embeddings vary along far fewer directions than
//! they have components; [`ClusteredGaussian::with_intrinsic_dim`] draws the noise in a
//! low-dimensional subspace instead, where nearest neighbours stand out.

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
    /// `[dim, intrinsic]` row-major, entries N(0, 1 / intrinsic); `None` for full-rank noise.
    basis: Option<(usize, Vec<f32>)>,
    seed: u64,
}

impl ClusteredGaussian {
    /// `clusters` centres (at least one) drawn with `seed`; points lie `spread` (per
    /// component standard deviation) around them.
    pub fn new(dim: usize, clusters: usize, spread: f32, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let centres =
            (0..clusters.max(1) * dim).map(|_| rng.sample::<f32, _>(StandardNormal)).collect();
        Self { dim, spread, centres, basis: None, seed }
    }

    /// The same centres as [`ClusteredGaussian::new`], with each point's offset from its
    /// centre `spread * A z`: `z` ~ N(0, I) in `intrinsic` dimensions (at least one) and
    /// `A` one seeded `[dim, intrinsic]` matrix of N(0, 1 / intrinsic) entries shared by
    /// all clusters, so each component still varies by about `spread`.
    pub fn with_intrinsic_dim(
        dim: usize,
        clusters: usize,
        spread: f32,
        intrinsic: usize,
        seed: u64,
    ) -> Self {
        let mut mixture = Self::new(dim, clusters, spread, seed);
        let intrinsic = intrinsic.max(1);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(u64::MAX);
        let scale = (intrinsic as f32).sqrt().recip();
        let basis =
            (0..dim * intrinsic).map(|_| scale * rng.sample::<f32, _>(StandardNormal)).collect();
        mixture.basis = Some((intrinsic, basis));
        mixture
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
        // One point's intrinsic coordinates, reused across points.
        let mut z: Vec<f32> = Vec::new();
        for _ in 0..n {
            let c = rng.random_range(0..clusters);
            let centre = &self.centres[c * self.dim..(c + 1) * self.dim];
            match &self.basis {
                None => out.extend(
                    centre.iter().map(|&x| x + self.spread * rng.sample::<f32, _>(StandardNormal)),
                ),
                Some((intrinsic, basis)) => {
                    z.clear();
                    z.extend((0..*intrinsic).map(|_| rng.sample::<f32, _>(StandardNormal)));
                    out.extend(centre.iter().zip(basis.chunks_exact(*intrinsic)).map(
                        |(&x, row)| {
                            x + self.spread * row.iter().zip(&z).map(|(a, b)| a * b).sum::<f32>()
                        },
                    ));
                }
            }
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

    /// The Gram determinant of three vectors (zero when they are linearly dependent).
    fn gram_det3(v: [&[f32]; 3]) -> f64 {
        let dot = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| f64::from(x * y)).sum();
        let g: Vec<f64> = (0..9).map(|i| dot(v[i / 3], v[i % 3])).collect();
        g[0] * (g[4] * g[8] - g[5] * g[7]) - g[1] * (g[3] * g[8] - g[5] * g[6])
            + g[2] * (g[3] * g[7] - g[4] * g[6])
    }

    #[test]
    fn intrinsic_noise_spans_its_dimension_with_the_same_centres_and_spread() {
        let (dim, spread) = (8, 0.5);
        let low = ClusteredGaussian::with_intrinsic_dim(dim, 1, spread, 2, 3);
        let full = ClusteredGaussian::new(dim, 1, spread, 3);
        assert_eq!(low.centres, full.centres);
        assert_eq!(
            low.sample(5, 0),
            ClusteredGaussian::with_intrinsic_dim(dim, 1, spread, 2, 3).sample(5, 0)
        );
        let offsets = |m: &ClusteredGaussian| -> Vec<Vec<f32>> {
            m.sample(3, 0)
                .chunks_exact(dim)
                .map(|p| p.iter().zip(&m.centres).map(|(x, c)| x - c).collect())
                .collect()
        };
        // Three offsets in a 2-d subspace are dependent; full-rank ones are not.
        let (l, f) = (offsets(&low), offsets(&full));
        let scale = |o: &[Vec<f32>]| {
            o.iter().map(|v| v.iter().map(|x| f64::from(x * x)).sum::<f64>()).product::<f64>()
        };
        assert!(gram_det3([&l[0], &l[1], &l[2]]).abs() < 1e-5 * scale(&l), "rank above 2");
        assert!(gram_det3([&f[0], &f[1], &f[2]]).abs() > 1e-2 * scale(&f), "full rank expected");
        // The components vary by about `spread` on average (2000 points, 64 components:
        // the mean of 64 squared basis rows is within 15 % of 1 by over three sd).
        let (n, dim) = (2000, 64);
        let points = ClusteredGaussian::with_intrinsic_dim(dim, 1, spread, 4, 9).sample(n, 0);
        let centre = &ClusteredGaussian::new(dim, 1, spread, 9).centres;
        let var: f64 = points
            .chunks_exact(dim)
            .flat_map(|p| p.iter().zip(centre).map(|(x, c)| f64::from((x - c) * (x - c))))
            .sum::<f64>()
            / (n * dim) as f64;
        assert!(
            (var.sqrt() - f64::from(spread)).abs() < 0.15 * f64::from(spread),
            "sd {}",
            var.sqrt()
        );
    }
}
