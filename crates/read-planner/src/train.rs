//! Training: motion-VAE pretraining, then the denoiser (Alg. 2 for READ and READ-O, the
//! latent objective for READ-L), with resumable checkpoints.
//!
//! Reproducibility is by construction: the initial weights come from the seed, and every
//! step draws its batch, times, neighbours and noise from a ChaCha8 generator seeded with
//! the run's seed on stream `step`, so no generator state has to be stored. A checkpoint
//! holds the step, every weight and Adam's moments; resuming from it replays exactly the
//! steps an uninterrupted run would have taken.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::{Device, Tensor};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use read_nets::{POSE_DIM, PoseKey, standard_normal};
use read_retrieval::MotionIndex;
use read_sde::IrSde;
use serde::{Deserialize, Serialize};

use crate::adam::Adam;
use crate::config::{NetworkConfigs, PlannerConfig, TrainConfig};
use crate::data::TrainingSet;
use crate::error::{PlannerError, Result};
use crate::forward::{latent_forward, marginal};
use crate::model::{Model, Weights};

/// Version of the training-checkpoint layout.
pub const CHECKPOINT_VERSION: u32 = 1;

/// The smallest diffusion time drawn in training (Alg. 2: `t ~ U(1e-5, 1)`).
pub const MIN_TRAIN_TIME: f32 = 1e-5;

/// Latents are computed in chunks of this many motions (a fixed size, so the values do
/// not depend on how the call was split).
const LATENT_CHUNK: usize = 64;

/// Key of the checkpoint's JSON metadata inside the safetensors header.
const META_KEY: &str = "read_planner_checkpoint";

/// Whether long runs draw a progress bar.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// An indicatif bar on stderr with the running loss.
    Bar,
    /// Nothing (tests, batch jobs).
    Hidden,
}

/// The two phases of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Motion-VAE pretraining.
    Vae,
    /// The reverse network (task-space or latent).
    Denoiser,
}

impl Phase {
    fn name(self) -> &'static str {
        match self {
            Phase::Vae => "vae",
            Phase::Denoiser => "denoiser",
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct CheckpointMeta {
    format_version: u32,
    step: u64,
    adam_phase: Phase,
    adam_steps: u64,
    config: PlannerConfig,
    train: TrainConfig,
    networks: NetworkConfigs,
    fingerprint: String,
}

/// A training run in progress.
pub struct Trainer<'a> {
    set: &'a TrainingSet,
    model: Model,
    sde: IrSde,
    neighbours: Vec<u32>,
    k: usize,
    latents: Option<Tensor>,
    adam: Adam,
    adam_phase: Phase,
    step: u64,
    losses: Vec<f32>,
    device: Device,
}

impl std::fmt::Debug for Trainer<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Trainer")
            .field("method", &self.model.config.method)
            .field("step", &self.step)
            .field("total_steps", &self.total_steps())
            .finish_non_exhaustive()
    }
}

impl<'a> Trainer<'a> {
    /// A fresh run: validates the configs, fits the networks to the data, precomputes each
    /// motion's K nearest other motions, and initialises the weights from `train.seed`.
    pub fn new(set: &'a TrainingSet, config: &PlannerConfig, train: &TrainConfig) -> Result<Self> {
        config.validate()?;
        train.validate()?;
        let k = config.neighbours;
        if set.len() <= k {
            return Err(PlannerError::InvalidData(format!(
                "{} episodes cannot give each one {k} nearest other motions (K = {k})",
                set.len()
            )));
        }
        let networks = NetworkConfigs::fitted(config.preset, set.image_size(), set.horizon())?;
        let features = set.motion_features()?;
        let index = MotionIndex::build(&features, features.len() / set.len(), k)?;
        let neighbours = (0..set.len())
            .map(|i| index.neighbours(i).map(<[u32]>::to_vec))
            .collect::<std::result::Result<Vec<_>, _>>()?
            .concat();
        let device = Device::Cpu;
        let weights = Weights::initial(config.method, &networks, &device, train.seed)?;
        let model = Model {
            config: config.clone(),
            train: *train,
            networks,
            fingerprint: set.fingerprint(),
            weights,
        };
        let phase = if model.config.method.uses_vae() && train.vae_steps > 0 {
            Phase::Vae
        } else {
            Phase::Denoiser
        };
        let mut trainer = Trainer {
            set,
            sde: config.irsde()?,
            adam: Adam::new(model.weights.varmap(phase)?)?,
            adam_phase: phase,
            model,
            neighbours,
            k,
            latents: None,
            step: 0,
            losses: Vec::new(),
            device,
        };
        trainer.enter_phase(phase)?;
        Ok(trainer)
    }

    /// Continues the run saved at `checkpoint`; the configs and the data must be those the
    /// checkpoint was written with.
    pub fn resume(
        set: &'a TrainingSet,
        config: &PlannerConfig,
        train: &TrainConfig,
        checkpoint: &Path,
    ) -> Result<Self> {
        let mut trainer = Trainer::new(set, config, train)?;
        let (meta, tensors) = read_checkpoint(checkpoint)?;
        let mismatch = |what: &str| PlannerError::Inconsistent {
            path: checkpoint.to_path_buf(),
            reason: format!("the checkpoint was written with a different {what}"),
        };
        if meta.config != trainer.model.config {
            return Err(mismatch("planner config"));
        }
        if meta.train != trainer.model.train {
            return Err(mismatch("training config"));
        }
        if meta.networks != trainer.model.networks {
            return Err(mismatch("network config"));
        }
        if meta.fingerprint != trainer.model.fingerprint {
            return Err(mismatch("training set (fingerprint)"));
        }
        if meta.step > trainer.total_steps() {
            return Err(PlannerError::Inconsistent {
                path: checkpoint.to_path_buf(),
                reason: format!(
                    "step {} is past the run's {} steps",
                    meta.step,
                    trainer.total_steps()
                ),
            });
        }
        trainer.model.weights.load_from(&tensors, checkpoint)?;
        let history = tensors.get("history.loss").ok_or_else(|| PlannerError::Inconsistent {
            path: checkpoint.to_path_buf(),
            reason: "no loss history".into(),
        })?;
        trainer.losses = history.to_vec1::<f32>()?;
        trainer.step = meta.step;
        trainer.latents = None;
        let phase = trainer.phase_of(meta.step);
        trainer.enter_phase(phase)?;
        if meta.adam_phase == phase {
            trainer.adam.load_state(meta.adam_steps, &tensors, checkpoint)?;
        }
        Ok(trainer)
    }

    /// Steps done so far (VAE and denoiser together).
    pub fn step(&self) -> u64 {
        self.step
    }

    /// Steps of the whole run: VAE steps (if the method has a VAE) plus denoiser steps.
    pub fn total_steps(&self) -> u64 {
        self.vae_steps() + self.model.train.steps
    }

    fn vae_steps(&self) -> u64 {
        if self.model.config.method.uses_vae() { self.model.train.vae_steps } else { 0 }
    }

    /// The loss of every step so far, in order (VAE steps first).
    pub fn losses(&self) -> &[f32] {
        &self.losses
    }

    /// The phase that step `step` belongs to.
    pub fn phase_of(&self, step: u64) -> Phase {
        if step < self.vae_steps() { Phase::Vae } else { Phase::Denoiser }
    }

    /// The model as it stands (weights shared with the trainer).
    pub fn model(&self) -> &Model {
        &self.model
    }

    fn enter_phase(&mut self, phase: Phase) -> Result<()> {
        // Recomputed on every entry: the VAE may have changed since any earlier encoding.
        if phase == Phase::Denoiser && self.model.config.method.uses_vae() {
            self.latents = Some(self.encode_all()?);
        }
        self.adam = Adam::new(self.model.weights.varmap(phase)?)?;
        self.adam_phase = phase;
        Ok(())
    }

    /// `Enc^M` of every training motion, `[N, d]`.
    fn encode_all(&self) -> Result<Tensor> {
        let vae = self
            .model
            .weights
            .vae()
            .ok_or_else(|| PlannerError::InvalidData("the method has no VAE".into()))?;
        let indices: Vec<usize> = (0..self.set.len()).collect();
        let chunks = indices
            .chunks(LATENT_CHUNK)
            .map(|c| {
                Ok(vae.encode(&self.set.motions_tensor(c, &self.device)?)?.detach().contiguous()?)
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Tensor::cat(&chunks, 0)?)
    }

    /// Runs steps until `until` (or the end of the run), writing a checkpoint to
    /// `checkpoint` every `checkpoint_every` steps and at the end of each phase.
    pub fn run(&mut self, until: u64, checkpoint: Option<&Path>, progress: Progress) -> Result<()> {
        let end = until.min(self.total_steps());
        let bar = match progress {
            Progress::Bar => ProgressBar::new(self.total_steps()),
            Progress::Hidden => ProgressBar::hidden(),
        };
        bar.set_style(
            ProgressStyle::with_template(
                "{prefix:>8} [{elapsed_precise}] {wide_bar} {pos}/{len} ({per_sec}) loss {msg}",
            )
            .map_err(|e| PlannerError::InvalidData(format!("progress template: {e}")))?,
        );
        bar.set_position(self.step);
        let started = Instant::now();
        let first = self.step;
        while self.step < end {
            let phase = self.phase_of(self.step);
            if phase != self.adam_phase {
                self.enter_phase(phase)?;
            }
            let loss = match phase {
                Phase::Vae => self.vae_step()?,
                Phase::Denoiser => self.denoiser_step()?,
            };
            if !loss.is_finite() {
                return Err(PlannerError::Diverged { phase: phase.name(), step: self.step, loss });
            }
            self.losses.push(loss);
            self.step += 1;
            bar.set_prefix(phase.name());
            bar.set_message(format!("{loss:.5}"));
            bar.inc(1);
            let every = self.model.train.checkpoint_every;
            let phase_end = self.step == self.vae_steps() || self.step == self.total_steps();
            if let Some(path) = checkpoint
                && ((every > 0 && self.step.is_multiple_of(every)) || phase_end)
            {
                self.save_checkpoint(path)?;
            }
        }
        bar.finish_and_clear();
        let done = self.step - first;
        if done > 0 {
            let seconds = started.elapsed().as_secs_f64();
            tracing::info!(
                steps = done,
                seconds,
                steps_per_second = done as f64 / seconds,
                "training steps done"
            );
        }
        Ok(())
    }

    fn step_rng(&self) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.model.train.seed);
        rng.set_stream(self.step);
        rng
    }

    fn batch_indices(&self, rng: &mut ChaCha8Rng) -> Vec<usize> {
        (0..self.model.train.batch_size).map(|_| rng.random_range(0..self.set.len())).collect()
    }

    fn learning_rate(&self) -> f64 {
        let phase_step = match self.phase_of(self.step) {
            Phase::Vae => self.step,
            Phase::Denoiser => self.step - self.vae_steps(),
        };
        self.model.train.schedule.rate(self.model.train.learning_rate, phase_step)
    }

    fn vae_step(&mut self) -> Result<f32> {
        let mut rng = self.step_rng();
        let indices = self.batch_indices(&mut rng);
        let vae = self
            .model
            .weights
            .vae()
            .ok_or_else(|| PlannerError::InvalidData("the method has no VAE".into()))?;
        let motions = self.set.motions_tensor(&indices, &self.device)?;
        let noise = standard_normal(
            (indices.len(), self.model.networks.vae.latent_dim),
            &mut rng,
            &self.device,
        )?;
        let loss = vae.loss(&motions, &noise)?.total;
        let value = loss.to_scalar::<f32>()?;
        let lr = self.learning_rate();
        self.adam.step(&loss.backward()?, lr)?;
        Ok(value)
    }

    fn denoiser_step(&mut self) -> Result<f32> {
        let mut rng = self.step_rng();
        let loss = self.denoiser_loss(&mut rng, self.latents.as_ref())?;
        let value = loss.to_scalar::<f32>()?;
        let lr = self.learning_rate();
        self.adam.step(&loss.backward()?, lr)?;
        Ok(value)
    }

    /// The denoiser loss averaged over `batches` batches drawn from streams reserved for
    /// evaluation (disjoint from every training step's), without updating anything: a
    /// low-variance measure of training progress.
    pub fn evaluation_loss(&self, batches: u64) -> Result<f32> {
        // Before the denoiser phase the latents do not exist yet: compute them for this call.
        let latents = match (&self.latents, self.model.config.method.uses_vae()) {
            (Some(l), _) => Some(l.clone()),
            (None, true) => Some(self.encode_all()?),
            (None, false) => None,
        };
        let mut total = 0.0f32;
        for b in 0..batches {
            let mut rng = ChaCha8Rng::seed_from_u64(self.model.train.seed);
            rng.set_stream(u64::MAX - b);
            total += self.denoiser_loss(&mut rng, latents.as_ref())?.to_scalar::<f32>()?;
        }
        Ok(total / batches.max(1) as f32)
    }

    /// The denoiser loss of the method on one batch drawn from `rng` (Alg. 2's objective).
    fn denoiser_loss(&self, rng: &mut ChaCha8Rng, latents: Option<&Tensor>) -> Result<Tensor> {
        let indices = self.batch_indices(rng);
        let partners: Vec<usize> = indices
            .iter()
            .map(|&i| self.neighbours[i * self.k + rng.random_range(0..self.k)] as usize)
            .collect();
        let t: Vec<f32> = indices.iter().map(|_| rng.random_range(MIN_TRAIN_TIME..1.0)).collect();
        let b = indices.len();
        let dev = &self.device;
        let t_tensor = Tensor::new(t.as_slice(), dev)?;
        let images = self.set.images_tensor(&indices, dev)?;
        let loss = match &self.model.weights {
            Weights::Read { vae, reverse } => {
                let (z0, zr) = latent_pair(latents, &indices, &partners, dev)?;
                let noise = standard_normal(z0.dims(), rng, dev)?;
                let noisy = latent_forward(&vae.network, &self.sde, &z0, &zr, &t, &noise)?.detach();
                let clean = self.set.motions_tensor(&indices, dev)?;
                pose_loss(&reverse.network.forward(&images, &noisy, &t_tensor)?, &clean)?
            }
            Weights::ReadO { reverse } => {
                let clean = self.set.motions_tensor(&indices, dev)?;
                let retrieved = self.set.motions_tensor(&partners, dev)?;
                let noise = standard_normal((b, self.set.horizon(), POSE_DIM), rng, dev)?;
                let noisy = marginal(&self.sde, &clean, &retrieved, &t, &noise)?;
                pose_loss(&reverse.network.forward(&images, &noisy, &t_tensor)?, &clean)?
            }
            Weights::ReadL { latent, .. } => {
                let (z0, zr) = latent_pair(latents, &indices, &partners, dev)?;
                let noise = standard_normal(z0.dims(), rng, dev)?;
                let noisy = marginal(&self.sde, &z0, &zr, &t, &noise)?;
                let predicted = latent.network.forward(&images, &noisy, &t_tensor)?;
                (predicted - &z0)?.sqr()?.mean_all()?
            }
        };
        Ok(loss)
    }

    /// Writes the run's state to `path` (one safetensors file, written to a temporary
    /// name and renamed): weights, Adam's moments, the loss history and, in the header,
    /// the step and the configs.
    pub fn save_checkpoint(&self, path: &Path) -> Result<()> {
        let (adam_steps, adam_state) = self.adam.state();
        let meta = CheckpointMeta {
            format_version: CHECKPOINT_VERSION,
            step: self.step,
            adam_phase: self.adam_phase,
            adam_steps,
            config: self.model.config.clone(),
            train: self.model.train,
            networks: self.model.networks.clone(),
            fingerprint: self.model.fingerprint.clone(),
        };
        let mut tensors = self.model.weights.named_tensors()?;
        tensors.extend(adam_state);
        tensors.push(("history.loss".into(), Tensor::new(self.losses.as_slice(), &self.device)?));
        let json = serde_json::to_string(&meta)
            .map_err(|source| PlannerError::Json { path: path.to_path_buf(), source })?;
        write_safetensors(path, &tensors, Some(HashMap::from([(META_KEY.to_string(), json)])))
    }

    /// The trained model; fails unless every step has run.
    pub fn finish(self) -> Result<Model> {
        if self.step < self.total_steps() {
            return Err(PlannerError::Unfinished { step: self.step, total: self.total_steps() });
        }
        Ok(self.model)
    }
}

fn latent_pair(
    latents: Option<&Tensor>,
    indices: &[usize],
    partners: &[usize],
    device: &Device,
) -> Result<(Tensor, Tensor)> {
    let latents =
        latents.ok_or_else(|| PlannerError::InvalidData("latents not computed".into()))?;
    let select = |ids: &[usize]| -> Result<Tensor> {
        let ids: Vec<u32> = ids.iter().map(|&i| i as u32).collect();
        Ok(latents.index_select(&Tensor::new(ids.as_slice(), device)?, 0)?)
    };
    Ok((select(indices)?, select(partners)?))
}

/// READ's training loss: the sum over the pose keys (uv, z, rot, grip) of each key's MSE.
pub fn pose_loss(predicted: &Tensor, target: &Tensor) -> Result<Tensor> {
    let mut total: Option<Tensor> = None;
    for key in PoseKey::ALL {
        let r = key.range();
        let term = (predicted.narrow(2, r.start, r.len())?
            - target.narrow(2, r.start, r.len())?)?
        .sqr()?
        .mean_all()?;
        total = Some(match total {
            Some(t) => (t + term)?,
            None => term,
        });
    }
    total.ok_or_else(|| PlannerError::InvalidData("no pose keys".into()))
}

/// Writes named tensors (and optional header metadata) to a temporary file beside `path`
/// and renames it into place.
pub(crate) fn write_safetensors(
    path: &Path,
    tensors: &[(String, Tensor)],
    metadata: Option<HashMap<String, String>>,
) -> Result<()> {
    let err = |reason: String| PlannerError::Safetensors { path: path.to_path_buf(), reason };
    let contiguous = tensors
        .iter()
        .map(|(k, t)| Ok((k.clone(), t.contiguous()?)))
        .collect::<Result<Vec<(String, Tensor)>>>()?;
    let bytes = safetensors::serialize(contiguous.iter().map(|(k, t)| (k.as_str(), t)), metadata)
        .map_err(|e| err(e.to_string()))?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp: PathBuf = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
    std::fs::write(&tmp, bytes).map_err(crate::error::io_error(&tmp))?;
    std::fs::rename(&tmp, path).map_err(crate::error::io_error(path))
}

/// Reads every tensor of a safetensors file and its header metadata.
pub(crate) fn read_safetensors(
    path: &Path,
) -> Result<(HashMap<String, Tensor>, HashMap<String, String>)> {
    let bytes = std::fs::read(path).map_err(crate::error::io_error(path))?;
    let err = |reason: String| PlannerError::Safetensors { path: path.to_path_buf(), reason };
    let (_, header) =
        safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| err(e.to_string()))?;
    let metadata = header.metadata().clone().unwrap_or_default();
    let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)?;
    Ok((tensors, metadata))
}

fn read_checkpoint(path: &Path) -> Result<(CheckpointMeta, HashMap<String, Tensor>)> {
    let (tensors, metadata) = read_safetensors(path)?;
    let json = metadata.get(META_KEY).ok_or_else(|| PlannerError::Inconsistent {
        path: path.to_path_buf(),
        reason: "not a read-planner training checkpoint (no metadata)".into(),
    })?;
    let value: serde_json::Value = serde_json::from_str(json)
        .map_err(|source| PlannerError::Json { path: path.to_path_buf(), source })?;
    let version = value.get("format_version").and_then(serde_json::Value::as_u64).unwrap_or(0);
    if version != u64::from(CHECKPOINT_VERSION) {
        return Err(PlannerError::WrongVersion {
            path: path.to_path_buf(),
            found: u32::try_from(version).unwrap_or(u32::MAX),
            supported: CHECKPOINT_VERSION,
        });
    }
    let meta: CheckpointMeta = serde_json::from_value(value)
        .map_err(|source| PlannerError::Json { path: path.to_path_buf(), source })?;
    Ok((meta, tensors))
}

/// Trains a model from scratch to the end (a convenience over [`Trainer`]).
pub fn train(
    set: &TrainingSet,
    config: &PlannerConfig,
    train: &TrainConfig,
    checkpoint: Option<&Path>,
    progress: Progress,
) -> Result<Model> {
    let mut trainer = Trainer::new(set, config, train)?;
    trainer.run(u64::MAX, checkpoint, progress)?;
    trainer.finish()
}
