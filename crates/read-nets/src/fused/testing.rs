//! What the kernels' tests share: seeded inputs, and the comparison of a fused op's
//! values and gradients with its primitive formula.

use candle_core::{Device, Tensor, Var};

pub(crate) fn random(shape: &[usize], seed: u64) -> Tensor {
    use rand::SeedableRng;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    crate::rng::standard_normal(shape, &mut rng, &Device::Cpu).unwrap()
}

pub(crate) fn values(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

pub(crate) fn assert_close(a: &[f32], b: &[f32], tol: f32, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!((x - y).abs() <= tol * (1.0 + y.abs()), "{what}[{i}]: fused {x} vs primitive {y}");
    }
}

/// Runs `f` on fresh variables, backpropagates `sum(f(..) * probe)` and returns the
/// output and every input's gradient.
pub(crate) fn run(
    inputs: &[Tensor],
    probe: &Tensor,
    f: impl Fn(&[Tensor]) -> Tensor,
) -> (Vec<f32>, Vec<Vec<f32>>) {
    let vars: Vec<Var> = inputs.iter().map(|t| Var::from_tensor(t).unwrap()).collect();
    let ts: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
    let out = f(&ts);
    let grads = out.mul(probe).unwrap().sum_all().unwrap().backward().unwrap();
    let g = vars.iter().map(|v| values(grads.get(v).expect("gradient"))).collect();
    (values(&out), g)
}

pub(crate) fn compare(
    inputs: &[Tensor],
    fused: impl Fn(&[Tensor]) -> Tensor,
    prim: impl Fn(&[Tensor]) -> Tensor,
    what: &str,
) {
    let out_shape = prim(inputs).dims().to_vec();
    let probe = random(&out_shape, 99);
    let (fv, fg) = run(inputs, &probe, fused);
    let (pv, pg) = run(inputs, &probe, prim);
    assert_close(&fv, &pv, 1e-4, &format!("{what} value"));
    for (i, (a, b)) in fg.iter().zip(&pg).enumerate() {
        assert_close(a, b, 2e-3, &format!("{what} grad of input {i}"));
    }
}
