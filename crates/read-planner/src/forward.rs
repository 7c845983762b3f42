//! The forward processes as batched candle ops.
//!
//! Every row of a batch has its own time `t`; its two scalar coefficients, the surviving
//! fraction `e^{-thetabar(t)}` and the marginal standard deviation, come from
//! [`read_sde::IrSde`], so the tensor code and the SDE crate cannot drift apart.

use candle_core::{Device, Tensor};
use read_nets::MotionVae;
use read_sde::IrSde;

use crate::error::{PlannerError, Result};

/// Per-row `e^{-thetabar(t)}` and `std(t)`, shaped `[B, 1, ..]` to broadcast against a
/// tensor of rank `rank` whose first axis is the batch.
pub fn marginal_coefficients(
    sde: &IrSde,
    t: &[f32],
    rank: usize,
    device: &Device,
) -> Result<(Tensor, Tensor)> {
    if let Some(&bad) = t.iter().find(|t| !(0.0..=1.0).contains(*t)) {
        return Err(PlannerError::InvalidInput {
            name: "t",
            reason: format!("{bad} is outside [0, 1]"),
        });
    }
    let mut shape = vec![1usize; rank.max(1)];
    shape[0] = t.len();
    let mean: Vec<f32> = t.iter().map(|&t| sde.mean_coefficient(f64::from(t)) as f32).collect();
    let std: Vec<f32> = t.iter().map(|&t| sde.std(f64::from(t)) as f32).collect();
    Ok((
        Tensor::from_vec(mean, shape.as_slice(), device)?,
        Tensor::from_vec(std, shape.as_slice(), device)?,
    ))
}

/// The IR-SDE marginal `x(t) = xR + (x0 - xR) e^{-thetabar(t)} + std(t) eps`, row by row:
/// `clean`, `retrieved` and `noise` share a shape `[B, ..]`, `t` has B entries.
/// READ-O applies it to motions `[B, S, 10]`, READ and READ-L to latents `[B, d]`.
pub fn marginal(
    sde: &IrSde,
    clean: &Tensor,
    retrieved: &Tensor,
    t: &[f32],
    noise: &Tensor,
) -> Result<Tensor> {
    if clean.dims() != retrieved.dims() || clean.dims() != noise.dims() {
        return Err(PlannerError::InvalidInput {
            name: "marginal",
            reason: format!(
                "clean {:?}, retrieved {:?} and noise {:?} differ",
                clean.dims(),
                retrieved.dims(),
                noise.dims()
            ),
        });
    }
    if clean.dims().first() != Some(&t.len()) {
        return Err(PlannerError::InvalidInput {
            name: "t",
            reason: format!("{} times for a batch of shape {:?}", t.len(), clean.dims()),
        });
    }
    let (mean, std) = marginal_coefficients(sde, t, clean.rank(), clean.device())?;
    let drift = (clean - retrieved)?.broadcast_mul(&mean)?;
    Ok(((retrieved + drift)? + noise.broadcast_mul(&std)?)?)
}

/// READ's forward process in latent space, decoded: `Dec(z(t))` with
/// `z(t) = zR + (z0 - zR) e^{-thetabar(t)} + std(t) eps`. `z0`, `zr`, `noise` are `[B, d]`.
pub fn latent_forward(
    vae: &MotionVae,
    sde: &IrSde,
    z0: &Tensor,
    zr: &Tensor,
    t: &[f32],
    noise: &Tensor,
) -> Result<Tensor> {
    Ok(vae.decode(&marginal(sde, z0, zr, t, noise)?)?)
}

/// `Forward(M0, MR, t) = Dec(Enc(MR) + (Enc(M0) - Enc(MR)) e^{-thetabar(t)} + std(t) eps)`
/// (ALGORITHMS.md section 3): motions `[B, S, 10]`, `noise [B, d]`.
pub fn read_forward(
    vae: &MotionVae,
    sde: &IrSde,
    m0: &Tensor,
    mr: &Tensor,
    t: &[f32],
    noise: &Tensor,
) -> Result<Tensor> {
    let z0 = vae.encode(m0)?;
    let zr = vae.encode(mr)?;
    latent_forward(vae, sde, &z0, &zr, t, noise)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use read_sde::IrSdeConfig;

    #[test]
    fn marginal_matches_the_sde_crate_row_by_row() {
        let sde = IrSde::new(IrSdeConfig::paper()).unwrap();
        let dev = Device::Cpu;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let shape = (3, 4, 2);
        let clean = read_nets::standard_normal(shape, &mut rng, &dev).unwrap();
        let retrieved = read_nets::standard_normal(shape, &mut rng, &dev).unwrap();
        let noise = read_nets::standard_normal(shape, &mut rng, &dev).unwrap();
        let t = [0.0f32, 0.3, 1.0];
        let got = marginal(&sde, &clean, &retrieved, &t, &noise).unwrap();
        let flat = |x: &Tensor| x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let (c, r, e, g) = (flat(&clean), flat(&retrieved), flat(&noise), flat(&got));
        for (row, &ti) in t.iter().enumerate() {
            let range = row * 8..(row + 1) * 8;
            let as64 = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<_>>();
            let mut want = vec![0.0; 8];
            sde.sample_marginal(
                f64::from(ti),
                &as64(&c[range.clone()]),
                &as64(&r[range.clone()]),
                &as64(&e[range.clone()]),
                &mut want,
            )
            .unwrap();
            for (a, b) in g[range].iter().zip(&want) {
                assert!((f64::from(*a) - b).abs() < 1e-5, "{a} vs {b}");
            }
        }
        // At t = 0 the marginal is the clean sample (up to rounding in `r + (c - r)`).
        for (a, b) in g[..8].iter().zip(&c[..8]) {
            assert!((a - b).abs() < 1e-6, "{a} vs {b}");
        }
    }

    #[test]
    fn marginal_rejects_bad_times_and_shapes() {
        let sde = IrSde::new(IrSdeConfig::paper()).unwrap();
        let x = Tensor::zeros((2, 3), candle_core::DType::F32, &Device::Cpu).unwrap();
        assert!(marginal(&sde, &x, &x, &[0.5, 1.5], &x).is_err());
        assert!(marginal(&sde, &x, &x, &[0.5], &x).is_err());
        let y = Tensor::zeros((2, 4), candle_core::DType::F32, &Device::Cpu).unwrap();
        assert!(marginal(&sde, &x, &y, &[0.5, 0.5], &x).is_err());
    }
}
