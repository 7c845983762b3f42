//! The crate's one error type.

use thiserror::Error;

/// Everything that can go wrong in `read-sde`: a bad configuration value, mismatched slice
/// lengths, a time outside the process's domain, or an ODE solve that cannot finish.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SdeError {
    /// A configuration field holds a value the schedule cannot use.
    #[error("{config}.{field} = {value} is invalid: {reason}")]
    InvalidConfig {
        /// The configuration struct, e.g. `IrSdeConfig`.
        config: &'static str,
        /// The offending field, e.g. `theta1`.
        field: &'static str,
        /// The value it holds.
        value: f64,
        /// What the value must satisfy.
        reason: &'static str,
    },
    /// A slice argument does not have the length of the state vector.
    #[error("{what} has length {found}, expected {expected}")]
    LengthMismatch {
        /// Which argument, e.g. `noise`.
        what: &'static str,
        /// The length of the state vector.
        expected: usize,
        /// The length passed.
        found: usize,
    },
    /// A diffusion time outside the domain `[min, max]` of the process (or not finite).
    #[error("time t = {t} is outside [{min}, {max}]")]
    TimeOutOfRange {
        /// The time passed.
        t: f64,
        /// The smallest allowed time.
        min: f64,
        /// The largest allowed time.
        max: f64,
    },
    /// A reverse-time step that does not go strictly backwards inside `[0, 1]`.
    #[error("a reverse step must go strictly backwards inside [0, 1], got t = {from} -> {to}")]
    InvalidReverseStep {
        /// The time the step starts from.
        from: f64,
        /// The time the step ends at.
        to: f64,
    },
    /// The marginal standard deviation vanishes (t = 0), so noise and score are undefined.
    #[error("the marginal standard deviation at t = {t} is zero: the score is undefined there")]
    ZeroStd {
        /// The time at which the score was requested.
        t: f64,
    },
    /// A DDPM step index past the end of the schedule.
    #[error("DDPM step {step} is out of range for a schedule of {steps} steps")]
    StepOutOfRange {
        /// The step requested.
        step: usize,
        /// The number of steps in the schedule.
        steps: usize,
    },
    /// A time grid that cannot be built.
    #[error("invalid time grid: {reason}")]
    InvalidGrid {
        /// Why.
        reason: &'static str,
    },
    /// No DDPM end beta in `(beta_start, 1)` reaches the requested final cumulative alpha.
    #[error(
        "no end beta in ({beta_start}, 1) gives a final cumulative alpha of {target} over {steps} steps"
    )]
    UnreachableAlphaBar {
        /// The requested final cumulative product of alphas.
        target: f64,
        /// The fixed first beta.
        beta_start: f64,
        /// The number of steps.
        steps: usize,
    },
    /// The ODE solver used its whole step budget before reaching the end time.
    #[error("ODE solver used all {max_steps} steps and stopped at t = {t} (target {t_end})")]
    StepLimit {
        /// The step budget (accepted plus rejected steps).
        max_steps: usize,
        /// Where the solution had got to.
        t: f64,
        /// Where it was meant to go.
        t_end: f64,
    },
    /// The adaptive step size shrank below what floating point can resolve at `t`.
    #[error("ODE step size underflowed to {h} at t = {t}: the problem may be stiff or singular")]
    StepSizeUnderflow {
        /// Where the solver stalled.
        t: f64,
        /// The step size it would have needed.
        h: f64,
    },
    /// The ODE right-hand side returned NaN or infinity at the initial point.
    #[error("ODE right-hand side is not finite at t = {t}, component {index}")]
    NonFiniteDerivative {
        /// The time of the evaluation.
        t: f64,
        /// The first non-finite component.
        index: usize,
    },
}

/// Checks that slice argument `what` has the state vector's length.
pub(crate) fn check_len(what: &'static str, expected: usize, found: usize) -> Result<(), SdeError> {
    if expected == found { Ok(()) } else { Err(SdeError::LengthMismatch { what, expected, found }) }
}

/// Checks that `t` is a finite time in `[0, 1]`, the domain of every continuous process here.
pub(crate) fn check_unit_time(t: f64) -> Result<(), SdeError> {
    if (0.0..=1.0).contains(&t) {
        Ok(())
    } else {
        Err(SdeError::TimeOutOfRange { t, min: 0.0, max: 1.0 })
    }
}

/// Checks a reverse step `from -> to` goes strictly backwards inside `[0, 1]`.
pub(crate) fn check_reverse_step(from: f64, to: f64) -> Result<(), SdeError> {
    if (0.0..=1.0).contains(&from) && (0.0..=1.0).contains(&to) && to < from {
        Ok(())
    } else {
        Err(SdeError::InvalidReverseStep { from, to })
    }
}

/// Checks that a configuration value is finite and strictly positive.
pub(crate) fn check_positive(
    config: &'static str,
    field: &'static str,
    value: f64,
) -> Result<(), SdeError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SdeError::InvalidConfig { config, field, value, reason: "must be finite and > 0" })
    }
}
