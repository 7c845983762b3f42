//! Shared helpers for the integration tests.
#![allow(dead_code)]

use candle_core::{DType, Device, Tensor};
use candle_nn::VarMap;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use read_nets::{POSE_DIM, standard_normal, uniform};

pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// Random images `[b, h, w, 4]` in [0, 1).
pub fn images(b: usize, size: [usize; 2], seed: u64) -> Tensor {
    uniform((b, size[0], size[1], 4), 0.0, 1.0, &mut rng(seed), &Device::Cpu).unwrap()
}

/// Random poses `[b, s, 10]`, uv inside the image.
pub fn poses(b: usize, s: usize, seed: u64) -> Tensor {
    uniform((b, s, POSE_DIM), -0.9, 0.9, &mut rng(seed), &Device::Cpu).unwrap()
}

/// Diffusion times `[b]` in (0, 1).
pub fn times(b: usize, seed: u64) -> Tensor {
    uniform(b, 0.01, 1.0, &mut rng(seed), &Device::Cpu).unwrap()
}

pub fn normal(shape: (usize, usize), seed: u64) -> Tensor {
    standard_normal(shape, &mut rng(seed), &Device::Cpu).unwrap()
}

/// Backpropagates `loss` and asserts that every variable of `varmap` received a finite,
/// non-zero gradient; names the offending variable otherwise.
pub fn assert_every_parameter_learns(varmap: &VarMap, loss: &Tensor) {
    assert_every_parameter_learns_except(varmap, loss, &[]);
}

/// As [`assert_every_parameter_learns`], but variables whose name contains one of
/// `structurally_zero` must get an all-zero gradient or none at all (checked, not skipped).
pub fn assert_every_parameter_learns_except(
    varmap: &VarMap,
    loss: &Tensor,
    structurally_zero: &[&str],
) {
    let grads = loss.backward().unwrap();
    let data = varmap.data().lock().unwrap();
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    assert!(!names.is_empty());
    for name in names {
        let var = &data[name];
        let expected_zero = structurally_zero.iter().any(|p| name.contains(p));
        let Some(grad) = grads.get(var.as_tensor()) else {
            // A parameter that takes no part in the loss has, exactly, a zero gradient.
            assert!(expected_zero, "`{name}` received no gradient");
            continue;
        };
        let g = grad.flatten_all().unwrap().to_dtype(DType::F64).unwrap().to_vec1::<f64>().unwrap();
        assert!(g.iter().all(|x| x.is_finite()), "`{name}` has a non-finite gradient");
        let norm: f64 = g.iter().map(|x| x * x).sum::<f64>().sqrt();
        if expected_zero {
            assert!(norm < 1e-6, "`{name}` was expected to have a zero gradient, got norm {norm}");
        } else {
            assert!(norm > 0.0, "`{name}` has an all-zero gradient");
        }
    }
}
