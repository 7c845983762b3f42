//! The baselines' training objectives, and R2-Diff's schedule fit.

use candle_core::{Device, Tensor};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use read_motion::POSE_DIM;
use read_nets::{Conditioning, GuidedReverseNet, ReverseNet, standard_normal};
use read_retrieval::MotionIndex;
use read_sde::{DdpmConfig, VpSde};

use super::BaselineSettings;
use crate::config::Method;
use crate::data::TrainingSet;
use crate::error::{PlannerError, Result};
use crate::objective::pose_loss;

/// The network's time input for DDPM step `k` (0-based) of `steps`: `(k + 1) / steps`.
pub(super) fn step_time(k: usize, steps: usize) -> f32 {
    (k + 1) as f32 / steps as f32
}

/// The discrete step a training time `t` in (0, 1) stands for: uniform over the steps.
pub(super) fn step_of(t: f32, steps: usize) -> usize {
    ((t * steps as f32) as usize).min(steps - 1)
}

/// Per-row scalars as a `[B, 1, 1]` tensor.
fn column(values: &[f32], device: &Device) -> Result<Tensor> {
    Ok(Tensor::new(values, device)?.reshape((values.len(), 1, 1))?)
}

/// The loss of a baseline on a batch: `images [B, H, W, 4]`, `clean [B, S, 10]`, training
/// times `t` (one per row, in (0, 1)), noise from `rng`. `query [S, 10]` is Deterministic's
/// fixed input motion (the training set's mean).
#[allow(clippy::too_many_arguments)]
pub fn loss(
    method: Method,
    settings: &BaselineSettings,
    network: &ReverseNet,
    images: &Tensor,
    clean: &Tensor,
    query: Option<&Tensor>,
    t: &[f32],
    rng: &mut ChaCha8Rng,
) -> Result<Tensor> {
    let dev = clean.device();
    let (b, s, _) = clean.dims3()?;
    // (mean coefficient, noise coefficient, network time) per row.
    let coefficients: Vec<(f32, f32, f32)> = match method {
        Method::Deterministic => {
            let query = query.ok_or_else(|| {
                PlannerError::InvalidData("deterministic needs its query motion".into())
            })?;
            let input = query.unsqueeze(0)?.broadcast_as((b, s, POSE_DIM))?.contiguous()?;
            let ones = Tensor::ones(b, candle_core::DType::F32, dev)?;
            return pose_loss(&network.forward(images, &input, &ones)?, clean);
        }
        Method::Ddpm | Method::R2Diff => {
            let schedule = settings.schedule(method)?;
            let steps = schedule.steps();
            t.iter()
                .map(|&ti| {
                    let k = step_of(ti, steps);
                    let ab = schedule.alpha_bars()[k];
                    (ab.sqrt() as f32, (1.0 - ab).sqrt() as f32, step_time(k, steps))
                })
                .collect()
        }
        Method::Vpsde => {
            let sde = VpSde::new(settings.vpsde)?;
            t.iter()
                .map(|&ti| {
                    let ti64 = f64::from(ti);
                    (sde.mean_coefficient(ti64) as f32, sde.std(ti64) as f32, ti)
                })
                .collect()
        }
        other => {
            return Err(PlannerError::InvalidData(format!("{other} is not a baseline")));
        }
    };
    let mean: Vec<f32> = coefficients.iter().map(|c| c.0).collect();
    let std: Vec<f32> = coefficients.iter().map(|c| c.1).collect();
    let times: Vec<f32> = coefficients.iter().map(|c| c.2).collect();
    let noise = standard_normal((b, s, POSE_DIM), rng, dev)?;
    let noisy =
        (clean.broadcast_mul(&column(&mean, dev)?)? + noise.broadcast_mul(&column(&std, dev)?)?)?;
    let predicted =
        (network.forward(images, &noisy, &Tensor::new(times.as_slice(), dev)?)? - &noisy)?;
    pose_loss(&predicted, &noise)
}

/// VPSDE+CG's loss: VPSDE's noise objective with the retrieved motions `retrieved
/// [B, S, 10]` as a condition that is kept for the whole batch with probability
/// `settings.condition_rate` and dropped otherwise (the image stays).
#[allow(clippy::too_many_arguments)]
pub fn guided_loss(
    settings: &BaselineSettings,
    network: &GuidedReverseNet,
    images: &Tensor,
    clean: &Tensor,
    retrieved: &Tensor,
    t: &[f32],
    rng: &mut ChaCha8Rng,
) -> Result<Tensor> {
    let dev = clean.device();
    let (b, s, _) = clean.dims3()?;
    let sde = VpSde::new(settings.vpsde)?;
    let mean: Vec<f32> = t.iter().map(|&ti| sde.mean_coefficient(f64::from(ti)) as f32).collect();
    let std: Vec<f32> = t.iter().map(|&ti| sde.std(f64::from(ti)) as f32).collect();
    let conditioning = if rng.random_bool(settings.condition_rate) {
        Conditioning::ImageAndRetrieval
    } else {
        Conditioning::Image
    };
    let noise = standard_normal((b, s, POSE_DIM), rng, dev)?;
    let noisy =
        (clean.broadcast_mul(&column(&mean, dev)?)? + noise.broadcast_mul(&column(&std, dev)?)?)?;
    let out = network.forward(images, &noisy, &Tensor::new(t, dev)?, retrieved, conditioning)?;
    pose_loss(&(out - &noisy)?, &noise)
}

/// R2-Diff's schedule for `set`: `steps` linear betas from `beta_start` to the end beta
/// with `alpha_bar_K = sigma^2 / (sigma^2 + d)`, `d` the largest squared difference in u,
/// v or z between a training motion and its `rank`-th nearest other motion (motion
/// distance of ALGORITHMS.md section 1).
pub fn fit_r2diff_schedule(set: &TrainingSet, settings: &BaselineSettings) -> Result<DdpmConfig> {
    let r = &settings.r2diff;
    if set.len() <= r.rank {
        return Err(PlannerError::InvalidData(format!(
            "{} episodes have no {}-th nearest other motion for r2-diff's schedule",
            set.len(),
            r.rank
        )));
    }
    let features = set.motion_features()?;
    let index = MotionIndex::build(&features, features.len() / set.len(), r.rank)?;
    let mut d = 0.0f64;
    for i in 0..set.len() {
        let j = index.neighbours(i)?[r.rank - 1] as usize;
        let (a, b) = (set.motion_flat(i), set.motion_flat(j));
        for (pa, pb) in a.chunks_exact(POSE_DIM).zip(b.chunks_exact(POSE_DIM)) {
            // u, v and z: the first three values of a pose.
            for c in 0..3 {
                d = d.max(f64::from(pa[c] - pb[c]).powi(2));
            }
        }
    }
    if d <= 0.0 {
        return Err(PlannerError::InvalidData(
            "every training motion equals its nearest neighbour in u, v and z: r2-diff's \
             schedule would add no noise"
                .into(),
        ));
    }
    let target = r.sigma * r.sigma / (r.sigma * r.sigma + d);
    r2diff_config(r.steps, r.beta_start, target)
}

/// The linear schedule from `beta_start` whose final cumulative alpha is `target`; where
/// the training motions lie so close together that even a constant `beta_start` noises
/// further than `target` (RW's motions at 200 demonstrations: `target` 0.994 against
/// 0.990 for 1000 steps at 1e-5), the constant schedule that ends at `target` instead, so
/// that the retrieved motion is still noised only as far as its neighbours call for.
fn r2diff_config(steps: usize, beta_start: f64, target: f64) -> Result<DdpmConfig> {
    let constant = DdpmConfig { steps, beta_start, beta_end: beta_start };
    if target >= constant.final_alpha_bar() {
        return Ok(DdpmConfig::constant_with_final_alpha_bar(steps, target)?);
    }
    Ok(DdpmConfig::with_final_alpha_bar(steps, beta_start, target)?)
}

#[cfg(test)]
mod tests {
    use read_sde::DdpmSchedule;

    use super::*;
    use crate::synthetic;

    #[test]
    fn training_times_cover_every_ddpm_step_once() {
        let steps = 1000;
        let mut hits = vec![0usize; steps];
        for i in 0..steps {
            // The middle of each step's share of (0, 1).
            hits[step_of((i as f32 + 0.5) / steps as f32, steps)] += 1;
        }
        assert!(hits.iter().all(|&h| h == 1));
        assert_eq!(step_of(0.99999, steps), steps - 1);
        assert_eq!(step_time(999, 1000), 1.0);
    }

    #[test]
    fn every_parameter_gets_a_finite_nonzero_gradient_from_each_baseline_loss() {
        use rand::SeedableRng;
        use read_nets::{Preset, ReverseNetConfig, Trainable};

        let set = synthetic::reaching_set(6, [16, 16], 8, 4).unwrap();
        let dev = Device::Cpu;
        let mut cfg = ReverseNetConfig::preset(Preset::Tiny);
        cfg.horizon = set.horizon();
        cfg.image.image_size = set.image_size();
        let mut settings = BaselineSettings::default();
        settings.r2diff.fitted = Some(fit_r2diff_schedule(&set, &settings).unwrap());
        let rows = [0, 3, 5];
        let images = set.images_tensor(&rows, &dev).unwrap();
        let clean = set.motions_tensor(&rows, &dev).unwrap();
        let mean = crate::baselines::mean_of(set.motions_flat(), set.horizon() * POSE_DIM).unwrap();
        let query = Tensor::from_vec(mean, (set.horizon(), POSE_DIM), &dev).unwrap();
        for method in [Method::Deterministic, Method::Ddpm, Method::Vpsde, Method::R2Diff] {
            let net = Trainable::<ReverseNet>::new(&cfg, &dev, 3).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let t = [0.2, 0.5, 0.9];
            let l =
                loss(method, &settings, &net.network, &images, &clean, Some(&query), &t, &mut rng)
                    .unwrap();
            let grads = l.backward().unwrap();
            let data = net.varmap.data().lock().unwrap();
            assert!(!data.is_empty());
            for (name, var) in data.iter() {
                let g = grads
                    .get(var.as_tensor())
                    .unwrap_or_else(|| panic!("{method}: `{name}` received no gradient"));
                let g = g.flatten_all().unwrap().to_vec1::<f32>().unwrap();
                assert!(g.iter().all(|x| x.is_finite()), "{method}: `{name}` non-finite");
                assert!(g.iter().any(|&x| x != 0.0), "{method}: `{name}` all-zero gradient");
            }
        }
    }

    #[test]
    fn r2diff_noises_near_identical_motions_with_a_constant_beta_below_the_start() {
        // 1000 steps at 1e-5 reach 0.990; a target of 0.994 needs less noise than that.
        let config = r2diff_config(1000, 1e-5, 0.994).unwrap();
        assert_eq!(config.beta_start, config.beta_end);
        assert!(config.beta_start > 0.0 && config.beta_start < 1e-5, "{config:?}");
        let schedule = DdpmSchedule::new(config).unwrap();
        let last = *schedule.alpha_bars().last().unwrap();
        assert!((last - 0.994).abs() < 1e-9, "{last}");
        // A model keeps it: the settings accept the constant schedule below their start ...
        let mut settings = BaselineSettings::default();
        settings.r2diff.fitted = Some(config);
        settings.validate(Method::R2Diff, 1000).unwrap();
        // ... and still refuse a rising one from anywhere else.
        settings.r2diff.fitted = Some(DdpmConfig { beta_end: 1e-3, ..config });
        assert!(settings.validate(Method::R2Diff, 1000).is_err());
        // Below the constant schedule's reach the end beta is fitted from 1e-5 upwards.
        let fitted = r2diff_config(1000, 1e-5, 0.5).unwrap();
        assert_eq!(fitted.beta_start, 1e-5);
        assert!(fitted.beta_end > 1e-5);
        assert!(r2diff_config(1000, 1e-5, 1.0).is_err(), "no noise at all is refused");
    }

    #[test]
    fn r2diff_schedule_ends_at_the_fitted_alpha_bar() {
        let set = synthetic::reaching_set(6, [16, 16], 8, 3).unwrap();
        let settings = BaselineSettings::default();
        let fitted = fit_r2diff_schedule(&set, &settings).unwrap();
        // d by hand: the largest squared u, v or z gap to each motion's nearest neighbour.
        let features = set.motion_features().unwrap();
        let index = MotionIndex::build(&features, features.len() / set.len(), 1).unwrap();
        let mut d = 0.0f64;
        for i in 0..set.len() {
            let j = index.neighbours(i).unwrap()[0] as usize;
            for (a, b) in set
                .motion_flat(i)
                .iter()
                .zip(set.motion_flat(j))
                .enumerate()
                .filter_map(|(n, (a, b))| (n % POSE_DIM < 3).then_some((a, b)))
            {
                d = d.max(f64::from(a - b).powi(2));
            }
        }
        assert!(d > 0.0);
        let schedule = DdpmSchedule::new(fitted).unwrap();
        let expected = 4.0 / (4.0 + d);
        let last = *schedule.alpha_bars().last().unwrap();
        assert!((last - expected).abs() < 1e-9, "{last} vs {expected}");
        assert_eq!((fitted.steps, fitted.beta_start), (1000, 1e-5));
    }
}
