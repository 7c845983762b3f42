//! Checkpoints: safetensors weights plus the config as JSON, written atomically and loaded
//! with validation.
//!
//! A checkpoint `<stem>` is two files: `<stem>.safetensors` (every variable of the
//! network's `VarMap`, by name) and `<stem>.json` (`{format_version, kind, config}`).
//! Loading rebuilds the network from the stored config and then checks, tensor by tensor,
//! that the file holds exactly the tensors the network needs with the shapes it expects.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::byol::ByolNet;
use crate::config::{LatentReverseConfig, MotionVaeConfig, ReverseNetConfig, Validate};
use crate::energy::EnergyNet;
use crate::error::{NetsError, Result};
use crate::guided::GuidedReverseNet;
use crate::init::seeded_var_builder;
use crate::latent::LatentReverseNet;
use crate::reverse::ReverseNet;
use crate::vae::MotionVae;

/// Version of the checkpoint layout written by this crate.
pub const CHECKPOINT_FORMAT_VERSION: u32 = 1;

/// A network that can be built from a config and stored in a checkpoint.
pub trait Network: Sized {
    /// Its configuration.
    type Config: Serialize + DeserializeOwned + Validate + Clone;
    /// The name stored in the checkpoint's `kind` field.
    const KIND: &'static str;
    /// Builds the network, creating its variables through `vb`.
    fn build(cfg: &Self::Config, vb: VarBuilder<'_>) -> Result<Self>;
}

impl Network for ReverseNet {
    type Config = ReverseNetConfig;
    const KIND: &'static str = "reverse_net";
    fn build(cfg: &Self::Config, vb: VarBuilder<'_>) -> Result<Self> {
        ReverseNet::new(cfg, vb)
    }
}

impl Network for GuidedReverseNet {
    type Config = ReverseNetConfig;
    const KIND: &'static str = "guided_reverse_net";
    fn build(cfg: &Self::Config, vb: VarBuilder<'_>) -> Result<Self> {
        GuidedReverseNet::new(cfg, vb)
    }
}

impl Network for EnergyNet {
    type Config = ReverseNetConfig;
    const KIND: &'static str = "energy_net";
    fn build(cfg: &Self::Config, vb: VarBuilder<'_>) -> Result<Self> {
        EnergyNet::new(cfg, vb)
    }
}

impl Network for ByolNet {
    type Config = ReverseNetConfig;
    const KIND: &'static str = "byol_net";
    fn build(cfg: &Self::Config, vb: VarBuilder<'_>) -> Result<Self> {
        ByolNet::new(cfg, vb)
    }
}

impl Network for MotionVae {
    type Config = MotionVaeConfig;
    const KIND: &'static str = "motion_vae";
    fn build(cfg: &Self::Config, vb: VarBuilder<'_>) -> Result<Self> {
        MotionVae::new(cfg, vb)
    }
}

impl Network for LatentReverseNet {
    type Config = LatentReverseConfig;
    const KIND: &'static str = "latent_reverse_net";
    fn build(cfg: &Self::Config, vb: VarBuilder<'_>) -> Result<Self> {
        LatentReverseNet::new(cfg, vb)
    }
}

/// A freshly built network together with the `VarMap` that owns its (trainable) weights.
pub struct Trainable<N> {
    /// The network.
    pub network: N,
    /// Its variables, for an optimiser and for saving.
    pub varmap: VarMap,
}

impl<N: Network> Trainable<N> {
    /// Builds `N` with new f32 variables on `device`, initialised from a generator seeded
    /// with `seed` (the same seed gives the same weights).
    pub fn new(cfg: &N::Config, device: &Device, seed: u64) -> Result<Self> {
        let varmap = VarMap::new();
        let vb = seeded_var_builder(&varmap, seed, DType::F32, device);
        let network = N::build(cfg, vb)?;
        Ok(Trainable { network, varmap })
    }

    /// Number of trainable scalars.
    pub fn parameter_count(&self) -> usize {
        parameter_count(&self.varmap)
    }

    /// The same network with its weights read as constants, for inference: built on
    /// detached views of these variables (`cfg` must be the one `self` was built with).
    /// The views share the variables' storage, so it computes what `self.network` computes,
    /// updates included, but records no autograd graph: candle otherwise keeps every
    /// intermediate tensor of a forward alive until its output is dropped. Its outputs
    /// carry no gradient to the variables, so it cannot be trained.
    pub fn frozen(&self, cfg: &N::Config) -> Result<N> {
        let data = self.varmap.data().lock().expect("VarMap lock poisoned");
        let device = data.values().next().map_or(Device::Cpu, |v| v.device().clone());
        let constants: HashMap<String, Tensor> =
            data.iter().map(|(name, var)| (name.clone(), var.as_tensor().detach())).collect();
        N::build(cfg, VarBuilder::from_tensors(constants, DType::F32, &device))
    }
}

/// Number of scalars in all variables of `varmap`.
pub fn parameter_count(varmap: &VarMap) -> usize {
    varmap.all_vars().iter().map(|v| v.elem_count()).sum()
}

/// The two files of a checkpoint.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CheckpointPaths {
    /// `<stem>.safetensors`.
    pub weights: PathBuf,
    /// `<stem>.json`.
    pub config: PathBuf,
}

impl CheckpointPaths {
    /// The paths for `stem` (any extension of `stem` is replaced).
    pub fn for_stem(stem: &Path) -> Self {
        CheckpointPaths {
            weights: stem.with_extension("safetensors"),
            config: stem.with_extension("json"),
        }
    }
}

#[derive(Serialize, Deserialize)]
struct ConfigFile<C> {
    format_version: u32,
    kind: String,
    config: C,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> NetsError + '_ {
    move |source| NetsError::Io { path: path.to_path_buf(), source }
}

/// Saves the network's variables and config under `stem` (two files, each written to a
/// temporary name and renamed).
pub fn save_checkpoint<N: Network>(
    stem: &Path,
    cfg: &N::Config,
    varmap: &VarMap,
) -> Result<CheckpointPaths> {
    let paths = CheckpointPaths::for_stem(stem);
    let tensors: HashMap<String, Tensor> = {
        let data = varmap.data().lock().expect("VarMap lock poisoned");
        data.iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect()
    };
    read_fs::write_atomic_with(&paths.weights, |tmp| -> Result<()> {
        candle_core::safetensors::save(&tensors, tmp)?;
        Ok(())
    })?;
    let file = ConfigFile {
        format_version: CHECKPOINT_FORMAT_VERSION,
        kind: N::KIND.to_string(),
        config: cfg,
    };
    let json = serde_json::to_vec_pretty(&file)
        .map_err(|source| NetsError::Json { path: paths.config.clone(), source })?;
    read_fs::write_atomic(&paths.config, &json)?;
    Ok(paths)
}

fn first_difference(
    expected: &serde_json::Value,
    found: &serde_json::Value,
    path: &str,
) -> Option<(String, String, String)> {
    use serde_json::Value;
    match (expected, found) {
        (Value::Object(a), Value::Object(b)) => {
            let mut keys: Vec<&String> = a.keys().chain(b.keys()).collect();
            keys.sort();
            keys.dedup();
            keys.into_iter().find_map(|k| {
                let sub = if path.is_empty() { k.clone() } else { format!("{path}.{k}") };
                match (a.get(k), b.get(k)) {
                    (Some(x), Some(y)) => first_difference(x, y, &sub),
                    (x, y) => Some((sub, fmt_opt(x), fmt_opt(y))),
                }
            })
        }
        (Value::Array(a), Value::Array(b)) if a.len() == b.len() => a
            .iter()
            .zip(b)
            .enumerate()
            .find_map(|(i, (x, y))| first_difference(x, y, &format!("{path}[{i}]"))),
        (a, b) if a == b => None,
        (a, b) => Some((path.to_string(), a.to_string(), b.to_string())),
    }
}

fn fmt_opt(v: Option<&serde_json::Value>) -> String {
    v.map_or_else(|| "absent".to_string(), |v| v.to_string())
}

/// Reads and validates a checkpoint's config file without touching the weights.
pub fn read_checkpoint_config<N: Network>(stem: &Path) -> Result<N::Config> {
    let paths = CheckpointPaths::for_stem(stem);
    let path = &paths.config;
    let text = fs::read(path).map_err(io(path))?;
    let json = |source| NetsError::Json { path: path.clone(), source };
    let file: ConfigFile<serde_json::Value> = serde_json::from_slice(&text).map_err(json)?;
    if file.kind != N::KIND {
        return Err(NetsError::KindMismatch {
            path: path.clone(),
            expected: N::KIND.into(),
            found: file.kind,
        });
    }
    if file.format_version != CHECKPOINT_FORMAT_VERSION {
        return Err(NetsError::ConfigMismatch {
            path: path.clone(),
            field: "format_version".into(),
            expected: CHECKPOINT_FORMAT_VERSION.to_string(),
            found: file.format_version.to_string(),
        });
    }
    let cfg: N::Config = serde_json::from_value(file.config).map_err(json)?;
    cfg.validate()?;
    Ok(cfg)
}

/// Loads a checkpoint written by [`save_checkpoint`] onto `device`.
///
/// With `expected = Some(cfg)`, the stored config must equal `cfg` (the first differing
/// field is named). Every variable of the rebuilt network must be in the file with the
/// same shape, and the file may hold no other tensors.
pub fn load_checkpoint<N: Network>(
    stem: &Path,
    device: &Device,
    expected: Option<&N::Config>,
) -> Result<Trainable<N>> {
    let paths = CheckpointPaths::for_stem(stem);
    let cfg = read_checkpoint_config::<N>(stem)?;
    if let Some(expected) = expected {
        let to_value = |c: &N::Config| {
            serde_json::to_value(c)
                .map_err(|source| NetsError::Json { path: paths.config.clone(), source })
        };
        if let Some((field, expected, found)) =
            first_difference(&to_value(expected)?, &to_value(&cfg)?, "")
        {
            return Err(NetsError::ConfigMismatch {
                path: paths.config.clone(),
                field,
                expected,
                found,
            });
        }
    }
    let trainable = Trainable::<N>::new(&cfg, device, 0)?;
    load_weights_into(&trainable.varmap, &paths.weights, device)?;
    Ok(trainable)
}

/// Copies the tensors of a safetensors file into `varmap`'s variables, checking that the
/// names and shapes match exactly.
pub fn load_weights_into(varmap: &VarMap, weights: &Path, device: &Device) -> Result<()> {
    if !weights.exists() {
        return Err(NetsError::Io {
            path: weights.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "weights file not found"),
        });
    }
    let mut stored = candle_core::safetensors::load(weights, device)?;
    let data = varmap.data().lock().expect("VarMap lock poisoned");
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let tensor = stored.remove(name).ok_or_else(|| NetsError::MissingTensor {
            path: weights.to_path_buf(),
            name: name.clone(),
        })?;
        if tensor.dims() != var.dims() {
            return Err(NetsError::TensorShape {
                path: weights.to_path_buf(),
                name: name.clone(),
                expected: var.dims().to_vec(),
                found: tensor.dims().to_vec(),
            });
        }
        var.set(&tensor.to_dtype(var.dtype())?)?;
    }
    if let Some(name) = stored.keys().min() {
        return Err(NetsError::UnexpectedTensor {
            path: weights.to_path_buf(),
            name: name.clone(),
        });
    }
    Ok(())
}
