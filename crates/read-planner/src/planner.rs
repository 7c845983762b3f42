//! The `Planner` trait and the diffusion planner behind READ, READ-O and READ-L.

use std::time::{Duration, Instant};

use candle_core::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use read_dataset::EpisodeView;
use read_motion::{Motion, POSE_DIM};
use read_sde::IrSde;

use crate::baselines;
use crate::config::{Method, PlannerConfig, ReverseSolver};
use crate::data::IMAGE_CHANNELS;
use crate::database::{RetrievalDatabase, Retrieved};
use crate::error::{PlannerError, Result, invalid};
use crate::features::ImageFeatures;
use crate::model::{Model, Weights};
use crate::refine::{self, Codec, FirstInput, LatentReverse, PlanningVae, TaskSpaceReverse};

/// What a planner sees: one channels-last RGB-D network image `[H, W, 4]` (RGB and depth
/// in [0, 1], as `read_dataset::EpisodeView::network_input` makes them).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    image: Vec<f32>,
    size: [usize; 2],
}

impl Observation {
    /// An observation from a flat `[H, W, 4]` image; every value must be finite.
    pub fn new(image: Vec<f32>, size: [usize; 2]) -> Result<Self> {
        let expected = size[0] * size[1] * IMAGE_CHANNELS;
        if image.len() != expected || expected == 0 {
            return Err(PlannerError::InvalidInput {
                name: "image",
                reason: format!(
                    "{} values for a {}x{}x{IMAGE_CHANNELS} image",
                    image.len(),
                    size[0],
                    size[1]
                ),
            });
        }
        if let Some(i) = image.iter().position(|x| !x.is_finite()) {
            return Err(PlannerError::InvalidInput {
                name: "image",
                reason: format!("non-finite value at flat index {i}"),
            });
        }
        Ok(Observation { image, size })
    }

    /// The network image of a dataset episode (`EpisodeView::network_image`).
    pub fn from_episode(episode: &EpisodeView<'_>) -> Result<Self> {
        let (h, w) = episode.depth.dim();
        Observation::new(episode.network_image(), [h, w])
    }

    /// The image, `[H, W, 4]` flat.
    pub fn image(&self) -> &[f32] {
        &self.image
    }

    /// `[H, W]`.
    pub fn size(&self) -> [usize; 2] {
        self.size
    }

    /// A seed derived from the image bytes, so a plan depends on the observation alone and
    /// not on the order plans were asked for.
    pub(crate) fn noise_seed(&self, base: u64) -> u64 {
        let mut hasher = crc32fast::Hasher::new();
        for x in &self.image {
            hasher.update(&x.to_le_bytes());
        }
        base ^ (u64::from(hasher.finalize()) << 16)
    }
}

/// How long the parts of a plan took.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PlanTiming {
    /// Image encoding (once per plan).
    pub encode: Duration,
    /// Retrieval (shortlist and re-rank).
    pub retrieval: Duration,
    /// The N refinement steps.
    pub refinement: Duration,
    /// Network calls the plan made after encoding the image: N for READ, READ-O and
    /// READ-L, the sampler's count for a baseline (the adaptive solver's for VPSDE), 0 for
    /// a plan without a network.
    pub network_calls: usize,
}

impl PlanTiming {
    /// The whole plan.
    pub fn total(&self) -> Duration {
        self.encode + self.retrieval + self.refinement
    }
}

/// A planner's answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The refined motion (the network's output: grip clamped to [0, 1], poses otherwise
    /// unchecked; validate before executing).
    pub motion: Motion,
    /// The motion refinement started from, and where it came from.
    pub retrieved: Retrieved,
    /// Timing (for a batch, the batch's time shared equally among its plans).
    pub timing: PlanTiming,
}

/// Maps observations to motions.
pub trait Planner {
    /// Plans one motion.
    fn plan(&self, observation: &Observation) -> Result<Plan> {
        let mut plans = self.plan_batch(std::slice::from_ref(observation))?;
        plans.pop().ok_or_else(|| PlannerError::InvalidData("an empty batch of plans".into()))
    }

    /// Plans one motion per observation, batching the network calls.
    fn plan_batch(&self, observations: &[Observation]) -> Result<Vec<Plan>>;
}

/// Where the starting motion of a plan comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RetrievalMode {
    /// Image retrieval with the trained encoder (the method itself).
    Image,
    /// Motion-space neighbours of a given ground-truth motion: rank 1 is the "Cheat" upper
    /// bound, ranks 1, 3, 10 the i-th NN rows of Table 2a.
    NearestToTruth {
        /// 1-based rank.
        rank: usize,
    },
}

/// READ, READ-O, READ-L or a baseline (by the model's method) over a retrieval database.
///
/// - READ (Alg. 1): `M^0 = Reverse(I, MR, 1)`; then for each later grid time t:
///   `M(t) = Forward(M^0, MR, t)` in the VAE latent with fresh noise, `M^0 = Reverse(I, M(t), t)`.
/// - READ-O: Euler-Maruyama on the reverse task-space SDE with the score implied by the
///   predicted clean motion, or the same loop as READ with the task-space forward
///   ([`ReverseSolver`]).
/// - READ-L: Euler-Maruyama in latent space from `Enc(MR)`, output `Dec(z^0)`.
/// - a baseline: its own sampler ([`crate::baselines`]); R2-Diff starts from MR, the
///   others retrieve only to report the nearest demonstration beside the plan.
///
/// Image features are computed once per plan and shared by retrieval and all N steps;
/// `N = 0` returns the retrieved motion unchanged.
#[derive(Debug)]
pub struct DiffusionPlanner {
    model: Model,
    database: RetrievalDatabase,
    sde: IrSde,
    device: Device,
}

impl DiffusionPlanner {
    /// A planner from a trained model and a database built with that model's encoder.
    pub fn new(model: Model, database: RetrievalDatabase) -> Result<Self> {
        model.config.validate()?;
        if database.horizon() != model.networks.horizon() {
            return Err(PlannerError::InvalidInput {
                name: "database",
                reason: format!(
                    "{}-pose motions, the model plans {}",
                    database.horizon(),
                    model.networks.horizon()
                ),
            });
        }
        // Plans never train: the networks read their weights as constants.
        let model = Model { weights: model.weights.frozen(&model.networks)?, ..model };
        Ok(DiffusionPlanner { sde: model.config.irsde()?, model, database, device: Device::Cpu })
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// The database.
    pub fn database(&self) -> &RetrievalDatabase {
        &self.database
    }

    /// Swaps the retrieval database (a different task's demonstrations switch the task,
    /// the paper's section 4.3).
    pub fn set_database(&mut self, database: RetrievalDatabase) -> Result<()> {
        if database.horizon() != self.model.networks.horizon() {
            return Err(PlannerError::InvalidInput {
                name: "database",
                reason: format!(
                    "{}-pose motions, the model plans {}",
                    database.horizon(),
                    self.model.networks.horizon()
                ),
            });
        }
        self.database = database;
        Ok(())
    }

    /// Sets the seed of the inference noise ([`crate::PlannerConfig::seed`]): plans of the
    /// same observation with different seeds are different draws of the diffusion.
    pub fn set_noise_seed(&mut self, seed: u64) {
        self.model.config.seed = seed;
    }

    /// Applies `change` to a copy of the planner's configuration and keeps it if it
    /// validates; on an error the planner is unchanged.
    fn reconfigure(&mut self, change: impl FnOnce(&mut PlannerConfig) -> Result<()>) -> Result<()> {
        let mut config = self.model.config.clone();
        change(&mut config)?;
        config.validate()?;
        self.model.config = config;
        Ok(())
    }

    /// Sets N, the reverse-network calls per plan (0: retrieval alone).
    pub fn set_inference_steps(&mut self, steps: usize) -> Result<()> {
        self.reconfigure(|c| {
            c.inference_steps = steps;
            Ok(())
        })
    }

    /// Begins the reverse process at time `start` instead of 1
    /// ([`TimeGrid::starting_at`](read_sde::TimeGrid::starting_at)): the first call reads
    /// the retrieved motion as the forward process at `start`, so the plan keeps more of
    /// it. Not the paper's Alg. 1 (`start` = 1, the default); an error for the baselines,
    /// whose samplers have their own schedules.
    pub fn set_start_time(&mut self, start: f64) -> Result<()> {
        self.reconfigure(|c| {
            c.time_grid = (c.time_grid.starting_at(start))
                .map_err(|e| invalid("time_grid", format!("start time {start}: {e}")))?;
            Ok(())
        })
    }

    /// READ only: whether the first reverse call reads the VAE's decoding of the retrieved
    /// motion instead of the motion itself ([`crate::PlannerConfig::decoded_start`]).
    pub fn set_decoded_start(&mut self, decoded: bool) -> Result<()> {
        self.reconfigure(|c| {
            c.decoded_start = decoded;
            Ok(())
        })
    }

    /// Sets READ-O's reverse solver. READ always runs the cold-diffusion loop of Alg. 1 and
    /// READ-L Euler-Maruyama in its latent, so for them this is an error rather than a
    /// setting that would be silently ignored.
    pub fn set_solver(&mut self, solver: ReverseSolver) -> Result<()> {
        let method = self.model.config.method;
        if method != Method::ReadO {
            return Err(PlannerError::InvalidConfig {
                field: "solver".into(),
                reason: format!(
                    "{method} has no choice of reverse solver (only read-o does: {method} always \
                     uses {})",
                    match method {
                        Method::Read => "the cold-diffusion loop",
                        Method::ReadL => "Euler-Maruyama in latent space",
                        _ => "its own sampler (see read_planner::baselines)",
                    }
                ),
            });
        }
        self.model.config.solver = solver;
        Ok(())
    }

    fn images(&self, observations: &[Observation]) -> Result<Tensor> {
        let size = self.model.networks.image_size();
        let mut data = Vec::with_capacity(observations.len() * size[0] * size[1] * IMAGE_CHANNELS);
        for o in observations {
            if o.size != size {
                return Err(PlannerError::InvalidInput {
                    name: "image",
                    reason: format!(
                        "{}x{}, the model takes {}x{}",
                        o.size[0], o.size[1], size[0], size[1]
                    ),
                });
            }
            data.extend_from_slice(&o.image);
        }
        Ok(Tensor::from_vec(
            data,
            (observations.len(), size[0], size[1], IMAGE_CHANNELS),
            &self.device,
        )?)
    }

    /// Plans for each observation, starting from the motion `mode` selects; with
    /// [`RetrievalMode::NearestToTruth`], `truths` holds one ground-truth motion per observation.
    pub fn plan_with(
        &self,
        observations: &[Observation],
        mode: RetrievalMode,
        truths: &[Motion],
    ) -> Result<Vec<Plan>> {
        if observations.is_empty() {
            return Ok(Vec::new());
        }
        let b = observations.len();
        let started = Instant::now();
        let features = ImageFeatures::encode(&self.model.weights, &self.images(observations)?)?;
        let encode = started.elapsed();

        let started = Instant::now();
        let retrieved = match mode {
            RetrievalMode::Image => (0..b)
                .map(|i| self.retrieve(&features.narrow(i, 1)?))
                .collect::<Result<Vec<_>>>()?,
            RetrievalMode::NearestToTruth { rank } => {
                if truths.len() != b {
                    return Err(PlannerError::InvalidInput {
                        name: "truths",
                        reason: format!(
                            "{} ground-truth motions for {b} observations",
                            truths.len()
                        ),
                    });
                }
                truths
                    .iter()
                    .map(|t| self.database.nearest_in_motion_space(t, rank))
                    .collect::<Result<Vec<_>>>()?
            }
        };
        let retrieval = started.elapsed();

        let started = Instant::now();
        let seeds: Vec<u64> =
            observations.iter().map(|o| o.noise_seed(self.model.config.seed)).collect();
        let (refined, calls) = self.refine(&features, &retrieved, &seeds)?;
        let refinement = started.elapsed();
        Ok(assemble(refined, retrieved, calls, [encode, retrieval, refinement]))
    }

    /// `samples` plans of one observation, each a different draw of the diffusion's noise:
    /// draw `k` is the plan this planner makes with the noise seed `seed + k` (`seed`:
    /// [`crate::PlannerConfig::seed`], [`DiffusionPlanner::set_noise_seed`]), up to the
    /// rounding of a batched call. The image is encoded and retrieved once and the draws
    /// are refined as one batch. A plan without noise (retrieval alone, the Deterministic
    /// and VINN baselines) gives `samples` equal plans.
    pub fn plan_samples(&self, observation: &Observation, samples: usize) -> Result<Vec<Plan>> {
        if samples == 0 {
            return Ok(Vec::new());
        }
        let started = Instant::now();
        let features = ImageFeatures::encode(
            &self.model.weights,
            &self.images(std::slice::from_ref(observation))?,
        )?;
        let encode = started.elapsed();

        let started = Instant::now();
        let retrieved = self.retrieve(&features)?;
        let retrieval = started.elapsed();

        let started = Instant::now();
        let seed = self.model.config.seed;
        let seeds: Vec<u64> =
            (0..samples as u64).map(|k| observation.noise_seed(seed.wrapping_add(k))).collect();
        let retrieved = vec![retrieved; samples];
        let (refined, calls) = self.refine(&features.repeat(samples)?, &retrieved, &seeds)?;
        let refinement = started.elapsed();
        Ok(assemble(refined, retrieved, calls, [encode, retrieval, refinement]))
    }

    /// Image retrieval for one image's features: VINN's nearest embedding, the
    /// trajectory-aligned retrieval for every other method.
    pub fn retrieve(&self, features: &ImageFeatures) -> Result<Retrieved> {
        if self.model.config.method != Method::Vinn {
            return self.database.retrieve(features);
        }
        let embedding = features.global_embedding()?.flatten_all()?.to_vec1::<f32>()?;
        let (index, score) = *self
            .database
            .nearest_embeddings(&embedding, 1)?
            .first()
            .ok_or_else(|| PlannerError::InvalidData("retrieval found nothing".into()))?;
        Ok(Retrieved { index, motion: self.database.motion(index)?, score })
    }

    /// VINN's plans: for each image, the softmin-weighted mean of its k nearest
    /// demonstrations' motions by embedding distance.
    fn vinn_regression(&self, features: &ImageFeatures) -> Result<Vec<Motion>> {
        let settings = &self.model.config.baselines.vinn;
        let s = self.model.networks.horizon();
        let embeddings = features.global_embedding()?.to_vec2::<f32>()?;
        embeddings
            .iter()
            .map(|e| {
                let found = self.database.nearest_embeddings(e, settings.neighbours)?;
                let distances: Vec<f32> = found.iter().map(|n| n.1).collect();
                let motions = found
                    .iter()
                    .map(|n| self.database.motion(n.0).map(|m| m.to_flat()))
                    .collect::<Result<Vec<_>>>()?;
                let refs: Vec<&[f32]> = motions.iter().map(Vec::as_slice).collect();
                let mean =
                    baselines::locally_weighted_mean(&distances, &refs, settings.temperature)?;
                Ok(Motion::from_flat_unchecked(&mean, s)?)
            })
            .collect()
    }

    /// Refines the retrieved motions (or, for a baseline, plans): `[B]` motions out, with
    /// each one's number of network calls.
    fn refine(
        &self,
        features: &ImageFeatures,
        retrieved: &[Retrieved],
        seeds: &[u64],
    ) -> Result<(Vec<Motion>, Vec<usize>)> {
        let s = self.model.networks.horizon();
        let b = retrieved.len();
        let flat: Vec<f32> = retrieved.iter().flat_map(|r| r.motion.to_flat()).collect();
        let mr = Tensor::from_vec(flat, (b, s, POSE_DIM), &self.device)?;
        let mut rngs: Vec<ChaCha8Rng> =
            seeds.iter().map(|&s| ChaCha8Rng::seed_from_u64(s)).collect();
        if let Weights::Baseline { method, .. } = &self.model.weights {
            let query = if *method == Method::Deterministic {
                let mean = baselines::mean_of(self.database.motions_flat(), s * POSE_DIM)?;
                Some(Tensor::from_vec(mean, (s, POSE_DIM), &self.device)?)
            } else {
                None
            };
            let denoiser = self.task_space_reverse(features)?;
            let (out, calls) =
                baselines::plan(&self.model.config, &denoiser, &mr, query.as_ref(), &mut rngs)?;
            return Ok((to_motions(&out, s)?, calls));
        }
        if let Weights::Vinn { .. } = &self.model.weights {
            return Ok((self.vinn_regression(features)?, vec![0; b]));
        }
        if let Weights::Energy { energy } = &self.model.weights {
            let ImageFeatures::Map(map) = features else {
                return Err(PlannerError::InvalidData("dmo-ebm needs a feature map".into()));
            };
            let steps = self.model.config.inference_steps;
            let settings = &self.model.config.baselines.ebm;
            let (out, _, calls) =
                baselines::descend(&energy.network, map, &mr, steps, settings, &mut rngs)?;
            return Ok((to_motions(&out, s)?, vec![calls; b]));
        }
        if let Weights::Guided { reverse } = &self.model.weights {
            let ImageFeatures::Map(features) = features else {
                return Err(PlannerError::InvalidData("vpsde-cg needs a feature map".into()));
            };
            let predictor = baselines::GuidedPredictor {
                network: &reverse.network,
                features,
                retrieved: &mr,
                weight: self.model.config.baselines.guidance_weight,
            };
            let (out, calls) = baselines::plan_guided(&self.model.config, &predictor, &mut rngs)?;
            return Ok((to_motions(&out, s)?, calls));
        }
        let steps = self.model.config.inference_steps;
        if steps == 0 {
            return Ok((retrieved.iter().map(|r| r.motion.clone()).collect(), vec![0; b]));
        }
        let times = self.model.config.time_grid.times(steps)?;
        let weights = &self.model.weights;
        let out = match (weights, self.model.config.solver) {
            (Weights::Read { .. }, _) | (Weights::ReadO { .. }, ReverseSolver::ColdDiffusion) => {
                // READ re-noises in the VAE latent, READ-O (w/ CD) in task space.
                let planning_vae = match weights.vae() {
                    Some(vae) if self.model.config.method == Method::Read => {
                        Some(PlanningVae::new(vae)?)
                    }
                    _ => None,
                };
                let codec = planning_vae.as_ref().map(|vae| vae as &dyn Codec);
                let denoiser = self.task_space_reverse(features)?;
                let first = if self.model.config.decoded_start {
                    FirstInput::Decoded
                } else {
                    FirstInput::Retrieved
                };
                refine::cold_diffusion(&denoiser, codec, &self.sde, &mr, &times, first, &mut rngs)?
            }
            (Weights::ReadO { .. }, ReverseSolver::EulerMaruyama) => {
                let denoiser = self.task_space_reverse(features)?;
                refine::euler_maruyama(&denoiser, &self.sde, &mr, &mr, &times, &mut rngs)?
            }
            (Weights::ReadL { .. }, _) => {
                let (Some(vae), Some(network)) = (weights.vae(), weights.latent()) else {
                    return Err(PlannerError::InvalidData(
                        "READ-L needs its VAE and latent network".into(),
                    ));
                };
                let ImageFeatures::Tokens { tokens, .. } = features else {
                    return Err(PlannerError::InvalidData("READ-L needs image tokens".into()));
                };
                let denoiser = LatentReverse { network, tokens };
                refine::latent_euler_maruyama(&denoiser, vae, &self.sde, &mr, &times, &mut rngs)?
            }
            (
                Weights::Baseline { .. }
                | Weights::Guided { .. }
                | Weights::Vinn { .. }
                | Weights::Energy { .. },
                _,
            ) => {
                return Err(PlannerError::InvalidData("a baseline reached READ's loop".into()));
            }
        };
        Ok((to_motions(&out, s)?, vec![steps; b]))
    }

    /// The task-space reverse network with this batch's feature map.
    fn task_space_reverse<'a>(
        &'a self,
        features: &'a ImageFeatures,
    ) -> Result<TaskSpaceReverse<'a>> {
        let network = self
            .model
            .weights
            .reverse()
            .ok_or_else(|| PlannerError::InvalidData("no task-space reverse network".into()))?;
        let ImageFeatures::Map(features) = features else {
            return Err(PlannerError::InvalidData("task-space reverse needs a feature map".into()));
        };
        Ok(TaskSpaceReverse { network, features })
    }
}

impl Planner for DiffusionPlanner {
    fn plan_batch(&self, observations: &[Observation]) -> Result<Vec<Plan>> {
        self.plan_with(observations, RetrievalMode::Image, &[])
    }
}

/// The plans of a batch, its encoding, retrieval and refinement times shared equally
/// among them.
fn assemble(
    refined: Vec<Motion>,
    retrieved: Vec<Retrieved>,
    calls: Vec<usize>,
    [encode, retrieval, refinement]: [Duration; 3],
) -> Vec<Plan> {
    let share = |d: Duration| d / u32::try_from(refined.len().max(1)).unwrap_or(u32::MAX);
    let timing = PlanTiming {
        encode: share(encode),
        retrieval: share(retrieval),
        refinement: share(refinement),
        network_calls: 0,
    };
    refined
        .into_iter()
        .zip(retrieved)
        .zip(calls)
        .map(|((motion, retrieved), network_calls)| Plan {
            motion,
            retrieved,
            timing: PlanTiming { network_calls, ..timing },
        })
        .collect()
}

/// `[B, S, 10]` -> motions, grip clamped to [0, 1].
pub fn to_motions(motions: &Tensor, horizon: usize) -> Result<Vec<Motion>> {
    let b = motions.dim(0)?;
    let mut flat = motions.flatten_all()?.to_vec1::<f32>()?;
    for pose in flat.chunks_exact_mut(POSE_DIM) {
        pose[POSE_DIM - 1] = pose[POSE_DIM - 1].clamp(0.0, 1.0);
    }
    if let Some(i) = flat.iter().position(|x| !x.is_finite()) {
        return Err(PlannerError::InvalidData(format!(
            "the refined motion {} has a non-finite value",
            i / (horizon * POSE_DIM)
        )));
    }
    (0..b)
        .map(|i| {
            Ok(Motion::from_flat_unchecked(
                &flat[i * horizon * POSE_DIM..(i + 1) * horizon * POSE_DIM],
                horizon,
            )?)
        })
        .collect()
}

/// Judges a candidate model by executing its plans on held-out episodes (for example in
/// read-sim, by read-eval): the success rate in `[0, 1]`. Training uses it to choose a
/// model by success.
pub trait ValidationJudge {
    /// The success rate of `planner`'s plans on the judge's episodes.
    fn success_rate(&mut self, planner: &DiffusionPlanner) -> Result<f64>;
}
