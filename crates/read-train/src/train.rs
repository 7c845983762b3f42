//! Training: motion-VAE pretraining, then the denoiser (Alg. 2 for READ and READ-O, the
//! latent objective for READ-L), with resumable checkpoints.
//!
//! Reproducibility is by construction: the initial weights come from the seed, and every
//! step draws its batch, times, neighbours and noise from a ChaCha8 generator seeded with
//! the run's seed on stream `step`, so no generator state has to be stored. A checkpoint
//! holds the step, every weight and Adam's moments; resuming from it replays exactly the
//! steps an uninterrupted run would have taken.

use std::cell::OnceCell;
use std::collections::HashMap;
use std::ops::Range;
use std::path::Path;
use std::sync::Mutex;
use std::time::Instant;

use candle_core::backprop::GradStore;
use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use read_motion::distance::FEATURES_PER_POSE;
use read_nets::{ByolNet, POSE_DIM, ReverseNet, standard_normal};
use read_retrieval::{ExactIndex, Metric, MotionIndex};
use read_sde::IrSde;
use serde::{Deserialize, Serialize};

use crate::adam::Adam;
use crate::augment::{ImageShift, shift_images, shift_motions};
use crate::config::{Method, NetworkConfigs, PlannerConfig, Selection, TrainConfig};
use crate::error::{PlannerError, Result};
use crate::objective;
use crate::retrieval_loss::{candidate_targets, retrieval_info_nce};
use crate::validation::{
    ChosenWeights, SELECTION_CRITERION, SUCCESS_CRITERION, ValidationHistory, ValidationRecord,
    check_compatible, mean_and_median, planned_distances, validation_planner,
};
use read_planner::TrainingSet;
use read_planner::baselines;
use read_planner::pose_loss;
use read_planner::safetensors_io::{data_crc32, read_safetensors, serialize_safetensors};
use read_planner::{Model, Phase, ValidationJudge, Weights};

/// Version of the training-checkpoint layout.
pub const CHECKPOINT_VERSION: u32 = 2;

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
    /// Updates folded into the weight average so far.
    #[serde(default)]
    ema_updates: u64,
    /// The validations so far.
    #[serde(default)]
    history: ValidationHistory,
    /// CRC-32 of the file's tensor data (everything after the header), so that a flipped
    /// bit in the weights or Adam's moments is found before a resume uses it.
    data_crc32: u32,
}

/// Named denoiser tensors (variable names without a prefix), sorted by name.
type NamedTensors = Vec<(String, Tensor)>;

/// The held-out split a run validates on, with what its loss needs precomputed.
struct ValidationState<'a> {
    set: &'a TrainingSet,
    /// K nearest *training* motions of each validation motion, `[N_val * K]`.
    neighbours: Vec<u32>,
    /// `Enc^M` of every validation motion (methods with a VAE, denoiser phase).
    latents: Option<Tensor>,
}

/// A training run in progress.
pub struct Trainer<'a> {
    set: &'a TrainingSet,
    model: Model,
    /// The schedule (the model keeps its record, [`read_planner::TrainingRecord`]).
    train: TrainConfig,
    sde: IrSde,
    neighbours: Vec<u32>,
    k: usize,
    /// Every training motion's feature vector (the motion distance's), for the retrieval
    /// objective's targets.
    motion_features: Vec<f32>,
    latents: Option<Tensor>,
    adam: Adam,
    adam_phase: Phase,
    step: u64,
    losses: Vec<f32>,
    device: Device,
    ema: Option<NamedTensors>,
    ema_updates: u64,
    validation: Option<ValidationState<'a>>,
    /// Executes the plans of each validation, when the run has one (behind a lock only so
    /// that the trainer is `Sync` and its shards can share it; it is never contended).
    judge: Option<Mutex<Box<dyn ValidationJudge + Send + 'a>>>,
    history: ValidationHistory,
    best: Option<NamedTensors>,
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
        if config.method.is_baseline() && train.experimental.clean_start_fraction > 0.0 {
            return Err(PlannerError::InvalidConfig {
                field: "train.experimental.clean_start_fraction".into(),
                reason: format!(
                    "clean starts are READ's (a retrieved motion as input at t = 1); {} has none",
                    config.method
                ),
            });
        }
        if !matches!(config.method, Method::Read | Method::ReadO | Method::ReadL)
            && train.shards > 1
        {
            return Err(PlannerError::InvalidConfig {
                field: "train.shards".into(),
                reason: format!(
                    "sharded steps are for the paper's methods (READ, READ-O, READ-L), whose \
                     losses are means over the batch's rows; {} is trained unsharded",
                    config.method
                ),
            });
        }
        if !matches!(config.method, Method::Read | Method::ReadO)
            && train.experimental.retrieval_loss_weight > 0.0
        {
            return Err(PlannerError::InvalidConfig {
                field: "train.experimental.retrieval_loss_weight".into(),
                reason: format!(
                    "the retrieval objective trains the task-space reverse network's image \
                     encoder (READ, READ-O); {} has none",
                    config.method
                ),
            });
        }
        for (field, given) in [
            ("vae_kl_weight", train.vae_kl_weight.is_some()),
            ("experimental.vae_depth_weight", train.experimental.vae_depth_weight.is_some()),
        ] {
            if given && !config.method.uses_vae() {
                return Err(PlannerError::InvalidConfig {
                    field: format!("train.{field}"),
                    reason: format!(
                        "the setting is of the motion VAE (READ, READ-L); {} has no VAE",
                        config.method
                    ),
                });
            }
        }
        if matches!(config.method, Method::Vinn | Method::DmoEbm)
            && train.experimental.augment_shift > 0
        {
            return Err(PlannerError::InvalidConfig {
                field: "train.experimental.augment_shift".into(),
                reason: format!(
                    "{} does not shift its training images ({})",
                    config.method,
                    if config.method == Method::Vinn {
                        "BYOL crops, jitters and blurs them instead"
                    } else {
                        "its negatives are other motions and perturbed ones"
                    }
                ),
            });
        }
        // BYOL's target network is the trainer's weight average.
        let mut train = *train;
        if config.method == Method::Vinn && train.ema_decay.is_none() {
            train.ema_decay = Some(config.baselines.vinn.target_decay);
        }
        let train = &train;
        let mut config = config.clone();
        if config.method == Method::R2Diff {
            config.baselines.r2diff.fitted =
                Some(baselines::fit_r2diff_schedule(set, &config.baselines)?);
        }
        let config = &config;
        let mut networks = NetworkConfigs::fitted(config.preset, set.image_size(), set.horizon())?;
        if let Some(weight) = train.vae_kl_weight {
            networks.vae.kl_weight = weight;
        }
        if let Some(weight) = train.experimental.vae_depth_weight {
            networks.vae.depth_weight = weight;
        }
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
            train: train.record()?,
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
            train: *train,
            sde: config.irsde()?,
            adam: Adam::new(model.weights.varmap(phase)?)?,
            adam_phase: phase,
            model,
            neighbours,
            k,
            motion_features: features,
            latents: None,
            step: 0,
            losses: Vec::new(),
            device,
            ema: None,
            ema_updates: 0,
            validation: None,
            judge: None,
            history: ValidationHistory::default(),
            best: None,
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
        if meta.train != trainer.train {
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
        if let Some(ema) = &mut trainer.ema {
            restore_named(ema, &tensors, "ema", checkpoint)?;
            trainer.ema_updates = meta.ema_updates;
        }
        if meta.history.best().is_some() {
            let mut best = trainer.denoiser_tensors()?;
            restore_named(&mut best, &tensors, "best", checkpoint)?;
            trainer.best = Some(best);
        }
        trainer.history = meta.history;
        Ok(trainer)
    }

    /// Steps done so far (VAE and denoiser together).
    pub fn step(&self) -> u64 {
        self.step
    }

    /// Steps of the whole run: VAE steps (if the method has a VAE) plus denoiser steps.
    pub fn total_steps(&self) -> u64 {
        self.vae_steps() + self.train.steps
    }

    fn vae_steps(&self) -> u64 {
        if self.model.config.method.uses_vae() { self.train.vae_steps } else { 0 }
    }

    /// The loss of every step so far, in order (VAE steps first).
    pub fn losses(&self) -> &[f32] {
        &self.losses
    }

    /// Starts the run at the denoiser phase with `source`'s motion VAE instead of
    /// pretraining one: the VAE this run would train, already trained by another method's
    /// run (READ and READ-L pretrain the same VAE from the same data, seed and schedule,
    /// so READ-L can reuse READ's). The result is bit-identical to training it again;
    /// anything that would make the VAEs differ (data, seed, VAE steps, batch size, shards,
    /// learning rate, schedule, network shape) is refused. The adopted steps' losses are
    /// recorded as NaN (they were not measured by this run).
    pub fn adopt_vae(&mut self, source: &Model) -> Result<()> {
        let refuse = |what: &str| {
            Err(PlannerError::InvalidData(format!(
                "cannot adopt the other model's motion VAE: {what} differs, so it is not the VAE \
                 this run would train"
            )))
        };
        if self.step != 0 {
            return refuse("the step (this run has started)");
        }
        if self.model.weights.vae().is_none() || source.weights.vae().is_none() {
            return refuse("the method (both need a motion VAE)");
        }
        let other = TrainConfig::from_record(&source.train)?;
        let mine = &self.train;
        if source.fingerprint != self.model.fingerprint {
            return refuse("the training data (fingerprint)");
        }
        if source.networks.vae != self.model.networks.vae {
            return refuse("the VAE's network config");
        }
        if (other.seed, other.vae_steps, other.batch_size, other.shards)
            != (mine.seed, mine.vae_steps, mine.batch_size, mine.shards)
            || other.learning_rate != mine.learning_rate
            || other.schedule != mine.schedule
        {
            return refuse(
                "the VAE schedule (seed, steps, batch size, shards, learning rate or schedule)",
            );
        }
        let tensors: HashMap<String, Tensor> = source
            .weights
            .named_tensors()?
            .into_iter()
            .filter(|(k, _)| k.starts_with("vae."))
            .collect();
        let varmap = self.model.weights.varmap(Phase::Vae)?;
        {
            let data = varmap
                .data()
                .lock()
                .map_err(|_| PlannerError::InvalidData("VarMap lock poisoned".into()))?;
            for (name, var) in data.iter() {
                let key = format!("vae.{name}");
                let value = read_planner::stored_tensor(
                    &tensors,
                    key,
                    var.dims(),
                    Path::new("<adopted VAE>"),
                    "missing tensor",
                )?;
                var.set(&value.detach().copy()?)?;
            }
        }
        let steps = self.vae_steps();
        self.losses = vec![f32::NAN; usize::try_from(steps).unwrap_or(usize::MAX)];
        self.step = steps;
        self.enter_phase(Phase::Denoiser)
    }

    /// Validates on `validation` every `validate_every` denoiser steps (and at the end of
    /// the run): see [`crate::validation`]. The set must have the training set's image size
    /// and horizon; a resumed run must be given the split it validated on before.
    pub fn with_validation(mut self, validation: &'a TrainingSet) -> Result<Self> {
        check_compatible(self.set, validation)?;
        let fingerprint = validation.fingerprint();
        if !self.history.records.is_empty() && self.history.fingerprint != fingerprint {
            return Err(PlannerError::InvalidData(format!(
                "the run validated on data with fingerprint {}, this validation set's is {}",
                self.history.fingerprint, fingerprint
            )));
        }
        let training = self.set.motion_features()?;
        let dim = self.set.horizon() * FEATURES_PER_POSE;
        let index = ExactIndex::from_vectors(&training, dim, Metric::L2)?;
        let queries = validation.motion_features()?;
        let k = self.k.min(self.set.len());
        let neighbours = index
            .search_batch(&queries, k)?
            .into_iter()
            .flat_map(|found| found.into_iter().map(|n| n.index as u32))
            .collect();
        self.history.episodes = validation.len();
        self.history.fingerprint = fingerprint;
        self.history.criterion = match self.train.selection {
            Selection::BestSuccess => SUCCESS_CRITERION,
            Selection::Last | Selection::BestValidation => SELECTION_CRITERION,
        }
        .into();
        // In the denoiser phase already (READ-O from the start, or a resumed run), the
        // validation latents are needed now; otherwise entering that phase computes them.
        let latents = if self.adam_phase == Phase::Denoiser && self.model.config.method.uses_vae() {
            Some(encode_set(&self.model.weights, validation, &self.device)?)
        } else {
            None
        };
        self.validation = Some(ValidationState { set: validation, neighbours, latents });
        Ok(self)
    }

    /// Also executes the plans of every validation with `judge` and records their success
    /// rate ([`ValidationRecord::success`]); [`Selection::BestSuccess`] needs one. A resumed
    /// run must be given a judge if and only if its earlier validations had one.
    pub fn with_judge(mut self, judge: Box<dyn ValidationJudge + Send + 'a>) -> Self {
        self.judge = Some(Mutex::new(judge));
        self
    }

    /// The validations so far (and, after [`Trainer::finish`], the choice).
    pub fn validation_history(&self) -> &ValidationHistory {
        &self.history
    }

    /// The phase that step `step` belongs to.
    pub fn phase_of(&self, step: u64) -> Phase {
        if step < self.vae_steps() { Phase::Vae } else { Phase::Denoiser }
    }

    /// The model as it stands (weights shared with the trainer).
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The run's schedule (the model records it as [`read_planner::TrainingRecord`]).
    pub fn schedule(&self) -> &TrainConfig {
        &self.train
    }

    fn enter_phase(&mut self, phase: Phase) -> Result<()> {
        // Recomputed on every entry: the VAE may have changed since any earlier encoding.
        if phase == Phase::Denoiser && self.model.config.method.uses_vae() {
            self.latents = Some(self.encode_all()?);
        }
        self.adam = Adam::new(self.model.weights.varmap(phase)?)?;
        self.adam_phase = phase;
        if phase == Phase::Denoiser && self.train.ema_decay.is_some() && self.ema.is_none() {
            self.ema = Some(deep_copy(self.denoiser_tensors()?)?);
        }
        if phase == Phase::Denoiser
            && self.model.config.method.uses_vae()
            && let Some(v) = &mut self.validation
        {
            v.latents = Some(encode_set(&self.model.weights, v.set, &self.device)?);
        }
        Ok(())
    }

    /// The denoiser's variables as named tensors (sharing storage with the variables).
    fn denoiser_tensors(&self) -> Result<NamedTensors> {
        let varmap = self.model.weights.varmap(Phase::Denoiser)?;
        let data = varmap
            .data()
            .lock()
            .map_err(|_| PlannerError::InvalidData("VarMap lock poisoned".into()))?;
        let mut out: NamedTensors =
            data.iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect();
        out.sort_by(|a, b| a.0.cmp(&b.0));
        Ok(out)
    }

    /// Folds the current denoiser weights into the average.
    fn update_ema(&mut self) -> Result<()> {
        let Some(decay) = self.train.ema_decay else { return Ok(()) };
        let current = self.denoiser_tensors()?;
        let Some(ema) = &mut self.ema else { return Ok(()) };
        let n = self.ema_updates as f64;
        let d = decay.min((1.0 + n) / (10.0 + n));
        for ((_, avg), (_, now)) in ema.iter_mut().zip(&current) {
            // Detached: the average must not join the autograd graph of the variables, or
            // every update would keep the previous ones alive.
            *avg = ((&*avg * d)? + (now.detach() * (1.0 - d))?)?.detach();
        }
        self.ema_updates += 1;
        Ok(())
    }

    /// VINN's BYOL target branch: the network with the weight average's values (the
    /// online weights before the average exists).
    fn byol_target(&self) -> Result<ByolNet> {
        let named = match &self.ema {
            Some(ema) => ema.clone(),
            None => self.denoiser_tensors()?,
        };
        let tensors: HashMap<String, Tensor> =
            named.into_iter().map(|(k, t)| (k, t.detach())).collect();
        let vb = VarBuilder::from_tensors(tensors, DType::F32, &self.device);
        Ok(ByolNet::new(&self.model.networks.reverse, vb)?)
    }

    /// The denoiser weights the model plans with now: the average if the run keeps one.
    fn planning_tensors(&self) -> Result<NamedTensors> {
        match &self.ema {
            Some(ema) => Ok(ema.clone()),
            None => self.denoiser_tensors(),
        }
    }

    /// An independent copy of the model with `denoiser` as its denoiser weights.
    fn snapshot(&self, denoiser: &[(String, Tensor)]) -> Result<Model> {
        let m = &self.model;
        let mut weights = Weights::initial(m.config.method, &m.networks, &self.device, 0)?;
        let mut tensors: HashMap<String, Tensor> = m.weights.named_tensors()?.into_iter().collect();
        for (k, t) in denoiser {
            tensors.insert(format!("net.{k}"), t.clone());
        }
        weights.load_from(&tensors, Path::new("<training snapshot>"))?;
        Ok(Model {
            config: m.config.clone(),
            train: m.train.clone(),
            networks: m.networks.clone(),
            fingerprint: m.fingerprint.clone(),
            weights,
        })
    }

    /// The model with the best validation's weights so far (`None` before any validation):
    /// the "best" model beside a last-step choice.
    pub fn best_model(&self) -> Result<Option<Model>> {
        self.best.as_ref().map(|best| self.snapshot(best)).transpose()
    }

    /// The model as the last step left it (the weight average if the run keeps one): the
    /// "last" model beside a best-validation choice.
    pub fn last_model(&self) -> Result<Model> {
        self.snapshot(&self.planning_tensors()?)
    }

    /// Measures the planning weights on the validation split and records the result.
    fn validate_now(&mut self) -> Result<()> {
        let Some(v) = &self.validation else {
            return Err(PlannerError::InvalidData(
                "validate_every is set but the run has no validation set".into(),
            ));
        };
        let denoiser_step = self.step - self.vae_steps();
        if self.history.records.last().is_some_and(|r| r.step == denoiser_step) {
            return Ok(());
        }
        let planning = self.planning_tensors()?;
        let model = self.snapshot(&planning)?;
        let loss = self.validation_loss(&model, v)?;
        let planner = validation_planner(model, self.set, v.set)?;
        let (plans, retrievals) = planned_distances(&planner, v.set)?;
        let success = match &mut self.judge {
            Some(judge) => Some(
                judge
                    .get_mut()
                    .map_err(|_| {
                        PlannerError::InvalidData("validation judge lock poisoned".into())
                    })?
                    .success_rate(&planner)?,
            ),
            None => None,
        };
        let (plan_distance, plan_distance_median) = mean_and_median(&plans);
        let (retrieval_distance, retrieval_distance_median) = mean_and_median(&retrievals);
        let since = self.history.records.last().map_or(0, |r| r.step);
        let recent = usize::try_from(denoiser_step - since).unwrap_or(usize::MAX);
        let recent = &self.losses[self.losses.len().saturating_sub(recent)..];
        let train_loss = (!recent.is_empty()).then(|| {
            (recent.iter().map(|&l| f64::from(l)).sum::<f64>() / recent.len() as f64) as f32
        });
        let record = ValidationRecord {
            step: denoiser_step,
            loss,
            train_loss,
            plan_distance,
            plan_distance_median,
            retrieval_distance,
            retrieval_distance_median,
            success,
        };
        tracing::info!(?record, "validation");
        let previous = self.history.best_by(self.train.selection).map(|r| r.step);
        self.history.records.push(record);
        let best = self.history.best_by(self.train.selection).map(|r| r.step);
        if best != previous {
            self.best = Some(deep_copy(planning)?);
        }
        Ok(())
    }

    /// The denoiser loss of `model` over the whole validation split, each batch from a
    /// fixed stream, so successive validations see the same times and noise.
    fn validation_loss(&self, model: &Model, v: &ValidationState<'_>) -> Result<f32> {
        let k = v.neighbours.len() / v.set.len().max(1);
        let indices: Vec<usize> = (0..v.set.len()).collect();
        let (mut total, mut count) = (0.0f64, 0usize);
        for (b, chunk) in indices.chunks(self.train.batch_size).enumerate() {
            let mut rng = ChaCha8Rng::seed_from_u64(self.train.seed);
            rng.set_stream((u64::MAX / 2).wrapping_add(b as u64));
            let partners: Vec<usize> = chunk
                .iter()
                .map(|&i| v.neighbours[i * k + rng.random_range(0..k)] as usize)
                .collect();
            let mut t: Vec<f32> =
                chunk.iter().map(|_| rng.random_range(MIN_TRAIN_TIME..1.0)).collect();
            let starts = self.clean_starts(&mut t, &mut rng);
            let pairs = Pairs {
                images: v.set,
                clean: v.set,
                clean_latents: v.latents.as_ref(),
                retrieved: self.set,
                retrieved_latents: self.latents.as_ref(),
            };
            // Held-out data is measured as planning sees it: never shifted; and by Alg. 2's
            // objective, from the clean motion.
            let draw = Draw { t: &t, starts: &starts, shifts: &[], retrieval: false };
            let loss = self.loss_on(&model.weights, &pairs, chunk, &partners, draw, &mut rng)?;
            total += f64::from(loss.to_scalar::<f32>()?) * chunk.len() as f64;
            count += chunk.len();
        }
        Ok((total / count.max(1) as f64) as f32)
    }

    /// `Enc^M` of every training motion, `[N, d]`.
    fn encode_all(&self) -> Result<Tensor> {
        encode_set(&self.model.weights, self.set, &self.device)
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
            if phase == Phase::Denoiser && self.train.validate_every > 0 {
                // Checked here, not at construction: a run may be built, then given its set.
                if self.validation.is_none() {
                    return Err(PlannerError::InvalidData(
                        "validate_every is set but the run has no validation set".into(),
                    ));
                }
                if self.train.selection == Selection::BestSuccess && self.judge.is_none() {
                    return Err(PlannerError::InvalidData(
                        "best-success selection needs a validation judge (read-cli train \
                         --validation-success)"
                            .into(),
                    ));
                }
                let judged = self.history.records.last().map(|r| r.success.is_some());
                if judged.is_some_and(|was| was != self.judge.is_some()) {
                    return Err(PlannerError::InvalidData(
                        "the run's earlier validations were judged by executing their plans and \
                         this one is not, or the other way round: resume it as it was started"
                            .into(),
                    ));
                }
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
            if phase == Phase::Denoiser {
                self.update_ema()?;
                let every = self.train.validate_every;
                let denoiser_step = self.step - self.vae_steps();
                if every > 0
                    && (denoiser_step.is_multiple_of(every) || self.step == self.total_steps())
                {
                    self.validate_now()?;
                }
            }
            bar.set_prefix(phase.name());
            bar.set_message(format!("{loss:.5}"));
            bar.inc(1);
            let every = self.train.checkpoint_every;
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
        let mut rng = ChaCha8Rng::seed_from_u64(self.train.seed);
        rng.set_stream(self.step);
        rng
    }

    fn batch_indices(&self, rng: &mut ChaCha8Rng) -> Vec<usize> {
        (0..self.train.batch_size).map(|_| rng.random_range(0..self.set.len())).collect()
    }

    fn learning_rate(&self) -> f64 {
        let (phase_step, phase_total) = match self.phase_of(self.step) {
            Phase::Vae => (self.step, self.vae_steps()),
            Phase::Denoiser => (self.step - self.vae_steps(), self.train.steps),
        };
        self.train.schedule.rate(self.train.learning_rate, phase_step, phase_total)
    }

    fn vae_step(&mut self) -> Result<f32> {
        let mut rng = self.step_rng();
        let indices = self.batch_indices(&mut rng);
        let vae = self
            .model
            .weights
            .vae()
            .ok_or_else(|| PlannerError::InvalidData("the method has no VAE".into()))?;
        let latent_dim = self.model.networks.vae.latent_dim;
        let (value, grads) = self.sharded_backward(indices.len(), rng, |rows, rng| {
            let motions = self.set.motions_tensor(&indices[rows.clone()], &self.device)?;
            let noise = standard_normal((rows.len(), latent_dim), rng, &self.device)?;
            Ok(vae.loss(&motions, &noise)?.total)
        })?;
        let lr = self.learning_rate();
        self.adam.step_summed(&grads, lr)?;
        Ok(value)
    }

    fn denoiser_step(&mut self) -> Result<f32> {
        let mut rng = self.step_rng();
        let batch = self.draw_batch(&mut rng, true);
        let latents = self.latents.as_ref();
        let (value, grads) = self.sharded_backward(batch.indices.len(), rng, |rows, rng| {
            self.batch_loss(&batch, rows, latents, rng)
        })?;
        let lr = self.learning_rate();
        self.adam.step_summed(&grads, lr)?;
        Ok(value)
    }

    /// The loss of one step's batch of `b` rows and its gradients, in
    /// [`TrainConfig::shards`] data-parallel shards: `shard_loss(rows, rng)` is the mean
    /// loss over `rows`, drawing its noise from `rng` (the step's generator itself when
    /// there is one shard, so the unsharded step is unchanged; otherwise one generator per
    /// shard seeded from it in shard order). Each shard's loss is weighted by its share of
    /// the batch, so the shards' values and gradients sum to the whole batch's mean.
    /// Shards run on rayon's pool; the result does not depend on its size.
    fn sharded_backward(
        &self,
        b: usize,
        mut rng: ChaCha8Rng,
        shard_loss: impl Fn(Range<usize>, &mut ChaCha8Rng) -> Result<Tensor> + Sync,
    ) -> Result<(f32, Vec<GradStore>)> {
        let shards = self.train.shards.clamp(1, b.max(1));
        if shards == 1 {
            let loss = shard_loss(0..b, &mut rng)?;
            let value = loss.to_scalar::<f32>()?;
            return Ok((value, vec![loss.backward()?]));
        }
        let forks: Vec<ChaCha8Rng> =
            (0..shards).map(|_| ChaCha8Rng::seed_from_u64(rng.next_u64())).collect();
        let parts = forks
            .into_par_iter()
            .enumerate()
            .map(|(k, mut rng)| -> Result<(f32, GradStore)> {
                let rows = k * b / shards..(k + 1) * b / shards;
                let share = rows.len() as f64 / b as f64;
                let loss = shard_loss(rows, &mut rng)?.affine(share, 0.0)?;
                Ok((loss.to_scalar::<f32>()?, loss.backward()?))
            })
            .collect::<Result<Vec<_>>>()?;
        let value = parts.iter().map(|(v, _)| v).sum();
        Ok((value, parts.into_iter().map(|(_, g)| g).collect()))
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
            let mut rng = ChaCha8Rng::seed_from_u64(self.train.seed);
            rng.set_stream(u64::MAX - b);
            let batch = self.draw_batch(&mut rng, false);
            let rows = 0..batch.indices.len();
            total +=
                self.batch_loss(&batch, rows, latents.as_ref(), &mut rng)?.to_scalar::<f32>()?;
        }
        Ok(total / batches.max(1) as f32)
    }

    /// One denoiser batch drawn from `rng`: its episodes, their partners, times, clean
    /// starts and image shifts. The retrieval objective joins the loss when the run has it
    /// and `training` (training steps; the evaluation loss measures Alg. 2's reverse
    /// objective alone).
    fn draw_batch(&self, rng: &mut ChaCha8Rng, training: bool) -> DenoiserBatch {
        let indices = self.batch_indices(rng);
        let partners: Vec<usize> = indices
            .iter()
            .map(|&i| self.neighbours[i * self.k + rng.random_range(0..self.k)] as usize)
            .collect();
        let mut t: Vec<f32> =
            indices.iter().map(|_| rng.random_range(MIN_TRAIN_TIME..1.0)).collect();
        let starts = self.clean_starts(&mut t, rng);
        let shifts = ImageShift::draw(self.train.experimental.augment_shift, indices.len(), rng);
        let retrieval = training && self.train.experimental.retrieval_loss_weight > 0.0;
        DenoiserBatch { indices, partners, t, starts, shifts, retrieval }
    }

    /// The denoiser loss of the method (Alg. 2's objective) on rows `rows` of `batch`, with
    /// the noise from `rng`.
    fn batch_loss(
        &self,
        batch: &DenoiserBatch,
        rows: Range<usize>,
        latents: Option<&Tensor>,
        rng: &mut ChaCha8Rng,
    ) -> Result<Tensor> {
        let pairs = Pairs {
            images: self.set,
            clean: self.set,
            clean_latents: latents,
            retrieved: self.set,
            retrieved_latents: latents,
        };
        // No shifts are drawn when the run has none.
        let shifts = if batch.shifts.is_empty() { &[][..] } else { &batch.shifts[rows.clone()] };
        let draw = Draw {
            t: &batch.t[rows.clone()],
            starts: &batch.starts[rows.clone()],
            shifts,
            retrieval: batch.retrieval,
        };
        let (indices, partners) = (&batch.indices[rows.clone()], &batch.partners[rows]);
        self.loss_on(&self.model.weights, &pairs, indices, partners, draw, rng)
    }

    /// Marks each sample a clean start with probability `clean_start_fraction` (and sets its
    /// time to 1). Draws nothing when the fraction is 0, so the paper's runs keep their
    /// random streams.
    fn clean_starts(&self, t: &mut [f32], rng: &mut ChaCha8Rng) -> Vec<f32> {
        let Some(starts) = row_mask(self.train.experimental.clean_start_fraction, t.len(), rng)
        else {
            return vec![0.0; t.len()];
        };
        for (ti, &start) in t.iter_mut().zip(&starts) {
            if start > 0.0 {
                *ti = 1.0;
            }
        }
        starts
    }

    /// Alg. 2's loss of `weights` for episodes `indices` of `pairs.clean`, each paired with
    /// motion `partners[i]` of `pairs.retrieved`, at the times of `draw`; the noise comes
    /// from `rng`. Rows whose `starts` entry is 1 get the retrieved motion itself as input
    /// (clean starts); with shifts, each row's image and every task-space motion of the row
    /// move together ([`crate::augment`]).
    fn loss_on(
        &self,
        weights: &Weights,
        pairs: &Pairs<'_>,
        indices: &[usize],
        partners: &[usize],
        draw: Draw<'_>,
        rng: &mut ChaCha8Rng,
    ) -> Result<Tensor> {
        let Draw { t, starts, shifts, retrieval } = draw;
        let any_start = starts.iter().any(|&s| s > 0.0);
        // noisy * (1 - m) + retrieved * m, row by row.
        let with_starts = |noisy: Tensor, retrieved: &Tensor| -> Result<Tensor> {
            if !any_start {
                return Ok(noisy);
            }
            blend_rows(starts, retrieved, &noisy)
        };
        let b = indices.len();
        let dev = &self.device;
        let t_tensor = Tensor::new(t, dev)?;
        let image_size = pairs.images.image_size();
        let images = pairs.images.images_tensor(indices, dev)?;
        let images = if shifts.is_empty() { images } else { shift_images(&images, shifts)? };
        let shifted = |motions: Tensor| -> Result<Tensor> {
            if shifts.is_empty() {
                Ok(motions)
            } else {
                shift_motions(&motions, shifts, image_size)
            }
        };
        // Read (and shifted) at most once per batch, whichever of the latents, the target
        // and the clean starts asks first.
        let (clean_cell, retrieved_cell) = (OnceCell::new(), OnceCell::new());
        let clean_motions =
            || cached(&clean_cell, || shifted(pairs.clean.motions_tensor(indices, dev)?));
        let retrieved_motions =
            || cached(&retrieved_cell, || shifted(pairs.retrieved.motions_tensor(partners, dev)?));
        // The latents of the (shifted) motions: the precomputed ones when nothing moves.
        let latent_pair = || -> Result<(Tensor, Tensor)> {
            if shifts.is_empty() {
                return Ok((
                    select_rows(pairs.clean_latents, indices, dev)?,
                    select_rows(pairs.retrieved_latents, partners, dev)?,
                ));
            }
            let vae = weights
                .vae()
                .ok_or_else(|| PlannerError::InvalidData("the method has no VAE".into()))?;
            Ok((
                vae.encode(&clean_motions()?)?.detach(),
                vae.encode(&retrieved_motions()?)?.detach(),
            ))
        };
        // Lines 5 and 6 of Alg. 2 for READ and READ-O, with the retrieval objective added
        // when the draw has it (a departure: crate::retrieval_loss).
        let task_space = |network: &ReverseNet, input: &Tensor| -> Result<Tensor> {
            let clean = clean_motions()?;
            if retrieval {
                let batch = RetrievalBatch { pairs, indices, partners, images: &images };
                return self.with_retrieval_objective(network, batch, input, &t_tensor, &clean);
            }
            objective::task_space_loss(network, &images, input, &t_tensor, &clean)
        };
        let loss = match weights {
            Weights::Read { vae, reverse } => {
                let (z0, zr) = latent_pair()?;
                let noise = standard_normal(z0.dims(), rng, dev)?;
                let input = objective::read_input(&vae.network, &self.sde, (&z0, &zr), t, &noise)?;
                let input =
                    if any_start { with_starts(input, &retrieved_motions()?)? } else { input };
                task_space(&reverse.network, &input)?
            }
            Weights::ReadO { reverse } => {
                let (clean, retrieved) = (clean_motions()?, retrieved_motions()?);
                let noise = standard_normal((b, self.set.horizon(), POSE_DIM), rng, dev)?;
                let input = objective::direct_input(&self.sde, (&clean, &retrieved), t, &noise)?;
                task_space(&reverse.network, &with_starts(input, &retrieved)?)?
            }
            Weights::Baseline { method, reverse } => {
                let clean = clean_motions()?;
                // Deterministic's query: the mean training motion (the retrieval side's
                // set is the training set, for validation batches too).
                let query = if *method == Method::Deterministic {
                    let s = self.set.horizon();
                    let mean = baselines::mean_of(pairs.retrieved.motions_flat(), s * POSE_DIM)?;
                    Some(Tensor::from_vec(mean, (s, POSE_DIM), dev)?)
                } else {
                    None
                };
                let settings = &self.model.config.baselines;
                baselines::loss(
                    *method,
                    settings,
                    &reverse.network,
                    &images,
                    &clean,
                    query.as_ref(),
                    t,
                    rng,
                )?
            }
            Weights::Guided { reverse } => {
                let clean = clean_motions()?;
                let retrieved = retrieved_motions()?;
                let settings = &self.model.config.baselines;
                baselines::guided_loss(
                    settings,
                    &reverse.network,
                    &images,
                    &clean,
                    &retrieved,
                    t,
                    rng,
                )?
            }
            Weights::Vinn { byol } => {
                let target = self.byol_target()?;
                let flat = images.flatten_all()?.to_vec1::<f32>()?;
                let settings = &self.model.config.baselines.vinn;
                let (first, second) = baselines::two_views(&flat, image_size, settings, rng, dev)?;
                baselines::byol_objective(&byol.network, &target, &first, &second)?
            }
            Weights::Energy { energy } => {
                let settings = &self.model.config.baselines.ebm;
                let same_set = std::ptr::eq(pairs.clean, pairs.retrieved);
                let others = baselines::other_motions(
                    indices,
                    pairs.retrieved.len(),
                    settings.other_negatives,
                    same_set,
                    rng,
                )?;
                let others = pairs.retrieved.motions_tensor(&others, dev)?;
                baselines::contrastive_loss(
                    &energy.network,
                    settings,
                    &images,
                    &clean_motions()?,
                    &others,
                    rng,
                )?
            }
            Weights::ReadL { latent, .. } => {
                let (z0, zr) = latent_pair()?;
                let noise = standard_normal(z0.dims(), rng, dev)?;
                let input = objective::direct_input(&self.sde, (&z0, &zr), t, &noise)?;
                let input = with_starts(input, &zr)?;
                objective::read_l_loss(&latent.network, &images, &input, &t_tensor, &z0)?
            }
        };
        Ok(loss)
    }

    /// READ's and READ-O's loss with the retrieval objective (a departure from Alg. 2,
    /// [`crate::Experimental::retrieval_loss_weight`]): the pose loss of the prediction from
    /// `input`, plus the weighted InfoNCE of [`crate::retrieval_loss`]. Its candidates are
    /// the batch's episodes (with their images' shifts, as `clean` has them) and their
    /// partners (as stored: a database entry is an unshifted image with its own motion).
    fn with_retrieval_objective(
        &self,
        network: &ReverseNet,
        batch: RetrievalBatch<'_>,
        input: &Tensor,
        t: &Tensor,
        clean: &Tensor,
    ) -> Result<Tensor> {
        let RetrievalBatch { pairs, indices, partners, images } = batch;
        if !std::ptr::eq(pairs.clean, pairs.retrieved) {
            return Err(PlannerError::InvalidData(
                "the retrieval objective scores training episodes among training episodes".into(),
            ));
        }
        let (b, dev) = (indices.len(), &self.device);
        let candidates: Vec<usize> = indices.iter().chain(partners).copied().collect();
        let per_motion = FEATURES_PER_POSE * self.set.horizon();
        let targets = candidate_targets(indices, &candidates, &self.motion_features, per_motion)?;
        let partner_uv = pairs.retrieved.motions_tensor(partners, dev)?.narrow(2, 0, 2)?;
        let (c, s) = (candidates.len(), self.set.horizon());
        let candidate_uv = Tensor::cat(&[&clean.narrow(2, 0, 2)?, &partner_uv], 0)?;
        let probe_uv =
            candidate_uv.reshape((1, c * s, 2))?.broadcast_as((b, c * s, 2))?.contiguous()?;
        let (prediction, probed) = network.forward_probed(images, input, t, &probe_uv)?;
        let d = probed.dim(2)?;
        let probed = probed.reshape((b, c, s, d))?;
        // Each batch episode's own features along its own trajectory: probe (i, i).
        let diagonal: Vec<u32> = (0..b).map(|i| (i * c + i) as u32).collect();
        let own_batch = probed
            .reshape((b * c, s, d))?
            .index_select(&Tensor::new(diagonal.as_slice(), dev)?, 0)?;
        let partner_images = pairs.retrieved.images_tensor(partners, dev)?;
        let own_partners = network.encode_image_at(&partner_images, &partner_uv)?;
        let own = Tensor::cat(&[&own_batch, &own_partners], 0)?;
        let train = &self.train;
        let term =
            retrieval_info_nce(&probed, &own, &targets, train.experimental.retrieval_temperature)?;
        let pose = pose_loss(&prediction, clean)?;
        Ok((pose + term.affine(train.experimental.retrieval_loss_weight, 0.0)?)?)
    }

    /// Writes the run's state to `path` (one safetensors file, written to a temporary
    /// name and renamed): weights, Adam's moments, the loss history and, in the header,
    /// the step and the configs.
    pub fn save_checkpoint(&self, path: &Path) -> Result<()> {
        let (adam_steps, adam_state) = self.adam.state();
        let mut meta = CheckpointMeta {
            format_version: CHECKPOINT_VERSION,
            step: self.step,
            adam_phase: self.adam_phase,
            adam_steps,
            config: self.model.config.clone(),
            train: self.train,
            networks: self.model.networks.clone(),
            fingerprint: self.model.fingerprint.clone(),
            ema_updates: self.ema_updates,
            history: self.history.clone(),
            data_crc32: 0,
        };
        let mut tensors = self.model.weights.named_tensors()?;
        tensors.extend(adam_state);
        for (prefix, named) in [("ema", &self.ema), ("best", &self.best)] {
            if let Some(named) = named {
                tensors.extend(named.iter().map(|(k, t)| (format!("{prefix}.{k}"), t.clone())));
            }
        }
        tensors.push(("history.loss".into(), Tensor::new(self.losses.as_slice(), &self.device)?));
        let header = |meta: &CheckpointMeta| -> Result<Option<HashMap<String, String>>> {
            let json = serde_json::to_string(meta)
                .map_err(|source| PlannerError::Json { path: path.to_path_buf(), source })?;
            Ok(Some(HashMap::from([(META_KEY.to_string(), json)])))
        };
        // The data section does not depend on the header, so its checksum from a first
        // serialisation holds for the second, which records it.
        let draft = serialize_safetensors(path, &tensors, header(&meta)?)?;
        meta.data_crc32 = data_crc32(path, &draft)?;
        let bytes = serialize_safetensors(path, &tensors, header(&meta)?)?;
        read_fs::write_atomic(path, &bytes)?;
        Ok(())
    }

    /// The trained model; fails unless every step has run. Its denoiser weights are the
    /// ones [`TrainConfig::selection`] picks: the best validation's, or the last step's
    /// (the weight average when the run keeps one). The choice is recorded in
    /// [`Trainer::validation_history`] (read it from the returned pair).
    pub fn finish(self) -> Result<Model> {
        Ok(self.finish_with_history()?.0)
    }

    /// [`Trainer::finish`], also returning the validations and the recorded choice.
    pub fn finish_with_history(mut self) -> Result<(Model, ValidationHistory)> {
        if self.step < self.total_steps() {
            return Err(PlannerError::Unfinished { step: self.step, total: self.total_steps() });
        }
        let last_step = self.train.steps;
        let averaged = if self.ema.is_some() { " (weight average)" } else { "" };
        let selection = self.train.selection;
        let last = self.history.records.last();
        let (chosen, tensors) = match (&self.best, self.history.best_by(selection)) {
            (Some(best), Some(record)) if selection != Selection::Last => {
                let reason = match selection {
                    Selection::BestSuccess => format!(
                        "step {} of {last_step}{averaged} had the highest validation success \
                         rate, {:.3} (last: {:.3}), at mean plan distance {:.4}",
                        record.step,
                        record.success.unwrap_or(f64::NAN),
                        last.and_then(|r| r.success).unwrap_or(f64::NAN),
                        record.plan_distance
                    ),
                    Selection::Last | Selection::BestValidation => format!(
                        "step {} of {last_step}{averaged} had the lowest mean validation plan \
                         distance, {:.4} (last: {:.4})",
                        record.step,
                        record.plan_distance,
                        last.map_or(f64::NAN, |r| r.plan_distance)
                    ),
                };
                (ChosenWeights { selection, step: record.step, reason }, best.clone())
            }
            _ => (
                ChosenWeights {
                    selection: Selection::Last,
                    step: last_step,
                    reason: format!("the last step's weights{averaged}"),
                },
                self.planning_tensors()?,
            ),
        };
        let by_name: HashMap<&str, &Tensor> =
            tensors.iter().map(|(k, t)| (k.as_str(), t)).collect();
        {
            let varmap = self.model.weights.varmap(Phase::Denoiser)?;
            let data = varmap
                .data()
                .lock()
                .map_err(|_| PlannerError::InvalidData("VarMap lock poisoned".into()))?;
            for (name, var) in data.iter() {
                let value = by_name.get(name.as_str()).ok_or_else(|| {
                    PlannerError::InvalidData(format!("no chosen weights for `{name}`"))
                })?;
                // A copy: the chosen tensors may share storage with the variable itself.
                var.set(&value.detach().copy()?)?;
            }
        }
        self.history.chosen = Some(chosen);
        Ok((self.model, self.history))
    }
}

/// One denoiser step's batch: what [`Draw`] slices per shard, and its episodes.
struct DenoiserBatch {
    indices: Vec<usize>,
    partners: Vec<usize>,
    t: Vec<f32>,
    starts: Vec<f32>,
    shifts: Vec<ImageShift>,
    retrieval: bool,
}

/// What one loss evaluation draws besides the episodes: each row's time, whether it is a
/// clean start (1) or not (0), and its image shift (empty: no augmentation).
#[derive(Clone, Copy)]
struct Draw<'a> {
    t: &'a [f32],
    starts: &'a [f32],
    shifts: &'a [ImageShift],
    /// Whether the task-space loss adds the retrieval objective (training steps of a run
    /// with a retrieval weight).
    retrieval: bool,
}

/// What the retrieval objective scores: a batch's episodes, their partners and their images.
#[derive(Clone, Copy)]
struct RetrievalBatch<'a> {
    pairs: &'a Pairs<'a>,
    indices: &'a [usize],
    partners: &'a [usize],
    images: &'a Tensor,
}

/// Where the two sides of a training pair come from: the clean episode (image, motion,
/// latent) and the retrieved motion it is paired with.
struct Pairs<'s> {
    images: &'s TrainingSet,
    clean: &'s TrainingSet,
    clean_latents: Option<&'s Tensor>,
    retrieved: &'s TrainingSet,
    retrieved_latents: Option<&'s Tensor>,
}

fn select_rows(latents: Option<&Tensor>, ids: &[usize], device: &Device) -> Result<Tensor> {
    let latents =
        latents.ok_or_else(|| PlannerError::InvalidData("latents not computed".into()))?;
    let ids: Vec<u32> = ids.iter().map(|&i| i as u32).collect();
    Ok(latents.index_select(&Tensor::new(ids.as_slice(), device)?, 0)?)
}

/// `Enc^M` of every motion of `set`, `[N, d]`, in fixed-size chunks.
fn encode_set(weights: &Weights, set: &TrainingSet, device: &Device) -> Result<Tensor> {
    let vae =
        weights.vae().ok_or_else(|| PlannerError::InvalidData("the method has no VAE".into()))?;
    let indices: Vec<usize> = (0..set.len()).collect();
    let chunks = indices
        .chunks(LATENT_CHUNK)
        .map(|c| Ok(vae.encode(&set.motions_tensor(c, device)?)?.detach().contiguous()?))
        .collect::<Result<Vec<_>>>()?;
    Ok(Tensor::cat(&chunks, 0)?)
}

/// The tensor in `cell`, made by `make` the first time.
fn cached(cell: &OnceCell<Tensor>, make: impl FnOnce() -> Result<Tensor>) -> Result<Tensor> {
    if let Some(t) = cell.get() {
        return Ok(t.clone());
    }
    let t = make()?;
    Ok(cell.get_or_init(|| t).clone())
}

/// Copies of the tensors with storage of their own, outside any autograd graph.
fn deep_copy(named: NamedTensors) -> Result<NamedTensors> {
    named.into_iter().map(|(k, t)| Ok((k, t.detach().copy()?))).collect()
}

/// Overwrites each named tensor with the checkpoint's `<prefix>.<name>`.
fn restore_named(
    named: &mut NamedTensors,
    tensors: &HashMap<String, Tensor>,
    prefix: &str,
    path: &Path,
) -> Result<()> {
    for (name, value) in named.iter_mut() {
        let key = format!("{prefix}.{name}");
        let stored =
            read_planner::stored_tensor(tensors, key, value.dims(), path, "missing tensor")?;
        *value = stored.copy()?;
    }
    Ok(())
}

fn read_checkpoint(path: &Path) -> Result<(CheckpointMeta, HashMap<String, Tensor>)> {
    let (tensors, metadata, bytes) = read_safetensors(path)?;
    let json = metadata.get(META_KEY).ok_or_else(|| PlannerError::Inconsistent {
        path: path.to_path_buf(),
        reason: "not a read-planner training checkpoint (no metadata)".into(),
    })?;
    let mut value: serde_json::Value = serde_json::from_str(json)
        .map_err(|source| PlannerError::Json { path: path.to_path_buf(), source })?;
    let version = value.get("format_version").and_then(serde_json::Value::as_u64).unwrap_or(0);
    if version != u64::from(CHECKPOINT_VERSION) {
        return Err(PlannerError::WrongVersion {
            path: path.to_path_buf(),
            found: u32::try_from(version).unwrap_or(u32::MAX),
            supported: CHECKPOINT_VERSION,
        });
    }
    read_planner::retired::strip(&mut value, "config")
        .map_err(|reason| PlannerError::Inconsistent { path: path.to_path_buf(), reason })?;
    if let Some(train) = value.get_mut("train") {
        crate::config::nest_experiments(train);
    }
    let meta: CheckpointMeta = serde_json::from_value(value)
        .map_err(|source| PlannerError::Json { path: path.to_path_buf(), source })?;
    let found = data_crc32(path, &bytes)?;
    if found != meta.data_crc32 {
        return Err(PlannerError::Checksum {
            path: path.to_path_buf(),
            expected: meta.data_crc32,
            found,
        });
    }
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

/// Marks each of `b` rows 1 with probability `fraction`, else 0; `None`, drawing nothing
/// from `rng`, when the fraction is 0, so that runs without the option keep their random
/// streams.
fn row_mask(fraction: f64, b: usize, rng: &mut ChaCha8Rng) -> Option<Vec<f32>> {
    (fraction > 0.0)
        .then(|| (0..b).map(|_| f32::from(u8::from(rng.random_bool(fraction)))).collect())
}

/// Row `i` of `chosen` where `mask[i]` is 1 and of `otherwise` where it is 0:
/// `otherwise * (1 - m) + chosen * m`, the mask broadcast over each row's other dimensions.
fn blend_rows(mask: &[f32], chosen: &Tensor, otherwise: &Tensor) -> Result<Tensor> {
    let mut shape = vec![mask.len()];
    shape.extend(std::iter::repeat_n(1, otherwise.rank() - 1));
    let m = Tensor::new(mask, otherwise.device())?.reshape(shape)?;
    let keep = m.affine(-1.0, 1.0)?;
    Ok((otherwise.broadcast_mul(&keep)? + chosen.broadcast_mul(&m)?)?)
}

/// Sets each named variable of `varmap` to its value (a fitted network's weights).
#[cfg(test)]
mod tests {
    use super::*;
    use read_nets::Preset;

    /// With a loss that draws nothing, the shards' weighted values and summed gradients are
    /// the whole batch's, for even and uneven splits: the weighting by share is right.
    #[test]
    fn sharded_gradients_sum_to_the_whole_batch_gradient() {
        let set = read_planner::synthetic::reaching_set(10, [16, 16], 8, 7).unwrap();
        let config = PlannerConfig::new(Method::Read, Preset::Tiny);
        let batch = 6;
        let run = |shards: usize| {
            let train =
                TrainConfig { batch_size: batch, shards, ..TrainConfig::preset(Preset::Tiny) };
            let trainer = Trainer::new(&set, &config, &train).unwrap();
            let vae = trainer.model.weights.vae().unwrap();
            let indices: Vec<usize> = (0..batch).collect();
            let (value, grads) = trainer
                .sharded_backward(batch, ChaCha8Rng::seed_from_u64(0), |rows, _| {
                    let motions = set.motions_tensor(&indices[rows.clone()], &trainer.device)?;
                    let noise = Tensor::zeros(
                        (rows.len(), vae.config().latent_dim),
                        DType::F32,
                        &trainer.device,
                    )?;
                    Ok(vae.loss(&motions, &noise)?.total)
                })
                .unwrap();
            assert_eq!(grads.len(), shards);
            let varmap = trainer.model.weights.varmap(Phase::Vae).unwrap();
            let mut named: Vec<(String, Vec<f32>)> = varmap
                .data()
                .lock()
                .unwrap()
                .iter()
                .map(|(name, var)| {
                    let mut total = vec![0f32; var.elem_count()];
                    for g in grads.iter().filter_map(|g| g.get(var.as_tensor())) {
                        let g = g.flatten_all().unwrap().to_vec1::<f32>().unwrap();
                        total.iter_mut().zip(g).for_each(|(t, x)| *t += x);
                    }
                    (name.clone(), total)
                })
                .collect();
            named.sort_by(|a, b| a.0.cmp(&b.0));
            (value, named)
        };
        let (whole, expected) = run(1);
        for shards in [2, 4, 6] {
            let (value, got) = run(shards);
            assert!((value - whole).abs() <= 1e-5 * whole.abs(), "{shards}: {value} vs {whole}");
            for ((name, g), (_, e)) in got.iter().zip(&expected) {
                let scale = e.iter().fold(1e-6f32, |m, x| m.max(x.abs()));
                let worst = g.iter().zip(e).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
                assert!(worst <= 1e-4 * scale, "{shards} shards, `{name}`: {worst} of {scale}");
            }
        }
        // (A cross-attention query over the decoder's single latent token has none.)
        let nonzero = expected.iter().filter(|(_, e)| e.iter().any(|x| *x != 0.0)).count();
        assert!(nonzero * 10 >= expected.len() * 9, "{nonzero} of {} compared", expected.len());
    }
}
