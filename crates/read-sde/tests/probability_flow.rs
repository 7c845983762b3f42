//! The VPSDE baseline's sampler end to end: the probability-flow ODE with an exact score,
//! integrated by RKF45 from t = 1 down to the authors' 1e-3, at their tolerances and tighter.
//!
//! For Gaussian data `x0 ~ N(m, s^2)` the marginal at t is `N(a m, v)` with `a = alpha(t)`
//! and `v = a^2 s^2 + 1 - a^2`, and the flow is the affine map that carries quantiles along:
//! `x(t) = a(t) m + sqrt(v(t)) u` for a fixed `u`. So the ODE's end point is known exactly.

use read_sde::{AUTHORS_END_TIME, Rkf45, Rkf45Config, SdeError, VpSde, VpSdeConfig};

#[test]
fn probability_flow_ode_transports_quantiles_of_a_gaussian() {
    let (m, s) = (0.8, 0.25);
    // (solver settings, allowed end-point error): the global error of an adaptive solve is a
    // small multiple of its local tolerance.
    let settings =
        [(Rkf45Config::authors(), 5e-4), (Rkf45Config::with_tolerances(1e-9, 1e-9), 1e-6)];
    for config in [VpSdeConfig::authors_code(), VpSdeConfig::score_sde()] {
        for (solver_config, tolerance) in settings {
            let sde = VpSde::new(config).unwrap();
            let marginal = |t: f64| {
                let a = sde.mean_coefficient(t);
                (a * m, a * a * s * s + sde.std(t).powi(2))
            };
            let quantiles = [-2.0, -0.5, 0.0, 1.0, 2.5];
            let (mean1, var1) = marginal(1.0);
            let mut x: Vec<f64> = quantiles.iter().map(|u| mean1 + var1.sqrt() * u).collect();

            let solver = Rkf45::new(solver_config).unwrap();
            let mut score = vec![0.0; x.len()];
            let stats = solver
                .try_integrate(
                    |t, x: &[f64], dx: &mut [f64]| {
                        let (mean_t, var_t) = marginal(t);
                        for (sc, v) in score.iter_mut().zip(x) {
                            *sc = -(v - mean_t) / var_t;
                        }
                        sde.probability_flow_drift(t, x, &score, dx)
                    },
                    1.0,
                    AUTHORS_END_TIME,
                    &mut x,
                )
                .unwrap();

            let (mean_end, var_end) = marginal(AUTHORS_END_TIME);
            for (got, u) in x.iter().zip(quantiles) {
                let exact = mean_end + var_end.sqrt() * u;
                assert!(
                    (got - exact).abs() < tolerance,
                    "{config:?} {solver_config:?}: {got} vs {exact} after {stats:?}"
                );
            }
            assert!(stats.accepted_steps > 0 && stats.accepted_steps < 1000, "{stats:?}");
        }
    }
}

#[test]
fn the_flow_cannot_run_past_the_process_domain() {
    // The drift rejects t outside [0, 1], and that error surfaces from the solver.
    let sde = VpSde::new(VpSdeConfig::default()).unwrap();
    let solver = Rkf45::new(Rkf45Config::authors()).unwrap();
    let mut x = [0.5];
    let result =
        solver.try_integrate(|t, x: &[f64], dx: &mut [f64]| sde.drift(t, x, dx), 0.5, 1.5, &mut x);
    assert!(matches!(result, Err(SdeError::TimeOutOfRange { .. })), "{result:?}");
}
