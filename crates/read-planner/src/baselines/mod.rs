//! The paper's seven baselines (Table 1): Deterministic, DDPM, VPSDE, R2-Diff and VPSDE+CG
//! on READ's image-conditioned reverse network, VINN and DMO-EBM on its image encoder
//! (and, for DMO-EBM, its STE and transformer) with heads of their own.
//!
//! The first four use [`read_nets::ReverseNet`] unchanged: the ConvNeXt UNet image encoder, STE
//! (image features sampled under each input pose), the transformer and the per-key heads
//! with their skip connection. So a row of Table 1 measures the method (objective and
//! sampler), not a different network. What changes is what the network is asked for:
//!
//! - **Deterministic** regresses the motion directly (READ's pose loss, no diffusion, no
//!   retrieval). Its input motion is a fixed query: the mean motion of the training set at
//!   training time and of the retrieval database at planning time (the same motions when
//!   the database is the training set, as `read-cli train` builds it), at t = 1, so STE
//!   samples the image along the average path. The authors' network instead pools the
//!   image features to 16x16 tokens and decodes a learned query; ours keeps STE so that
//!   the comparison with READ is about the objective.
//! - **DDPM** predicts the noise of the discrete 1000-step linear schedule (Ho et al.,
//!   betas 1e-4 to 0.02) in task space and samples ancestrally from Gaussian noise, 1000
//!   network calls per plan. The noise prediction is read off the reverse network as
//!   `eps^ = Reverse(I, x_k, (k + 1) / K) - x_k` (the heads' output without the skip), so
//!   the network is the same module with the same weights layout.
//! - **VPSDE** predicts the noise of the continuous VP-SDE (beta 0.01 -> 2.0, the authors'
//!   setting), `eps^ = Reverse(I, x_t, t) - x_t`, and samples by integrating the
//!   probability-flow ODE from t = 1 to 1e-3 with read-sde's adaptive RKF45
//!   (rtol = atol = 1e-5), one ODE per plan so that a plan does not depend on its batch.
//!   The number of network calls is the solver's and is reported per plan
//!   ([`crate::PlanTiming::network_calls`]). Note that with beta_max = 2 the marginal at
//!   t = 1 is not N(0, I) (its mean keeps e^{-0.5025} = 0.60 of the clean motion), yet the
//!   sampler starts from N(0, I), as the authors' does.
//! - **R2-Diff** (SDEdit from the retrieved motion): a DDPM whose linear schedule runs from
//!   beta 1e-5 over 1000 steps to an end beta fitted on the training data so that
//!   `alpha_bar_K = sigma^2 / (sigma^2 + d)`, with `sigma = 2` and `d` the largest squared
//!   uv or z gap between a training motion and its nearest other motion (the authors'
//!   `calculate_end`, `TARGET_MODE: max`, `MAX_RANK: 1`; they fit the end beta by gradient
//!   descent on their product, read-sde by bisection). Where the training motions are so
//!   alike that a constant 1e-5 already noises further than that (RW at 200
//!   demonstrations), the schedule is the constant beta that ends at the target instead.
//!   Planning retrieves MR, noises it to
//!   step N (default: all K steps) and denoises ancestrally with the image-conditioned
//!   noise predictor; N = 0 is the retrieved motion alone, as for READ.
//!
//! - **VPSDE+CG**: VPSDE conditioned on the retrieved motion with classifier-free guidance.
//!   Its network ([`read_nets::GuidedReverseNet`]) is the reverse network with a third
//!   token stream, the retrieved motion MR embedded pose by pose (the only network that
//!   differs: a condition needs an input). Training pairs each motion with one of its K = 3
//!   nearest other motions as MR (READ's pairing) and keeps the condition in a batch with
//!   probability 0.9 ([`BaselineSettings::condition_rate`], the authors' rate), dropping
//!   the MR stream otherwise. Planning integrates VPSDE's probability-flow ODE from N(0, I)
//!   with `eps = w eps(x | I, MR) + (1 - w) eps(x | I)`, `w` =
//!   [`BaselineSettings::guidance_weight`] (`read-cli train --guidance-weight`, default 1,
//!   the value the authors evaluate with). Two departures from the authors' code, on
//!   purpose: their guided branch at sampling time feeds MR *without* the image tokens, a
//!   combination their training never shows the network (it always keeps the image), and
//!   they combine as `w a - (1 - w) b`; here the conditional branch is the trained one
//!   (image and MR) and the combination the standard one. Their variant ignores the image
//!   at w = 1, which may be why it is the paper's weakest row (14.6 %); ours is not
//!   expected to reproduce that.
//!
//! For Deterministic, DDPM and VPSDE the planner still retrieves a demonstration: the
//! model directory format holds a database for every method, and the retrieved motion is
//! reported beside the plan as a diagnostic, but the plan does not use it. Its cost is in
//! [`crate::PlanTiming::retrieval`], apart from encoding and refinement.
//!
//! - **VINN** (Pari et al.): a self-supervised image embedding and locally weighted
//!   regression. The network ([`read_nets::ByolNet`]) is READ's image encoder with BYOL's
//!   projector and predictor; the representation is the pixel mean of the encoder's map.
//!   It is trained by BYOL on the database images alone (no motion enters the loss): two
//!   augmented views per image ([`augmented_view`]: the authors' random resized crop of
//!   scale 0.6 to 1, colour jitter 0.8 with probability 0.3, greyscale 0.2, 3x3 blur 0.2; the
//!   jitter has no hue term), the online prediction of one view against the target
//!   projection of the other, symmetrised. The target network is the trainer's weight
//!   average ([`crate::TrainConfig::ema_decay`], [`VinnSettings::target_decay`] 0.99 when
//!   the run gives none), and that average is what the model keeps. Planning embeds the
//!   image, finds the k = 5 nearest database images by mean squared embedding difference
//!   and returns the mean of their motions weighted by `softmax(-d)` ([`locally_weighted_mean`];
//!   the pose values, the 6D rotation included, averaged as they are). The retrieved motion
//!   reported beside the plan is the nearest one. Departures: the authors' embedding is an
//!   ImageNet-pretrained ResNet-50 on RGB (this machine cannot download weights; ours is
//!   trained from scratch on RGB-D), and their code's k is 1.
//! - **DMO-EBM** (Oba and Ukita): an energy model `E(I, M)` ([`read_nets::EnergyNet`]: READ's
//!   image encoder, STE, pose embedding and transformer, the pose tokens' mean through a
//!   scalar head) trained by InfoNCE: for each training image its own motion against 7
//!   other training motions and 8 smooth perturbations of it (offsets drawn at the first,
//!   middle and last pose and interpolated, scale log-uniform in 0.01 to 0.3); the authors
//!   use 31 and 32, with the perturbations decoded from a motion VAE's posterior.
//!   Planning retrieves MR as READ does (trajectory-aligned, on the energy network's image
//!   features) and descends the energy from it for N steps (default 20, N = 0 is MR alone)
//!   by derivative-free search ([`EbmSettings`]: 16 smooth perturbations scored per step,
//!   kept only when lower, scale from 0.1 shrinking by 0.7), because STE is differentiable
//!   in the image features and not in the pixel coordinates, so the energy's gradient
//!   would ignore where the path meets the scene. The authors instead rank every training
//!   motion by the energy and refine the best eight with a separately trained regression
//!   network (their "DMO"), keeping the lowest-energy result; we build the energy model and
//!   its descent, as ALGORITHMS.md describes the method, not that second network.

mod ebm;
mod objective;
mod sample;
mod vinn;

use read_sde::{DdpmConfig, DdpmSchedule, Rkf45, Rkf45Config, VpSdeConfig};
use serde::{Deserialize, Serialize};

use crate::config::Method;
use crate::error::{PlannerError, Result, invalid};

pub use ebm::EbmSettings;
pub(crate) use ebm::{contrastive_loss, descend, other_motions};
pub(crate) use objective::{fit_r2diff_schedule, guided_loss, loss};
pub(crate) use sample::{GuidedPredictor, plan, plan_guided};
pub use vinn::{VinnSettings, augmented_view, locally_weighted_mean};
pub(crate) use vinn::{byol_objective, two_views};

/// DMO-EBM's default number of descent steps (N).
pub const DMO_EBM_DESCENT_STEPS: usize = 20;

/// R2-Diff's schedule: 1000 steps from beta 1e-5, end beta fitted on the training data.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct R2DiffSettings {
    /// Diffusion steps K.
    pub steps: usize,
    /// `beta[0]`.
    pub beta_start: f64,
    /// `sigma` of the fit `alpha_bar_K = sigma^2 / (sigma^2 + d)`.
    pub sigma: f64,
    /// `d` is measured to each training motion's `rank`-th nearest other motion.
    pub rank: usize,
    /// The fitted schedule, set by training (absent before).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fitted: Option<DdpmConfig>,
}

impl Default for R2DiffSettings {
    /// The authors' values: 1000 steps, beta_start 1e-5, sigma 2, rank 1.
    fn default() -> Self {
        R2DiffSettings { steps: 1000, beta_start: 1e-5, sigma: 2.0, rank: 1, fitted: None }
    }
}

/// The processes and solvers of the baselines (ignored by READ, READ-O and READ-L).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BaselineSettings {
    /// DDPM's discrete schedule (Ho et al.: 1000 steps, 1e-4 to 0.02).
    pub ddpm: DdpmConfig,
    /// VPSDE's process (the authors': beta 0.01 to 2.0).
    pub vpsde: VpSdeConfig,
    /// VPSDE's probability-flow ODE solver (rtol = atol = 1e-5).
    pub ode: Rkf45Config,
    /// Where the ODE stops (the authors': 1e-3).
    pub ode_end_time: f64,
    /// R2-Diff's schedule.
    pub r2diff: R2DiffSettings,
    /// VPSDE+CG: the fraction of training batches whose retrieved-motion condition is kept
    /// (the authors' 0.9: dropped from one batch in ten).
    pub condition_rate: f64,
    /// VPSDE+CG: the guidance weight w of `eps = w eps(x | I, MR) + (1 - w) eps(x | I)`;
    /// 1 (the authors' evaluation setting) is the conditional prediction alone, w > 1
    /// pushes towards the retrieved motion.
    pub guidance_weight: f64,
    /// VINN's regression and BYOL augmentations.
    pub vinn: VinnSettings,
    /// DMO-EBM's negatives and descent.
    pub ebm: EbmSettings,
}

impl Default for BaselineSettings {
    fn default() -> Self {
        BaselineSettings {
            ddpm: DdpmConfig::paper(),
            vpsde: VpSdeConfig::authors_code(),
            ode: Rkf45Config::authors(),
            ode_end_time: read_sde::AUTHORS_END_TIME,
            r2diff: R2DiffSettings::default(),
            condition_rate: 0.9,
            guidance_weight: 1.0,
            vinn: VinnSettings::default(),
            ebm: EbmSettings::default(),
        }
    }
}

impl BaselineSettings {
    /// Short schedules for tests: 8-step DDPM and R2-Diff schedules (the same beta range)
    /// and ODE tolerances of 1e-3, so a plan takes a handful of network calls.
    pub fn tiny() -> Self {
        let d = BaselineSettings::default();
        BaselineSettings {
            ddpm: DdpmConfig { steps: 8, ..d.ddpm },
            ode: Rkf45Config::with_tolerances(1e-3, 1e-3),
            r2diff: R2DiffSettings { steps: 8, ..d.r2diff },
            ..d
        }
    }

    /// The network calls per plan a baseline makes by default: 1 (Deterministic), the
    /// schedule's steps (DDPM, R2-Diff), 20 descent steps (DMO-EBM), 0 for VPSDE, whose
    /// adaptive solver picks its own, and for VINN, which only encodes the image.
    pub fn default_inference_steps(&self, method: Method) -> usize {
        match method {
            Method::Deterministic => 1,
            Method::Ddpm => self.ddpm.steps,
            Method::R2Diff => self.r2diff.steps,
            Method::DmoEbm => DMO_EBM_DESCENT_STEPS,
            _ => 0,
        }
    }

    /// Checks the settings and that `steps` (the planner's N) means something for `method`.
    pub(crate) fn validate(&self, method: Method, steps: usize) -> Result<()> {
        self.ddpm.validate()?;
        self.vpsde.validate()?;
        Rkf45::new(self.ode)?;
        if !(self.ode_end_time.is_finite() && self.ode_end_time > 0.0 && self.ode_end_time < 1.0) {
            return Err(invalid(
                "baselines.ode_end_time",
                format!("must lie in (0, 1), got {}", self.ode_end_time),
            ));
        }
        let r = &self.r2diff;
        DdpmConfig { steps: r.steps, beta_start: r.beta_start, beta_end: r.beta_start }
            .validate()?;
        if !(r.sigma.is_finite() && r.sigma > 0.0) {
            return Err(invalid(
                "baselines.r2diff.sigma",
                format!("must be finite and positive, got {}", r.sigma),
            ));
        }
        if !(self.condition_rate.is_finite() && (0.0..=1.0).contains(&self.condition_rate)) {
            return Err(invalid(
                "baselines.condition_rate",
                format!("must be in [0, 1], got {}", self.condition_rate),
            ));
        }
        if !self.guidance_weight.is_finite() {
            return Err(invalid(
                "baselines.guidance_weight",
                format!("must be finite, got {}", self.guidance_weight),
            ));
        }
        if r.rank == 0 {
            return Err(invalid("baselines.r2diff.rank", "must be at least 1"));
        }
        self.vinn.validate()?;
        self.ebm.validate()?;
        if let Some(fitted) = r.fitted {
            fitted.validate()?;
            // A fitted schedule starts at the settings' beta, or is the constant one below
            // it that near-identical motions call for.
            let constant_below =
                fitted.beta_start == fitted.beta_end && fitted.beta_start <= r.beta_start;
            if fitted.steps != r.steps || (fitted.beta_start != r.beta_start && !constant_below) {
                return Err(invalid(
                    "baselines.r2diff.fitted",
                    format!(
                        "a schedule of {} steps from {}, the settings say {} from {}",
                        fitted.steps, fitted.beta_start, r.steps, r.beta_start
                    ),
                ));
            }
        }
        let fixed = |n: usize, what: &str| {
            if steps == n {
                Ok(())
            } else {
                Err(invalid(
                    "inference_steps",
                    format!("{method} makes {n} network calls per plan ({what}), not {steps}"),
                ))
            }
        };
        match method {
            Method::Deterministic => fixed(1, "one regression"),
            Method::Ddpm => fixed(self.ddpm.steps, "one per step of its schedule"),
            Method::Vpsde | Method::VpsdeCg => {
                if steps == 0 {
                    Ok(())
                } else {
                    Err(invalid(
                        "inference_steps",
                        format!(
                            "{method}'s adaptive ODE solver chooses its own steps: N must be 0, \
                             not {steps} (its tolerances are baselines.ode)"
                        ),
                    ))
                }
            }
            Method::R2Diff => {
                if steps <= r.steps {
                    Ok(())
                } else {
                    Err(invalid(
                        "inference_steps",
                        format!(
                            "r2-diff's SDEdit starts at a step between 1 and its schedule's {} \
                             (0: the retrieved motion alone), not {steps}",
                            r.steps
                        ),
                    ))
                }
            }
            Method::Vinn => fixed(0, "it encodes the image and averages its neighbours"),
            // N = 0 is the retrieved motion alone, as for READ.
            Method::Read | Method::ReadO | Method::ReadL | Method::DmoEbm => Ok(()),
        }
    }

    /// The discrete schedule of DDPM or R2-Diff (R2-Diff's once training has fitted it).
    pub(crate) fn schedule(&self, method: Method) -> Result<DdpmSchedule> {
        let config = match method {
            Method::Ddpm => self.ddpm,
            Method::R2Diff => self.r2diff.fitted.ok_or_else(|| {
                PlannerError::InvalidData(
                    "r2-diff's schedule has not been fitted (it is fitted on the training data \
                     when training starts)"
                        .into(),
                )
            })?,
            other => {
                return Err(PlannerError::InvalidData(format!(
                    "{other} has no discrete diffusion schedule"
                )));
            }
        };
        Ok(DdpmSchedule::new(config)?)
    }
}

/// The mean of flat motions of `per_motion` values each (Deterministic's query).
pub(crate) fn mean_of(motions: &[f32], per_motion: usize) -> Result<Vec<f32>> {
    let n = motions.len() / per_motion.max(1);
    if n == 0 || motions.len() != n * per_motion {
        return Err(PlannerError::InvalidData(format!(
            "{} motion values are not a whole number of {per_motion}-value motions",
            motions.len()
        )));
    }
    let mut sum = vec![0.0f64; per_motion];
    for motion in motions.chunks_exact(per_motion) {
        for (s, &x) in sum.iter_mut().zip(motion) {
            *s += f64::from(x);
        }
    }
    Ok(sum.iter().map(|s| (s / n as f64) as f32).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_baseline_accepts_only_its_own_number_of_network_calls() {
        let s = BaselineSettings::default();
        for method in [Method::Deterministic, Method::Ddpm, Method::Vpsde, Method::R2Diff] {
            s.validate(method, s.default_inference_steps(method)).unwrap();
        }
        assert_eq!(s.default_inference_steps(Method::Ddpm), 1000);
        let e = s.validate(Method::Ddpm, 10).unwrap_err().to_string();
        assert!(e.contains("inference_steps") && e.contains("1000"), "{e}");
        assert!(s.validate(Method::Vpsde, 5).unwrap_err().to_string().contains("adaptive"));
        assert!(s.validate(Method::Deterministic, 0).is_err());
        s.validate(Method::R2Diff, 300).unwrap();
        assert!(s.validate(Method::R2Diff, 1001).is_err());
        s.validate(Method::R2Diff, 0).unwrap();
    }

    #[test]
    fn bad_settings_name_the_field() {
        let mut s = BaselineSettings::default();
        s.r2diff.sigma = -1.0;
        assert!(s.validate(Method::R2Diff, 1000).unwrap_err().to_string().contains("sigma"));
        let s = BaselineSettings { ode_end_time: 0.0, ..Default::default() };
        assert!(s.validate(Method::Vpsde, 0).unwrap_err().to_string().contains("ode_end_time"));
        let s = BaselineSettings::default();
        assert!(s.schedule(Method::R2Diff).unwrap_err().to_string().contains("fitted"));
        assert_eq!(s.schedule(Method::Ddpm).unwrap().steps(), 1000);
    }

    #[test]
    fn mean_of_averages_motion_by_motion() {
        assert_eq!(mean_of(&[1.0, 2.0, 3.0, 6.0], 2).unwrap(), vec![2.0, 4.0]);
        assert!(mean_of(&[1.0, 2.0, 3.0], 2).is_err());
        assert!(mean_of(&[], 2).is_err());
    }
}
