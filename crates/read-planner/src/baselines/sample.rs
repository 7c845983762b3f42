//! The baselines' samplers, written against [`NoisePredictor`] so that tests can drive
//! them with the exact noise predictor of a Gaussian data set.

use std::ops::Range;

use candle_core::Tensor;
use rand_chacha::ChaCha8Rng;
use read_motion::POSE_DIM;
use read_nets::{Conditioning, GuidedReverseNet};
use read_sde::{DdpmSchedule, Rkf45, VpSde};

use super::objective::step_time;
use crate::config::{Method, PlannerConfig};
use crate::error::{PlannerError, Result};
use crate::refine::{Denoiser, TaskSpaceReverse, row_noise};

/// Predicts the noise in `x [B, ..]` at per-row times `t [B]`, for rows `rows` of the batch
/// the predictor was built for (`x` holds just those rows).
pub(crate) trait NoisePredictor {
    fn predict_noise(&self, rows: Range<usize>, x: &Tensor, t: &Tensor) -> Result<Tensor>;
}

/// The reverse network read as a noise predictor: its heads' output without the skip
/// connection, `Reverse(I, x, t) - x`.
impl NoisePredictor for TaskSpaceReverse<'_> {
    fn predict_noise(&self, rows: Range<usize>, x: &Tensor, t: &Tensor) -> Result<Tensor> {
        let features = self.features.narrow(0, rows.start, rows.len())?;
        let rows = TaskSpaceReverse { network: self.network, features: &features };
        Ok((rows.predict_clean(x, t)? - x)?)
    }
}

/// VPSDE+CG's guided noise predictor with a batch's image features and retrieved motions
/// bound in: `w eps(x | I, MR) + (1 - w) eps(x | I)`, each `eps = out - x`.
pub(crate) struct GuidedPredictor<'a> {
    pub network: &'a GuidedReverseNet,
    pub features: &'a Tensor,
    pub retrieved: &'a Tensor,
    pub weight: f64,
}

impl NoisePredictor for GuidedPredictor<'_> {
    fn predict_noise(&self, rows: Range<usize>, x: &Tensor, t: &Tensor) -> Result<Tensor> {
        let features = self.features.narrow(0, rows.start, rows.len())?;
        let retrieved = self.retrieved.narrow(0, rows.start, rows.len())?;
        let eps = |conditioning| -> Result<Tensor> {
            let out =
                self.network.forward_with_features(&features, x, t, &retrieved, conditioning)?;
            Ok((out - x)?.detach())
        };
        let conditional = eps(Conditioning::ImageAndRetrieval)?;
        if self.weight == 1.0 {
            return Ok(conditional);
        }
        let unconditional = eps(Conditioning::Image)?;
        Ok(((conditional * self.weight)? + (unconditional * (1.0 - self.weight))?)?)
    }
}

/// VPSDE+CG's plan: the probability-flow ODE from N(0, I) with the guided predictor.
/// Returns the motions and each row's number of ODE right-hand-side evaluations (each is
/// one network call at w = 1, two otherwise).
pub(crate) fn plan_guided(
    config: &PlannerConfig,
    predictor: &GuidedPredictor<'_>,
    rngs: &mut [ChaCha8Rng],
) -> Result<(Tensor, Vec<usize>)> {
    let settings = &config.baselines;
    let sde = VpSde::new(settings.vpsde)?;
    let solver = Rkf45::new(settings.ode)?;
    let start = row_noise(rngs, &predictor.retrieved.dims()[1..], predictor.retrieved)?;
    let (out, evaluations) = vpsde_ode(predictor, &sde, &solver, settings.ode_end_time, &start)?;
    let per = if predictor.weight == 1.0 { 1 } else { 2 };
    Ok((out, evaluations.into_iter().map(|e| e * per).collect()))
}

/// Ancestral sampling (Ho et al., Alg. 2) from `x` at step `steps_run - 1` down to step 0:
/// `x_{k-1} = (x_k - beta_k / sqrt(1 - alpha_bar_k) eps^) / sqrt(alpha_k) + sqrt(beta~_k) z`,
/// no noise at the last step. One predictor call per step.
pub(crate) fn ddpm_ancestral(
    predictor: &dyn NoisePredictor,
    schedule: &DdpmSchedule,
    x: &Tensor,
    steps_run: usize,
    rngs: &mut [ChaCha8Rng],
) -> Result<Tensor> {
    let b = x.dim(0)?;
    let steps = schedule.steps();
    if steps_run == 0 || steps_run > steps {
        return Err(PlannerError::InvalidInput {
            name: "steps",
            reason: format!("{steps_run} steps of a {steps}-step schedule"),
        });
    }
    let mut x = x.clone();
    for k in (0..steps_run).rev() {
        let t = Tensor::new(vec![step_time(k, steps); b].as_slice(), x.device())?;
        let eps = predictor.predict_noise(0..b, &x, &t)?;
        let (beta, alpha, ab) =
            (schedule.betas()[k], schedule.alphas()[k], schedule.alpha_bars()[k]);
        let mean = ((&x - (eps * (beta / (1.0 - ab).sqrt()))?)? * (1.0 / alpha.sqrt()))?;
        x = if k > 0 {
            let sd = schedule.posterior_variance(k)?.sqrt();
            (mean + (row_noise(rngs, &x.dims()[1..], &x)? * sd)?)?
        } else {
            mean
        };
    }
    Ok(x)
}

/// SDEdit's start: `mr` noised by the schedule's marginal to step `steps_run - 1`, from
/// which [`ddpm_ancestral`] runs `steps_run` steps.
pub(crate) fn sdedit_start(
    schedule: &DdpmSchedule,
    mr: &Tensor,
    steps_run: usize,
    rngs: &mut [ChaCha8Rng],
) -> Result<Tensor> {
    let ab =
        steps_run.checked_sub(1).and_then(|k| schedule.alpha_bars().get(k)).ok_or_else(|| {
            PlannerError::InvalidInput {
                name: "steps",
                reason: format!(
                    "SDEdit from step {steps_run} of a {}-step schedule",
                    schedule.steps()
                ),
            }
        })?;
    let noise = row_noise(rngs, &mr.dims()[1..], mr)?;
    Ok(((mr * ab.sqrt())? + (noise * (1.0 - ab).sqrt())?)?)
}

/// The VP-SDE's probability-flow ODE `dx/dt = -beta(t) (x - eps^ / std(t)) / 2` integrated
/// from `t = 1` to `end` by adaptive RKF45, row by row (each row's steps depend on that
/// row alone). Returns the solutions and each row's number of predictor calls.
pub(crate) fn vpsde_ode(
    predictor: &dyn NoisePredictor,
    sde: &VpSde,
    solver: &Rkf45,
    end: f64,
    x: &Tensor,
) -> Result<(Tensor, Vec<usize>)> {
    let b = x.dim(0)?;
    let row_shape: Vec<usize> = std::iter::once(1).chain(x.dims()[1..].iter().copied()).collect();
    let mut rows = Vec::with_capacity(b);
    let mut calls = Vec::with_capacity(b);
    for i in 0..b {
        let mut y: Vec<f64> = x
            .narrow(0, i, 1)?
            .flatten_all()?
            .to_vec1::<f32>()?
            .into_iter()
            .map(f64::from)
            .collect();
        let stats = solver.try_integrate(
            |t, y: &[f64], dy: &mut [f64]| -> Result<()> {
                let xi = Tensor::from_vec(
                    y.iter().map(|&v| v as f32).collect::<Vec<f32>>(),
                    row_shape.as_slice(),
                    x.device(),
                )?;
                let ti = Tensor::new(&[t as f32], x.device())?;
                let eps: Vec<f64> = predictor
                    .predict_noise(i..i + 1, &xi, &ti)?
                    .flatten_all()?
                    .to_vec1::<f32>()?
                    .into_iter()
                    .map(f64::from)
                    .collect();
                sde.probability_flow_drift_from_noise(t, y, &eps, dy)?;
                Ok(())
            },
            1.0,
            end,
            &mut y,
        )?;
        calls.push(stats.evaluations);
        rows.push(Tensor::from_vec(
            y.into_iter().map(|v| v as f32).collect::<Vec<f32>>(),
            row_shape.as_slice(),
            x.device(),
        )?);
    }
    Ok((Tensor::cat(&rows, 0)?, calls))
}

/// Plans with a baseline: `mr [B, S, 10]` are the retrieved motions (R2-Diff's start),
/// `query [S, 10]` Deterministic's fixed input. Returns the motions and each row's number
/// of network calls.
pub(crate) fn plan(
    config: &PlannerConfig,
    predictor: &TaskSpaceReverse<'_>,
    mr: &Tensor,
    query: Option<&Tensor>,
    rngs: &mut [ChaCha8Rng],
) -> Result<(Tensor, Vec<usize>)> {
    let method = config.method;
    let settings = &config.baselines;
    let (b, s, _) = mr.dims3()?;
    let n = config.inference_steps;
    match method {
        Method::Deterministic => {
            let query = query.ok_or_else(|| {
                PlannerError::InvalidData("deterministic needs its query motion".into())
            })?;
            let input = query.unsqueeze(0)?.broadcast_as((b, s, POSE_DIM))?.contiguous()?;
            let ones = Tensor::ones(b, candle_core::DType::F32, mr.device())?;
            Ok((predictor.predict_clean(&input, &ones)?, vec![1; b]))
        }
        Method::Ddpm => {
            let schedule = settings.schedule(method)?;
            let start = row_noise(rngs, &[s, POSE_DIM], mr)?;
            Ok((ddpm_ancestral(predictor, &schedule, &start, n, rngs)?, vec![n; b]))
        }
        Method::R2Diff if n == 0 => Ok((mr.clone(), vec![0; b])),
        Method::R2Diff => {
            let schedule = settings.schedule(method)?;
            let start = sdedit_start(&schedule, mr, n, rngs)?;
            Ok((ddpm_ancestral(predictor, &schedule, &start, n, rngs)?, vec![n; b]))
        }
        Method::Vpsde => {
            let sde = VpSde::new(settings.vpsde)?;
            let solver = Rkf45::new(settings.ode)?;
            let start = row_noise(rngs, &[s, POSE_DIM], mr)?;
            vpsde_ode(predictor, &sde, &solver, settings.ode_end_time, &start)
        }
        other => Err(PlannerError::InvalidData(format!("{other} is not a baseline"))),
    }
}

#[cfg(test)]
mod tests {
    use candle_core::Device;
    use rand::SeedableRng;
    use read_sde::{DdpmConfig, Rkf45Config, VpSdeConfig};

    use super::*;

    /// Data x0 ~ N(mu, s^2) per element; the marginal at a time with mean coefficient a and
    /// noise coefficient c is N(a mu, a^2 s^2 + c^2), and E[eps | x] = c (x - a mu) / var.
    struct GaussianNoise {
        mu: f64,
        s: f64,
        /// (a, c) for a network time.
        coefficients: Box<dyn Fn(f64) -> (f64, f64)>,
    }

    impl NoisePredictor for GaussianNoise {
        fn predict_noise(&self, _: Range<usize>, x: &Tensor, t: &Tensor) -> Result<Tensor> {
            let t = f64::from(t.to_vec1::<f32>()?[0]);
            let (a, c) = (self.coefficients)(t);
            let var = a * a * self.s * self.s + c * c;
            Ok(x.affine(c / var, -c * a * self.mu / var)?)
        }
    }

    fn moments(x: &Tensor) -> (f64, f64) {
        let v: Vec<f64> =
            x.flatten_all().unwrap().to_vec1::<f32>().unwrap().into_iter().map(f64::from).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64;
        (mean, var)
    }

    #[test]
    fn ddpm_ancestral_sampling_with_the_exact_noise_predictor_recovers_the_data_gaussian() {
        let schedule = DdpmSchedule::new(DdpmConfig::paper()).unwrap();
        let steps = schedule.steps();
        let predictor = ddpm_oracle(&schedule, 0.7, 0.3);
        let mut rngs = vec![ChaCha8Rng::seed_from_u64(3), ChaCha8Rng::seed_from_u64(4)];
        let start = row_noise(
            &mut rngs,
            &[200, POSE_DIM],
            &Tensor::zeros(1, candle_core::DType::F32, &Device::Cpu).unwrap(),
        )
        .unwrap();
        let out = ddpm_ancestral(&predictor, &schedule, &start, steps, &mut rngs).unwrap();
        let (mean, var) = moments(&out);
        // 4000 samples: standard errors 0.005 (mean) and 0.002 (variance).
        assert!((mean - 0.7).abs() < 0.02, "mean {mean}");
        assert!((var - 0.09).abs() < 0.01, "variance {var}");
    }

    /// The DDPM schedule's exact noise predictor for data N(mu, s^2).
    fn ddpm_oracle(schedule: &DdpmSchedule, mu: f64, s: f64) -> GaussianNoise {
        let steps = schedule.steps();
        let ab = schedule.alpha_bars().to_vec();
        GaussianNoise {
            mu,
            s,
            coefficients: Box::new(move |t| {
                // Network time (k + 1) / K back to the step.
                let k = ((t * steps as f64).round() as usize).clamp(1, steps) - 1;
                (ab[k].sqrt(), (1.0 - ab[k]).sqrt())
            }),
        }
    }

    #[test]
    fn sdedit_from_a_data_sample_with_the_exact_predictor_returns_the_data_gaussian() {
        // R2-Diff's path: a "retrieved" sample of the data, noised part of the way and
        // denoised, is again a sample of the data; a short path stays near its start.
        let schedule = DdpmSchedule::new(DdpmConfig::paper()).unwrap();
        let (mu, s) = (-0.4, 0.5);
        let predictor = ddpm_oracle(&schedule, mu, s);
        let mut rngs = vec![ChaCha8Rng::seed_from_u64(8), ChaCha8Rng::seed_from_u64(9)];
        let like = Tensor::zeros(1, candle_core::DType::F32, &Device::Cpu).unwrap();
        let mr = row_noise(&mut rngs, &[200, POSE_DIM], &like).unwrap().affine(s, mu).unwrap();
        let start = sdedit_start(&schedule, &mr, 300, &mut rngs).unwrap();
        let out = ddpm_ancestral(&predictor, &schedule, &start, 300, &mut rngs).unwrap();
        let (mean, var) = moments(&out);
        assert!((mean - mu).abs() < 0.03, "mean {mean}");
        assert!((var - s * s).abs() < 0.02, "variance {var}");
        let start = sdedit_start(&schedule, &mr, 5, &mut rngs).unwrap();
        let near = ddpm_ancestral(&predictor, &schedule, &start, 5, &mut rngs).unwrap();
        let gap =
            (near - &mr).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
        assert!(gap < 0.2, "5 steps moved a sample by {gap}");
        assert!(sdedit_start(&schedule, &mr, 0, &mut rngs).is_err());
        assert!(sdedit_start(&schedule, &mr, 1001, &mut rngs).is_err());
    }

    #[test]
    fn guidance_combines_the_conditional_and_the_image_only_predictions() {
        use read_nets::{Preset, ReverseNetConfig, Trainable};

        let cfg = ReverseNetConfig::preset(Preset::Tiny);
        let dev = Device::Cpu;
        let net = Trainable::<GuidedReverseNet>::new(&cfg, &dev, 4).unwrap();
        let mut rngs = vec![ChaCha8Rng::seed_from_u64(1), ChaCha8Rng::seed_from_u64(2)];
        let like = Tensor::zeros(1, candle_core::DType::F32, &dev).unwrap();
        let [h, w] = cfg.image.image_size;
        let images = row_noise(&mut rngs, &[h, w, 4], &like).unwrap().affine(0.1, 0.5).unwrap();
        let features = net.network.reverse().encode_image(&images).unwrap();
        let retrieved = row_noise(&mut rngs, &[cfg.horizon, POSE_DIM], &like).unwrap();
        let x = row_noise(&mut rngs, &[cfg.horizon, POSE_DIM], &like).unwrap();
        let t = Tensor::new(&[0.3f32, 0.7], &dev).unwrap();
        let at = |weight| {
            let p = GuidedPredictor {
                network: &net.network,
                features: &features,
                retrieved: &retrieved,
                weight,
            };
            p.predict_noise(0..2, &x, &t).unwrap()
        };
        let (c, u) = (at(1.0), at(0.0));
        assert!(
            (&c - &u).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap() > 1e-4,
            "the retrieved motion changes the prediction"
        );
        let expected = ((&c * 3.0).unwrap() - (&u * 2.0).unwrap()).unwrap();
        let gap = (at(3.0) - expected).unwrap().abs().unwrap().max_all().unwrap();
        assert!(gap.to_scalar::<f32>().unwrap() < 1e-4, "{gap}");
    }

    #[test]
    fn vpsde_probability_flow_maps_the_time_one_marginal_to_the_data_gaussian() {
        let sde = VpSde::new(VpSdeConfig::authors_code()).unwrap();
        let solver = Rkf45::new(Rkf45Config::authors()).unwrap();
        let (mu, s) = (0.7, 0.3);
        let predictor = GaussianNoise {
            mu,
            s,
            coefficients: Box::new(move |t| (sde.mean_coefficient(t), sde.std(t))),
        };
        // Start from the exact marginal at t = 1 (with beta_max = 2 it is not N(0, I)).
        let (a, c) = (sde.mean_coefficient(1.0), sde.std(1.0));
        let sd = (a * a * s * s + c * c).sqrt();
        let mut rngs = vec![ChaCha8Rng::seed_from_u64(5), ChaCha8Rng::seed_from_u64(6)];
        let z = row_noise(
            &mut rngs,
            &[200, POSE_DIM],
            &Tensor::zeros(1, candle_core::DType::F32, &Device::Cpu).unwrap(),
        )
        .unwrap();
        let start = z.affine(sd, a * mu).unwrap();
        let (out, calls) = vpsde_ode(&predictor, &sde, &solver, 1e-3, &start).unwrap();
        assert_eq!(calls.len(), 2);
        assert!(calls.iter().all(|&c| c > 6), "{calls:?}");
        // At t = 1e-3 the marginal is N(a mu, a^2 s^2 + c^2) with a ~ 1 - 5e-6, c^2 ~ 1e-5.
        let (a_end, c_end) = (sde.mean_coefficient(1e-3), sde.std(1e-3));
        let (mean, var) = moments(&out);
        assert!((mean - a_end * mu).abs() < 0.02, "mean {mean}");
        assert!((var - (a_end * a_end * s * s + c_end * c_end)).abs() < 0.01, "variance {var}");
        // For Gaussian data the flow is the affine map between the two marginals' standard
        // forms, element by element.
        let scale = ((a_end * a_end * s * s + c_end * c_end) / (sd * sd)).sqrt();
        let expected = start.affine(scale, a_end * mu - scale * a * mu).unwrap();
        let worst = (&out - expected).unwrap().abs().unwrap().max_all().unwrap();
        assert!(worst.to_scalar::<f32>().unwrap() < 1e-3, "{worst}");
        // The flow is deterministic: the same start gives the same end.
        let (again, _) = vpsde_ode(&predictor, &sde, &solver, 1e-3, &start).unwrap();
        assert_eq!(out.to_vec3::<f32>().unwrap(), again.to_vec3::<f32>().unwrap());
    }
}
