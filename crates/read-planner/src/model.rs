//! A trained model in memory: its configs and the networks of its method.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};
use candle_nn::VarMap;
use read_nets::{
    ByolNet, EnergyNet, GuidedReverseNet, LatentReverseNet, MotionVae, Network, ReverseNet,
    Trainable,
};
use serde::{Deserialize, Serialize};

use crate::config::{Method, NetworkConfigs, PlannerConfig};
use crate::error::{PlannerError, Result};

/// How a model was trained, as its training run recorded it (read-train's `TrainConfig` as
/// JSON). Planning never reads it, so a planner built without training loads a model from
/// any training version; read-train parses it when a run builds on the model.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct TrainingRecord(pub serde_json::Value);

/// The two variable groups of a model, trained one after the other: the motion VAE and
/// the denoiser (a training run's two phases).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Motion-VAE pretraining.
    Vae,
    /// The reverse network (task-space or latent).
    Denoiser,
}

impl Phase {
    /// The name in progress bars and messages.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Vae => "vae",
            Phase::Denoiser => "denoiser",
        }
    }
}

/// The networks of one method, each with the variables that own its weights.
pub enum Weights {
    /// READ: the motion VAE (frozen after pretraining) and the task-space reverse network.
    Read {
        /// Enc^M / Dec^M.
        vae: Trainable<MotionVae>,
        /// Reverse(I, M(t), t).
        reverse: Trainable<ReverseNet>,
    },
    /// READ-O: the task-space reverse network alone.
    ReadO {
        /// Reverse(I, M(t), t).
        reverse: Trainable<ReverseNet>,
    },
    /// READ-L: the motion VAE and the latent reverse network.
    ReadL {
        /// Enc^M / Dec^M.
        vae: Trainable<MotionVae>,
        /// The latent denoiser.
        latent: Trainable<LatentReverseNet>,
    },
    /// A baseline of [`crate::baselines`]: READ's task-space reverse network, trained with
    /// the baseline's objective.
    Baseline {
        /// Which baseline.
        method: Method,
        /// Reverse(I, x, t), read as the motion (Deterministic) or the noise (the others).
        reverse: Trainable<ReverseNet>,
    },
    /// VPSDE+CG: READ's reverse network with the retrieved motion as a third, droppable
    /// token stream.
    Guided {
        /// Reverse(I, x, t | MR), read as the noise.
        reverse: Trainable<GuidedReverseNet>,
    },
    /// VINN: the BYOL-trained image encoder with its projector and predictor (the weights
    /// of BYOL's target branch, the average the trainer keeps, are the ones saved).
    Vinn {
        /// The embedding network.
        byol: Trainable<ByolNet>,
    },
    /// DMO-EBM: the energy network.
    Energy {
        /// E(I, M).
        energy: Trainable<EnergyNet>,
    },
}

impl std::fmt::Debug for Weights {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Weights::{}", self.method())
    }
}

fn tensors_of(varmap: &VarMap, prefix: &str) -> Result<Vec<(String, Tensor)>> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| PlannerError::InvalidData("VarMap lock poisoned".into()))?;
    let mut out: Vec<(String, Tensor)> =
        data.iter().map(|(k, v)| (format!("{prefix}.{k}"), v.as_tensor().clone())).collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

/// The tensor stored under `key`, checked to have the shape `dims`; a missing tensor is
/// reported as `{missing} `key``.
pub fn stored_tensor<'a>(
    tensors: &'a HashMap<String, Tensor>,
    key: String,
    dims: &[usize],
    path: &Path,
    missing: &str,
) -> Result<&'a Tensor> {
    let Some(t) = tensors.get(&key) else {
        return Err(PlannerError::Inconsistent {
            path: path.to_path_buf(),
            reason: format!("{missing} `{key}`"),
        });
    };
    if t.dims() != dims {
        return Err(PlannerError::ShapeMismatch {
            path: path.to_path_buf(),
            name: key,
            expected: dims.to_vec(),
            found: t.dims().to_vec(),
        });
    }
    Ok(t)
}

fn load_into(
    varmap: &VarMap,
    prefix: &str,
    tensors: &HashMap<String, Tensor>,
    path: &Path,
) -> Result<()> {
    let data = varmap
        .data()
        .lock()
        .map_err(|_| PlannerError::InvalidData("VarMap lock poisoned".into()))?;
    for (name, var) in data.iter() {
        let key = format!("{prefix}.{name}");
        var.set(stored_tensor(tensors, key, var.dims(), path, "missing tensor")?)?;
    }
    Ok(())
}

impl Weights {
    /// Freshly initialised networks for `method`: the VAE from `seed`, the denoiser from
    /// `seed + 1`.
    pub fn initial(
        method: Method,
        networks: &NetworkConfigs,
        device: &Device,
        seed: u64,
    ) -> Result<Self> {
        let denoiser_seed = seed.wrapping_add(1);
        Ok(match method {
            Method::Read => Weights::Read {
                vae: Trainable::new(&networks.vae, device, seed)?,
                reverse: Trainable::new(&networks.reverse, device, denoiser_seed)?,
            },
            Method::ReadO => Weights::ReadO {
                reverse: Trainable::new(&networks.reverse, device, denoiser_seed)?,
            },
            Method::ReadL => Weights::ReadL {
                vae: Trainable::new(&networks.vae, device, seed)?,
                latent: Trainable::new(&networks.latent, device, denoiser_seed)?,
            },
            Method::VpsdeCg => Weights::Guided {
                reverse: Trainable::new(&networks.reverse, device, denoiser_seed)?,
            },
            Method::Vinn => {
                Weights::Vinn { byol: Trainable::new(&networks.reverse, device, denoiser_seed)? }
            }
            Method::DmoEbm => Weights::Energy {
                energy: Trainable::new(&networks.reverse, device, denoiser_seed)?,
            },
            baseline => Weights::Baseline {
                method: baseline,
                reverse: Trainable::new(&networks.reverse, device, denoiser_seed)?,
            },
        })
    }

    /// These networks with their weights read as constants ([`Trainable::frozen`]), for
    /// planning: the same weights, shared, without an autograd graph. The variables are
    /// kept for saving; networks frozen this way give no gradient to them.
    pub(crate) fn frozen(&self, networks: &NetworkConfigs) -> Result<Self> {
        fn freeze<N: Network>(t: &Trainable<N>, cfg: &N::Config) -> Result<Trainable<N>> {
            Ok(Trainable { network: t.frozen(cfg)?, varmap: t.varmap.clone() })
        }
        Ok(match self {
            Weights::Read { vae, reverse } => Weights::Read {
                vae: freeze(vae, &networks.vae)?,
                reverse: freeze(reverse, &networks.reverse)?,
            },
            Weights::ReadO { reverse } => {
                Weights::ReadO { reverse: freeze(reverse, &networks.reverse)? }
            }
            Weights::ReadL { vae, latent } => Weights::ReadL {
                vae: freeze(vae, &networks.vae)?,
                latent: freeze(latent, &networks.latent)?,
            },
            Weights::Baseline { method, reverse } => {
                Weights::Baseline { method: *method, reverse: freeze(reverse, &networks.reverse)? }
            }
            Weights::Guided { reverse } => {
                Weights::Guided { reverse: freeze(reverse, &networks.reverse)? }
            }
            Weights::Vinn { byol } => Weights::Vinn { byol: freeze(byol, &networks.reverse)? },
            Weights::Energy { energy } => {
                Weights::Energy { energy: freeze(energy, &networks.reverse)? }
            }
        })
    }

    /// The method these networks belong to.
    pub fn method(&self) -> Method {
        match self {
            Weights::Read { .. } => Method::Read,
            Weights::ReadO { .. } => Method::ReadO,
            Weights::ReadL { .. } => Method::ReadL,
            Weights::Baseline { method, .. } => *method,
            Weights::Guided { .. } => Method::VpsdeCg,
            Weights::Vinn { .. } => Method::Vinn,
            Weights::Energy { .. } => Method::DmoEbm,
        }
    }

    /// The motion VAE, if the method has one.
    pub fn vae(&self) -> Option<&MotionVae> {
        match self {
            Weights::Read { vae, .. } | Weights::ReadL { vae, .. } => Some(&vae.network),
            _ => None,
        }
    }

    /// The task-space reverse network (READ, READ-O).
    pub fn reverse(&self) -> Option<&ReverseNet> {
        match self {
            Weights::Read { reverse, .. }
            | Weights::ReadO { reverse }
            | Weights::Baseline { reverse, .. } => Some(&reverse.network),
            Weights::Guided { reverse } => Some(reverse.network.reverse()),
            Weights::ReadL { .. } | Weights::Vinn { .. } | Weights::Energy { .. } => None,
        }
    }

    /// The energy network (DMO-EBM).
    pub fn energy(&self) -> Option<&EnergyNet> {
        match self {
            Weights::Energy { energy } => Some(&energy.network),
            _ => None,
        }
    }

    /// The BYOL embedding network (VINN).
    pub fn byol(&self) -> Option<&ByolNet> {
        match self {
            Weights::Vinn { byol } => Some(&byol.network),
            _ => None,
        }
    }

    /// The latent reverse network (READ-L).
    pub fn latent(&self) -> Option<&LatentReverseNet> {
        match self {
            Weights::ReadL { latent, .. } => Some(&latent.network),
            _ => None,
        }
    }

    /// The variables trained in `phase`.
    pub fn varmap(&self, phase: Phase) -> Result<&VarMap> {
        match (self, phase) {
            (Weights::Read { vae, .. } | Weights::ReadL { vae, .. }, Phase::Vae) => Ok(&vae.varmap),
            (
                Weights::Read { reverse, .. }
                | Weights::ReadO { reverse }
                | Weights::Baseline { reverse, .. },
                Phase::Denoiser,
            ) => Ok(&reverse.varmap),
            (Weights::ReadL { latent, .. }, Phase::Denoiser) => Ok(&latent.varmap),
            (Weights::Guided { reverse }, Phase::Denoiser) => Ok(&reverse.varmap),
            (Weights::Vinn { byol }, Phase::Denoiser) => Ok(&byol.varmap),
            (Weights::Energy { energy }, Phase::Denoiser) => Ok(&energy.varmap),
            (
                Weights::ReadO { .. }
                | Weights::Baseline { .. }
                | Weights::Guided { .. }
                | Weights::Vinn { .. }
                | Weights::Energy { .. },
                Phase::Vae,
            ) => {
                Err(PlannerError::InvalidData(format!("{} has no VAE to pretrain", self.method())))
            }
        }
    }

    /// Every weight, named `vae.<var>` or `net.<var>`, sorted by name.
    pub fn named_tensors(&self) -> Result<Vec<(String, Tensor)>> {
        let mut out = Vec::new();
        if let Ok(v) = self.varmap(Phase::Vae) {
            out.extend(tensors_of(v, "vae")?);
        }
        out.extend(tensors_of(self.varmap(Phase::Denoiser)?, "net")?);
        Ok(out)
    }

    /// Copies weights saved by [`Weights::named_tensors`] into these networks.
    pub fn load_from(&mut self, tensors: &HashMap<String, Tensor>, path: &Path) -> Result<()> {
        if let Ok(v) = self.varmap(Phase::Vae) {
            load_into(v, "vae", tensors, path)?;
        }
        load_into(self.varmap(Phase::Denoiser)?, "net", tensors, path)
    }
}

/// A trained model: what it is, how it was trained, on what, and its networks.
#[derive(Debug)]
pub struct Model {
    /// Method and inference settings.
    pub config: PlannerConfig,
    /// How it was trained, as its training run recorded it.
    pub train: TrainingRecord,
    /// The network shapes.
    pub networks: NetworkConfigs,
    /// [`crate::TrainingSet::fingerprint`] of the training data.
    pub fingerprint: String,
    /// The networks.
    pub weights: Weights,
}
