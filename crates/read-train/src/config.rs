//! Training configuration: the schedule, its learning rate and the experiments that
//! depart from Alg. 2, a serde struct with named presets, validated with errors that name
//! the field.

use read_nets::Preset;
use read_planner::TrainingRecord;
pub(crate) use read_planner::{Method, NetworkConfigs, PlannerConfig, ReverseSolver};
use serde::{Deserialize, Serialize};

use crate::error::{PlannerError, Result, invalid};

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

/// Which weights a finished run hands out as its model: `last`, `best` or `best-success`,
/// spelt so in configs, on the command line and in Python.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Selection {
    /// The weights after the last step.
    #[default]
    Last,
    /// The weights at the validation with the lowest mean motion distance from the plans
    /// (at the model's N) to the expert motions of the validation split; needs a
    /// validation set and `validate_every > 0`. (Files before this spelling say
    /// `best-validation`.)
    #[serde(rename = "best", alias = "best-validation")]
    BestValidation,
    /// The weights at the validation whose plans succeeded most often when executed on the
    /// validation split (a [`read_planner::ValidationJudge`], e.g. read-sim through `read-cli
    /// train --validation-success`); needs `validate_every > 0`.
    BestSuccess,
}

impl Selection {
    /// Every choice.
    pub const ALL: [Selection; 3] =
        [Selection::Last, Selection::BestValidation, Selection::BestSuccess];

    /// The name in configs, on the command line and in Python.
    pub fn name(self) -> &'static str {
        match self {
            Selection::Last => "last",
            Selection::BestValidation => "best",
            Selection::BestSuccess => "best-success",
        }
    }

    /// What the choice keeps, in a few words (command-line help).
    pub fn summary(self) -> &'static str {
        match self {
            Selection::Last => "The last step's weights",
            Selection::BestValidation => {
                "The validation with the lowest mean plan distance to the experts (needs --validation)"
            }
            Selection::BestSuccess => {
                "The validation whose plans succeeded most often in read-sim (needs --validation-success)"
            }
        }
    }
}

impl std::fmt::Display for Selection {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Selection {
    type Err = PlannerError;
    fn from_str(s: &str) -> Result<Self> {
        Selection::ALL.into_iter().find(|c| c.name() == s).ok_or_else(|| {
            let names: Vec<&str> = Selection::ALL.iter().map(|c| c.name()).collect();
            invalid("select", format!("unknown choice `{s}` ({})", names.join(", ")))
        })
    }
}

/// Moves the experiments of a training config written before they had their own object
/// (`clean_start_fraction` and the others at the top) into `experimental`.
pub(crate) fn nest_experiments(train: &mut serde_json::Value) {
    let Some(object) = train.as_object_mut() else { return };
    let mut moved = serde_json::Map::new();
    for key in Experimental::keys() {
        if let Some(value) = object.remove(&key) {
            moved.insert(key, value);
        }
    }
    if !moved.is_empty() && !object.contains_key("experimental") {
        object.insert("experimental".into(), serde_json::Value::Object(moved));
    }
}

/// `value` with every object's keys in order (whatever serde_json's `preserve_order`).
fn sorted(value: serde_json::Value) -> serde_json::Value {
    match value {
        serde_json::Value::Object(map) => {
            let mut fields: Vec<(String, serde_json::Value)> = map.into_iter().collect();
            fields.sort_by(|a, b| a.0.cmp(&b.0));
            serde_json::Value::Object(fields.into_iter().map(|(k, v)| (k, sorted(v))).collect())
        }
        other => other,
    }
}

/// The experiments a training run may add to Alg. 2, each measured in docs/results and each
/// off (the paper's training) by default. One struct, so that the command line
/// (`read-cli train --experimental KEY=VALUE`) and Python (`experimental={...}`) reach every
/// field by its name without a flag or keyword of its own.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Experimental {
    /// Fraction of training samples drawn as the first inference call sees them: at t = 1
    /// with the retrieved motion itself as input, instead of Alg. 2's noisy interpolation
    /// (at t = 1 Alg. 2's input still holds 37 % of the clean latent plus noise, while
    /// Alg. 1's first call gets the clean retrieved motion). 0 is the paper's algorithm.
    pub clean_start_fraction: f64,
    /// Largest random shift of a training image's content, in pixels (uniform in
    /// `[-n, n]` on each axis, border replicated), with the sample's motions shifted alike
    /// in the image plane ([`crate::augment`]); 0 (the paper's setting) trains on the
    /// images as they are. Planning never shifts.
    pub augment_shift: u32,
    /// Weight of a retrieval objective on the reverse network's image encoder (READ,
    /// READ-O), added to the pose loss: InfoNCE on the trajectory-aligned retrieval score,
    /// each training image scoring lowest on the candidate demonstration whose motion is
    /// nearest its own ([`crate::retrieval_loss`]). 0 is the paper's: the encoder learns
    /// from the reverse objective alone, and retrieval reads whatever features that gives.
    /// The training losses a run records include the weighted term; the evaluation and
    /// validation losses are the reverse objective's alone, comparable across weights.
    pub retrieval_loss_weight: f64,
    /// The retrieval objective's temperature, on scores divided by their mean over each
    /// image's candidates (so it does not depend on the features' scale).
    pub retrieval_temperature: f64,
    /// Weight of the depth term in the motion VAE's loss (READ, READ-L), in place of the
    /// authors' 1 ([`read_nets::MotionVaeConfig::depth_weight`]); recorded in the model's
    /// VAE config. `None` keeps 1.
    pub vae_depth_weight: Option<f64>,
}

impl Default for Experimental {
    /// The paper's training: no clean starts, no shifts, no retrieval objective, the
    /// authors' VAE depth weight.
    fn default() -> Self {
        Experimental {
            clean_start_fraction: 0.0,
            augment_shift: 0,
            retrieval_loss_weight: 0.0,
            retrieval_temperature: DEFAULT_RETRIEVAL_TEMPERATURE,
            vae_depth_weight: None,
        }
    }
}

impl Experimental {
    /// The field names, sorted.
    pub fn keys() -> Vec<String> {
        let mut keys: Vec<String> = match serde_json::to_value(Experimental::default()) {
            Ok(serde_json::Value::Object(map)) => map.keys().cloned().collect(),
            _ => Vec::new(),
        };
        keys.sort_unstable();
        keys
    }

    /// These settings with `key` set to `value` (JSON: a number, `null`), refusing an
    /// unknown key or a value of the wrong type by name.
    pub fn with(self, key: &str, value: serde_json::Value) -> Result<Self> {
        let field = format!("experimental.{key}");
        let mut map = match serde_json::to_value(self) {
            Ok(serde_json::Value::Object(map)) => map,
            _ => return Err(invalid(field, "the settings are not an object")),
        };
        if !map.contains_key(key) {
            let known = Experimental::keys().join(", ");
            return Err(invalid(field, format!("no such experiment (the keys: {known})")));
        }
        map.insert(key.to_string(), value.clone());
        serde_json::from_value(serde_json::Value::Object(map))
            .map_err(|e| invalid(field, format!("{value}: {e}")))
    }

    /// These settings with each `KEY=VALUE` of `pairs` applied in turn (`VALUE` read as JSON).
    pub fn with_pairs<S: AsRef<str>>(self, pairs: &[S]) -> Result<Self> {
        pairs.iter().try_fold(self, |settings, pair| {
            let pair = pair.as_ref();
            let (key, value) = pair
                .split_once('=')
                .ok_or_else(|| invalid("experimental", format!("`{pair}` is not KEY=VALUE")))?;
            let value = serde_json::from_str(value.trim()).map_err(|_| {
                invalid(format!("experimental.{key}"), format!("`{value}` is not a number"))
            })?;
            settings.with(key.trim(), value)
        })
    }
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
    /// The departures from Alg. 2 that the project measured and keeps as options
    /// ([`Experimental`]); the default is the paper's training.
    #[serde(default)]
    pub experimental: Experimental,
    /// Weight of the KL term in the motion VAE's loss (READ, READ-L), in place of the
    /// preset's ([`read_nets::MotionVaeConfig::kl_weight`], the authors' 0.01); the model records
    /// the weight it was trained with in its VAE config. `None` keeps the preset's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vae_kl_weight: Option<f64>,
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

/// See [`Experimental::retrieval_temperature`].
pub const DEFAULT_RETRIEVAL_TEMPERATURE: f64 = 0.1;

impl TrainConfig {
    /// The model directory's record of this schedule (the planner keeps it as data),
    /// written with its keys in order so that it does not depend on serde_json's features.
    pub fn record(&self) -> Result<TrainingRecord> {
        let value = serde_json::to_value(self).map_err(|e| invalid("train", e.to_string()))?;
        Ok(TrainingRecord(sorted(value)))
    }

    /// The schedule a model's record holds (strictly: every field known, none retired).
    pub fn from_record(record: &TrainingRecord) -> Result<Self> {
        let mut value = record.0.clone();
        nest_experiments(&mut value);
        serde_json::from_value(value).map_err(|e| invalid("train", e.to_string()))
    }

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
            experimental: Experimental::default(),
            vae_kl_weight: None,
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
        if !(self.experimental.clean_start_fraction.is_finite()
            && (0.0..=1.0).contains(&self.experimental.clean_start_fraction))
        {
            return Err(invalid(
                "train.experimental.clean_start_fraction",
                format!("must be in [0, 1], got {}", self.experimental.clean_start_fraction),
            ));
        }
        if !(self.experimental.retrieval_loss_weight.is_finite()
            && self.experimental.retrieval_loss_weight >= 0.0)
        {
            return Err(invalid(
                "train.experimental.retrieval_loss_weight",
                format!(
                    "must be finite and non-negative, got {}",
                    self.experimental.retrieval_loss_weight
                ),
            ));
        }
        if !(self.experimental.retrieval_temperature.is_finite()
            && self.experimental.retrieval_temperature > 0.0)
        {
            return Err(invalid(
                "train.experimental.retrieval_temperature",
                format!(
                    "must be finite and positive, got {}",
                    self.experimental.retrieval_temperature
                ),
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
        if let Some(w) = self.experimental.vae_depth_weight
            && !(w.is_finite() && w > 0.0)
        {
            return Err(invalid(
                "train.experimental.vae_depth_weight",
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
        if self.shards > 1 && self.experimental.retrieval_loss_weight > 0.0 {
            return Err(invalid(
                "train.shards",
                "the retrieval objective's negatives are the whole batch, so its steps cannot \
                 be sharded",
            ));
        }
        if self.experimental.augment_shift > MAX_AUGMENT_SHIFT {
            return Err(invalid(
                "train.experimental.augment_shift",
                format!(
                    "{} pixels is more than {MAX_AUGMENT_SHIFT}",
                    self.experimental.augment_shift
                ),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_values() {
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
    fn a_record_round_trips_and_is_written_in_key_order() {
        let t = TrainConfig { ema_decay: Some(0.9), ..TrainConfig::preset(Preset::Tiny) };
        let record = t.record().unwrap();
        assert_eq!(TrainConfig::from_record(&record).unwrap(), t);
        let json = serde_json::to_string(&record).unwrap();
        let keys: Vec<&str> = record.0.as_object().unwrap().keys().map(String::as_str).collect();
        let mut sorted = keys.clone();
        sorted.sort_unstable();
        assert_eq!(keys, sorted, "{json}");
        let bad = read_planner::TrainingRecord(serde_json::json!({ "steps": "many" }));
        let e = TrainConfig::from_record(&bad).unwrap_err().to_string();
        assert!(e.contains("train"), "{e}");
    }

    #[test]
    fn selections_are_spelt_alike_in_serde_and_from_str() {
        for choice in Selection::ALL {
            let json = serde_json::to_string(&choice).unwrap();
            assert_eq!(json, format!("\"{}\"", choice.name()));
            assert_eq!(choice.name().parse::<Selection>().unwrap(), choice);
        }
        let old: Selection = serde_json::from_str("\"best-validation\"").unwrap();
        assert_eq!(old, Selection::BestValidation, "files written before read the same");
        assert!("best-validation".parse::<Selection>().is_err(), "one spelling for users");
    }

    #[test]
    fn records_written_before_the_experiments_had_their_own_object_still_read() {
        let flat = serde_json::json!({
            "vae_steps": 4, "steps": 4, "batch_size": 3, "learning_rate": 0.001,
            "schedule": { "step_size": 5000, "gamma": 0.99 }, "seed": 0, "checkpoint_every": 10,
            "clean_start_fraction": 0.25, "augment_shift": 2, "retrieval_loss_weight": 0.0,
            "retrieval_temperature": 0.1,
        });
        let t = TrainConfig::from_record(&TrainingRecord(flat)).unwrap();
        assert_eq!((t.experimental.clean_start_fraction, t.experimental.augment_shift), (0.25, 2));
        assert_eq!(t.experimental.vae_depth_weight, None);
    }
}
