//! DMO-EBM: an energy model E(I, M) trained contrastively, and the descent of the
//! retrieved motion on it.

use candle_core::Tensor;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use read_motion::POSE_DIM;
use read_nets::{EnergyNet, standard_normal};
use serde::{Deserialize, Serialize};

use crate::error::{PlannerError, Result, invalid};

/// DMO-EBM's settings: the negatives of its InfoNCE objective and the descent.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EbmSettings {
    /// Negatives per positive drawn from the other training motions.
    pub other_negatives: usize,
    /// Negatives per positive made by perturbing it (a smooth random offset).
    pub perturbed_negatives: usize,
    /// The perturbations' scale is drawn log-uniformly from `[min, max]`.
    pub perturbation_std_min: f64,
    /// See `perturbation_std_min`.
    pub perturbation_std_max: f64,
    /// Candidates the descent scores per step around the current motion.
    pub search_candidates: usize,
    /// The first step's perturbation scale (smooth offsets as the training negatives'), in
    /// the units of the flat pose (normalised uv, metres of z, the 6D rotation, the grip).
    pub search_std: f64,
    /// The scale is multiplied by this after every step.
    pub search_shrink: f64,
}

impl Default for EbmSettings {
    /// 7 other motions and 8 perturbed ones per positive (the authors use 31 and 32; a
    /// 2-core CPU affords a quarter), perturbations 0.01 to 0.3; the descent scores 16
    /// candidates per step from scale 0.1, shrinking by 0.7 (the authors' derivative-free
    /// optimiser resamples with a shrinking noise too).
    fn default() -> Self {
        EbmSettings {
            other_negatives: 7,
            perturbed_negatives: 8,
            perturbation_std_min: 0.01,
            perturbation_std_max: 0.3,
            search_candidates: 16,
            search_std: 0.1,
            search_shrink: 0.7,
        }
    }
}

impl EbmSettings {
    pub(crate) fn validate(&self) -> Result<()> {
        if self.other_negatives + self.perturbed_negatives == 0 {
            return Err(invalid(
                "baselines.ebm",
                "a contrastive objective needs at least one negative per positive",
            ));
        }
        let (lo, hi) = (self.perturbation_std_min, self.perturbation_std_max);
        if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
            return Err(invalid(
                "baselines.ebm.perturbation_std_min",
                format!("the perturbation range must satisfy 0 < min <= max, got [{lo}, {hi}]"),
            ));
        }
        if self.search_candidates == 0 {
            return Err(invalid("baselines.ebm.search_candidates", "must be at least 1"));
        }
        if !(self.search_std.is_finite() && self.search_std > 0.0) {
            return Err(invalid(
                "baselines.ebm.search_std",
                format!("must be finite and positive, got {}", self.search_std),
            ));
        }
        if !(self.search_shrink.is_finite()
            && self.search_shrink > 0.0
            && self.search_shrink <= 1.0)
        {
            return Err(invalid(
                "baselines.ebm.search_shrink",
                format!("must be in (0, 1], got {}", self.search_shrink),
            ));
        }
        Ok(())
    }
}

/// Smooth perturbations of `motions [B, S, 10]`: for each of `per` copies of every row, a
/// random offset per pose value drawn at three knots (the first, middle and last pose) and
/// interpolated linearly between them, scaled by a per-copy standard deviation drawn
/// log-uniformly from `[std_min, std_max]`. Returns `[B, per, S, 10]`.
pub fn perturbed(
    motions: &Tensor,
    per: usize,
    [std_min, std_max]: [f64; 2],
    rng: &mut ChaCha8Rng,
) -> Result<Tensor> {
    let (b, s, _) = motions.dims3()?;
    let dev = motions.device();
    let knots = standard_normal((b * per, 3, POSE_DIM), rng, dev)?.to_vec3::<f32>()?;
    let (lo, hi) = (std_min.ln(), std_max.ln());
    let mut offsets = Vec::with_capacity(b * per * s * POSE_DIM);
    for knot in &knots {
        let std = rng.random_range(lo..=hi).exp() as f32;
        for l in 0..s {
            // Position along the motion in [0, 2]: between knots 0-1, then 1-2.
            let x = if s > 1 { 2.0 * l as f32 / (s - 1) as f32 } else { 0.0 };
            let (k, f) = if x < 1.0 { (0, x) } else { (1, x - 1.0) };
            let k1 = (k + 1).min(2);
            for (a, b) in knot[k].iter().zip(&knot[k1]) {
                offsets.push(std * (a * (1.0 - f) + b * f));
            }
        }
    }
    let offsets = Tensor::from_vec(offsets, (b, per, s, POSE_DIM), dev)?;
    Ok(motions.unsqueeze(1)?.broadcast_add(&offsets)?)
}

/// Indices of `count` other motions for each row `rows[i]` of a set of `n` (drawn
/// uniformly, never the row's own motion when `same_set`).
pub fn other_motions(
    rows: &[usize],
    n: usize,
    count: usize,
    same_set: bool,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<usize>> {
    if same_set && n < 2 || n == 0 {
        return Err(PlannerError::InvalidData(format!(
            "{n} training motions leave no other motion to contrast with"
        )));
    }
    let mut out = Vec::with_capacity(rows.len() * count);
    for &row in rows {
        for _ in 0..count {
            let j = if same_set {
                // Uniform over the n - 1 others.
                let j = rng.random_range(0..n - 1);
                if j >= row { j + 1 } else { j }
            } else {
                rng.random_range(0..n)
            };
            out.push(j);
        }
    }
    Ok(out)
}

/// InfoNCE over candidates `[B, Q, S, 10]` whose first is the positive: the cross-entropy
/// of `softmax(-E)` against candidate 0, `mean_b (E_b0 + log sum_q exp(-E_bq))`, written
/// with primitives (candle's fused softmax drops gradients).
pub fn info_nce(network: &EnergyNet, images: &Tensor, candidates: &Tensor) -> Result<Tensor> {
    let energy = network.energy(images, candidates)?;
    let negated = energy.neg()?;
    let max = negated.max_keepdim(1)?.detach();
    let log_sum = (negated.broadcast_sub(&max)?.exp()?.sum_keepdim(1)?.log()? + &max)?;
    let positive = energy.narrow(1, 0, 1)?;
    Ok((positive + log_sum)?.mean_all()?)
}

/// The contrastive loss of a batch: positives `clean [B, S, 10]`, the other motions
/// `others [B * other_negatives, S, 10]` (row-major by positive) and perturbations of
/// each positive drawn from `rng`.
pub fn contrastive_loss(
    network: &EnergyNet,
    settings: &EbmSettings,
    images: &Tensor,
    clean: &Tensor,
    others: &Tensor,
    rng: &mut ChaCha8Rng,
) -> Result<Tensor> {
    let (b, s, _) = clean.dims3()?;
    let mut parts = vec![clean.unsqueeze(1)?];
    if settings.other_negatives > 0 {
        parts.push(others.reshape((b, settings.other_negatives, s, POSE_DIM))?);
    }
    if settings.perturbed_negatives > 0 {
        let range = [settings.perturbation_std_min, settings.perturbation_std_max];
        parts.push(perturbed(clean, settings.perturbed_negatives, range, rng)?);
    }
    info_nce(network, images, &Tensor::cat(&parts, 1)?)
}

/// Descends `E(I, .)` from `start [B, S, 10]` for `steps` steps without gradients (STE's
/// sampling is differentiable in the image features, not in the pixel coordinates, so the
/// energy's gradient would miss how a motion's path meets the scene): each step scores
/// `search_candidates` smooth perturbations of each row's current motion (one batched
/// network call) and moves to the lowest if it is lower than the current; the scale starts
/// at `search_std` and shrinks by `search_shrink`. A row's randomness comes from its own
/// generator, so a plan does not depend on its batch. The returned motions' energies are
/// never above the start's. Returns the motions, their energies and the network calls per
/// row (`steps + 1`; 0 when `steps` is 0).
pub(crate) fn descend(
    network: &EnergyNet,
    features: &Tensor,
    start: &Tensor,
    steps: usize,
    settings: &EbmSettings,
    rngs: &mut [ChaCha8Rng],
) -> Result<(Tensor, Vec<f32>, usize)> {
    if steps == 0 {
        return Ok((start.clone(), Vec::new(), 0));
    }
    let (b, s, _) = start.dims3()?;
    if rngs.len() != b {
        return Err(PlannerError::InvalidData(format!("{} generators for {b} rows", rngs.len())));
    }
    let q = settings.search_candidates;
    let energy = |motions: &Tensor| -> Result<Vec<Vec<f32>>> {
        Ok(network.energy_with_features(features, motions)?.detach().to_vec2::<f32>()?)
    };
    let mut best: Vec<Tensor> =
        (0..b).map(|r| start.narrow(0, r, 1)).collect::<candle_core::Result<_>>()?;
    let mut best_e: Vec<f32> = energy(&start.unsqueeze(1)?)?.into_iter().map(|e| e[0]).collect();
    let mut std = settings.search_std;
    for _ in 0..steps {
        let candidates = best
            .iter()
            .zip(rngs.iter_mut())
            .map(|(m, rng)| perturbed(m, q, [std, std], rng))
            .collect::<Result<Vec<_>>>()?;
        let candidates = Tensor::cat(&candidates, 0)?;
        for (r, row) in energy(&candidates)?.iter().enumerate() {
            let (j, &e) = row
                .iter()
                .enumerate()
                .min_by(|a, b| a.1.total_cmp(b.1))
                .ok_or_else(|| PlannerError::InvalidData("no descent candidates".into()))?;
            if e < best_e[r] {
                best_e[r] = e;
                best[r] = candidates.narrow(0, r, 1)?.narrow(1, j, 1)?.reshape((1, s, POSE_DIM))?;
            }
        }
        std *= settings.search_shrink;
    }
    Ok((Tensor::cat(&best, 0)?, best_e, steps + 1))
}

#[cfg(test)]
mod tests {
    use candle_core::Device;
    use rand::SeedableRng;
    use read_nets::{Preset, ReverseNetConfig, Trainable};

    use super::*;

    #[test]
    fn perturbations_are_smooth_and_scaled() {
        let dev = Device::Cpu;
        let clean = Tensor::zeros((2, 9, POSE_DIM), candle_core::DType::F32, &dev).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let p = perturbed(&clean, 3, [0.1, 0.1], &mut rng).unwrap();
        assert_eq!(p.dims(), &[2, 3, 9, POSE_DIM]);
        let v = p.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        // Piecewise linear in the pose index: pose 1 is the mean of poses 0 and 2... of its
        // segment (knots at poses 0, 4, 8).
        for m in v.chunks_exact(9 * POSE_DIM) {
            for d in 0..POSE_DIM {
                let at = |l: usize| m[l * POSE_DIM + d];
                assert!((at(2) - (at(0) + at(4)) / 2.0).abs() < 1e-5);
                assert!((at(6) - (at(4) + at(8)) / 2.0).abs() < 1e-5);
            }
        }
        let rms = (v.iter().map(|x| x * x).sum::<f32>() / v.len() as f32).sqrt();
        assert!(rms > 0.03 && rms < 0.2, "{rms}");
    }

    #[test]
    fn other_motions_never_pick_the_row_itself() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let picks = other_motions(&[0, 1, 2], 3, 50, true, &mut rng).unwrap();
        for (i, chunk) in picks.chunks_exact(50).enumerate() {
            assert!(chunk.iter().all(|&j| j != i && j < 3));
            assert!(
                chunk.iter().any(|&j| j == (i + 1) % 3) && chunk.iter().any(|&j| j == (i + 2) % 3)
            );
        }
        assert!(other_motions(&[0], 1, 2, true, &mut rng).is_err());
    }

    fn tiny_net() -> (Trainable<EnergyNet>, ReverseNetConfig) {
        let cfg = ReverseNetConfig::preset(Preset::Tiny);
        (Trainable::<EnergyNet>::new(&cfg, &Device::Cpu, 5).unwrap(), cfg)
    }

    #[test]
    fn every_parameter_gets_a_gradient_from_the_contrastive_loss() {
        let (net, cfg) = tiny_net();
        let dev = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let [h, w] = cfg.image.image_size;
        let images = read_nets::uniform((2, h, w, 4), 0.0, 1.0, &mut rng, &dev).unwrap();
        let clean = standard_normal((2, cfg.horizon, POSE_DIM), &mut rng, &dev).unwrap();
        let settings =
            EbmSettings { other_negatives: 2, perturbed_negatives: 2, ..Default::default() };
        let others = standard_normal((4, cfg.horizon, POSE_DIM), &mut rng, &dev).unwrap();
        let loss =
            contrastive_loss(&net.network, &settings, &images, &clean, &others, &mut rng).unwrap();
        // Five candidates with random energies: the loss is near log 5.
        let value = loss.to_scalar::<f32>().unwrap();
        assert!(value.is_finite() && value > 0.0, "{value}");
        let grads = loss.backward().unwrap();
        let data = net.varmap.data().lock().unwrap();
        for (name, var) in data.iter() {
            let g =
                grads.get(var.as_tensor()).unwrap_or_else(|| panic!("`{name}` got no gradient"));
            let g = g.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert!(g.iter().all(|x| x.is_finite()), "`{name}` non-finite");
            assert!(g.iter().any(|&x| x != 0.0), "`{name}` all-zero gradient");
        }
    }

    #[test]
    fn the_descent_lowers_the_energy_never_raises_it_and_each_row_is_its_own() {
        let (net, cfg) = tiny_net();
        let dev = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let [h, w] = cfg.image.image_size;
        let images = read_nets::uniform((3, h, w, 4), 0.0, 1.0, &mut rng, &dev).unwrap();
        let features = net.network.encode_image(&images).unwrap();
        let start =
            (standard_normal((3, cfg.horizon, POSE_DIM), &mut rng, &dev).unwrap() * 0.3).unwrap();
        let energy = |m: &Tensor| {
            net.network
                .energy_with_features(&features, &m.unsqueeze(1).unwrap())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        };
        let initial = energy(&start);
        let settings = EbmSettings::default();
        let rngs =
            |seed: u64| (0..3).map(|r| ChaCha8Rng::seed_from_u64(seed + r)).collect::<Vec<_>>();
        let (out, energies, calls) =
            descend(&net.network, &features, &start, 10, &settings, &mut rngs(7)).unwrap();
        assert_eq!(calls, 11);
        let check = energy(&out);
        for r in 0..3 {
            assert!((check[r] - energies[r]).abs() < 1e-4, "{check:?} vs {energies:?}");
            assert!(energies[r] < initial[r], "row {r}: {} -> {}", initial[r], energies[r]);
        }
        // Row 1 alone, with row 1's generator, ends where it ended in the batch.
        let mut one = vec![ChaCha8Rng::seed_from_u64(8)];
        let (alone, _, _) = descend(
            &net.network,
            &features.narrow(0, 1, 1).unwrap(),
            &start.narrow(0, 1, 1).unwrap(),
            10,
            &settings,
            &mut one,
        )
        .unwrap();
        let (a, b) = (
            alone.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            out.narrow(0, 1, 1).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        );
        assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-5));
        // No steps: the start itself, no calls.
        let (same, _, calls) =
            descend(&net.network, &features, &start, 0, &settings, &mut rngs(7)).unwrap();
        assert_eq!(calls, 0);
        assert_eq!(same.to_vec3::<f32>().unwrap(), start.to_vec3::<f32>().unwrap());
    }
}
