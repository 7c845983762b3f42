//! The mean-reverting IR-SDE that carries a clean sample towards a retrieved one.
//!
//! `dz = theta(t) (zR - z) dt + omega(t) dW`, with a linear `theta(t)` and
//! `omega(t)^2 = 2 lambda^2 theta(t)` (ALGORITHMS.md section 3, paper Eq. 1-4). The
//! stationary law is `N(zR, lambda^2 I)`, and the marginal has a closed form:
//! `z(t) = zR + (z0 - zR) e^{-thetabar(t)} + lambda sqrt(1 - e^{-2 thetabar(t)}) eps`.

use serde::{Deserialize, Serialize};

use crate::error::{SdeError, check_len, check_positive, check_reverse_step, check_unit_time};

/// The IR-SDE's three numbers: `theta` runs linearly from `theta0` (t = 0) to `theta1`
/// (`theta_max`, t = 1), and `lambda` is the stationary standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IrSdeConfig {
    /// `theta(0)`.
    pub theta0: f64,
    /// `theta(1)`, the paper's `theta_max`.
    pub theta1: f64,
    /// The stationary standard deviation `lambda`.
    pub lambda: f64,
}

impl IrSdeConfig {
    /// The paper's values: `theta` from 0.01 to 2.0, `lambda` = 0.5.
    pub const fn paper() -> Self {
        Self { theta0: 0.01, theta1: 2.0, lambda: 0.5 }
    }

    /// The authors' code's choice: it passes `lambda` where `theta0` is expected, so
    /// `theta` runs from `lambda` to `theta1` (0.5 to 2.0 with the paper's numbers).
    pub const fn authors_code() -> Self {
        Self::with_theta0_equal_to_lambda(2.0, 0.5)
    }

    /// A schedule with `theta0 = lambda`, as in the authors' code, for any `theta1` and `lambda`.
    pub const fn with_theta0_equal_to_lambda(theta1: f64, lambda: f64) -> Self {
        Self { theta0: lambda, theta1, lambda }
    }

    /// Checks that every value is finite and positive and that `theta1 >= theta0`.
    pub fn validate(&self) -> Result<(), SdeError> {
        const NAME: &str = "IrSdeConfig";
        check_positive(NAME, "theta0", self.theta0)?;
        check_positive(NAME, "theta1", self.theta1)?;
        check_positive(NAME, "lambda", self.lambda)?;
        if self.theta1 < self.theta0 {
            return Err(SdeError::InvalidConfig {
                config: NAME,
                field: "theta1",
                value: self.theta1,
                reason: "must be >= theta0 (theta increases with t)",
            });
        }
        Ok(())
    }
}

impl Default for IrSdeConfig {
    /// [`IrSdeConfig::paper`].
    fn default() -> Self {
        Self::paper()
    }
}

/// A validated IR-SDE. Scalar schedule functions accept any `t` and extend the formulas
/// beyond `[0, 1]`; the slice operations reject times outside `[0, 1]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IrSde {
    config: IrSdeConfig,
}

impl IrSde {
    /// Builds the process after validating `config`.
    pub fn new(config: IrSdeConfig) -> Result<Self, SdeError> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The configuration this process was built from.
    pub fn config(&self) -> IrSdeConfig {
        self.config
    }

    /// `theta(t) = theta0 + (theta1 - theta0) t`, the mean-reversion rate.
    pub fn theta(&self, t: f64) -> f64 {
        let c = &self.config;
        c.theta0 + (c.theta1 - c.theta0) * t
    }

    /// `thetabar(t) = integral_0^t theta = theta0 t + (theta1 - theta0) t^2 / 2`.
    pub fn thetabar(&self, t: f64) -> f64 {
        let c = &self.config;
        c.theta0 * t + 0.5 * (c.theta1 - c.theta0) * t * t
    }

    /// `e^{-thetabar(t)}`: how much of `z0 - zR` survives at time `t`.
    pub fn mean_coefficient(&self, t: f64) -> f64 {
        (-self.thetabar(t)).exp()
    }

    /// The marginal standard deviation `lambda sqrt(1 - e^{-2 thetabar(t)})`.
    pub fn std(&self, t: f64) -> f64 {
        // expm1 keeps precision for small t, where 1 - e^{-x} would cancel.
        self.config.lambda * (-(-2.0 * self.thetabar(t)).exp_m1()).max(0.0).sqrt()
    }

    /// The marginal variance `lambda^2 (1 - e^{-2 thetabar(t)})` (the paper's `sigma_t`).
    pub fn variance(&self, t: f64) -> f64 {
        self.std(t).powi(2)
    }

    /// The diffusion coefficient `omega(t) = lambda sqrt(2 theta(t))`.
    pub fn diffusion(&self, t: f64) -> f64 {
        self.config.lambda * (2.0 * self.theta(t)).max(0.0).sqrt()
    }

    /// The forward drift `theta(t) (zR - z)`, written into `out`.
    pub fn drift(
        &self,
        t: f64,
        z: &[f64],
        retrieved: &[f64],
        out: &mut [f64],
    ) -> Result<(), SdeError> {
        check_unit_time(t)?;
        check_len("retrieved", z.len(), retrieved.len())?;
        check_len("out", z.len(), out.len())?;
        let theta = self.theta(t);
        for ((o, &zi), &ri) in out.iter_mut().zip(z).zip(retrieved) {
            *o = theta * (ri - zi);
        }
        Ok(())
    }

    /// The marginal mean `zR + (z0 - zR) e^{-thetabar(t)}`, written into `out`.
    pub fn mean(
        &self,
        t: f64,
        clean: &[f64],
        retrieved: &[f64],
        out: &mut [f64],
    ) -> Result<(), SdeError> {
        check_unit_time(t)?;
        check_len("retrieved", clean.len(), retrieved.len())?;
        check_len("out", clean.len(), out.len())?;
        let a = self.mean_coefficient(t);
        for ((o, &c), &r) in out.iter_mut().zip(clean).zip(retrieved) {
            *o = r + (c - r) * a;
        }
        Ok(())
    }

    /// Draws `z(t) = zR + (z0 - zR) e^{-thetabar(t)} + std(t) eps` from the marginal, with
    /// the standard normal `noise` (eps) supplied by the caller, into `out`.
    pub fn sample_marginal(
        &self,
        t: f64,
        clean: &[f64],
        retrieved: &[f64],
        noise: &[f64],
        out: &mut [f64],
    ) -> Result<(), SdeError> {
        check_len("noise", clean.len(), noise.len())?;
        self.mean(t, clean, retrieved, out)?;
        let std = self.std(t);
        for (o, &e) in out.iter_mut().zip(noise) {
            *o += std * e;
        }
        Ok(())
    }

    /// The noise implied by a predicted clean sample:
    /// `eps^ = (z(t) - mean_t(z0^)) / std(t)`, into `out`. Fails at t = 0, where std is 0.
    pub fn noise_from_clean(
        &self,
        t: f64,
        noisy: &[f64],
        predicted_clean: &[f64],
        retrieved: &[f64],
        out: &mut [f64],
    ) -> Result<(), SdeError> {
        check_len("predicted_clean", noisy.len(), predicted_clean.len())?;
        let std = self.nonzero_std(t)?;
        self.mean(t, predicted_clean, retrieved, out)?;
        for (o, &x) in out.iter_mut().zip(noisy) {
            *o = (x - *o) / std;
        }
        Ok(())
    }

    /// The score implied by a predicted clean sample (READ-O, ALGORITHMS.md section 8):
    /// `score = -(z(t) - mean_t(z0^)) / std(t)^2`, into `out`. Fails at t = 0.
    pub fn score_from_clean(
        &self,
        t: f64,
        noisy: &[f64],
        predicted_clean: &[f64],
        retrieved: &[f64],
        out: &mut [f64],
    ) -> Result<(), SdeError> {
        self.noise_from_clean(t, noisy, predicted_clean, retrieved, out)?;
        let std = self.std(t);
        for o in out.iter_mut() {
            *o = -*o / std;
        }
        Ok(())
    }

    /// One Euler-Maruyama step of the reverse-time SDE
    /// `dz = [theta(t) (zR - z) - omega(t)^2 score] dt + omega(t) dW-bar`, from `t` back to
    /// `t_next < t`, updating `z` in place. `score` is evaluated at `(z, t)`; `noise` is
    /// standard normal (pass zeros for a deterministic step).
    pub fn reverse_step(
        &self,
        t: f64,
        t_next: f64,
        z: &mut [f64],
        retrieved: &[f64],
        score: &[f64],
        noise: &[f64],
    ) -> Result<(), SdeError> {
        check_reverse_step(t, t_next)?;
        check_len("retrieved", z.len(), retrieved.len())?;
        check_len("score", z.len(), score.len())?;
        check_len("noise", z.len(), noise.len())?;
        let dt = t - t_next;
        let theta = self.theta(t);
        let g = self.diffusion(t);
        let g2 = g * g;
        let noise_scale = g * dt.sqrt();
        for (((zi, &ri), &si), &ei) in z.iter_mut().zip(retrieved).zip(score).zip(noise) {
            let drift = theta * (ri - *zi) - g2 * si;
            // Time runs backwards, so the step subtracts the reverse drift.
            *zi += -drift * dt + noise_scale * ei;
        }
        Ok(())
    }

    fn nonzero_std(&self, t: f64) -> Result<f64, SdeError> {
        check_unit_time(t)?;
        let std = self.std(t);
        if std > 0.0 { Ok(std) } else { Err(SdeError::ZeroStd { t }) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    fn paper() -> IrSde {
        IrSde::new(IrSdeConfig::paper()).unwrap()
    }

    #[test]
    fn paper_values_at_t_one_match_hand_computation() {
        let sde = paper();
        // thetabar(1) = 0.01 + (2.0 - 0.01) / 2 = 1.005.
        assert_relative_eq!(sde.thetabar(1.0), 1.005, epsilon = 1e-15);
        assert_relative_eq!(sde.mean_coefficient(1.0), 0.366_044_634_804_015, epsilon = 1e-13);
        // 0.5 * sqrt(1 - e^{-2.01}).
        assert_relative_eq!(sde.std(1.0), 0.465_298_647_465_043, epsilon = 1e-13);
        assert_relative_eq!(
            sde.diffusion(1.0),
            0.5 * 2.0_f64.sqrt() * 2.0_f64.sqrt(),
            epsilon = 1e-15
        );
        assert_eq!(sde.std(0.0), 0.0);
        assert_eq!(sde.mean_coefficient(0.0), 1.0);
    }

    #[test]
    fn authors_code_preset_sets_theta0_to_lambda() {
        let c = IrSdeConfig::authors_code();
        assert_eq!((c.theta0, c.theta1, c.lambda), (0.5, 2.0, 0.5));
        assert_eq!(IrSdeConfig::default(), IrSdeConfig::paper());
    }

    #[test]
    fn invalid_configs_are_typed_errors_naming_the_field() {
        let cases = [
            (IrSdeConfig { theta0: 0.0, ..IrSdeConfig::paper() }, "theta0"),
            (IrSdeConfig { theta1: f64::NAN, ..IrSdeConfig::paper() }, "theta1"),
            (IrSdeConfig { lambda: -1.0, ..IrSdeConfig::paper() }, "lambda"),
            (IrSdeConfig { theta0: 3.0, ..IrSdeConfig::paper() }, "theta1"),
        ];
        for (config, expected) in cases {
            match IrSde::new(config) {
                Err(SdeError::InvalidConfig { field, .. }) => assert_eq!(field, expected),
                other => panic!("{config:?} gave {other:?}"),
            }
        }
    }

    #[test]
    fn config_round_trips_through_json() {
        let c = IrSdeConfig::authors_code();
        let json = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<IrSdeConfig>(&json).unwrap(), c);
        assert!(serde_json::from_str::<IrSdeConfig>(r#"{"theta0":1,"theta1":2}"#).is_err());
    }

    #[test]
    fn thetabar_is_the_integral_of_theta() {
        // Composite trapezoid rule, independent of the closed form; error O(h^2).
        for config in [IrSdeConfig::paper(), IrSdeConfig::authors_code()] {
            let sde = IrSde::new(config).unwrap();
            for &t in &[0.1, 0.37, 0.5, 1.0] {
                let n = 20_000;
                let h = t / n as f64;
                let inner: f64 = (1..n).map(|k| sde.theta(k as f64 * h)).sum();
                let integral = h * (0.5 * sde.theta(0.0) + inner + 0.5 * sde.theta(t));
                assert_relative_eq!(sde.thetabar(t), integral, max_relative = 1e-9);
            }
        }
    }

    #[test]
    fn slice_operations_reject_bad_lengths_and_times() {
        let sde = paper();
        let mut out = [0.0; 2];
        assert_eq!(
            sde.sample_marginal(0.5, &[0.0, 1.0], &[0.0], &[0.0, 0.0], &mut out),
            Err(SdeError::LengthMismatch { what: "retrieved", expected: 2, found: 1 })
        );
        assert!(matches!(
            sde.mean(1.5, &[0.0, 1.0], &[0.0, 0.0], &mut out),
            Err(SdeError::TimeOutOfRange { .. })
        ));
        assert_eq!(
            sde.score_from_clean(0.0, &[0.0, 1.0], &[0.0, 0.0], &[0.0, 0.0], &mut out),
            Err(SdeError::ZeroStd { t: 0.0 })
        );
        let mut z = [0.0, 1.0];
        assert!(matches!(
            sde.reverse_step(0.5, 0.6, &mut z, &[0.0; 2], &[0.0; 2], &[0.0; 2]),
            Err(SdeError::InvalidReverseStep { .. })
        ));
    }

    proptest! {
        #[test]
        fn variance_tends_to_lambda_squared_and_is_monotone(
            theta0 in 0.01f64..2.0, extra in 0.0f64..5.0, lambda in 0.05f64..2.0,
            t in 0.0f64..1.0, dt in 1e-6f64..1e-2,
        ) {
            let sde = IrSde::new(IrSdeConfig { theta0, theta1: theta0 + extra, lambda }).unwrap();
            let (v0, v1) = (sde.variance(t), sde.variance((t + dt).min(1.0)));
            prop_assert!(v0 <= v1 + 1e-15);
            prop_assert!(v1 < lambda * lambda);
            // std^2 + (lambda * mean coefficient)^2 = lambda^2 at every t.
            let a = sde.mean_coefficient(t);
            prop_assert!((v0 + (lambda * a).powi(2) - lambda * lambda).abs() < 1e-12);
        }

        #[test]
        fn score_from_the_true_clean_sample_is_minus_noise_over_std(
            t in 1e-3f64..1.0,
            clean in prop::collection::vec(-3.0f64..3.0, 5),
            retrieved in prop::collection::vec(-3.0f64..3.0, 5),
            noise in prop::collection::vec(-3.0f64..3.0, 5),
        ) {
            let sde = paper();
            let mut noisy = vec![0.0; 5];
            sde.sample_marginal(t, &clean, &retrieved, &noise, &mut noisy).unwrap();
            let mut eps = vec![0.0; 5];
            sde.noise_from_clean(t, &noisy, &clean, &retrieved, &mut eps).unwrap();
            let mut score = vec![0.0; 5];
            sde.score_from_clean(t, &noisy, &clean, &retrieved, &mut score).unwrap();
            let std = sde.std(t);
            for i in 0..5 {
                prop_assert!((eps[i] - noise[i]).abs() < 1e-9 * (1.0 + 1.0 / std));
                prop_assert!((score[i] + noise[i] / std).abs() < 1e-9 * (1.0 + 1.0 / (std * std)));
            }
        }

        #[test]
        fn noiseless_reverse_step_with_zero_score_follows_the_mean_reversion_backwards(
            t in 0.1f64..1.0, z0 in -2.0f64..2.0, r in -2.0f64..2.0,
        ) {
            // With score 0 and no noise the step is explicit Euler on dz/dt = theta (r - z)
            // run backwards: z moves away from r by theta |r - z| dt.
            let sde = paper();
            let dt = 1e-3;
            let mut z = [z0];
            sde.reverse_step(t, t - dt, &mut z, &[r], &[0.0], &[0.0]).unwrap();
            let expected = z0 - sde.theta(t) * (r - z0) * dt;
            prop_assert!((z[0] - expected).abs() < 1e-14);
        }
    }
}
