//! An adaptive Runge-Kutta-Fehlberg 4(5) solver for `dy/dt = f(t, y)` over `&mut [f64]`.
//!
//! The VPSDE baseline integrates its probability-flow ODE from t = 1 down to 1e-3 with
//! `rtol = atol = 1e-5` (the authors' settings), so the solver runs in either direction.
//! Each step takes Fehlberg's six stages; the difference of the embedded 4th- and 5th-order
//! solutions estimates the local error, and the 5th-order solution is kept (local
//! extrapolation). The error is measured in the RMS norm scaled by
//! `atol + rtol max(|y_old|, |y_new|)`, and the step is accepted when that norm is <= 1.
//! A step budget bounds the work: a problem the solver cannot finish is an error, never a hang.

use serde::{Deserialize, Serialize};

use crate::error::SdeError;

/// Tolerances and limits for [`Rkf45`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rkf45Config {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance.
    pub atol: f64,
    /// The most steps (accepted plus rejected) one integration may take.
    pub max_steps: usize,
    /// The first step's size; `None` picks one from the problem (Hairer et al.'s heuristic).
    pub initial_step: Option<f64>,
}

impl Rkf45Config {
    /// The authors' VPSDE sampler: `rtol = atol = 1e-5`, with a budget of 10 000 steps.
    pub const fn authors() -> Self {
        Self { rtol: 1e-5, atol: 1e-5, max_steps: 10_000, initial_step: None }
    }

    /// The same budget with other tolerances.
    pub const fn with_tolerances(rtol: f64, atol: f64) -> Self {
        Self { rtol, atol, ..Self::authors() }
    }

    /// Checks the tolerances are finite, non-negative and not both zero, the budget is
    /// positive, and any initial step is finite and non-zero.
    pub fn validate(&self) -> Result<(), SdeError> {
        const NAME: &str = "Rkf45Config";
        let invalid =
            |field, value, reason| SdeError::InvalidConfig { config: NAME, field, value, reason };
        for (field, value) in [("rtol", self.rtol), ("atol", self.atol)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(invalid(field, value, "must be finite and >= 0"));
            }
        }
        if self.rtol == 0.0 && self.atol == 0.0 {
            return Err(invalid("atol", 0.0, "rtol and atol cannot both be 0"));
        }
        if self.max_steps == 0 {
            return Err(invalid("max_steps", 0.0, "must be at least 1"));
        }
        if let Some(h) = self.initial_step
            && !(h.is_finite() && h != 0.0)
        {
            return Err(invalid("initial_step", h, "must be finite and non-zero"));
        }
        Ok(())
    }
}

impl Default for Rkf45Config {
    /// [`Rkf45Config::authors`].
    fn default() -> Self {
        Self::authors()
    }
}

/// What an integration cost.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OdeStats {
    /// Steps whose error estimate passed.
    pub accepted_steps: usize,
    /// Steps retried with a smaller size.
    pub rejected_steps: usize,
    /// Calls of the right-hand side.
    pub evaluations: usize,
}

/// A validated adaptive RKF45 solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rkf45 {
    config: Rkf45Config,
}

// Fehlberg's tableau.
const C: [f64; 6] = [0.0, 1.0 / 4.0, 3.0 / 8.0, 12.0 / 13.0, 1.0, 1.0 / 2.0];
const A: [[f64; 5]; 6] = [
    [0.0; 5],
    [1.0 / 4.0, 0.0, 0.0, 0.0, 0.0],
    [3.0 / 32.0, 9.0 / 32.0, 0.0, 0.0, 0.0],
    [1932.0 / 2197.0, -7200.0 / 2197.0, 7296.0 / 2197.0, 0.0, 0.0],
    [439.0 / 216.0, -8.0, 3680.0 / 513.0, -845.0 / 4104.0, 0.0],
    [-8.0 / 27.0, 2.0, -3544.0 / 2565.0, 1859.0 / 4104.0, -11.0 / 40.0],
];
const B5: [f64; 6] =
    [16.0 / 135.0, 0.0, 6656.0 / 12825.0, 28561.0 / 56430.0, -9.0 / 50.0, 2.0 / 55.0];
const B4: [f64; 6] = [25.0 / 216.0, 0.0, 1408.0 / 2565.0, 2197.0 / 4104.0, -1.0 / 5.0, 0.0];

/// Step-size control: never grow more than 5x or shrink more than 5x at once.
const SAFETY: f64 = 0.9;
const MAX_FACTOR: f64 = 5.0;
const MIN_FACTOR: f64 = 0.2;

impl Rkf45 {
    /// Builds the solver after validating `config`.
    pub fn new(config: Rkf45Config) -> Result<Self, SdeError> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The configuration this solver was built from.
    pub fn config(&self) -> Rkf45Config {
        self.config
    }

    /// Integrates `dy/dt = f(t, y)` from `t0` to `t1` (either direction), overwriting `y`
    /// with the solution at `t1`. `f(t, y, dy)` writes the derivative into `dy`.
    pub fn integrate<F>(
        &self,
        mut f: F,
        t0: f64,
        t1: f64,
        y: &mut [f64],
    ) -> Result<OdeStats, SdeError>
    where
        F: FnMut(f64, &[f64], &mut [f64]),
    {
        self.try_integrate(
            |t, y: &[f64], dy: &mut [f64]| {
                f(t, y, dy);
                Ok::<(), SdeError>(())
            },
            t0,
            t1,
            y,
        )
    }

    /// [`Rkf45::integrate`] for a right-hand side that can fail (a network forward pass, say):
    /// its error stops the integration and is returned; solver errors convert into `E`.
    pub fn try_integrate<E, F>(
        &self,
        mut f: F,
        t0: f64,
        t1: f64,
        y: &mut [f64],
    ) -> Result<OdeStats, E>
    where
        E: From<SdeError>,
        F: FnMut(f64, &[f64], &mut [f64]) -> Result<(), E>,
    {
        for t in [t0, t1] {
            if !t.is_finite() {
                return Err(SdeError::TimeOutOfRange { t, min: f64::MIN, max: f64::MAX }.into());
            }
        }
        let mut stats = OdeStats::default();
        if t0 == t1 {
            return Ok(stats);
        }
        let Rkf45Config { rtol, atol, max_steps, initial_step } = self.config;
        let n = y.len();
        let direction = (t1 - t0).signum();
        let mut k = [(); 6].map(|_| vec![0.0; n]);
        let mut stage = vec![0.0; n];
        let mut y_new = vec![0.0; n];

        f(t0, y, &mut k[0])?;
        stats.evaluations += 1;
        if let Some(index) = k[0].iter().position(|v| !v.is_finite()) {
            return Err(SdeError::NonFiniteDerivative { t: t0, index }.into());
        }
        let mut h = match initial_step {
            Some(h) => h.abs(),
            None => {
                stats.evaluations += 1;
                initial_step_size(&mut f, t0, direction, y, &k[0], rtol, atol, &mut stage)?
            }
        };

        let mut t = t0;
        loop {
            if stats.accepted_steps + stats.rejected_steps >= max_steps {
                return Err(SdeError::StepLimit { max_steps, t, t_end: t1 }.into());
            }
            let remaining = (t1 - t).abs();
            let last = h >= remaining;
            if last {
                h = remaining;
            }
            if h <= 16.0 * f64::EPSILON * t.abs().max(t1.abs()).max(f64::MIN_POSITIVE) {
                return Err(SdeError::StepSizeUnderflow { t, h }.into());
            }
            let hs = direction * h;

            for s in 1..6 {
                for i in 0..n {
                    let acc: f64 = (0..s).map(|j| A[s][j] * k[j][i]).sum();
                    stage[i] = y[i] + hs * acc;
                }
                f(t + C[s] * hs, &stage, &mut k[s])?;
                stats.evaluations += 1;
            }
            let mut sum_sq = 0.0;
            for i in 0..n {
                let (mut high, mut low) = (0.0, 0.0);
                for s in 0..6 {
                    high += B5[s] * k[s][i];
                    low += B4[s] * k[s][i];
                }
                y_new[i] = y[i] + hs * high;
                let scale = atol + rtol * y[i].abs().max(y_new[i].abs());
                sum_sq += (hs * (high - low) / scale).powi(2);
            }
            let error = if n == 0 { 0.0 } else { (sum_sq / n as f64).sqrt() };

            if error <= 1.0 {
                t = if last { t1 } else { t + hs };
                y.copy_from_slice(&y_new);
                stats.accepted_steps += 1;
                if last {
                    return Ok(stats);
                }
                f(t, y, &mut k[0])?;
                stats.evaluations += 1;
                let factor = if error == 0.0 { MAX_FACTOR } else { SAFETY * error.powf(-0.2) };
                h *= factor.clamp(MIN_FACTOR, MAX_FACTOR);
            } else {
                stats.rejected_steps += 1;
                // A NaN error (an overflowing trial step) shrinks as hard as allowed.
                let factor = if error.is_finite() { SAFETY * error.powf(-0.2) } else { MIN_FACTOR };
                h *= factor.clamp(MIN_FACTOR, 1.0);
            }
        }
    }
}

/// Hairer, Norsett and Wanner's starting step (Solving ODEs I, II.4) for a 4th-order method;
/// costs one evaluation of `f`. `scratch` must have `y`'s length.
#[allow(clippy::too_many_arguments)]
fn initial_step_size<E, F>(
    f: &mut F,
    t0: f64,
    direction: f64,
    y0: &[f64],
    f0: &[f64],
    rtol: f64,
    atol: f64,
    scratch: &mut [f64],
) -> Result<f64, E>
where
    F: FnMut(f64, &[f64], &mut [f64]) -> Result<(), E>,
{
    let n = y0.len().max(1) as f64;
    let scale = |i: usize| atol + rtol * y0[i].abs();
    let rms = |v: &mut dyn Iterator<Item = f64>| (v.map(|x| x * x).sum::<f64>() / n).sqrt();
    let d0 = rms(&mut (0..y0.len()).map(|i| y0[i] / scale(i)));
    let d1 = rms(&mut (0..y0.len()).map(|i| f0[i] / scale(i)));
    let h0 = if d0 < 1e-5 || d1 < 1e-5 { 1e-6 } else { 0.01 * d0 / d1 };
    for i in 0..y0.len() {
        scratch[i] = y0[i] + direction * h0 * f0[i];
    }
    let mut f1 = vec![0.0; y0.len()];
    f(t0 + direction * h0, scratch, &mut f1)?;
    let d2 = rms(&mut (0..y0.len()).map(|i| (f1[i] - f0[i]) / scale(i))) / h0;
    let d = d1.max(d2);
    let h1 = if d.is_finite() && d > 1e-15 { (0.01 / d).powf(0.2) } else { (h0 * 1e-3).max(1e-6) };
    Ok((100.0 * h0).min(h1))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::TAU;

    fn tight() -> Rkf45 {
        Rkf45::new(Rkf45Config::with_tolerances(1e-8, 1e-10)).unwrap()
    }

    #[test]
    fn exponential_decay_to_1e_6_with_a_modest_step_count() {
        let mut y = [1.0];
        let stats = tight().integrate(|_, y, dy| dy[0] = -y[0], 0.0, 5.0, &mut y).unwrap();
        assert!((y[0] - (-5.0f64).exp()).abs() < 1e-6, "y(5) = {}", y[0]);
        assert!(stats.accepted_steps > 5 && stats.accepted_steps < 200, "{stats:?}");
        assert!(stats.evaluations >= 6 * (stats.accepted_steps + stats.rejected_steps));
    }

    #[test]
    fn tighter_tolerances_take_more_steps_and_get_closer() {
        let run = |tol: f64| {
            let solver = Rkf45::new(Rkf45Config::with_tolerances(tol, tol)).unwrap();
            let mut y = [1.0];
            let stats = solver.integrate(|_, y, dy| dy[0] = -y[0], 0.0, 5.0, &mut y).unwrap();
            (stats.accepted_steps, (y[0] - (-5.0f64).exp()).abs())
        };
        let (loose_steps, loose_err) = run(1e-4);
        let (tight_steps, tight_err) = run(1e-10);
        assert!(tight_steps > 2 * loose_steps, "{loose_steps} vs {tight_steps}");
        assert!(tight_err < loose_err);
    }

    #[test]
    fn harmonic_oscillator_returns_after_one_period_both_ways() {
        let oscillator = |_: f64, y: &[f64], dy: &mut [f64]| {
            dy[0] = y[1];
            dy[1] = -y[0];
        };
        let mut y = [1.0, 0.0];
        let stats = tight().integrate(oscillator, 0.0, TAU, &mut y).unwrap();
        assert!((y[0] - 1.0).abs() < 1e-6 && y[1].abs() < 1e-6, "{y:?} after {stats:?}");
        // Backwards a quarter period: (cos, -sin) at t = -pi/2 is (0, 1).
        let mut y = [1.0, 0.0];
        tight().integrate(oscillator, 0.0, -TAU / 4.0, &mut y).unwrap();
        assert!(y[0].abs() < 1e-6 && (y[1] - 1.0).abs() < 1e-6, "{y:?}");
    }

    #[test]
    fn backwards_integration_of_decay_grows() {
        let mut y = [1.0];
        tight().integrate(|_, y, dy| dy[0] = -y[0], 1.0, 1e-3, &mut y).unwrap();
        assert!((y[0] - (1.0f64 - 1e-3).exp()).abs() < 1e-6);
    }

    #[test]
    fn time_dependent_right_hand_side_is_integrated() {
        // y' = 3 t^2 cos(t^3), y(0) = 0  =>  y = sin(t^3).
        let mut y = [0.0];
        tight()
            .integrate(|t, _, dy| dy[0] = 3.0 * t * t * (t * t * t).cos(), 0.0, 1.5, &mut y)
            .unwrap();
        assert!((y[0] - 1.5f64.powi(3).sin()).abs() < 1e-6);
    }

    #[test]
    fn exhausted_budget_and_blow_up_are_errors_not_hangs() {
        let small = Rkf45::new(Rkf45Config { max_steps: 3, ..Rkf45Config::authors() }).unwrap();
        let mut y = [1.0, 0.0];
        let err = small
            .integrate(
                |_, y, dy| {
                    dy[0] = y[1];
                    dy[1] = -y[0];
                },
                0.0,
                100.0,
                &mut y,
            )
            .unwrap_err();
        assert!(matches!(err, SdeError::StepLimit { max_steps: 3, .. }), "{err}");
        // y' = y^2, y(0) = 1 blows up at t = 1.
        let mut y = [1.0];
        let err = Rkf45::new(Rkf45Config::authors())
            .unwrap()
            .integrate(|_, y, dy| dy[0] = y[0] * y[0], 0.0, 2.0, &mut y)
            .unwrap_err();
        assert!(
            matches!(err, SdeError::StepSizeUnderflow { t, .. } | SdeError::StepLimit { t, .. } if (t - 1.0).abs() < 1e-2),
            "{err}"
        );
    }

    #[test]
    fn right_hand_side_errors_propagate() {
        #[derive(Debug, PartialEq)]
        enum Failure {
            Model,
            Solver(SdeError),
        }
        impl From<SdeError> for Failure {
            fn from(e: SdeError) -> Self {
                Failure::Solver(e)
            }
        }
        let mut y = [1.0];
        let result = tight().try_integrate(
            |t, y: &[f64], dy: &mut [f64]| {
                if t > 0.5 {
                    return Err(Failure::Model);
                }
                dy[0] = -y[0];
                Ok(())
            },
            0.0,
            1.0,
            &mut y,
        );
        assert_eq!(result, Err(Failure::Model));
        let mut y = [1.0];
        let result = tight().integrate(|_, _, dy| dy[0] = f64::NAN, 0.0, 1.0, &mut y);
        assert_eq!(result, Err(SdeError::NonFiniteDerivative { t: 0.0, index: 0 }));
    }

    #[test]
    fn invalid_configs_and_trivial_spans() {
        assert!(Rkf45::new(Rkf45Config::with_tolerances(0.0, 0.0)).is_err());
        assert!(Rkf45::new(Rkf45Config::with_tolerances(-1.0, 1e-6)).is_err());
        assert!(
            Rkf45::new(Rkf45Config { initial_step: Some(0.0), ..Rkf45Config::authors() }).is_err()
        );
        let mut y = [2.0];
        let stats = tight().integrate(|_, y, dy| dy[0] = y[0], 0.3, 0.3, &mut y).unwrap();
        assert_eq!((y[0], stats), (2.0, OdeStats::default()));
        assert!(tight().integrate(|_, _, _| {}, 0.0, f64::NAN, &mut y).is_err());
    }

    proptest! {
        #[test]
        fn linear_growth_and_decay_match_the_exponential(
            rate in -3.0f64..3.0, t0 in -1.0f64..1.0, span in -2.0f64..2.0, y0 in 0.1f64..10.0,
        ) {
            let mut y = [y0];
            tight().integrate(|_, y, dy| dy[0] = rate * y[0], t0, t0 + span, &mut y).unwrap();
            let exact = y0 * (rate * span).exp();
            prop_assert!((y[0] - exact).abs() <= 1e-6 * exact.max(1.0), "{} vs {}", y[0], exact);
        }
    }
}
