//! Method, planner and training configuration: serde structs with named presets, validated
//! with errors that name the field.

use std::fmt;
use std::str::FromStr;

use read_nets::{LatentReverseConfig, MotionVaeConfig, Preset, ReverseNetConfig, Validate};
use read_retrieval::{HnswConfig, Insertion, RetrieverConfig};
use read_sde::{IrSde, IrSdeConfig, TimeGrid};
use serde::{Deserialize, Serialize};

use crate::baselines::BaselineSettings;
use crate::error::{PlannerError, Result, invalid};
pub use crate::method::Method;

/// How READ-O walks back from t = 1 (the paper's Table 2c compares the two).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ReverseSolver {
    /// Euler-Maruyama on the reverse-time SDE, with the score implied by the predicted
    /// clean motion (`IrSde::score_from_clean`). READ-O's default.
    EulerMaruyama,
    /// Predict the clean motion, re-noise it with the forward marginal to the next time,
    /// repeat (Alg. 1's loop; "w/ CD" in Table 2c).
    ColdDiffusion,
}

impl ReverseSolver {
    /// Both solvers.
    pub const ALL: [ReverseSolver; 2] =
        [ReverseSolver::EulerMaruyama, ReverseSolver::ColdDiffusion];

    /// The name used in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ReverseSolver::EulerMaruyama => "euler-maruyama",
            ReverseSolver::ColdDiffusion => "cold-diffusion",
        }
    }

    /// What the solver does, in a few words (command-line help).
    pub fn summary(self) -> &'static str {
        match self {
            ReverseSolver::EulerMaruyama => "Euler-Maruyama on the reverse SDE (READ-O's default)",
            ReverseSolver::ColdDiffusion => "Predict, re-noise, repeat (Alg. 1's loop)",
        }
    }
}

impl fmt::Display for ReverseSolver {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ReverseSolver {
    type Err = PlannerError;
    fn from_str(s: &str) -> Result<Self> {
        ReverseSolver::ALL.into_iter().find(|r| r.name() == s).ok_or_else(|| {
            invalid("solver", format!("unknown solver `{s}` (euler-maruyama, cold-diffusion)"))
        })
    }
}

/// Retrieval settings: the two-stage retriever and when to build an HNSW index.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RetrievalSettings {
    /// Shortlist size and re-rank batching.
    pub retriever: RetrieverConfig,
    /// Databases with at least this many entries shortlist through an HNSW index;
    /// smaller ones use exact search (recall 1, and fast at that size).
    pub hnsw_above: usize,
    /// HNSW parameters (insertion is sequential so that plans are reproducible).
    pub hnsw: HnswConfig,
}

impl Default for RetrievalSettings {
    fn default() -> Self {
        RetrievalSettings {
            retriever: RetrieverConfig::small(),
            hnsw_above: 4096,
            hnsw: HnswConfig { insertion: Insertion::Sequential, ..HnswConfig::small() },
        }
    }
}

/// Everything a trained planner needs at inference, and the schedule it was trained with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerConfig {
    /// READ, READ-O or READ-L.
    pub method: Method,
    /// Network sizes (image size and horizon are taken from the training data).
    pub preset: Preset,
    /// The IR-SDE: paper defaults theta 0.01 -> 2.0, lambda 0.5.
    pub sde: IrSdeConfig,
    /// Reverse-network calls per plan, N. 0 returns the retrieved motion (Table 2b).
    ///
    /// Default 10 for READ: Table 3 of the paper gives 87.1 / 88.0 / 88.8 % (Avg12) for
    /// N = 1 / 10 / 100 with READ's predict-and-re-noise loop, so 10 keeps nearly all of
    /// the benefit at a tenth of the paper's cost, which matters on a CPU. Default 100 (the
    /// paper's) for READ-O and READ-L, whose Euler-Maruyama solver needs small steps: even
    /// with a perfect clean-motion predictor, one step from MR overshoots the gap by a
    /// factor 1.7, and ten steps leave about 10 % of it (see [`ReverseSolver`]).
    pub inference_steps: usize,
    /// Layout of the N steps between t = 1 and the end (the authors' `linspace(1, 1e-3, N+1)`).
    pub time_grid: TimeGrid,
    /// READ only: the first reverse call reads `Dec(Enc(MR))`, the VAE's decoding of the
    /// retrieved motion, instead of MR itself, so that every call's input is a decoding as
    /// in training (Alg. 2). Not the paper's Alg. 1, which starts from MR (`false`).
    #[serde(default)]
    pub decoded_start: bool,
    /// K: training pairs each motion with one of its K nearest other motions.
    pub neighbours: usize,
    /// READ-O's reverse loop (READ always uses the cold-diffusion loop of Alg. 1, READ-L
    /// always Euler-Maruyama in latent space).
    pub solver: ReverseSolver,
    /// Retrieval at inference.
    pub retrieval: RetrievalSettings,
    /// Seed of the inference noise. Each plan's noise generator is seeded from this seed
    /// and a CRC-32 of its observation's image, so a plan depends on the seed and the
    /// observation alone, not on the order or the batch it was asked for in.
    pub seed: u64,
    /// The baselines' processes and solvers ([`crate::baselines`]; unused by READ,
    /// READ-O and READ-L).
    #[serde(default)]
    pub baselines: BaselineSettings,
}

impl PlannerConfig {
    /// The defaults for `method` at `preset`: the paper's SDE, K = 3, N = 10 for READ and
    /// 100 for the Euler-Maruyama methods (see [`PlannerConfig::inference_steps`]).
    pub fn new(method: Method, preset: Preset) -> Self {
        PlannerConfig {
            method,
            preset,
            sde: IrSdeConfig::paper(),
            inference_steps: Self::default_inference_steps(method, ReverseSolver::EulerMaruyama),
            baselines: BaselineSettings::default(),
            time_grid: TimeGrid::authors(),
            decoded_start: false,
            neighbours: 3,
            solver: ReverseSolver::EulerMaruyama,
            retrieval: RetrievalSettings::default(),
            seed: 0,
        }
    }

    /// The default N for a method and (READ-O's) solver: 10 for the predict-and-re-noise
    /// loop, 100 for Euler-Maruyama, and for a baseline the calls its sampler makes
    /// ([`BaselineSettings::default_inference_steps`]).
    pub fn default_inference_steps(method: Method, solver: ReverseSolver) -> usize {
        match (method, solver) {
            (Method::Read, _) | (Method::ReadO, ReverseSolver::ColdDiffusion) => 10,
            (Method::ReadO, ReverseSolver::EulerMaruyama) | (Method::ReadL, _) => 100,
            (baseline, _) => BaselineSettings::default().default_inference_steps(baseline),
        }
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        self.sde.validate()?;
        if self.neighbours == 0 || self.neighbours > MAX_NEIGHBOURS {
            return Err(invalid(
                "neighbours",
                format!("K = {} must be between 1 and {MAX_NEIGHBOURS}", self.neighbours),
            ));
        }
        if self.inference_steps > MAX_INFERENCE_STEPS {
            return Err(invalid(
                "inference_steps",
                format!(
                    "N = {} is above the limit of {MAX_INFERENCE_STEPS} network calls per plan",
                    self.inference_steps
                ),
            ));
        }
        if self.method.is_baseline() {
            self.baselines.validate(self.method, self.inference_steps)?;
        } else if self.inference_steps > 0 {
            self.time_grid.times(self.inference_steps)?;
        }
        if self.method.is_baseline() && self.time_grid.start() != 1.0 {
            return Err(invalid(
                "time_grid",
                format!("{} has its own sampler schedule and no start time", self.method),
            ));
        }
        if self.decoded_start && self.method != Method::Read {
            return Err(invalid(
                "decoded_start",
                format!("{} has no VAE decoding to start from (only read does)", self.method),
            ));
        }
        self.retrieval.retriever.validate()?;
        self.retrieval.hnsw.validate()?;
        Ok(())
    }

    /// The validated IR-SDE.
    pub fn irsde(&self) -> Result<IrSde> {
        Ok(IrSde::new(self.sde)?)
    }
}

/// The most reverse-network calls per plan (`N`): the paper's Euler-Maruyama uses 100.
pub const MAX_INFERENCE_STEPS: usize = 10_000;
/// The most neighbours `K` a training motion is paired among.
pub const MAX_NEIGHBOURS: usize = 1_000;
/// The largest training batch, far above the presets': at 256 x 256 a batch of 1024
/// images is 1 GiB of input before any activation.
pub const MAX_BATCH_SIZE: usize = 1_024;
/// The largest training image shift, in pixels: beyond it a 64 x 64 image is mostly border.
pub const MAX_AUGMENT_SHIFT: u32 = 16;

/// The step learning-rate schedule of the authors' code: `lr * gamma^(step / step_size)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StepLr {
    /// Steps between decays.
    pub step_size: u64,
    /// Factor per decay.
    pub gamma: f64,
}

impl StepLr {
    /// The learning rate at `step` (0-based) for base rate `base`.
    pub fn rate(&self, base: f64, step: u64) -> f64 {
        let decays = i32::try_from(step / self.step_size).unwrap_or(i32::MAX);
        base * self.gamma.powi(decays)
    }
}

/// Linear warm-up from zero over `warmup_steps`, then a half-cosine decay from the base
/// rate to `final_fraction` of it at the last step of the phase: the usual schedule of
/// diffusion training (not the paper's, which uses [`StepLr`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WarmupCosine {
    /// Steps of linear warm-up at the start of each phase.
    pub warmup_steps: u64,
    /// The rate at the end of the phase, as a fraction of the base rate.
    pub final_fraction: f64,
}

impl WarmupCosine {
    /// The learning rate at `step` (0-based) of a phase of `total` steps.
    pub fn rate(&self, base: f64, step: u64, total: u64) -> f64 {
        let warmup = self.warmup_steps.min(total);
        if step < warmup {
            return base * (step + 1) as f64 / warmup as f64;
        }
        let span = total.saturating_sub(warmup).saturating_sub(1);
        let progress = if span == 0 { 1.0 } else { (step - warmup).min(span) as f64 / span as f64 };
        let cosine = 0.5 * (1.0 + (std::f64::consts::PI * progress).cos());
        base * (self.final_fraction + (1.0 - self.final_fraction) * cosine)
    }
}

/// How the learning rate changes within a training phase (the VAE's and the denoiser's
/// phases each run the schedule from their own first step).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum LrSchedule {
    /// The authors' step decay (the default).
    Step(StepLr),
    /// Linear warm-up, then cosine decay.
    WarmupCosine(WarmupCosine),
}

impl LrSchedule {
    /// The paper's `StepLR(5000, 0.99)`.
    pub fn paper() -> Self {
        LrSchedule::Step(StepLr { step_size: 5_000, gamma: 0.99 })
    }

    /// The learning rate at `step` (0-based) of a phase of `total` steps, for base rate `base`.
    pub fn rate(&self, base: f64, step: u64, total: u64) -> f64 {
        match self {
            LrSchedule::Step(s) => s.rate(base, step),
            LrSchedule::WarmupCosine(c) => c.rate(base, step, total),
        }
    }

    fn validate(&self) -> Result<()> {
        match *self {
            LrSchedule::Step(s) => {
                if s.step_size == 0 {
                    return Err(invalid("train.schedule.step_size", "must be at least 1"));
                }
                if !(s.gamma.is_finite() && s.gamma > 0.0 && s.gamma <= 1.0) {
                    return Err(invalid(
                        "train.schedule.gamma",
                        format!("must be in (0, 1], got {}", s.gamma),
                    ));
                }
            }
            LrSchedule::WarmupCosine(c) => {
                if !(c.final_fraction.is_finite() && (0.0..=1.0).contains(&c.final_fraction)) {
                    return Err(invalid(
                        "train.schedule.final_fraction",
                        format!("must be in [0, 1], got {}", c.final_fraction),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Which weights a finished run hands out as its model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Selection {
    /// The weights after the last step.
    #[default]
    Last,
    /// The weights at the validation with the lowest mean motion distance from the plans
    /// (at the model's N) to the expert motions of the validation split; needs a
    /// validation set and `validate_every > 0`.
    BestValidation,
    /// The weights at the validation whose plans succeeded most often when executed on the
    /// validation split (a [`crate::ValidationJudge`], e.g. read-sim through `read-cli
    /// train --validation-success`); needs `validate_every > 0`.
    BestSuccess,
}

/// Training hyper-parameters (ALGORITHMS.md sections 2 and 5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Motion-VAE pretraining steps (ignored by READ-O, which has no VAE).
    pub vae_steps: u64,
    /// Reverse-network steps.
    pub steps: u64,
    /// Episodes per step.
    pub batch_size: usize,
    /// Adam's base learning rate.
    pub learning_rate: f64,
    /// Learning-rate schedule within each phase.
    pub schedule: LrSchedule,
    /// Seed of the initial weights and of every step's randomness.
    pub seed: u64,
    /// Steps between checkpoints (0: only at the end of each phase).
    pub checkpoint_every: u64,
    /// Decay of an exponential moving average of the denoiser's weights, which then
    /// become the model's weights (planning, retrieval, validation). `None`: no average,
    /// the paper's setting. The decay warms up as `min(decay, (1 + n) / (10 + n))` after
    /// `n` updates, so early averages do not remember the initialisation.
    #[serde(default)]
    pub ema_decay: Option<f64>,
    /// Denoiser steps between validations (0: never). Needs a validation set.
    #[serde(default)]
    pub validate_every: u64,
    /// Which weights become the model.
    #[serde(default)]
    pub selection: Selection,
    /// Fraction of training samples drawn as the first inference call sees them: at t = 1
    /// with the retrieved motion itself as input, instead of Alg. 2's noisy interpolation
    /// (at t = 1 Alg. 2's input still holds 37 % of the clean latent plus noise, while
    /// Alg. 1's first call gets the clean retrieved motion). 0 is the paper's algorithm.
    #[serde(default)]
    pub clean_start_fraction: f64,
    /// Largest random shift of a training image's content, in pixels (uniform in
    /// `[-n, n]` on each axis, border replicated), with the sample's motions shifted alike
    /// in the image plane ([`crate::augment`]); 0 (the paper's setting) trains on the
    /// images as they are. Planning never shifts.
    #[serde(default)]
    pub augment_shift: u32,
    /// Weight of a retrieval objective on the reverse network's image encoder (READ,
    /// READ-O), added to the pose loss: InfoNCE on the trajectory-aligned retrieval score,
    /// each training image scoring lowest on the candidate demonstration whose motion is
    /// nearest its own ([`crate::retrieval_loss`]). 0 is the paper's: the encoder learns
    /// from the reverse objective alone, and retrieval reads whatever features that gives.
    /// The training losses a run records include the weighted term; the evaluation and
    /// validation losses are the reverse objective's alone, comparable across weights.
    #[serde(default)]
    pub retrieval_loss_weight: f64,
    /// The retrieval objective's temperature, on scores divided by their mean over each
    /// image's candidates (so it does not depend on the features' scale).
    #[serde(default = "default_retrieval_temperature")]
    pub retrieval_temperature: f64,
    /// Weight of the KL term in the motion VAE's loss (READ, READ-L), in place of the
    /// preset's ([`read_nets::MotionVaeConfig::kl_weight`], the authors' 0.01); the model records
    /// the weight it was trained with in its VAE config. `None` keeps the preset's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vae_kl_weight: Option<f64>,
    /// Weight of the depth term in the motion VAE's loss (READ, READ-L), in place of the
    /// authors' 1 ([`read_nets::MotionVaeConfig::depth_weight`]); recorded in the model's
    /// VAE config. `None` keeps 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vae_depth_weight: Option<f64>,
    /// Data-parallel shards of each step's batch: the batch is drawn as one, cut into this
    /// many contiguous parts of (nearly) equal size, each part's loss weighted by its share
    /// of the batch and differentiated on its own (on as many threads as rayon has), and
    /// the gradients summed in shard order. The result depends on the shard count, never
    /// on the thread count; 1 (the default) is the unsharded step, bit for bit. Each shard
    /// draws its noise from its own generator, forked from the step's. Only the paper's
    /// methods (READ, READ-O, READ-L), whose losses are means over the batch's rows, and
    /// not with the retrieval objective, whose negatives are the whole batch.
    #[serde(default = "one_shard", skip_serializing_if = "is_one_shard")]
    pub shards: usize,
}

fn one_shard() -> usize {
    1
}

fn is_one_shard(shards: &usize) -> bool {
    *shards == 1
}

/// See [`TrainConfig::retrieval_temperature`].
pub const DEFAULT_RETRIEVAL_TEMPERATURE: f64 = 0.1;

fn default_retrieval_temperature() -> f64 {
    DEFAULT_RETRIEVAL_TEMPERATURE
}

impl TrainConfig {
    /// Named sizes: `tiny` trains in well under a second, `small` is a CPU run, `paper`
    /// is the authors' schedule (50k steps, batch 64).
    pub fn preset(preset: Preset) -> Self {
        let (vae_steps, steps, batch_size, checkpoint_every) = match preset {
            Preset::Tiny => (20, 20, 4, 10),
            Preset::Small => (2_000, 5_000, 16, 500),
            Preset::Paper => (50_000, 50_000, 64, 5_000),
        };
        TrainConfig {
            vae_steps,
            steps,
            batch_size,
            learning_rate: 1e-4,
            schedule: LrSchedule::paper(),
            seed: 0,
            checkpoint_every,
            ema_decay: None,
            validate_every: 0,
            selection: Selection::Last,
            clean_start_fraction: 0.0,
            augment_shift: 0,
            retrieval_loss_weight: 0.0,
            retrieval_temperature: DEFAULT_RETRIEVAL_TEMPERATURE,
            vae_kl_weight: None,
            vae_depth_weight: None,
            shards: 1,
        }
    }

    /// Checks every field, naming the first bad one.
    pub fn validate(&self) -> Result<()> {
        if self.batch_size == 0 || self.batch_size > MAX_BATCH_SIZE {
            return Err(invalid(
                "train.batch_size",
                format!("{} must be between 1 and {MAX_BATCH_SIZE}", self.batch_size),
            ));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(invalid(
                "train.learning_rate",
                format!("must be finite and positive, got {}", self.learning_rate),
            ));
        }
        self.schedule.validate()?;
        if let Some(d) = self.ema_decay
            && !(d.is_finite() && (0.0..1.0).contains(&d))
        {
            return Err(invalid("train.ema_decay", format!("must be in [0, 1), got {d}")));
        }
        if !(self.clean_start_fraction.is_finite()
            && (0.0..=1.0).contains(&self.clean_start_fraction))
        {
            return Err(invalid(
                "train.clean_start_fraction",
                format!("must be in [0, 1], got {}", self.clean_start_fraction),
            ));
        }
        if !(self.retrieval_loss_weight.is_finite() && self.retrieval_loss_weight >= 0.0) {
            return Err(invalid(
                "train.retrieval_loss_weight",
                format!("must be finite and non-negative, got {}", self.retrieval_loss_weight),
            ));
        }
        if !(self.retrieval_temperature.is_finite() && self.retrieval_temperature > 0.0) {
            return Err(invalid(
                "train.retrieval_temperature",
                format!("must be finite and positive, got {}", self.retrieval_temperature),
            ));
        }
        if let Some(w) = self.vae_kl_weight
            && !(w.is_finite() && w >= 0.0)
        {
            return Err(invalid(
                "train.vae_kl_weight",
                format!("must be finite and non-negative, got {w}"),
            ));
        }
        if let Some(w) = self.vae_depth_weight
            && !(w.is_finite() && w > 0.0)
        {
            return Err(invalid(
                "train.vae_depth_weight",
                format!("must be finite and positive, got {w}"),
            ));
        }
        if self.shards == 0 || self.shards > self.batch_size {
            return Err(invalid(
                "train.shards",
                format!(
                    "{} must be between 1 and the batch size ({})",
                    self.shards, self.batch_size
                ),
            ));
        }
        if self.shards > 1 && self.retrieval_loss_weight > 0.0 {
            return Err(invalid(
                "train.shards",
                "the retrieval objective's negatives are the whole batch, so its steps cannot \
                 be sharded",
            ));
        }
        if self.augment_shift > MAX_AUGMENT_SHIFT {
            return Err(invalid(
                "train.augment_shift",
                format!("{} pixels is more than {MAX_AUGMENT_SHIFT}", self.augment_shift),
            ));
        }
        if self.selection != Selection::Last && self.validate_every == 0 {
            return Err(invalid(
                "train.selection",
                "selecting on the validation split needs validate_every > 0 (and a validation set)",
            ));
        }
        Ok(())
    }
}

/// The three network configurations of a model, sized by a preset and fitted to the data's
/// image size and horizon.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkConfigs {
    /// The motion VAE (READ, READ-L).
    pub vae: MotionVaeConfig,
    /// The task-space reverse network (READ, READ-O).
    pub reverse: ReverseNetConfig,
    /// The latent reverse network (READ-L).
    pub latent: LatentReverseConfig,
}

impl NetworkConfigs {
    /// The preset's networks for images of `image_size` (`[H, W]`) and motions of
    /// `horizon` poses; fails when the preset's encoder cannot take that image size.
    pub fn fitted(preset: Preset, image_size: [usize; 2], horizon: usize) -> Result<Self> {
        let mut vae = MotionVaeConfig::preset(preset);
        vae.horizon = horizon;
        let mut reverse = ReverseNetConfig::preset(preset);
        reverse.horizon = horizon;
        reverse.image.image_size = image_size;
        let mut latent = LatentReverseConfig::preset(preset);
        latent.image.image_size = image_size;
        latent.latent_dim = vae.latent_dim;
        let configs = NetworkConfigs { vae, reverse, latent };
        configs.validate()?;
        Ok(configs)
    }

    /// Validates all three networks and their agreement.
    pub fn validate(&self) -> Result<()> {
        self.vae.validate()?;
        self.reverse.validate()?;
        self.latent.validate()?;
        if self.vae.horizon != self.reverse.horizon {
            return Err(invalid(
                "networks.reverse.horizon",
                format!("{} differs from the VAE's {}", self.reverse.horizon, self.vae.horizon),
            ));
        }
        if self.latent.latent_dim != self.vae.latent_dim {
            return Err(invalid(
                "networks.latent.latent_dim",
                format!(
                    "{} differs from the VAE's {}",
                    self.latent.latent_dim, self.vae.latent_dim
                ),
            ));
        }
        Ok(())
    }

    /// Image `[H, W]` the networks take.
    pub fn image_size(&self) -> [usize; 2] {
        self.reverse.image.image_size
    }

    /// Poses per motion.
    pub fn horizon(&self) -> usize {
        self.reverse.horizon
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn method_names_round_trip_through_serde_and_from_str() {
        for m in Method::ALL {
            let json = serde_json::to_string(&m).unwrap();
            assert_eq!(json, format!("\"{}\"", m.name()));
            assert_eq!(serde_json::from_str::<Method>(&json).unwrap(), m);
            assert_eq!(m.name().parse::<Method>().unwrap(), m);
        }
        assert!("read_o".parse::<Method>().is_err());
        assert_eq!(
            serde_json::to_string(&ReverseSolver::ColdDiffusion).unwrap(),
            "\"cold-diffusion\""
        );
    }

    #[test]
    fn defaults_are_the_papers_values() {
        let c = PlannerConfig::new(Method::Read, Preset::Small);
        c.validate().unwrap();
        assert_eq!((c.sde.theta0, c.sde.theta1, c.sde.lambda), (0.01, 2.0, 0.5));
        assert_eq!(c.neighbours, 3);
        assert_eq!(c.inference_steps, 10);
        assert_eq!(PlannerConfig::new(Method::ReadO, Preset::Small).inference_steps, 100);
        assert_eq!(
            PlannerConfig::default_inference_steps(Method::ReadO, ReverseSolver::ColdDiffusion),
            10
        );
        let t = TrainConfig::preset(Preset::Paper);
        assert_eq!(
            (t.learning_rate, t.schedule),
            (1e-4, LrSchedule::Step(StepLr { step_size: 5000, gamma: 0.99 }))
        );
        assert_eq!((t.ema_decay, t.selection), (None, Selection::Last));
        assert_eq!((t.steps, t.batch_size), (50_000, 64));
    }

    #[test]
    fn validation_names_the_field() {
        let mut c = PlannerConfig::new(Method::ReadO, Preset::Tiny);
        c.neighbours = 0;
        assert!(c.validate().unwrap_err().to_string().contains("neighbours"));
        let mut c = PlannerConfig::new(Method::ReadO, Preset::Tiny);
        c.sde.lambda = -1.0;
        assert!(c.validate().unwrap_err().to_string().contains("lambda"));
        let mut t = TrainConfig::preset(Preset::Tiny);
        t.batch_size = 0;
        assert!(t.validate().unwrap_err().to_string().contains("train.batch_size"));
        let mut t = TrainConfig::preset(Preset::Tiny);
        t.schedule = LrSchedule::Step(StepLr { step_size: 10, gamma: 1.5 });
        assert!(t.validate().unwrap_err().to_string().contains("gamma"));
        let mut t = TrainConfig::preset(Preset::Tiny);
        t.ema_decay = Some(1.0);
        assert!(t.validate().unwrap_err().to_string().contains("ema_decay"));
        let mut t = TrainConfig::preset(Preset::Tiny);
        t.selection = Selection::BestValidation;
        assert!(t.validate().unwrap_err().to_string().contains("validate_every"));
        let e = NetworkConfigs::fitted(Preset::Tiny, [18, 16], 8).unwrap_err().to_string();
        assert!(e.contains("image_size[0]"), "{e}");
    }

    #[test]
    fn step_lr_decays_every_step_size_steps() {
        let s = StepLr { step_size: 5000, gamma: 0.5 };
        assert_eq!(s.rate(1.0, 0), 1.0);
        assert_eq!(s.rate(1.0, 4999), 1.0);
        assert_eq!(s.rate(1.0, 5000), 0.5);
        assert_eq!(s.rate(2.0, 10_001), 0.5);
    }

    #[test]
    fn warmup_cosine_rises_linearly_then_falls_to_its_floor() {
        let c = WarmupCosine { warmup_steps: 4, final_fraction: 0.1 };
        assert_eq!(c.rate(1.0, 0, 104), 0.25);
        assert_eq!(c.rate(1.0, 3, 104), 1.0);
        assert_eq!(c.rate(1.0, 4, 104), 1.0);
        // Half-way through the decay the cosine is at its mean.
        assert!((c.rate(1.0, 4 + 99 / 2, 104) - 0.5545).abs() < 0.01);
        assert!((c.rate(1.0, 103, 104) - 0.1).abs() < 1e-12);
        assert!((c.rate(2.0, 10_000, 104) - 0.2).abs() < 1e-12, "clamped past the end");
        // Monotone after the warm-up.
        let rates: Vec<f64> = (4..104).map(|s| c.rate(1.0, s, 104)).collect();
        assert!(rates.windows(2).all(|w| w[1] <= w[0]));
    }

    #[test]
    fn old_training_configs_still_parse() {
        // A config.json written before schedules, EMA and validation existed.
        let json = r#"{"vae_steps":600,"steps":1200,"batch_size":8,"learning_rate":0.001,
            "schedule":{"step_size":5000,"gamma":0.99},"seed":0,"checkpoint_every":500}"#;
        let t: TrainConfig = serde_json::from_str(json).unwrap();
        assert_eq!(t.schedule, LrSchedule::paper());
        assert_eq!((t.ema_decay, t.validate_every, t.selection), (None, 0, Selection::Last));
        let cosine = TrainConfig {
            schedule: LrSchedule::WarmupCosine(WarmupCosine {
                warmup_steps: 100,
                final_fraction: 0.05,
            }),
            ema_decay: Some(0.999),
            validate_every: 200,
            selection: Selection::BestValidation,
            ..t
        };
        let back: TrainConfig =
            serde_json::from_str(&serde_json::to_string(&cosine).unwrap()).unwrap();
        assert_eq!(back, cosine);
    }

    #[test]
    fn configs_round_trip_through_json() {
        let c = PlannerConfig::new(Method::ReadL, Preset::Paper);
        let back: PlannerConfig =
            serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        let n = NetworkConfigs::fitted(Preset::Tiny, [16, 16], 8).unwrap();
        let back: NetworkConfigs =
            serde_json::from_str(&serde_json::to_string(&n).unwrap()).unwrap();
        assert_eq!(back, n);
    }
}
