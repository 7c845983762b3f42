//! Seeded variable creation: a `VarBuilder` backend that creates the variables of a
//! `VarMap` from a ChaCha generator (candle's own CPU initialisers cannot be seeded).

use std::sync::Mutex;

use candle_core::{DType, Device, Result, Shape, Tensor, Var};
use candle_nn::{Init, VarBuilder, VarMap, var_builder::SimpleBackend};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, Uniform};

struct SeededBackend {
    varmap: VarMap,
    rng: Mutex<ChaCha8Rng>,
}

impl SeededBackend {
    fn draw(&self, shape: &Shape, init: Init) -> Result<Vec<f32>> {
        let n = shape.elem_count();
        let mut rng = self.rng.lock().expect("seeded rng lock poisoned");
        Ok(match init {
            Init::Const(c) => vec![c as f32; n],
            Init::Uniform { lo, up } => {
                let dist = Uniform::new(lo as f32, up as f32).map_err(candle_core::Error::wrap)?;
                (0..n).map(|_| dist.sample(&mut *rng)).collect()
            }
            Init::Randn { mean, stdev } => {
                let dist =
                    Normal::new(mean as f32, stdev as f32).map_err(candle_core::Error::wrap)?;
                (0..n).map(|_| dist.sample(&mut *rng)).collect()
            }
            Init::Kaiming { .. } => candle_core::bail!("Kaiming init is not used by read-nets"),
        })
    }
}

impl SimpleBackend for SeededBackend {
    fn get(
        &self,
        shape: Shape,
        name: &str,
        init: Init,
        dtype: DType,
        dev: &Device,
    ) -> Result<Tensor> {
        let mut data = self.varmap.data().lock().expect("VarMap lock poisoned");
        if let Some(var) = data.get(name) {
            if var.shape() != &shape {
                candle_core::bail!(
                    "variable `{name}` exists with shape {:?}, requested {:?}",
                    var.shape(),
                    shape
                );
            }
            return Ok(var.as_tensor().clone());
        }
        let values = self.draw(&shape, init)?;
        let var = Var::from_tensor(&Tensor::from_vec(values, shape, dev)?.to_dtype(dtype)?)?;
        let tensor = var.as_tensor().clone();
        data.insert(name.to_string(), var);
        Ok(tensor)
    }

    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> Result<Tensor> {
        let data = self.varmap.data().lock().expect("VarMap lock poisoned");
        match data.get(name) {
            Some(var) => Ok(var.as_tensor().clone()),
            None => candle_core::bail!("no variable `{name}`"),
        }
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.varmap.data().lock().expect("VarMap lock poisoned").contains_key(name)
    }
}

/// A `VarBuilder` that creates missing variables in `varmap`, drawing their initial values
/// from a ChaCha8 generator seeded with `seed` in creation order.
pub fn seeded_var_builder(
    varmap: &VarMap,
    seed: u64,
    dtype: DType,
    device: &Device,
) -> VarBuilder<'static> {
    let backend =
        SeededBackend { varmap: varmap.clone(), rng: Mutex::new(ChaCha8Rng::seed_from_u64(seed)) };
    VarBuilder::from_backend(Box::new(backend), dtype, device.clone())
}
