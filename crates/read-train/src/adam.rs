//! Adam with its state in the open, so a checkpoint can hold the moments and a resumed run
//! continues bit for bit (candle-nn's `AdamW` keeps them private).

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};
use candle_nn::VarMap;

use crate::error::{PlannerError, Result};

/// Adam (Kingma and Ba, 2015) without weight decay, as `torch.optim.Adam` with its defaults
/// `betas = (0.9, 0.999)`, `eps = 1e-8`.
#[derive(Debug)]
pub struct Adam {
    params: Vec<(String, Var)>,
    first: Vec<Tensor>,
    second: Vec<Tensor>,
    /// Updates applied so far (the bias-correction exponent).
    steps: u64,
    beta1: f64,
    beta2: f64,
    eps: f64,
}

impl Adam {
    /// An optimiser over every variable of `varmap`, with zero moments.
    pub fn new(varmap: &VarMap) -> Result<Self> {
        let mut params: Vec<(String, Var)> = {
            let data = varmap
                .data()
                .lock()
                .map_err(|_| PlannerError::InvalidData("VarMap lock poisoned".into()))?;
            data.iter().map(|(k, v)| (k.clone(), v.clone())).collect()
        };
        // A fixed order, so moments are saved and restored by name.
        params.sort_by(|a, b| a.0.cmp(&b.0));
        let first =
            params.iter().map(|(_, v)| v.zeros_like()).collect::<candle_core::Result<Vec<_>>>()?;
        let second =
            params.iter().map(|(_, v)| v.zeros_like()).collect::<candle_core::Result<Vec<_>>>()?;
        Ok(Adam { params, first, second, steps: 0, beta1: 0.9, beta2: 0.999, eps: 1e-8 })
    }

    /// Updates applied so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// One update with learning rate `lr`. Variables without a gradient are left alone
    /// (their moments too).
    pub fn step(&mut self, grads: &GradStore, lr: f64) -> Result<()> {
        self.step_summed(std::slice::from_ref(grads), lr)
    }

    /// One update with the sum of `shards`' gradients, added in their order (so the sum
    /// does not depend on which thread computed which shard): data-parallel training,
    /// where each shard's loss was weighted by its share of the batch. A variable without a
    /// gradient in any shard is left alone; one shard is [`Adam::step`].
    pub fn step_summed(&mut self, shards: &[GradStore], lr: f64) -> Result<()> {
        self.steps += 1;
        let exponent = i32::try_from(self.steps).unwrap_or(i32::MAX);
        let correction1 = 1.0 - self.beta1.powi(exponent);
        let correction2 = 1.0 - self.beta2.powi(exponent);
        for (i, (_, var)) in self.params.iter().enumerate() {
            let mut parts = shards.iter().filter_map(|g| g.get(var.as_tensor()));
            let Some(first) = parts.next() else { continue };
            let summed;
            let grad = match parts.next() {
                None => first,
                Some(second) => {
                    summed = parts.try_fold((first + second)?, |total, g| total + g)?;
                    &summed
                }
            };
            let m = ((&self.first[i] * self.beta1)? + (grad * (1.0 - self.beta1))?)?;
            let v = ((&self.second[i] * self.beta2)? + (grad.sqr()? * (1.0 - self.beta2))?)?;
            let denom = ((&v / correction2)?.sqrt()? + self.eps)?;
            let update = ((&m / correction1)? / denom)?;
            var.set(&(var.as_tensor() - (update * lr)?)?)?;
            self.first[i] = m;
            self.second[i] = v;
        }
        Ok(())
    }

    /// The state as named tensors (`adam.m.<var>`, `adam.v.<var>`) plus the step count.
    pub fn state(&self) -> (u64, Vec<(String, Tensor)>) {
        let mut out = Vec::with_capacity(2 * self.params.len());
        for (i, (name, _)) in self.params.iter().enumerate() {
            out.push((format!("adam.m.{name}"), self.first[i].clone()));
            out.push((format!("adam.v.{name}"), self.second[i].clone()));
        }
        (self.steps, out)
    }

    /// Restores a state saved by [`Adam::state`]; every moment must be present with its
    /// variable's shape.
    pub fn load_state(
        &mut self,
        steps: u64,
        tensors: &HashMap<String, Tensor>,
        path: &std::path::Path,
    ) -> Result<()> {
        for (i, (name, var)) in self.params.iter().enumerate() {
            for (slot, key) in [(0, format!("adam.m.{name}")), (1, format!("adam.v.{name}"))] {
                let t = read_planner::stored_tensor(
                    tensors,
                    key,
                    var.dims(),
                    path,
                    "optimiser state lacks",
                )?;
                if slot == 0 {
                    self.first[i] = t.clone();
                } else {
                    self.second[i] = t.clone();
                }
            }
        }
        self.steps = steps;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};

    /// Three Adam steps on `f(w) = sum (w - 3)^2`, against the update written out in f64.
    #[test]
    fn matches_a_hand_written_adam_on_a_quadratic() {
        let varmap = VarMap::new();
        let w = varmap.get(2, "w", candle_nn::Init::Const(0.5), DType::F32, &Device::Cpu).unwrap();
        let mut adam = Adam::new(&varmap).unwrap();
        let (b1, b2, eps, lr) = (0.9f64, 0.999f64, 1e-8f64, 0.1f64);
        let mut expect = [0.5f64, 0.5];
        let (mut m, mut v) = ([0.0f64; 2], [0.0f64; 2]);
        for step in 1..=3 {
            let loss = (&w - 3.0).unwrap().sqr().unwrap().sum_all().unwrap();
            adam.step(&loss.backward().unwrap(), lr).unwrap();
            for j in 0..2 {
                let g = 2.0 * (expect[j] - 3.0);
                m[j] = b1 * m[j] + (1.0 - b1) * g;
                v[j] = b2 * v[j] + (1.0 - b2) * g * g;
                let mhat = m[j] / (1.0 - b1.powi(step));
                let vhat = v[j] / (1.0 - b2.powi(step));
                expect[j] -= lr * mhat / (vhat.sqrt() + eps);
            }
        }
        let got = w.to_vec1::<f32>().unwrap();
        for (g, e) in got.iter().zip(expect) {
            assert!((f64::from(*g) - e).abs() < 1e-5, "{g} vs {e}");
        }
        // The first step of Adam moves every coordinate by about lr.
        assert!((expect[0] - (0.5 + 3.0 * 0.1)).abs() < 0.05);
        assert_eq!(adam.steps(), 3);
    }

    /// Two shards' gradients of the halves of a loss make the step the whole loss makes.
    #[test]
    fn a_summed_step_over_shards_is_the_step_of_their_total() {
        let run = |sharded: bool| {
            let varmap = VarMap::new();
            let w = varmap.get(3, "w", candle_nn::Init::Const(0.5), DType::F32, &Device::Cpu);
            let w = w.unwrap();
            let mut adam = Adam::new(&varmap).unwrap();
            for _ in 0..3 {
                let first = (&w - 3.0).unwrap().sqr().unwrap().sum_all().unwrap();
                let second = (&w * 2.0).unwrap().sqr().unwrap().sum_all().unwrap();
                if sharded {
                    let grads = [first.backward().unwrap(), second.backward().unwrap()];
                    adam.step_summed(&grads, 0.1).unwrap();
                } else {
                    adam.step(&(first + second).unwrap().backward().unwrap(), 0.1).unwrap();
                }
            }
            w.to_vec1::<f32>().unwrap()
        };
        let (whole, sharded) = (run(false), run(true));
        assert_ne!(whole, vec![0.5; 3], "the steps moved nothing");
        for (a, b) in whole.iter().zip(&sharded) {
            assert!((a - b).abs() < 1e-6, "{whole:?} vs {sharded:?}");
        }
    }

    #[test]
    fn state_round_trips_and_checks_shapes() {
        let varmap = VarMap::new();
        varmap.get((2, 3), "a", candle_nn::Init::Const(1.0), DType::F32, &Device::Cpu).unwrap();
        let adam = Adam::new(&varmap).unwrap();
        let (steps, state) = adam.state();
        let map: HashMap<String, Tensor> = state.into_iter().collect();
        let mut other = Adam::new(&varmap).unwrap();
        other.load_state(steps + 5, &map, std::path::Path::new("x")).unwrap();
        assert_eq!(other.steps(), 5);
        let mut bad = map.clone();
        bad.insert("adam.m.a".into(), Tensor::zeros(4, DType::F32, &Device::Cpu).unwrap());
        assert!(matches!(
            other.load_state(0, &bad, std::path::Path::new("x")),
            Err(PlannerError::ShapeMismatch { .. })
        ));
        bad.remove("adam.m.a");
        assert!(matches!(
            other.load_state(0, &bad, std::path::Path::new("x")),
            Err(PlannerError::Inconsistent { .. })
        ));
    }
}
