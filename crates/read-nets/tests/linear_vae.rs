//! The linear VAE's closed-form fit: exact where the motions' rank allows, the least
//! reconstruction loss of any rank-d linear codec otherwise, whitened latents, and clear
//! errors for bad input.

mod common;

use candle_core::{Device, Tensor};
use common::*;
use nalgebra::DMatrix;
use read_nets::{
    MotionVae, MotionVaeConfig, POSE_DIM, Preset, Trainable, VaeCodec, fit_linear_vae,
};

fn linear_config() -> MotionVaeConfig {
    MotionVaeConfig { codec: VaeCodec::Linear, ..MotionVaeConfig::preset(Preset::Tiny) }
}

/// A linear VAE with the fit of `motions [n, S, 10]` set into its variables.
fn fitted(cfg: &MotionVaeConfig, motions: &Tensor) -> MotionVae {
    let t = Trainable::<MotionVae>::new(cfg, &Device::Cpu, 0).unwrap();
    let flat = motions.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let fit = fit_linear_vae(cfg, &flat, &Device::Cpu).unwrap();
    let vars = t.varmap.data().lock().unwrap();
    for (name, value) in fit.named() {
        vars[name].set(value).unwrap();
    }
    drop(vars);
    t.network
}

fn values(x: &Tensor) -> Vec<f32> {
    x.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

/// The VAE loss's reconstruction terms, without the KL: `sum_k w_k MSE_k`.
fn reconstruction_loss(cfg: &MotionVaeConfig, motions: &Tensor, rec: &Tensor) -> f64 {
    let (m, r) = (values(motions), values(rec));
    let per_column = [cfg.uv_weight / 2.0, cfg.uv_weight / 2.0, cfg.depth_weight]
        .into_iter()
        .chain([1.0 / 6.0; 6])
        .chain([1.0])
        .collect::<Vec<_>>();
    let poses = (m.len() / POSE_DIM) as f64;
    m.iter()
        .zip(&r)
        .enumerate()
        .map(|(i, (a, b))| per_column[i % POSE_DIM] * f64::from(a - b).powi(2))
        .sum::<f64>()
        / poses
}

#[test]
fn motions_of_rank_below_the_latent_size_come_back_exactly_with_whitened_latents() {
    let cfg = linear_config();
    // 10 motions span at most 9 directions about their mean; the latent has 16.
    let motions = poses(10, cfg.horizon, 1);
    let vae = fitted(&cfg, &motions);
    let rec = vae.reconstruct(&motions).unwrap();
    let worst =
        values(&rec).iter().zip(values(&motions)).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    assert!(worst < 1e-4, "reconstruction off by {worst}");
    let z = vae.encode(&motions).unwrap();
    let (mean, var) = (z.mean(0).unwrap(), z.sqr().unwrap().mean(0).unwrap());
    let (mean, var) = (values(&mean), values(&var));
    // Nine components carry the motions, with the prior's zero mean and unit variance;
    // the other seven are zero for every motion.
    assert!(mean.iter().all(|m| m.abs() < 1e-4), "{mean:?}");
    assert_eq!(var.iter().filter(|v| (**v - 1.0).abs() < 1e-3).count(), 9, "{var:?}");
    assert_eq!(var.iter().filter(|v| v.abs() < 1e-9).count(), 7, "{var:?}");
    // The decoder inverts the encoder on the latents it uses.
    let again = vae.encode(&vae.decode(&z).unwrap()).unwrap();
    let drift =
        values(&again).iter().zip(values(&z)).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    assert!(drift < 1e-3, "{drift}");
}

#[test]
fn the_fit_loses_exactly_the_weighed_variance_beyond_the_latent_size() {
    // Eckart-Young: no rank-d linear codec reconstructs with less loss than the
    // projection on the d leading components, which loses the rest of the variance.
    for depth_weight in [1.0, 40.0] {
        let cfg = MotionVaeConfig { depth_weight, ..linear_config() };
        let n = 60;
        let motions = poses(n, cfg.horizon, 2);
        let vae = fitted(&cfg, &motions);
        let loss = reconstruction_loss(&cfg, &motions, &vae.reconstruct(&motions).unwrap());
        // The covariance's eigenvalues, computed independently of the fit's SVD.
        let m = values(&motions);
        let flat = cfg.horizon * POSE_DIM;
        let sqrt_w = |e: usize| {
            let c = e % POSE_DIM;
            match c {
                0 | 1 => (cfg.uv_weight / 2.0).sqrt(),
                2 => depth_weight.sqrt(),
                9 => 1.0,
                _ => (1.0f64 / 6.0).sqrt(),
            }
        };
        let mean: Vec<f64> = (0..flat)
            .map(|e| (0..n).map(|i| f64::from(m[i * flat + e])).sum::<f64>() / n as f64)
            .collect();
        let y =
            DMatrix::from_fn(n, flat, |i, e| (f64::from(m[i * flat + e]) - mean[e]) * sqrt_w(e));
        let mut eigen: Vec<f64> =
            (y.transpose() * &y).symmetric_eigenvalues().iter().copied().collect();
        eigen.sort_by(|a, b| b.total_cmp(a));
        let lost = eigen[cfg.latent_dim..].iter().sum::<f64>() / (n * cfg.horizon) as f64;
        assert!(
            (loss - lost).abs() <= 1e-3 * lost,
            "depth weight {depth_weight}: {loss} vs {lost}"
        );
        // A codec with fewer components loses more.
        assert!(lost < eigen[cfg.latent_dim - 1..].iter().sum::<f64>() / (n * cfg.horizon) as f64);
    }
}

#[test]
fn the_fit_refuses_bad_motions_and_the_transformer_codec_naming_the_problem() {
    let cfg = linear_config();
    let flat = cfg.horizon * POSE_DIM;
    let cpu = Device::Cpu;
    let short = vec![0.0f32; flat + 3];
    let e = fit_linear_vae(&cfg, &short, &cpu).unwrap_err().to_string();
    assert!(e.contains("motions") && e.contains(&flat.to_string()), "{e}");
    assert!(fit_linear_vae(&cfg, &[], &cpu).unwrap_err().to_string().contains("motions"));
    let mut nan = vec![0.5f32; 2 * flat];
    nan[7] = f32::NAN;
    let e = fit_linear_vae(&cfg, &nan, &cpu).unwrap_err().to_string();
    assert!(e.contains("non-finite") && e.contains('7'), "{e}");
    let transformer = MotionVaeConfig::preset(Preset::Tiny);
    let e = fit_linear_vae(&transformer, &vec![0.5f32; 2 * flat], &cpu).unwrap_err().to_string();
    assert!(e.contains("linear codec"), "{e}");
    // Identical motions fit to a codec that returns them, with every latent zero.
    let same = poses(1, cfg.horizon, 3).repeat((4, 1, 1)).unwrap();
    let vae = fitted(&cfg, &same);
    assert!(values(&vae.encode(&same).unwrap()).iter().all(|z| *z == 0.0));
    let rec = values(&vae.reconstruct(&same).unwrap());
    assert!(rec.iter().zip(values(&same)).all(|(a, b)| (a - b).abs() < 1e-5));
}

#[test]
fn every_linear_vae_parameter_gets_a_gradient() {
    let cfg = linear_config();
    let t = Trainable::<MotionVae>::new(&cfg, &Device::Cpu, 4).unwrap();
    let loss = t.network.loss(&poses(4, cfg.horizon, 5), &normal((4, cfg.latent_dim), 6)).unwrap();
    assert!(loss.total.to_scalar::<f32>().unwrap().is_finite());
    assert_every_parameter_learns(&t.varmap, &loss.total);
}

#[test]
fn the_linear_codec_and_standardised_poses_are_refused_together() {
    use read_nets::{MotionStatistics, Validate};
    let cfg = linear_config();
    let stats = MotionStatistics::of(&values(&poses(3, cfg.horizon, 7)), cfg.horizon).unwrap();
    let both = MotionVaeConfig { standardisation: Some(stats), ..cfg };
    let e = both.validate().unwrap_err().to_string();
    assert!(e.contains("standardisation") && e.contains("linear"), "{e}");
}
