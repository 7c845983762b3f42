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
    }

    #[test]
    fn validation_names_the_field() {
        let mut c = PlannerConfig::new(Method::ReadO, Preset::Tiny);
        c.neighbours = 0;
        assert!(c.validate().unwrap_err().to_string().contains("neighbours"));
        let mut c = PlannerConfig::new(Method::ReadO, Preset::Tiny);
        c.sde.lambda = -1.0;
        assert!(c.validate().unwrap_err().to_string().contains("lambda"));
        let e = NetworkConfigs::fitted(Preset::Tiny, [18, 16], 8).unwrap_err().to_string();
        assert!(e.contains("image_size[0]"), "{e}");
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
