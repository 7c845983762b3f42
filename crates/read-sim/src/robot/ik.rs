//! Damped-least-squares (Levenberg-Marquardt) inverse kinematics with a null-space pull
//! towards the middle of the joint ranges.

use super::*;

/// Settings of the damped-least-squares IK solver.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IkConfig {
    /// Maximum number of iterations (trial steps, one forward kinematics each) per solve.
    pub max_iterations: usize,
    /// Initial damping lambda of the step `J^T (J J^T + lambda^2 I)^-1 e`; the solver adapts
    /// it and never goes below a tenth of it.
    pub damping: f64,
    /// Weight of the rotation error (metres per radian) in the stacked error.
    pub rotation_weight: f64,
    /// Largest joint change per iteration (radians), for stability far from the target.
    pub max_step: f64,
    /// Gain of the null-space pull towards the middle of the joint ranges (0 for none);
    /// backed off whenever it stands in the way of reaching the target.
    pub posture_gain: f64,
    /// Converged when the position error is below this (metres) ...
    pub position_tolerance: f64,
    /// ... and the angle error below this (radians).
    pub angle_tolerance: f64,
}

impl IkConfig {
    /// The settings execution uses.
    pub fn standard() -> Self {
        Self {
            max_iterations: 150,
            damping: 0.02,
            rotation_weight: 0.3,
            max_step: 0.2,
            posture_gain: 0.1,
            position_tolerance: 1e-4,
            angle_tolerance: 1e-3,
        }
    }
}

impl Default for IkConfig {
    fn default() -> Self {
        Self::standard()
    }
}

/// The result of one IK solve: the best configuration found and how far it misses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// The joint configuration (always within the position limits).
    pub joints: Joints,
    /// Distance between the achieved and the requested TCP position (metres).
    pub position_error: f64,
    /// Geodesic angle between the achieved and the requested TCP rotation (radians).
    pub angle_error: f64,
    /// Iterations used.
    pub iterations: usize,
}

impl IkSolution {
    /// Whether the solution is within the given tolerances.
    pub fn within(&self, position_tolerance: f64, angle_tolerance: f64) -> bool {
        self.position_error <= position_tolerance && self.angle_error <= angle_tolerance
    }
}

impl Panda {
    /// Forward kinematics of `q` and its IK error with respect to `target`.
    fn ik_residual(&self, target: &Isometry3<f64>, q: &Joints, cfg: &IkConfig) -> IkResidual {
        let frames = self.forward(q);
        let pos_err = target.translation.vector - frames.tcp.translation.vector;
        let rot_err = (target.rotation * frames.tcp.rotation.inverse()).scaled_axis();
        let mut error = Vector6::zeros();
        for r in 0..3 {
            error[r] = pos_err[r];
            error[r + 3] = cfg.rotation_weight * rot_err[r];
        }
        IkResidual {
            position_error: pos_err.norm(),
            angle_error: rot_err.norm(),
            cost: 0.5 * error.norm_squared(),
            error,
            frames,
        }
    }

    /// IK for a TCP pose, warm-started from `start`, staying within the joint position
    /// limits: a projected Levenberg-Marquardt descent on the stacked position and
    /// (weighted) rotation error. Always returns the best configuration found; check
    /// [`IkSolution::within`] for success.
    ///
    /// Each iteration holds the joints that sit at a limit while the error gradient pushes
    /// them further out (and frees them again as soon as it points inwards), solves the
    /// damped step for the others, and adds a pull towards the middle of the joint ranges
    /// in the null space of that step. A trial step is kept only if it lowers the error; the
    /// damping then adapts to how well the linear model predicted the decrease (Nielsen's
    /// rule). The posture pull is a secondary objective: a rejected step that contained it
    /// is retried without it and the pull is halved for the rest of the solve, so it can
    /// never hold the arm away from the target (it used to, by millimetres, near limits).
    pub fn inverse(&self, target: &Isometry3<f64>, start: &Joints, cfg: &IkConfig) -> IkSolution {
        let mut q = *start;
        clamp_to_limits(&mut q);
        let mut current = self.ik_residual(target, &q, cfg);
        let min_damping_sq = (IK_MIN_DAMPING_FRACTION * cfg.damping).powi(2);
        let projector_damping_sq = min_damping_sq.max(f64::EPSILON);
        // mu = lambda^2, the Levenberg-Marquardt damping of `J^T (J J^T + mu I)^-1`.
        let mut mu = (cfg.damping * cfg.damping).max(min_damping_sq);
        let mut mu_growth = 2.0;
        let mut posture_scale = if cfg.posture_gain > 0.0 { 1.0 } else { 0.0 };
        let mut iterations = 0;
        let converged = |r: &IkResidual| {
            r.position_error <= cfg.position_tolerance && r.angle_error <= cfg.angle_tolerance
        };
        while iterations < cfg.max_iterations && !converged(&current) {
            let mut j = Self::weighted_jacobian(&current.frames, cfg.rotation_weight);
            let full_jacobian = j;
            // Active set from the first-order optimality conditions: the descent
            // direction of 0.5 |e|^2 is J^T e.
            let descent = j.transpose() * current.error;
            let mut held = [false; DOF];
            for i in 0..DOF {
                held[i] = (q[i] <= Q_MIN[i] && descent[i] < 0.0)
                    || (q[i] >= Q_MAX[i] && descent[i] > 0.0);
                if held[i] {
                    j.column_mut(i).fill(0.0);
                }
            }
            // The damped step may still push a free joint that sits at a limit outwards
            // (it is not the gradient): hold that one too and solve again.
            let mut task_step = Vector7::zeros();
            for _ in 0..DOF {
                let normal = j * j.transpose() + Matrix6::identity() * mu;
                let Some(chol) = normal.cholesky() else { break };
                task_step = j.transpose() * chol.solve(&current.error);
                let mut changed = false;
                for i in 0..DOF {
                    let outwards = (q[i] <= Q_MIN[i] && task_step[i] < 0.0)
                        || (q[i] >= Q_MAX[i] && task_step[i] > 0.0);
                    if outwards && !held[i] {
                        held[i] = true;
                        j.column_mut(i).fill(0.0);
                        changed = true;
                    }
                }
                if !changed {
                    break;
                }
            }
            let posture_step = if posture_scale > 0.0 {
                posture_null_space_step(&q, &held, &j, projector_damping_sq)
                    .map(|g| g * (posture_scale * cfg.posture_gain))
            } else {
                None
            };

            let mut accepted = false;
            let with_posture = posture_step.map(|p| (task_step + p, true));
            for (step, includes_posture) in with_posture.into_iter().chain([(task_step, false)]) {
                iterations += 1;
                let largest = step.amax();
                let scale = if largest > cfg.max_step { cfg.max_step / largest } else { 1.0 };
                let mut candidate = q;
                for i in 0..DOF {
                    candidate[i] += step[i] * scale;
                }
                clamp_to_limits(&mut candidate);
                let trial = self.ik_residual(target, &candidate, cfg);
                if trial.cost < current.cost {
                    let applied = Vector7::from_fn(|i, _| candidate[i] - q[i]);
                    let predicted = current.cost
                        - 0.5 * (current.error - full_jacobian * applied).norm_squared();
                    let actual = current.cost - trial.cost;
                    let gain_ratio = if predicted > 0.0 { actual / predicted } else { 1.0 };
                    mu = (mu * (1.0 - (2.0 * gain_ratio - 1.0).powi(3)).max(1.0 / 3.0))
                        .max(min_damping_sq);
                    mu_growth = 2.0;
                    q = candidate;
                    current = trial;
                    accepted = true;
                    break;
                }
                if includes_posture {
                    posture_scale = if posture_scale > IK_MIN_POSTURE_SCALE {
                        0.5 * posture_scale
                    } else {
                        0.0
                    };
                }
                if iterations >= cfg.max_iterations {
                    break;
                }
            }
            if !accepted {
                mu *= mu_growth;
                mu_growth *= 2.0;
                // Steps this short change nothing: a (limit-constrained) local minimum.
                if mu > IK_MAX_DAMPING_SQ {
                    break;
                }
            }
        }
        IkSolution {
            joints: q,
            position_error: current.position_error,
            angle_error: current.angle_error,
            iterations,
        }
    }
}

/// The smallest Levenberg-Marquardt damping, as a fraction of [`IkConfig::damping`]: it
/// keeps steps bounded next to singularities.
const IK_MIN_DAMPING_FRACTION: f64 = 0.1;

/// Below this fraction of [`IkConfig::posture_gain`] the posture pull is dropped for the
/// rest of a solve rather than halved again (each try costs a forward kinematics).
const IK_MIN_POSTURE_SCALE: f64 = 1.0 / 64.0;

/// Squared damping beyond which a solve gives up: its steps are around 1e-8 of the
/// gradient, so nothing within the limits lowers the error any more.
const IK_MAX_DAMPING_SQ: f64 = 1e8;

/// One configuration's forward kinematics and IK error.
struct IkResidual {
    frames: LinkFrames,
    /// Stacked error: position (metres), then weighted rotation vector.
    error: Vector6<f64>,
    cost: f64,
    position_error: f64,
    angle_error: f64,
}

/// The pull of the free joints towards the middle of their ranges (each component in
/// [-1, 1]), projected onto the null space of the free-joint Jacobian `j` (held joints'
/// columns are zero) so that, to first order, it leaves the TCP where it is. The
/// projector `I - J^T (J J^T + eps I)^-1 J` is regularised only slightly, and not by the
/// solver's adaptive damping: a heavily damped projector would let the pull leak into the
/// task. `None` when the pull is zero.
fn posture_null_space_step(
    q: &Joints,
    held: &[bool; DOF],
    j: &Matrix6x7,
    projector_damping_sq: f64,
) -> Option<Vector7> {
    let mut pull = Vector7::zeros();
    for i in 0..DOF {
        if !held[i] {
            let mid = 0.5 * (Q_MIN[i] + Q_MAX[i]);
            let half = 0.5 * (Q_MAX[i] - Q_MIN[i]);
            pull[i] = (mid - q[i]) / half;
        }
    }
    if pull.iter().all(|v| *v == 0.0) {
        return None;
    }
    let normal = j * j.transpose() + Matrix6::identity() * projector_damping_sq;
    let chol = normal.cholesky()?;
    let mut projected = pull - j.transpose() * chol.solve(&(j * pull));
    for i in 0..DOF {
        if held[i] {
            projected[i] = 0.0;
        }
    }
    Some(projected)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_config(rng: &mut ChaCha8Rng) -> Joints {
        let mut q = [0.0; DOF];
        for i in 0..DOF {
            let margin = 0.15 * (Q_MAX[i] - Q_MIN[i]);
            q[i] = rng.random_range(Q_MIN[i] + margin..Q_MAX[i] - margin);
        }
        q
    }

    #[test]
    fn ik_round_trips_random_reachable_poses() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let cfg = IkConfig::standard();
        let mut solved = 0;
        let trials = 60;
        for _ in 0..trials {
            let q_true = random_config(&mut rng);
            let target = Panda.tcp(&q_true);
            // Warm start near the answer, as execution does from the previous pose.
            let mut start = q_true;
            for v in start.iter_mut() {
                *v += rng.random_range(-0.25..0.25);
            }
            let sol = Panda.inverse(&target, &start, &cfg);
            let achieved = Panda.tcp(&sol.joints);
            // Recompute the errors independently of the solver's bookkeeping.
            let dp = (achieved.translation.vector - target.translation.vector).norm();
            let da = achieved.rotation.angle_to(&target.rotation);
            assert_relative_eq!(dp, sol.position_error, epsilon = 1e-9);
            if dp < 1e-3 && da < 0.5f64.to_radians() {
                solved += 1;
            }
            for i in 0..DOF {
                assert!(sol.joints[i] >= Q_MIN[i] && sol.joints[i] <= Q_MAX[i]);
            }
        }
        assert_eq!(solved, trials, "IK solved {solved}/{trials}");
    }

    #[test]
    fn ik_from_ready_reaches_workspace_poses() {
        // Top-down poses over the table, from the ready posture (no hint).
        let cfg = IkConfig::standard();
        let down = READY_ROTATION();
        for &(x, y, z) in &[(0.5, 0.0, 0.1), (0.4, 0.25, 0.05), (0.6, -0.2, 0.3), (0.35, -0.3, 0.2)]
        {
            let target = Isometry3::from_parts(Translation3::new(x, y, z), down);
            let sol = Panda.inverse(&target, &READY, &cfg);
            assert!(sol.within(1e-3, 0.5f64.to_radians()), "({x},{y},{z}): {sol:?}");
        }
    }

    #[allow(non_snake_case)]
    fn READY_ROTATION() -> UnitQuaternion<f64> {
        Panda.tcp(&READY).rotation
    }

    #[test]
    fn unreachable_pose_reports_failure() {
        let cfg = IkConfig::standard();
        let target = Isometry3::from_parts(Translation3::new(1.5, 0.0, 0.3), READY_ROTATION());
        let sol = Panda.inverse(&target, &READY, &cfg);
        assert!(!sol.within(0.01, 5f64.to_radians()));
        assert!(sol.position_error > 0.3);
    }

    #[test]
    fn ik_keeps_stepping_after_a_step_that_made_things_worse() {
        // Found by `fk_and_ik_agree_everywhere`: near the limits of joints 1 and 3 the first
        // step overshoots; the solver used to revert and then never step again. Once that
        // was fixed it stalled at 1.7 mm instead: the posture pull towards the middle of
        // the joint ranges was added to every step at full strength, and its second-order
        // (and, with the damping grown, first-order) effect on the TCP undid what the task
        // step gained, so the damping climbed to its cap and the same rejected step repeated.
        let u = [
            0.05,
            0.8714908644427467,
            0.05,
            0.8914026168464825,
            0.9079511583648959,
            0.47731139803135636,
            0.6814087208774521,
        ];
        let mut q = [0.0; DOF];
        for i in 0..DOF {
            q[i] = Q_MIN[i] + u[i] * (Q_MAX[i] - Q_MIN[i]);
        }
        let target = Panda.tcp(&q);
        let mut start = q;
        start[1] = (start[1] + 0.05).min(Q_MAX[1]);
        let sol = Panda.inverse(&target, &start, &IkConfig::standard());
        assert!(sol.position_error < 1e-3, "{sol:?}");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]

        /// Any reachable pose, up to and including the joint limits, from a warm start up to
        /// 0.1 rad off in every joint (execution's warm starts are closer): within 1 mm and
        /// 0.5 deg, inside the limits.
        #[test]
        fn ik_converges_from_any_nearby_start(
            u in proptest::collection::vec(0.0f64..=1.0, DOF),
            offset in proptest::collection::vec(-0.1f64..0.1, DOF),
        ) {
            let mut q = [0.0; DOF];
            let mut start = [0.0; DOF];
            for i in 0..DOF {
                q[i] = Q_MIN[i] + u[i] * (Q_MAX[i] - Q_MIN[i]);
                start[i] = q[i] + offset[i];
            }
            let target = Panda.tcp(&q);
            let sol = Panda.inverse(&target, &start, &IkConfig::standard());
            let achieved = Panda.tcp(&sol.joints);
            let dp = (achieved.translation.vector - target.translation.vector).norm();
            let da = achieved.rotation.angle_to(&target.rotation);
            proptest::prop_assert!(dp < 1e-3 && da < 0.5f64.to_radians(), "{:?}", sol);
            for i in 0..DOF {
                proptest::prop_assert!(sol.joints[i] >= Q_MIN[i] && sol.joints[i] <= Q_MAX[i]);
            }
        }

        /// Any configuration within the limits: FK gives a proper rotation, the TCP lies
        /// within the arm's reach of the shoulder, and a small IK step from the answer
        /// converges back to the same pose.
        #[test]
        fn fk_and_ik_agree_everywhere(u in proptest::collection::vec(0.05f64..0.95, DOF)) {
            let mut q = [0.0; DOF];
            for i in 0..DOF {
                q[i] = Q_MIN[i] + u[i] * (Q_MAX[i] - Q_MIN[i]);
            }
            let t = Panda.tcp(&q);
            let r = t.rotation.to_rotation_matrix();
            proptest::prop_assert!((r.matrix().determinant() - 1.0).abs() < 1e-9);
            let shoulder = Vector3::new(0.0, 0.0, DH_D[0]);
            let reach = DH_D[2] + DH_D[4] + 2.0 * 0.0825 + DH_A[6] + FLANGE_D + TCP_OFFSET;
            proptest::prop_assert!((t.translation.vector - shoulder).norm() <= reach + 1e-9);
            let mut start = q;
            start[1] = (start[1] + 0.05).min(Q_MAX[1]);
            let sol = Panda.inverse(&t, &start, &IkConfig::standard());
            proptest::prop_assert!(sol.position_error < 1e-3, "{:?}", sol);
        }
    }
}
