//! Closed forms against simulation: the forward IR-SDE's marginal against a fine
//! Euler-Maruyama run, and reverse-time sampling with an exact score against the data law.
//!
//! Tolerances come from the sample size: a sample mean is off by about `std / sqrt(n)` and a
//! sample variance by about `var sqrt(2 / n)`; we allow 5 of those plus the discretisation
//! bias of the Euler-Maruyama scheme, which is O(dt).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use read_sde::{IrSde, IrSdeConfig, TimeGrid, VpSde, VpSdeConfig};

const PATHS: usize = 20_000;

fn normals(rng: &mut ChaCha8Rng, out: &mut [f64]) {
    out.iter_mut().for_each(|e| *e = StandardNormal.sample(rng));
}

fn mean_and_variance(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var)
}

fn assert_close(what: &str, sample: f64, exact: f64, standard_error: f64, bias: f64) {
    let tolerance = 5.0 * standard_error + bias;
    assert!(
        (sample - exact).abs() < tolerance,
        "{what}: sample {sample}, closed form {exact}, tolerance {tolerance}"
    );
}

#[test]
fn forward_ir_sde_marginal_matches_euler_maruyama() {
    let (clean, retrieved) = (1.0, -0.2);
    for (seed, config) in [(1, IrSdeConfig::paper()), (2, IrSdeConfig::authors_code())] {
        let sde = IrSde::new(config).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let steps = 500;
        let dt = 1.0 / steps as f64;
        let mut z = vec![clean; PATHS];
        let mut noise = vec![0.0; PATHS];
        for k in 0..steps {
            // Only theta(t) and the diffusion enter the simulation, never the closed form.
            let t = k as f64 * dt;
            let (theta, g) = (sde.theta(t), sde.diffusion(t));
            normals(&mut rng, &mut noise);
            for (zi, e) in z.iter_mut().zip(&noise) {
                *zi += theta * (retrieved - *zi) * dt + g * dt.sqrt() * e;
            }
            let t_next = (k + 1) as f64 * dt;
            if [125, 250, 500].contains(&(k + 1)) {
                let (mean, var) = mean_and_variance(&z);
                let exact_mean = retrieved + (clean - retrieved) * sde.mean_coefficient(t_next);
                let std = sde.std(t_next);
                let n = PATHS as f64;
                assert_close("mean", mean, exact_mean, std / n.sqrt(), 2e-3);
                assert_close("std", var.sqrt(), std, std / (2.0 * n).sqrt(), 2e-3);
            }
        }
    }
}

#[test]
fn reverse_ir_sde_with_exact_gaussian_score_recovers_the_data_law() {
    // Data z0 ~ N(m, s^2): z(t) ~ N(zR + (m - zR) a, a^2 s^2 + std^2) with a = e^{-thetabar}.
    let (m, s, retrieved) = (0.7, 0.3, -0.5);
    let sde = IrSde::new(IrSdeConfig::paper()).unwrap();
    let marginal = |t: f64| {
        let a = sde.mean_coefficient(t);
        (retrieved + (m - retrieved) * a, a * a * s * s + sde.variance(t))
    };
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (mean1, var1) = marginal(1.0);
    let mut z = vec![0.0; PATHS];
    normals(&mut rng, &mut z);
    z.iter_mut().for_each(|x| *x = mean1 + var1.sqrt() * *x);

    let retrieved_vec = vec![retrieved; PATHS];
    let mut score = vec![0.0; PATHS];
    let mut noise = vec![0.0; PATHS];
    let times = TimeGrid::Uniform.times(400).unwrap();
    for step in times.windows(2) {
        let (mean_t, var_t) = marginal(step[0]);
        for (sc, x) in score.iter_mut().zip(&z) {
            *sc = -(x - mean_t) / var_t;
        }
        normals(&mut rng, &mut noise);
        sde.reverse_step(step[0], step[1], &mut z, &retrieved_vec, &score, &noise).unwrap();
    }
    let (mean, var) = mean_and_variance(&z);
    let n = PATHS as f64;
    assert_close("mean", mean, m, s / n.sqrt(), 5e-3);
    assert_close("variance", var, s * s, s * s * (2.0 / n).sqrt(), 5e-3);
}

#[test]
fn score_from_the_posterior_mean_clean_sample_is_the_exact_score() {
    // Tweedie: an MSE-trained denoiser predicts E[z0 | z(t)], and the score implied by that
    // prediction is the true score of the marginal. For Gaussian data both are closed form.
    let (m, s, retrieved) = (0.7, 0.3, -0.5);
    let sde = IrSde::new(IrSdeConfig::paper()).unwrap();
    for &t in &[0.01, 0.2, 0.6, 1.0] {
        let a = sde.mean_coefficient(t);
        let mean_t = retrieved + (m - retrieved) * a;
        let var_t = a * a * s * s + sde.variance(t);
        let noisy: Vec<f64> = (-4..=4).map(|k| mean_t + 0.5 * k as f64).collect();
        let posterior_mean: Vec<f64> =
            noisy.iter().map(|x| m + a * s * s / var_t * (x - mean_t)).collect();
        let mut score = vec![0.0; noisy.len()];
        let retrieved_vec = vec![retrieved; noisy.len()];
        sde.score_from_clean(t, &noisy, &posterior_mean, &retrieved_vec, &mut score).unwrap();
        for (x, sc) in noisy.iter().zip(&score) {
            let exact = -(x - mean_t) / var_t;
            assert!((sc - exact).abs() < 1e-9 * (1.0 + exact.abs()), "t = {t}: {sc} vs {exact}");
        }
    }
}

#[test]
fn reverse_vp_sde_with_exact_gaussian_score_recovers_the_data_law() {
    let (m, s) = (1.5, 0.4);
    let sde = VpSde::new(VpSdeConfig::score_sde()).unwrap();
    let marginal = |t: f64| {
        let a = sde.mean_coefficient(t);
        (a * m, a * a * s * s + sde.std(t).powi(2))
    };
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let (mean1, var1) = marginal(1.0);
    let mut x = vec![0.0; PATHS];
    normals(&mut rng, &mut x);
    x.iter_mut().for_each(|v| *v = mean1 + var1.sqrt() * *v);
    let mut score = vec![0.0; PATHS];
    let mut noise = vec![0.0; PATHS];
    let times = TimeGrid::Uniform.times(1000).unwrap();
    for step in times.windows(2) {
        let (mean_t, var_t) = marginal(step[0]);
        for (sc, v) in score.iter_mut().zip(&x) {
            *sc = -(v - mean_t) / var_t;
        }
        normals(&mut rng, &mut noise);
        sde.reverse_step(step[0], step[1], &mut x, &score, &noise).unwrap();
    }
    let (mean, var) = mean_and_variance(&x);
    let n = PATHS as f64;
    assert_close("mean", mean, m, s / n.sqrt(), 1e-2);
    assert_close("variance", var, s * s, s * s * (2.0 / n).sqrt(), 1e-2);
}
