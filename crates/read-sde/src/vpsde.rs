//! The variance-preserving SDE with a linear beta (Song et al. 2021), the VPSDE baseline.
//!
//! `dx = -beta(t) x / 2 dt + sqrt(beta(t)) dW` with `beta(t) = beta_min + (beta_max - beta_min) t`.
//! The marginal is `N(alpha(t) x0, (1 - alpha(t)^2) I)` with
//! `log alpha(t) = -(beta_max - beta_min) t^2 / 4 - beta_min t / 2`: the path ends near 0,
//! not near a retrieved sample as the IR-SDE's does.

use serde::{Deserialize, Serialize};

use crate::error::{SdeError, check_len, check_positive, check_reverse_step, check_unit_time};

/// The two ends of the linear beta schedule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VpSdeConfig {
    /// `beta(0)`.
    pub beta_min: f64,
    /// `beta(1)`.
    pub beta_max: f64,
}

impl VpSdeConfig {
    /// The authors' VPSDE baseline on motions: beta from 0.01 to 2.0.
    pub const fn authors_code() -> Self {
        Self { beta_min: 0.01, beta_max: 2.0 }
    }

    /// Song et al.'s image setting: beta from 0.1 to 20 (the authors' latent-space runs too).
    pub const fn score_sde() -> Self {
        Self { beta_min: 0.1, beta_max: 20.0 }
    }

    /// Checks both ends are finite and positive and that `beta_max >= beta_min`.
    pub fn validate(&self) -> Result<(), SdeError> {
        const NAME: &str = "VpSdeConfig";
        check_positive(NAME, "beta_min", self.beta_min)?;
        check_positive(NAME, "beta_max", self.beta_max)?;
        if self.beta_max < self.beta_min {
            return Err(SdeError::InvalidConfig {
                config: NAME,
                field: "beta_max",
                value: self.beta_max,
                reason: "must be >= beta_min",
            });
        }
        Ok(())
    }
}

impl Default for VpSdeConfig {
    /// [`VpSdeConfig::authors_code`], the setting the paper's VPSDE baseline ran with.
    fn default() -> Self {
        Self::authors_code()
    }
}

/// A validated VP-SDE. Scalar functions accept any `t`; slice operations require `[0, 1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VpSde {
    config: VpSdeConfig,
}

impl VpSde {
    /// Builds the process after validating `config`.
    pub fn new(config: VpSdeConfig) -> Result<Self, SdeError> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The configuration this process was built from.
    pub fn config(&self) -> VpSdeConfig {
        self.config
    }

    /// `beta(t) = beta_min + (beta_max - beta_min) t`.
    pub fn beta(&self, t: f64) -> f64 {
        let c = &self.config;
        c.beta_min + (c.beta_max - c.beta_min) * t
    }

    /// `log alpha(t) = -integral_0^t beta / 2`.
    pub fn log_mean_coefficient(&self, t: f64) -> f64 {
        let c = &self.config;
        -0.25 * t * t * (c.beta_max - c.beta_min) - 0.5 * t * c.beta_min
    }

    /// `alpha(t)`, the factor on `x0` in the marginal mean.
    pub fn mean_coefficient(&self, t: f64) -> f64 {
        self.log_mean_coefficient(t).exp()
    }

    /// The marginal standard deviation `sqrt(1 - alpha(t)^2)`.
    pub fn std(&self, t: f64) -> f64 {
        (-(2.0 * self.log_mean_coefficient(t)).exp_m1()).max(0.0).sqrt()
    }

    /// The diffusion coefficient `sqrt(beta(t))`.
    pub fn diffusion(&self, t: f64) -> f64 {
        self.beta(t).max(0.0).sqrt()
    }

    /// The marginal mean `alpha(t) x0`, into `out`.
    pub fn mean(&self, t: f64, clean: &[f64], out: &mut [f64]) -> Result<(), SdeError> {
        check_unit_time(t)?;
        check_len("out", clean.len(), out.len())?;
        let a = self.mean_coefficient(t);
        for (o, &c) in out.iter_mut().zip(clean) {
            *o = a * c;
        }
        Ok(())
    }

    /// Draws `x(t) = alpha(t) x0 + std(t) eps` with caller-supplied standard normal `noise`.
    pub fn sample_marginal(
        &self,
        t: f64,
        clean: &[f64],
        noise: &[f64],
        out: &mut [f64],
    ) -> Result<(), SdeError> {
        check_len("noise", clean.len(), noise.len())?;
        self.mean(t, clean, out)?;
        let std = self.std(t);
        for (o, &e) in out.iter_mut().zip(noise) {
            *o += std * e;
        }
        Ok(())
    }

    /// The forward drift `-beta(t) x / 2`, into `out`.
    pub fn drift(&self, t: f64, x: &[f64], out: &mut [f64]) -> Result<(), SdeError> {
        check_unit_time(t)?;
        check_len("out", x.len(), out.len())?;
        let half_beta = 0.5 * self.beta(t);
        for (o, &xi) in out.iter_mut().zip(x) {
            *o = -half_beta * xi;
        }
        Ok(())
    }

    /// The probability-flow ODE's right-hand side `-beta(t) (x + score) / 2`, into `out`.
    pub fn probability_flow_drift(
        &self,
        t: f64,
        x: &[f64],
        score: &[f64],
        out: &mut [f64],
    ) -> Result<(), SdeError> {
        check_unit_time(t)?;
        check_len("score", x.len(), score.len())?;
        check_len("out", x.len(), out.len())?;
        let half_beta = 0.5 * self.beta(t);
        for ((o, &xi), &si) in out.iter_mut().zip(x).zip(score) {
            *o = -half_beta * (xi + si);
        }
        Ok(())
    }

    /// The probability-flow drift for a noise-predicting model: `score = -eps^ / std(t)`.
    /// Fails at t = 0, where std is 0.
    pub fn probability_flow_drift_from_noise(
        &self,
        t: f64,
        x: &[f64],
        predicted_noise: &[f64],
        out: &mut [f64],
    ) -> Result<(), SdeError> {
        check_unit_time(t)?;
        check_len("predicted_noise", x.len(), predicted_noise.len())?;
        check_len("out", x.len(), out.len())?;
        let std = self.std(t);
        if std <= 0.0 {
            return Err(SdeError::ZeroStd { t });
        }
        let half_beta = 0.5 * self.beta(t);
        for ((o, &xi), &ei) in out.iter_mut().zip(x).zip(predicted_noise) {
            *o = -half_beta * (xi - ei / std);
        }
        Ok(())
    }

    /// One Euler-Maruyama step of the reverse SDE
    /// `dx = [-beta x / 2 - beta score] dt + sqrt(beta) dW-bar` from `t` back to `t_next`,
    /// updating `x` in place.
    pub fn reverse_step(
        &self,
        t: f64,
        t_next: f64,
        x: &mut [f64],
        score: &[f64],
        noise: &[f64],
    ) -> Result<(), SdeError> {
        check_reverse_step(t, t_next)?;
        check_len("score", x.len(), score.len())?;
        check_len("noise", x.len(), noise.len())?;
        let dt = t - t_next;
        let beta = self.beta(t);
        let noise_scale = (beta * dt).sqrt();
        for ((xi, &si), &ei) in x.iter_mut().zip(score).zip(noise) {
            let drift = -0.5 * beta * *xi - beta * si;
            *xi += -drift * dt + noise_scale * ei;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    #[test]
    fn default_is_the_authors_motion_setting() {
        let sde = VpSde::new(VpSdeConfig::default()).unwrap();
        assert_eq!(sde.beta(0.0), 0.01);
        assert_eq!(sde.beta(1.0), 2.0);
        // log alpha(1) = -(2.0 - 0.01) / 4 - 0.01 / 2 = -0.5025.
        assert_relative_eq!(sde.log_mean_coefficient(1.0), -0.5025, epsilon = 1e-15);
        assert_relative_eq!(sde.std(1.0), (1.0 - (-1.005f64).exp()).sqrt(), epsilon = 1e-15);
    }

    #[test]
    fn bad_configs_are_rejected() {
        let bad = VpSdeConfig { beta_min: 2.0, beta_max: 1.0 };
        assert!(matches!(VpSde::new(bad), Err(SdeError::InvalidConfig { field: "beta_max", .. })));
        assert!(VpSde::new(VpSdeConfig { beta_min: f64::INFINITY, beta_max: 1.0 }).is_err());
    }

    #[test]
    fn noise_form_of_the_probability_flow_matches_the_score_form() {
        let sde = VpSde::new(VpSdeConfig::score_sde()).unwrap();
        let (t, x, eps) = (0.3, [0.5, -1.0], [0.2, 0.7]);
        let std = sde.std(t);
        let score = [-eps[0] / std, -eps[1] / std];
        let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
        sde.probability_flow_drift(t, &x, &score, &mut a).unwrap();
        sde.probability_flow_drift_from_noise(t, &x, &eps, &mut b).unwrap();
        assert_relative_eq!(a[0], b[0], epsilon = 1e-12);
        assert_relative_eq!(a[1], b[1], epsilon = 1e-12);
        assert_eq!(
            sde.probability_flow_drift_from_noise(0.0, &x, &eps, &mut b),
            Err(SdeError::ZeroStd { t: 0.0 })
        );
    }

    proptest! {
        #[test]
        fn mean_coefficient_decays_at_rate_half_beta(
            beta_min in 0.01f64..1.0, extra in 0.0f64..20.0, t in 0.01f64..0.99,
        ) {
            let sde = VpSde::new(VpSdeConfig { beta_min, beta_max: beta_min + extra }).unwrap();
            let h = 1e-5;
            let slope = (sde.log_mean_coefficient(t + h) - sde.log_mean_coefficient(t - h)) / (2.0 * h);
            prop_assert!((slope + 0.5 * sde.beta(t)).abs() < 1e-7 * (1.0 + sde.beta(t)));
            // Variance preserving: alpha^2 + std^2 = 1.
            prop_assert!((sde.mean_coefficient(t).powi(2) + sde.std(t).powi(2) - 1.0).abs() < 1e-12);
        }
    }
}
