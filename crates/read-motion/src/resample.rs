//! Resampling a demonstration of any length to `S` poses at uniform times.
//!
//! Position follows a natural cubic spline through the keyframes (exact on motions that
//! are linear in time, smooth otherwise), rotation is slerped between neighbouring
//! keyframes, and the grip is interpolated linearly.

use nalgebra::{Point3, Rotation3};

use crate::{MotionError, WorldPose};

/// Resamples keyframes taken at uniform times to `horizon` poses at uniform times; the
/// first and last poses are kept exactly.
pub fn resample_uniform(
    poses: &[WorldPose],
    horizon: usize,
) -> Result<Vec<WorldPose>, MotionError> {
    let n = poses.len();
    let times: Vec<f64> = (0..n).map(|i| i as f64 / (n.max(2) - 1) as f64).collect();
    resample_timed(&times, poses, horizon)
}

/// Resamples keyframes at strictly increasing `times` to `horizon` poses at uniform times
/// between the first and the last time stamp.
pub fn resample_timed(
    times: &[f64],
    poses: &[WorldPose],
    horizon: usize,
) -> Result<Vec<WorldPose>, MotionError> {
    if poses.len() < 2 {
        return Err(MotionError::TooFewPoses { what: "resampling", got: poses.len(), min: 2 });
    }
    if horizon < 2 {
        return Err(MotionError::TooFewPoses { what: "a resampled motion", got: horizon, min: 2 });
    }
    if times.len() != poses.len() {
        return Err(MotionError::TimeCount { times: times.len(), poses: poses.len() });
    }
    for (i, &t) in times.iter().enumerate() {
        if !t.is_finite() || (i > 0 && t <= times[i - 1]) {
            return Err(MotionError::NonIncreasingTime { index: i, time: t });
        }
    }
    let splines: [NaturalCubicSpline<'_>; 3] = std::array::from_fn(|axis| {
        NaturalCubicSpline::new(times, poses.iter().map(|p| p.position[axis]).collect())
    });
    let (start, end) = (times[0], times[times.len() - 1]);
    let out = (0..horizon)
        .map(|k| {
            let t = if k == horizon - 1 {
                end
            } else {
                start + (end - start) * k as f64 / (horizon - 1) as f64
            };
            let (i, s) = locate(times, t);
            let (a, b) = (&poses[i], &poses[i + 1]);
            WorldPose {
                position: Point3::new(
                    splines[0].eval(i, t),
                    splines[1].eval(i, t),
                    splines[2].eval(i, t),
                ),
                rotation: slerp(&a.rotation, &b.rotation, s),
                grip: a.grip + (b.grip - a.grip) * s,
            }
        })
        .collect();
    Ok(out)
}

/// Interpolates rotations along the geodesic; `s = 0` gives `a`, `s = 1` gives `b`.
pub fn slerp(a: &Rotation3<f64>, b: &Rotation3<f64>, s: f64) -> Rotation3<f64> {
    let delta = a.inverse() * b;
    a * Rotation3::from_scaled_axis(delta.scaled_axis() * s)
}

/// The interval `i` with `times[i] <= t <= times[i + 1]` and the fraction of it at `t`.
fn locate(times: &[f64], t: f64) -> (usize, f64) {
    let i = times.partition_point(|&x| x <= t).saturating_sub(1).min(times.len() - 2);
    let s = (t - times[i]) / (times[i + 1] - times[i]);
    (i, s.clamp(0.0, 1.0))
}

/// A natural cubic spline (zero second derivative at both ends) through `(times, values)`.
struct NaturalCubicSpline<'a> {
    times: &'a [f64],
    values: Vec<f64>,
    second_derivatives: Vec<f64>,
}

impl<'a> NaturalCubicSpline<'a> {
    fn new(times: &'a [f64], values: Vec<f64>) -> Self {
        let n = times.len();
        let mut m = vec![0.0; n];
        if n > 2 {
            // Tridiagonal system for the interior second derivatives (Thomas algorithm).
            let h: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
            let slope: Vec<f64> = (0..n - 1).map(|i| (values[i + 1] - values[i]) / h[i]).collect();
            let interior = n - 2;
            let mut diag = vec![0.0; interior];
            let mut rhs = vec![0.0; interior];
            for k in 0..interior {
                diag[k] = 2.0 * (h[k] + h[k + 1]);
                rhs[k] = 6.0 * (slope[k + 1] - slope[k]);
            }
            for k in 1..interior {
                let w = h[k] / diag[k - 1];
                diag[k] -= w * h[k];
                rhs[k] -= w * rhs[k - 1];
            }
            m[interior] = rhs[interior - 1] / diag[interior - 1];
            for k in (0..interior - 1).rev() {
                m[k + 1] = (rhs[k] - h[k + 1] * m[k + 2]) / diag[k];
            }
        }
        NaturalCubicSpline { times, values, second_derivatives: m }
    }

    fn eval(&self, i: usize, t: f64) -> f64 {
        let (t0, t1) = (self.times[i], self.times[i + 1]);
        let h = t1 - t0;
        let a = (t1 - t) / h;
        let b = (t - t0) / h;
        let (m0, m1) = (self.second_derivatives[i], self.second_derivatives[i + 1]);
        a * self.values[i]
            + b * self.values[i + 1]
            + ((a * a * a - a) * m0 + (b * b * b - b) * m1) * h * h / 6.0
    }
}

#[cfg(test)]
mod tests {
    use approx::assert_relative_eq;
    use nalgebra::Vector3;

    use super::*;

    fn pose(x: f64, y: f64, z: f64, grip: f64) -> WorldPose {
        WorldPose::new(Point3::new(x, y, z), Rotation3::identity(), grip)
    }

    #[test]
    fn spline_interpolates_a_parabola_closely() {
        let times: Vec<f64> = (0..21).map(|i| i as f64 / 20.0).collect();
        let spline = NaturalCubicSpline::new(&times, times.iter().map(|t| t * t).collect());
        // Natural end conditions bend the ends; the middle is near exact.
        let t = 0.512;
        let (i, _) = locate(&times, t);
        assert_relative_eq!(spline.eval(i, t), t * t, epsilon = 1e-4);
    }

    #[test]
    fn spline_solves_the_tridiagonal_system() {
        // Three knots: one interior second derivative, M1 = 6 (s1 - s0) / (2 (h0 + h1)).
        let times = [0.0, 1.0, 3.0];
        let spline = NaturalCubicSpline::new(&times, vec![0.0, 1.0, 0.0]);
        let expected = 6.0 * ((-0.5) - 1.0) / (2.0 * 3.0);
        assert_relative_eq!(spline.second_derivatives[1], expected, epsilon = 1e-12);
    }

    #[test]
    fn grip_is_linear_and_rotation_is_slerped() {
        let a = pose(0.0, 0.0, 0.0, 1.0);
        let mut b = pose(1.0, 0.0, 0.0, 0.0);
        b.rotation = Rotation3::from_axis_angle(&Vector3::z_axis(), 1.0);
        let out = resample_uniform(&[a, b], 5).unwrap();
        assert_relative_eq!(out[1].grip, 0.75, epsilon = 1e-12);
        assert_relative_eq!(out[2].rotation.angle(), 0.5, epsilon = 1e-12);
        assert_relative_eq!(out[2].position.x, 0.5, epsilon = 1e-12);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let p = pose(0.0, 0.0, 0.0, 1.0);
        assert!(matches!(resample_uniform(&[p], 10), Err(MotionError::TooFewPoses { .. })));
        assert!(matches!(resample_uniform(&[p, p], 1), Err(MotionError::TooFewPoses { .. })));
        assert!(matches!(
            resample_timed(&[0.0, 0.0], &[p, p], 5),
            Err(MotionError::NonIncreasingTime { index: 1, .. })
        ));
        assert!(matches!(
            resample_timed(&[0.0, f64::NAN], &[p, p], 5),
            Err(MotionError::NonIncreasingTime { index: 1, .. })
        ));
        assert!(matches!(
            resample_timed(&[0.0], &[p, p], 5),
            Err(MotionError::TimeCount { times: 1, poses: 2 })
        ));
    }
}
