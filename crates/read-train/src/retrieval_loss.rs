//! An optional retrieval objective for the image encoder of the task-space reverse network.
//!
//! READ retrieves by the trajectory-aligned score (ALGORITHMS.md section 7): the query
//! image's features sampled along a database entry's uv trajectory, against the entry's own
//! image features along the same trajectory, by mean squared difference. In the paper the
//! encoder learns from the reverse objective alone, so nothing asks those features to rank
//! scenes. [`Experimental::retrieval_loss_weight`](crate::Experimental::retrieval_loss_weight)
//! adds an InfoNCE term that does (a departure from the paper, off by default).
//!
//! The candidates of a batch are its B training episodes and their B partners (the motion
//! neighbours Alg. 2 pairs them with, so every image has at least one near demonstration
//! among them). Training image `i` scores every candidate `j` as retrieval would,
//! `d_ij = mean_{l,c} (F_i(uv_j)[l, c] - F_j(uv_j)[l, c])^2`, and the loss is the
//! cross-entropy of `softmax_j(-d_ij / (T mean_j d_ij))` against the candidate whose motion
//! is nearest `i`'s by the motion distance training's neighbours use
//! ([`read_motion::distance`]). A candidate that is episode `i` itself is left out: its
//! score is 0 by construction, and a query is never in its own database. Dividing by the
//! row's mean makes the term independent of the features' scale, which the reverse network
//! reads too.

use candle_core::Tensor;

use crate::error::{PlannerError, Result};

/// Additive logit of a left-out candidate: far below any scaled score, so `exp` gives 0.
const LEFT_OUT_LOGIT: f64 = -1e4;

/// Keeps the mean score away from 0 (a constant feature map scores every candidate 0).
const MEAN_FLOOR: f64 = 1e-12;

/// What each training image should retrieve among a batch's candidates.
#[derive(Debug, Clone, PartialEq)]
pub struct CandidateTargets {
    /// Candidates per image, C.
    pub candidates: usize,
    /// `[B * C]`, row-major by image: 1 where the candidate is the image's own episode.
    pub left_out: Vec<f32>,
    /// For each image, the candidate whose motion is nearest its own (never a left-out one).
    pub positives: Vec<usize>,
}

/// The targets for images of episodes `anchors` among demonstrations `candidates`
/// (episode indices of one set), by the motion feature vectors `motion_features`
/// (`per_motion` numbers per episode, [`read_motion::distance::motion_features`]): the
/// nearest candidate by L2 distance, ties to the first. Fails when an image has no
/// candidate besides its own episode.
pub fn candidate_targets(
    anchors: &[usize],
    candidates: &[usize],
    motion_features: &[f32],
    per_motion: usize,
) -> Result<CandidateTargets> {
    let n = motion_features.len() / per_motion.max(1);
    if let Some(&bad) = anchors.iter().chain(candidates).find(|&&e| e >= n) {
        return Err(PlannerError::InvalidData(format!(
            "episode {bad} has no motion features (the set has {n})"
        )));
    }
    let features = |e: usize| &motion_features[e * per_motion..(e + 1) * per_motion];
    let mut left_out = Vec::with_capacity(anchors.len() * candidates.len());
    let mut positives = Vec::with_capacity(anchors.len());
    for &anchor in anchors {
        let mut best: Option<(usize, f32)> = None;
        for (j, &candidate) in candidates.iter().enumerate() {
            let own = candidate == anchor;
            left_out.push(f32::from(u8::from(own)));
            if own {
                continue;
            }
            let d: f32 = features(anchor)
                .iter()
                .zip(features(candidate))
                .map(|(a, b)| (a - b) * (a - b))
                .sum();
            if best.is_none_or(|(_, bd)| d < bd) {
                best = Some((j, d));
            }
        }
        let (j, _) = best.ok_or_else(|| {
            PlannerError::InvalidData(format!(
                "episode {anchor} has no retrieval candidate but itself"
            ))
        })?;
        positives.push(j);
    }
    Ok(CandidateTargets { candidates: candidates.len(), left_out, positives })
}

/// The retrieval InfoNCE of `probed [B, C, S, d]` (image `i`'s features along candidate
/// `j`'s trajectory) against `own [C, S, d]` (candidate `j`'s features along its own), with
/// `targets` for the same B images and C candidates, at `temperature`. Written with
/// primitives (candle's fused softmax drops gradients); differentiable in both inputs.
pub fn retrieval_info_nce(
    probed: &Tensor,
    own: &Tensor,
    targets: &CandidateTargets,
    temperature: f64,
) -> Result<Tensor> {
    let (b, c, s, d) = probed.dims4()?;
    if own.dims() != [c, s, d] || targets.candidates != c || targets.positives.len() != b {
        return Err(PlannerError::InvalidInput {
            name: "retrieval candidates",
            reason: format!(
                "probed {:?}, own {:?} and targets for {} images of {} candidates disagree",
                probed.dims(),
                own.dims(),
                targets.positives.len(),
                targets.candidates
            ),
        });
    }
    let dev = probed.device();
    let scores = probed.broadcast_sub(&own.unsqueeze(0)?)?.sqr()?.mean(3)?.mean(2)?;
    let left_out = Tensor::from_slice(&targets.left_out, (b, c), dev)?;
    let kept = left_out.affine(-1.0, 1.0)?;
    let mean = ((&scores * &kept)?.sum_keepdim(1)? / kept.sum_keepdim(1)?)?;
    let scale = mean.affine(temperature, temperature * MEAN_FLOOR)?;
    let logits = (scores.broadcast_div(&scale)?.neg()? + left_out.affine(LEFT_OUT_LOGIT, 0.0)?)?;
    let max = logits.max_keepdim(1)?.detach();
    let log_sum = (logits.broadcast_sub(&max)?.exp()?.sum_keepdim(1)?.log()? + &max)?;
    let mut one_hot = vec![0f32; b * c];
    for (i, &p) in targets.positives.iter().enumerate() {
        one_hot[i * c + p] = 1.0;
    }
    let positive = (logits * Tensor::from_vec(one_hot, (b, c), dev)?)?.sum_keepdim(1)?;
    Ok((log_sum - positive)?.mean_all()?)
}

#[cfg(test)]
mod tests {
    use candle_core::{Device, Var};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    fn random(len: usize, rng: &mut ChaCha8Rng) -> Vec<f32> {
        (0..len).map(|_| rng.random_range(-1.0f32..1.0)).collect()
    }

    /// The loss written out in f64 loops.
    fn by_hand(
        probed: &[f32],
        own: &[f32],
        [b, c, s, d]: [usize; 4],
        targets: &CandidateTargets,
        temperature: f64,
    ) -> f64 {
        let mut total = 0.0;
        for i in 0..b {
            let scores: Vec<f64> = (0..c)
                .map(|j| {
                    (0..s * d)
                        .map(|k| {
                            let x = f64::from(probed[(i * c + j) * s * d + k] - own[j * s * d + k]);
                            x * x
                        })
                        .sum::<f64>()
                        / (s * d) as f64
                })
                .collect();
            let kept: Vec<usize> = (0..c).filter(|&j| targets.left_out[i * c + j] == 0.0).collect();
            let mean = kept.iter().map(|&j| scores[j]).sum::<f64>() / kept.len() as f64;
            let logit = |j: usize| -scores[j] / (temperature * mean);
            let log_sum = kept.iter().map(|&j| logit(j).exp()).sum::<f64>().ln();
            total += log_sum - logit(targets.positives[i]);
        }
        total / b as f64
    }

    fn example(rng: &mut ChaCha8Rng) -> (Vec<f32>, Vec<f32>, [usize; 4], CandidateTargets) {
        let dims = [3, 5, 4, 6];
        let [b, c, s, d] = dims;
        let probed = random(b * c * s * d, rng);
        let own = random(c * s * d, rng);
        // Images of episodes 0, 1, 2 among candidates 0, 1, 2 (themselves) and 7, 1.
        let anchors = [0, 1, 2];
        let candidates = [0, 1, 2, 7, 1];
        let features = random(8 * 9, rng);
        let targets = candidate_targets(&anchors, &candidates, &features, 9).unwrap();
        (probed, own, dims, targets)
    }

    #[test]
    fn the_loss_matches_a_hand_computation_and_leaves_out_each_images_own_episode() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (probed, own, dims, targets) = example(&mut rng);
        let [b, c, s, d] = dims;
        // Episode 1 is candidate 1 and candidate 4: both left out for image 1.
        assert_eq!(&targets.left_out[c..2 * c], &[0.0, 1.0, 0.0, 0.0, 1.0]);
        for (i, &p) in targets.positives.iter().enumerate() {
            assert_eq!(targets.left_out[i * c + p], 0.0, "image {i}'s positive is its own episode");
        }
        let dev = Device::Cpu;
        let loss = retrieval_info_nce(
            &Tensor::from_slice(&probed, (b, c, s, d), &dev).unwrap(),
            &Tensor::from_slice(&own, (c, s, d), &dev).unwrap(),
            &targets,
            0.1,
        )
        .unwrap()
        .to_scalar::<f32>()
        .unwrap();
        let expected = by_hand(&probed, &own, dims, &targets, 0.1);
        assert!(
            (f64::from(loss) - expected).abs() < 1e-4 * expected.abs().max(1.0),
            "{loss} against {expected}"
        );
    }

    #[test]
    fn the_loss_ignores_the_features_scale_and_left_out_candidates() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let (probed, own, [b, c, s, d], targets) = example(&mut rng);
        let dev = Device::Cpu;
        let loss = |probed: &[f32], own: &[f32]| {
            retrieval_info_nce(
                &Tensor::from_slice(probed, (b, c, s, d), &dev).unwrap(),
                &Tensor::from_slice(own, (c, s, d), &dev).unwrap(),
                &targets,
                0.1,
            )
            .unwrap()
            .to_scalar::<f32>()
            .unwrap()
        };
        let base = loss(&probed, &own);
        let scaled = |v: &[f32]| v.iter().map(|x| 3.0 * x).collect::<Vec<_>>();
        assert!((loss(&scaled(&probed), &scaled(&own)) - base).abs() < 1e-4);
        // Image 0's features along its own episode (candidate 0) change nothing.
        let mut moved = probed.clone();
        for x in &mut moved[..s * d] {
            *x += 5.0;
        }
        assert!((loss(&moved, &own) - base).abs() < 1e-6);
    }

    #[test]
    fn the_loss_falls_when_the_positive_scores_best_and_has_gradients_on_both_sides() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (probed, own, [b, c, s, d], targets) = example(&mut rng);
        let dev = Device::Cpu;
        // Make each image's features along its positive equal to the positive's own.
        let mut matched = probed.clone();
        for (i, &p) in targets.positives.iter().enumerate() {
            matched[(i * c + p) * s * d..(i * c + p + 1) * s * d]
                .copy_from_slice(&own[p * s * d..(p + 1) * s * d]);
        }
        let value = |probed: &[f32]| {
            let t = Tensor::from_slice(probed, (b, c, s, d), &dev).unwrap();
            let own = Tensor::from_slice(&own, (c, s, d), &dev).unwrap();
            retrieval_info_nce(&t, &own, &targets, 0.1).unwrap().to_scalar::<f32>().unwrap()
        };
        assert!(value(&matched) < 0.1 * value(&probed), "{} {}", value(&matched), value(&probed));
        let probed = Var::from_slice(&probed, (b, c, s, d), &dev).unwrap();
        let own_var = Var::from_slice(&own, (c, s, d), &dev).unwrap();
        let loss =
            retrieval_info_nce(probed.as_tensor(), own_var.as_tensor(), &targets, 0.1).unwrap();
        let grads = loss.backward().unwrap();
        for var in [&probed, &own_var] {
            let g = grads.get(var.as_tensor()).expect("a gradient");
            let g = g.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            assert!(g.iter().all(|x| x.is_finite()) && g.iter().any(|&x| x != 0.0));
        }
    }

    #[test]
    fn an_image_without_another_candidate_or_features_is_refused() {
        let features = vec![0.0; 3 * 9];
        assert!(candidate_targets(&[1], &[1, 1], &features, 9).is_err());
        assert!(candidate_targets(&[0], &[1, 5], &features, 9).is_err());
        let t = candidate_targets(&[0, 1], &[0, 1, 2], &features, 9).unwrap();
        // Ties go to the first candidate that is not the image's own.
        assert_eq!(t.positives, [1, 0]);
    }
}
