//! Success rates of evaluations, with the 95 % Wilson score interval: the statistic every
//! table of the benchmark reports.

use serde::{Deserialize, Serialize};

/// `successes` out of `trials` executed motions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SuccessRate {
    /// Motions that succeeded.
    pub successes: usize,
    /// Motions executed.
    pub trials: usize,
}

/// The 97.5 % quantile of the standard normal distribution.
const Z95: f64 = 1.959_963_984_540_054;

impl SuccessRate {
    /// `successes` of `trials`; `None` when there are more successes than trials.
    pub fn new(successes: usize, trials: usize) -> Option<SuccessRate> {
        (successes <= trials).then_some(SuccessRate { successes, trials })
    }

    /// The fraction in `[0, 1]` (0 for no trials).
    pub fn rate(&self) -> f64 {
        if self.trials == 0 { 0.0 } else { self.successes as f64 / self.trials as f64 }
    }

    /// The 95 % Wilson score interval (`[0, 1]` for no trials). Unlike the normal
    /// approximation it stays inside `[0, 1]` and is sensible at 0 % and 100 %.
    pub fn wilson95(&self) -> [f64; 2] {
        if self.trials == 0 {
            return [0.0, 1.0];
        }
        let (k, n) = (self.successes as f64, self.trials as f64);
        let p = k / n;
        let z2 = Z95 * Z95;
        let denominator = 1.0 + z2 / n;
        let centre = (p + z2 / (2.0 * n)) / denominator;
        let half = Z95 * (p * (1.0 - p) / n + z2 / (4.0 * n * n)).sqrt() / denominator;
        [(centre - half).max(0.0), (centre + half).min(1.0)]
    }

    /// The pooled rate of several evaluations (the suite average when every task has the
    /// same number of test episodes).
    pub fn pooled<'a>(rates: impl IntoIterator<Item = &'a SuccessRate>) -> SuccessRate {
        rates.into_iter().fold(SuccessRate::default(), |acc, r| SuccessRate {
            successes: acc.successes + r.successes,
            trials: acc.trials + r.trials,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_golden_values() {
        // Reference values from the closed form evaluated independently (Python, float64).
        let close =
            |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-12 && (a[1] - b[1]).abs() < 1e-12;
        let w = |k, n| SuccessRate::new(k, n).unwrap().wilson95();
        assert!(close(w(8, 10), [0.49016247153664183, 0.9433178485456247]));
        assert!(close(w(0, 5), [0.0, 0.43448246478317476]));
        assert!(close(w(5, 5), [0.5655175352168251, 1.0]));
        assert!(close(w(1, 2), [0.09453120573423074, 0.9054687942657693]));
        assert_eq!(w(0, 0), [0.0, 1.0]);
    }

    #[test]
    fn rates_pool_and_reject_impossible_counts() {
        let a = SuccessRate::new(3, 4).unwrap();
        let b = SuccessRate::new(1, 4).unwrap();
        assert_eq!(SuccessRate::pooled([&a, &b]), SuccessRate { successes: 4, trials: 8 });
        assert_eq!(SuccessRate::pooled([&a, &b]).rate(), 0.5);
        assert!(SuccessRate::new(5, 4).is_none());
        assert_eq!(SuccessRate::default().rate(), 0.0);
    }
}
