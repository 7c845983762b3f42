//! Descending time grids for the reverse processes.

use serde::{Deserialize, Serialize};

use crate::error::SdeError;

/// The end time of the authors' grids: `linspace(1, 1e-3, N + 1)` stops short of 0, where
/// the score is undefined.
pub const AUTHORS_END_TIME: f64 = 1e-3;

/// How `N` reverse steps are laid out between t = 1 and the end.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeGrid {
    /// `linspace(1, end, N + 1)`, as the authors' code does with `end` = [`AUTHORS_END_TIME`].
    Linspace {
        /// The last time, in `(0, 1)`.
        end: f64,
    },
    /// `t_k = 1 - k / N` for `k = 0..=N`, ending at 0 (the paper's Alg. 1).
    Uniform,
    /// `linspace(start, end, N + 1)` with `start < 1`: the reverse process begun part-way,
    /// as if its input (the retrieved motion) were the forward process at time `start`
    /// rather than at 1. Not the paper's grid; [`TimeGrid::starting_at`] builds it.
    Truncated {
        /// The first time, in `(end, 1)`.
        start: f64,
        /// The last time, in `(0, start)`.
        end: f64,
    },
}

impl TimeGrid {
    /// The authors' grid, `linspace(1, 1e-3, N + 1)`.
    pub const fn authors() -> Self {
        Self::Linspace { end: AUTHORS_END_TIME }
    }

    /// This grid begun at `start` instead of 1: a [`TimeGrid::Linspace`] (or an already
    /// truncated grid) becomes `linspace(start, end, N + 1)`; `start` = 1 gives the
    /// linspace grid back. The uniform grid ends at 0, where a truncated grid may not, so
    /// it has no start time.
    pub fn starting_at(self, start: f64) -> Result<Self, SdeError> {
        let end = match self {
            Self::Linspace { end } | Self::Truncated { end, .. } => end,
            Self::Uniform => {
                return Err(SdeError::InvalidGrid {
                    reason: "the uniform grid always starts at 1 (use the linspace grid)",
                });
            }
        };
        let grid =
            if start == 1.0 { Self::Linspace { end } } else { Self::Truncated { start, end } };
        grid.times(1)?;
        Ok(grid)
    }

    /// The first time of the grid: 1, or a truncated grid's start.
    pub fn start(&self) -> f64 {
        match *self {
            Self::Truncated { start, .. } => start,
            Self::Linspace { .. } | Self::Uniform => 1.0,
        }
    }

    /// The `steps + 1` times of a grid with `steps` reverse steps, from its start (1 unless
    /// truncated) down to the end.
    pub fn times(&self, steps: usize) -> Result<Vec<f64>, SdeError> {
        if steps == 0 {
            return Err(SdeError::InvalidGrid { reason: "a grid needs at least one step" });
        }
        match *self {
            Self::Linspace { end } => linspace(1.0, checked_end(end)?, steps + 1),
            Self::Uniform => Ok((0..=steps).map(|k| 1.0 - k as f64 / steps as f64).collect()),
            Self::Truncated { start, end } => {
                let end = checked_end(end)?;
                if !(start.is_finite() && end < start && start < 1.0) {
                    return Err(SdeError::InvalidGrid {
                        reason: "a truncated grid's start time must lie between its end and 1",
                    });
                }
                linspace(start, end, steps + 1)
            }
        }
    }
}

/// A grid's last time, which must lie in `(0, 1)`.
fn checked_end(end: f64) -> Result<f64, SdeError> {
    if end.is_finite() && 0.0 < end && end < 1.0 {
        Ok(end)
    } else {
        Err(SdeError::InvalidGrid { reason: "the end time must lie in (0, 1)" })
    }
}

/// `points` evenly spaced values from `start` to `end`, both included (NumPy's `linspace`).
/// The ends are exact; interior points are `start + k (end - start) / (points - 1)`.
pub fn linspace(start: f64, end: f64, points: usize) -> Result<Vec<f64>, SdeError> {
    if !(start.is_finite() && end.is_finite()) {
        return Err(SdeError::InvalidGrid { reason: "linspace ends must be finite" });
    }
    match points {
        0 => Err(SdeError::InvalidGrid { reason: "linspace needs at least one point" }),
        1 => Ok(vec![start]),
        _ => {
            let step = (end - start) / (points - 1) as f64;
            let mut values: Vec<f64> = (0..points).map(|k| start + k as f64 * step).collect();
            values[points - 1] = end;
            Ok(values)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    #[test]
    fn authors_grid_matches_numpy_linspace() {
        let t = TimeGrid::authors().times(4).unwrap();
        let expected = [1.0, 0.75025, 0.5005, 0.25075, 0.001];
        assert_eq!(t.len(), expected.len());
        for (a, b) in t.iter().zip(expected) {
            assert_relative_eq!(*a, b, epsilon = 1e-15);
        }
    }

    #[test]
    fn uniform_grid_is_one_minus_k_over_n() {
        assert_eq!(TimeGrid::Uniform.times(4).unwrap(), vec![1.0, 0.75, 0.5, 0.25, 0.0]);
    }

    #[test]
    fn bad_grids_are_errors() {
        assert!(TimeGrid::Uniform.times(0).is_err());
        assert!(TimeGrid::Linspace { end: 0.0 }.times(3).is_err());
        assert!(TimeGrid::Linspace { end: f64::NAN }.times(3).is_err());
        assert!(linspace(0.0, 1.0, 0).is_err());
        assert_eq!(linspace(0.3, 1.0, 1).unwrap(), vec![0.3]);
    }

    #[test]
    fn grid_serialises_with_snake_case_tags() {
        let json = serde_json::to_string(&TimeGrid::authors()).unwrap();
        assert_eq!(json, r#"{"linspace":{"end":0.001}}"#);
        assert_eq!(serde_json::from_str::<TimeGrid>(r#""uniform""#).unwrap(), TimeGrid::Uniform);
    }

    #[test]
    fn a_truncated_grid_is_the_authors_linspace_from_its_start() {
        let grid = TimeGrid::authors().starting_at(0.5).unwrap();
        assert_eq!(grid, TimeGrid::Truncated { start: 0.5, end: AUTHORS_END_TIME });
        assert_eq!(grid.start(), 0.5);
        let t = grid.times(4).unwrap();
        let expected = [0.5, 0.37525, 0.2505, 0.12575, 0.001];
        for (a, b) in t.iter().zip(expected) {
            assert_relative_eq!(*a, b, epsilon = 1e-15);
        }
        // Truncating again moves the start; a start of 1 is the authors' grid.
        assert_eq!(grid.starting_at(0.3).unwrap().start(), 0.3);
        assert_eq!(grid.starting_at(1.0).unwrap(), TimeGrid::authors());
        assert_eq!(TimeGrid::authors().start(), 1.0);
    }

    #[test]
    fn bad_start_times_are_errors() {
        for start in [0.0, 1e-3, 5e-4, 1.5, -0.2, f64::NAN, f64::INFINITY] {
            assert!(TimeGrid::authors().starting_at(start).is_err(), "start {start}");
        }
        assert!(TimeGrid::Uniform.starting_at(0.5).is_err());
        assert!(TimeGrid::Truncated { start: 0.5, end: 0.6 }.times(3).is_err());
    }

    proptest! {
        #[test]
        fn truncated_grids_descend_strictly_from_their_start(
            steps in 1usize..500,
            start in 0.01f64..0.999,
        ) {
            let grid = TimeGrid::authors().starting_at(start).unwrap();
            let t = grid.times(steps).unwrap();
            prop_assert_eq!(t.len(), steps + 1);
            prop_assert_eq!(t[0], start);
            prop_assert_eq!(t[steps], AUTHORS_END_TIME);
            prop_assert!(t.windows(2).all(|w| w[1] < w[0]));
        }

        #[test]
        fn grids_descend_strictly_from_one(steps in 1usize..500, end in 1e-4f64..0.5) {
            for grid in [TimeGrid::Uniform, TimeGrid::Linspace { end }] {
                let t = grid.times(steps).unwrap();
                prop_assert_eq!(t.len(), steps + 1);
                prop_assert_eq!(t[0], 1.0);
                prop_assert!(t.windows(2).all(|w| w[1] < w[0]));
            }
        }
    }
}
