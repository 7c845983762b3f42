//! The baselines' processes and solvers: a leaf of the crate, so that the planner config
//! can hold them without importing any baseline's training or sampling.

use read_sde::{DdpmConfig, DdpmSchedule, Rkf45, Rkf45Config, VpSdeConfig};
use serde::{Deserialize, Serialize};

use super::ebm::EbmSettings;
use super::vinn::VinnSettings;
use crate::error::{PlannerError, Result, invalid};
use crate::method::Method;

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
