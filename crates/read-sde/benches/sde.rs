//! Costs of the hot paths at READ's sizes: a motion is 101 poses x 10 numbers.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use read_sde::{IrSde, IrSdeConfig, Rkf45, Rkf45Config, VpSde, VpSdeConfig};

const MOTION_LEN: usize = 101 * 10;

fn ir_sde_marginal_and_reverse_step(c: &mut Criterion) {
    let sde = IrSde::new(IrSdeConfig::paper()).unwrap();
    let clean: Vec<f64> = (0..MOTION_LEN).map(|i| (i as f64 * 0.01).sin()).collect();
    let retrieved: Vec<f64> = (0..MOTION_LEN).map(|i| (i as f64 * 0.01).cos()).collect();
    let noise: Vec<f64> = (0..MOTION_LEN).map(|i| ((i * 37 % 101) as f64 - 50.0) / 29.0).collect();
    let mut out = vec![0.0; MOTION_LEN];
    c.bench_function("irsde_sample_marginal_1010", |b| {
        b.iter(|| sde.sample_marginal(black_box(0.5), &clean, &retrieved, &noise, &mut out))
    });
    let mut score = vec![0.0; MOTION_LEN];
    c.bench_function("irsde_score_and_reverse_step_1010", |b| {
        b.iter(|| {
            sde.score_from_clean(0.5, &out, &clean, &retrieved, &mut score).unwrap();
            sde.reverse_step(0.5, 0.49, &mut out, &retrieved, &score, &noise).unwrap();
        })
    });
}

fn rkf45_probability_flow(c: &mut Criterion) {
    // The VPSDE sampler's ODE with a Gaussian-data score standing in for the network.
    let sde = VpSde::new(VpSdeConfig::default()).unwrap();
    let solver = Rkf45::new(Rkf45Config::authors()).unwrap();
    let start: Vec<f64> = (0..MOTION_LEN).map(|i| ((i * 37 % 101) as f64 - 50.0) / 29.0).collect();
    let mut score = vec![0.0; MOTION_LEN];
    c.bench_function("rkf45_vpsde_flow_1010", |b| {
        b.iter(|| {
            let mut x = start.clone();
            solver
                .try_integrate(
                    |t, x: &[f64], dx: &mut [f64]| {
                        let a = sde.mean_coefficient(t);
                        let var = a * a * 0.04 + sde.std(t).powi(2);
                        for (sc, v) in score.iter_mut().zip(x) {
                            *sc = -(v - 0.3 * a) / var;
                        }
                        sde.probability_flow_drift(t, x, &score, dx)
                    },
                    1.0,
                    1e-3,
                    &mut x,
                )
                .unwrap()
        })
    });
}

criterion_group!(benches, ir_sde_marginal_and_reverse_step, rkf45_probability_flow);
criterion_main!(benches);
