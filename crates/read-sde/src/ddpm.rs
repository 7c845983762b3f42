//! The discrete DDPM schedule (Ho et al. 2020): linear betas, their alphas and cumulative
//! products, the forward marginal and the Gaussian posterior `q(x_{k-1} | x_k, x_0)`.
//!
//! Steps are indexed `k = 0..steps`; `alpha_bar[k] = prod_{j <= k} (1 - beta[j])`, and
//! "before step 0" is the clean sample (`alpha_bar[-1] = 1`).

use serde::{Deserialize, Serialize};

use crate::error::{SdeError, check_len};

/// A linear beta schedule over `steps` discrete steps.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DdpmConfig {
    /// The number of diffusion steps.
    pub steps: usize,
    /// `beta[0]`.
    pub beta_start: f64,
    /// `beta[steps - 1]`.
    pub beta_end: f64,
}

impl DdpmConfig {
    /// Ho et al.'s schedule, used by the paper's DDPM baseline: 1000 steps, 1e-4 to 0.02.
    pub const fn paper() -> Self {
        Self { steps: 1000, beta_start: 1e-4, beta_end: 0.02 }
    }

    /// A linear schedule whose end beta is fitted (by bisection) so that the final cumulative
    /// alpha equals `final_alpha_bar`: R2-Diff's way of noising a retrieved motion only as far
    /// as its distance to the neighbours calls for.
    pub fn with_final_alpha_bar(
        steps: usize,
        beta_start: f64,
        final_alpha_bar: f64,
    ) -> Result<Self, SdeError> {
        let probe = Self { steps, beta_start, beta_end: beta_start };
        probe.validate()?;
        let unreachable =
            SdeError::UnreachableAlphaBar { target: final_alpha_bar, beta_start, steps };
        // The final alpha_bar falls monotonically as beta_end grows over (beta_start, 1).
        let final_of = |beta_end: f64| Self { beta_end, ..probe }.final_alpha_bar();
        let (mut lo, mut hi) = (beta_start, 1.0);
        if !(final_alpha_bar.is_finite() && final_alpha_bar < final_of(lo) && final_alpha_bar > 0.0)
        {
            return Err(unreachable);
        }
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if final_of(mid) > final_alpha_bar {
                lo = mid
            } else {
                hi = mid
            }
            if hi - lo <= f64::EPSILON * hi {
                break;
            }
        }
        let fitted = Self { beta_end: 0.5 * (lo + hi), ..probe };
        fitted.validate().map_err(|_| unreachable)?;
        Ok(fitted)
    }

    /// The constant schedule (`beta_start = beta_end`) whose final cumulative alpha is
    /// `final_alpha_bar`: `beta = 1 - final_alpha_bar^(1 / steps)`. For a target above what
    /// [`DdpmConfig::with_final_alpha_bar`] reaches from its `beta_start`.
    pub fn constant_with_final_alpha_bar(
        steps: usize,
        final_alpha_bar: f64,
    ) -> Result<Self, SdeError> {
        if !(final_alpha_bar.is_finite() && final_alpha_bar > 0.0 && final_alpha_bar < 1.0) {
            return Err(SdeError::InvalidConfig {
                config: "DdpmConfig",
                field: "final_alpha_bar",
                value: final_alpha_bar,
                reason: "must lie in (0, 1)",
            });
        }
        let beta = -(final_alpha_bar.ln() / steps.max(1) as f64).exp_m1();
        let config = Self { steps, beta_start: beta, beta_end: beta };
        config.validate()?;
        Ok(config)
    }

    /// `alpha_bar` after the last step.
    pub fn final_alpha_bar(&self) -> f64 {
        // Summing logs keeps precision when the product is tiny.
        (0..self.steps).map(|k| (-self.beta(k)).ln_1p()).sum::<f64>().exp()
    }

    /// Checks `steps > 0` and `0 < beta_start <= beta_end < 1`, all finite.
    pub fn validate(&self) -> Result<(), SdeError> {
        const NAME: &str = "DdpmConfig";
        let invalid =
            |field, value, reason| SdeError::InvalidConfig { config: NAME, field, value, reason };
        if self.steps == 0 {
            return Err(invalid("steps", 0.0, "must be at least 1"));
        }
        if !(self.beta_start.is_finite() && self.beta_start > 0.0 && self.beta_start < 1.0) {
            return Err(invalid("beta_start", self.beta_start, "must lie in (0, 1)"));
        }
        if !(self.beta_end.is_finite() && self.beta_end < 1.0) {
            return Err(invalid("beta_end", self.beta_end, "must be < 1"));
        }
        if self.beta_end < self.beta_start {
            return Err(invalid("beta_end", self.beta_end, "must be >= beta_start"));
        }
        Ok(())
    }

    fn beta(&self, k: usize) -> f64 {
        if self.steps == 1 {
            self.beta_start
        } else {
            let frac = k as f64 / (self.steps - 1) as f64;
            self.beta_start + (self.beta_end - self.beta_start) * frac
        }
    }
}

impl Default for DdpmConfig {
    /// [`DdpmConfig::paper`].
    fn default() -> Self {
        Self::paper()
    }
}

/// The tabulated schedule: betas, alphas and cumulative alphas for every step.
#[derive(Debug, Clone, PartialEq)]
pub struct DdpmSchedule {
    config: DdpmConfig,
    betas: Vec<f64>,
    alphas: Vec<f64>,
    alpha_bars: Vec<f64>,
}

impl DdpmSchedule {
    /// Tabulates the schedule after validating `config`.
    pub fn new(config: DdpmConfig) -> Result<Self, SdeError> {
        config.validate()?;
        let betas: Vec<f64> = (0..config.steps).map(|k| config.beta(k)).collect();
        let alphas: Vec<f64> = betas.iter().map(|b| 1.0 - b).collect();
        let alpha_bars = alphas
            .iter()
            .scan(1.0, |prod, a| {
                *prod *= a;
                Some(*prod)
            })
            .collect();
        Ok(Self { config, betas, alphas, alpha_bars })
    }

    /// The configuration this schedule was built from.
    pub fn config(&self) -> DdpmConfig {
        self.config
    }

    /// The number of steps.
    pub fn steps(&self) -> usize {
        self.betas.len()
    }

    /// `beta[k]` for every step.
    pub fn betas(&self) -> &[f64] {
        &self.betas
    }

    /// `alpha[k] = 1 - beta[k]`.
    pub fn alphas(&self) -> &[f64] {
        &self.alphas
    }

    /// `alpha_bar[k] = prod_{j <= k} alpha[j]`.
    pub fn alpha_bars(&self) -> &[f64] {
        &self.alpha_bars
    }

    /// Draws `x_k = sqrt(alpha_bar[k]) x0 + sqrt(1 - alpha_bar[k]) eps` into `out`.
    pub fn sample_marginal(
        &self,
        step: usize,
        clean: &[f64],
        noise: &[f64],
        out: &mut [f64],
    ) -> Result<(), SdeError> {
        self.check_step(step)?;
        check_len("noise", clean.len(), noise.len())?;
        check_len("out", clean.len(), out.len())?;
        let ab = self.alpha_bars[step];
        let (a, s) = (ab.sqrt(), (1.0 - ab).sqrt());
        for ((o, &c), &e) in out.iter_mut().zip(clean).zip(noise) {
            *o = a * c + s * e;
        }
        Ok(())
    }

    /// Inverts the marginal: `x0^ = (x_k - sqrt(1 - alpha_bar[k]) eps^) / sqrt(alpha_bar[k])`.
    pub fn clean_from_noise(
        &self,
        step: usize,
        noisy: &[f64],
        predicted_noise: &[f64],
        out: &mut [f64],
    ) -> Result<(), SdeError> {
        self.check_step(step)?;
        check_len("predicted_noise", noisy.len(), predicted_noise.len())?;
        check_len("out", noisy.len(), out.len())?;
        let ab = self.alpha_bars[step];
        let (a, s) = (ab.sqrt(), (1.0 - ab).sqrt());
        for ((o, &x), &e) in out.iter_mut().zip(noisy).zip(predicted_noise) {
            *o = (x - s * e) / a;
        }
        Ok(())
    }

    /// The two coefficients of the posterior mean, `(on x0, on x_k)`:
    /// `beta[k] sqrt(alpha_bar[k-1]) / (1 - alpha_bar[k])` and
    /// `(1 - alpha_bar[k-1]) sqrt(alpha[k]) / (1 - alpha_bar[k])`.
    pub fn posterior_mean_coefficients(&self, step: usize) -> Result<(f64, f64), SdeError> {
        self.check_step(step)?;
        let ab = self.alpha_bars[step];
        let ab_prev = self.previous_alpha_bar(step);
        let denom = 1.0 - ab;
        Ok((
            self.betas[step] * ab_prev.sqrt() / denom,
            (1.0 - ab_prev) * self.alphas[step].sqrt() / denom,
        ))
    }

    /// The posterior mean of `x_{k-1}` given `x_k` and `x0`, into `out`.
    pub fn posterior_mean(
        &self,
        step: usize,
        clean: &[f64],
        noisy: &[f64],
        out: &mut [f64],
    ) -> Result<(), SdeError> {
        let (c0, ck) = self.posterior_mean_coefficients(step)?;
        check_len("noisy", clean.len(), noisy.len())?;
        check_len("out", clean.len(), out.len())?;
        for ((o, &c), &x) in out.iter_mut().zip(clean).zip(noisy) {
            *o = c0 * c + ck * x;
        }
        Ok(())
    }

    /// The posterior variance `beta[k] (1 - alpha_bar[k-1]) / (1 - alpha_bar[k])`; 0 at step 0.
    pub fn posterior_variance(&self, step: usize) -> Result<f64, SdeError> {
        self.check_step(step)?;
        let ab_prev = self.previous_alpha_bar(step);
        Ok(self.betas[step] * (1.0 - ab_prev) / (1.0 - self.alpha_bars[step]))
    }

    fn previous_alpha_bar(&self, step: usize) -> f64 {
        step.checked_sub(1).map_or(1.0, |k| self.alpha_bars[k])
    }

    fn check_step(&self, step: usize) -> Result<(), SdeError> {
        if step < self.steps() {
            Ok(())
        } else {
            Err(SdeError::StepOutOfRange { step, steps: self.steps() })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn paper() -> DdpmSchedule {
        DdpmSchedule::new(DdpmConfig::paper()).unwrap()
    }

    #[test]
    fn cumulative_alphas_at_first_and_last_step_match_hand_values() {
        let s = paper();
        assert_eq!(s.steps(), 1000);
        assert_relative_eq!(s.alpha_bars()[0], 0.9999, epsilon = 1e-15);
        // beta[1] = 1e-4 + 0.0199 / 999.
        assert_relative_eq!(
            s.alpha_bars()[1],
            0.9999 * (1.0 - (1e-4 + 0.0199 / 999.0)),
            epsilon = 1e-15
        );
        // The end of Ho et al.'s schedule, multiplied out in 50-digit decimal arithmetic.
        assert_relative_eq!(s.alpha_bars()[999], 4.035_829_765_375_683e-5, max_relative = 1e-10);
        assert_relative_eq!(s.betas()[999], 0.02, epsilon = 1e-15);
    }

    #[test]
    fn posterior_at_step_zero_is_the_clean_sample() {
        let s = paper();
        let (c0, ck) = s.posterior_mean_coefficients(0).unwrap();
        assert_relative_eq!(c0, 1.0, epsilon = 1e-12);
        assert_eq!(ck, 0.0);
        assert_eq!(s.posterior_variance(0).unwrap(), 0.0);
        assert_eq!(
            s.posterior_variance(1000),
            Err(SdeError::StepOutOfRange { step: 1000, steps: 1000 })
        );
    }

    #[test]
    fn bad_configs_are_rejected() {
        for (config, field) in [
            (DdpmConfig { steps: 0, ..DdpmConfig::paper() }, "steps"),
            (DdpmConfig { beta_start: 0.0, ..DdpmConfig::paper() }, "beta_start"),
            (DdpmConfig { beta_end: 1.0, ..DdpmConfig::paper() }, "beta_end"),
            (DdpmConfig { beta_end: 1e-5, ..DdpmConfig::paper() }, "beta_end"),
        ] {
            assert!(
                matches!(DdpmSchedule::new(config), Err(SdeError::InvalidConfig { field: f, .. }) if f == field)
            );
        }
    }

    #[test]
    fn fitted_end_beta_reaches_the_target() {
        let config = DdpmConfig::with_final_alpha_bar(100, 1e-4, 0.3).unwrap();
        let s = DdpmSchedule::new(config).unwrap();
        assert_relative_eq!(s.alpha_bars()[99], 0.3, max_relative = 1e-10);
        assert!(matches!(
            DdpmConfig::with_final_alpha_bar(100, 1e-4, 0.999_999),
            Err(SdeError::UnreachableAlphaBar { .. })
        ));
        assert!(DdpmConfig::with_final_alpha_bar(100, 1e-4, 0.0).is_err());
    }

    #[test]
    fn constant_schedule_reaches_a_target_above_the_fitted_ones_reach() {
        let config = DdpmConfig::constant_with_final_alpha_bar(1000, 0.994).unwrap();
        assert_eq!(config.beta_start, config.beta_end);
        // 1 - 0.994^(1/1000) by hand.
        assert_relative_eq!(config.beta_start, 6.018_054_217e-6, max_relative = 1e-9);
        let s = DdpmSchedule::new(config).unwrap();
        assert_relative_eq!(s.alpha_bars()[999], 0.994, max_relative = 1e-12);
        assert_relative_eq!(config.final_alpha_bar(), 0.994, max_relative = 1e-12);
        for bad in [0.0, 1.0, f64::NAN] {
            assert!(DdpmConfig::constant_with_final_alpha_bar(1000, bad).is_err(), "{bad}");
        }
    }

    proptest! {
        #[test]
        fn posterior_is_consistent_with_the_marginals(step in 1usize..1000, x0 in -3.0f64..3.0) {
            // Averaging the posterior over x_k ~ q(x_k | x0) must give q(x_{k-1} | x0):
            // mean sqrt(ab_{k-1}) x0 and variance 1 - ab_{k-1}.
            let s = paper();
            let (c0, ck) = s.posterior_mean_coefficients(step).unwrap();
            let ab = s.alpha_bars()[step];
            let ab_prev = s.alpha_bars()[step - 1];
            let mean = c0 * x0 + ck * ab.sqrt() * x0;
            prop_assert!((mean - ab_prev.sqrt() * x0).abs() < 1e-12);
            let var = ck * ck * (1.0 - ab) + s.posterior_variance(step).unwrap();
            prop_assert!((var - (1.0 - ab_prev)).abs() < 1e-12);
        }

        #[test]
        fn clean_from_noise_inverts_the_marginal(
            step in 0usize..1000, x0 in -3.0f64..3.0, eps in -3.0f64..3.0,
        ) {
            let s = paper();
            let (mut xk, mut back) = ([0.0], [0.0]);
            s.sample_marginal(step, &[x0], &[eps], &mut xk).unwrap();
            s.clean_from_noise(step, &xk, &[eps], &mut back).unwrap();
            prop_assert!((back[0] - x0).abs() < 1e-7);
        }
    }
}
