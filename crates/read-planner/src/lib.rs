//! # read-planner: READ, its variants and the paper's baselines behind one `Planner` trait
//!
//! READ (Retrieval-Enhanced Asymmetric Diffusion, CVPR 2024) plans a robot motion from one
//! RGB-D image in two moves. First it *retrieves* the demonstration whose scene looks most
//! like the current one, comparing the trained image encoder's features along each
//! demonstration's own gripper path. Then it *refines* that motion with a diffusion model
//! whose forward process does not end in Gaussian noise but at the retrieved motion: an
//! IR-SDE carries a clean motion towards the retrieved one, and a reverse network learns to
//! walk back, conditioned on the image. The asymmetry is the point: the forward process runs
//! in the latent space of a motion VAE, where interpolating between two motions gives a
//! plausible motion, while the reverse network works in task space, where every pose can
//! look up the image features under it (spatially aligned temporal encoding).
//!
//! This crate is where the networks (`read-nets`), the SDE (`read-sde`), retrieval
//! (`read-retrieval`), the data (`read-dataset`) and the motion types (`read-motion`) meet:
//!
//! - [`PlannerConfig`], [`TrainConfig`], [`Method`] (`read`, `read-o`, `read-l`, and the
//!   baselines `r2-diff`, `deterministic`, `ddpm`, `vpsde`, `vpsde-cg`, `vinn`, `dmo-ebm`) and
//!   [`ReverseSolver`]: serde configs with the paper's defaults, validated field by field;
//!   [`TrainOptions`]: a run's options as a user gives them (`read-cli train`'s flags,
//!   `read_rs.train`'s keywords), resolved over a preset or a [`Recipe`] and refused where
//!   a method would ignore them.
//! - [`baselines`]: the seven baselines of the paper's Table 1 on READ's own networks (so
//!   a row measures the method, not the network): Deterministic regression, DDPM (1000
//!   ancestral steps from noise), VPSDE (probability-flow ODE by adaptive RKF45), R2-Diff
//!   (SDEdit from the retrieved motion with a fitted noise level), VPSDE+CG (the retrieved
//!   motion as a condition, classifier-free guidance), VINN (a BYOL image embedding and
//!   locally weighted regression over the 5 nearest demonstrations) and DMO-EBM (a
//!   contrastive energy model that the retrieved motion descends).
//! - [`marginal`], [`read_forward`], [`latent_forward`]: the forward processes as batched
//!   candle ops whose coefficients come from [`read_sde::IrSde`].
//! - [`Trainer`]: motion-VAE pretraining, then Alg. 2 (READ, READ-O) or the latent objective
//!   (READ-L), with a hand-written [`Adam`] whose moments go into atomic checkpoints, and
//!   per-step randomness derived from `(seed, step)`, so a resumed run ends with exactly the
//!   weights of an uninterrupted one.
//! - Training tools beyond the paper, each an option that defaults to the paper's
//!   setting: warm-up + cosine learning-rate schedules ([`LrSchedule`]), an exponential
//!   moving average of the denoiser's weights ([`TrainConfig::ema_decay`]), validation on a
//!   held-out split with the choice of the best validation's weights ([`validation`],
//!   [`Selection`]), clean starts ([`TrainConfig::clean_start_fraction`]: training samples
//!   drawn as Alg. 1's first call sees them), random image shifts with the motions shifted
//!   alike ([`augment`], [`TrainConfig::augment_shift`]), READ-L reusing READ's motion VAE
//!   ([`Trainer::adopt_vae`]), and the named schedules the benchmark trains with ([`Recipe`]).
//! - [`RetrievalDatabase`]: trajectory-aligned features and global embeddings of every
//!   demonstration; image retrieval (exact or HNSW shortlist, then re-rank), and the
//!   motion-space "Cheat" and i-th-NN retrievals of the paper's ablations.
//! - [`Planner`] and [`DiffusionPlanner`]: Alg. 1 for READ, Euler-Maruyama (or the
//!   cold-diffusion loop) in task space for READ-O, Euler-Maruyama in latent space for
//!   READ-L, and each baseline's sampler. Image features are computed once per plan and
//!   reused by retrieval and all N steps; N = 0 is retrieval alone (for READ's family).
//!   [`DiffusionPlanner::plan_samples`] draws several plans of one scene from the
//!   diffusion's noise in one batch (draw k is the plan of noise seed `seed + k`).
//! - [`ReferencePlanner`]: the rows a learned method must beat, with no network at all: the
//!   mean training motion, a random training demonstration, and the demonstration of the
//!   nearest training image by pixel distance ([`ReferenceKind`]).
//! - [`diagnostics`]: where a READ-family plan's error comes from on held-out episodes: the
//!   retrieval, the motion VAE's reconstruction and latent use, and the reverse network's
//!   prediction against its input at each t (`read-cli diagnose`).
//! - [`ModelDir`]: the model directory `read-cli infer` loads, written atomically and
//!   checked on load (missing files, versions, shapes); [`training_files`]: the rules a
//!   training run keeps around it (what its output may replace, the locks, the
//!   checkpoint, the held-out split, saving the chosen model), shared by `read-cli train`
//!   and `read_rs.train`.
//! - `embedded` (feature `embedded-model`): the default model of `fixtures/` compiled in,
//!   unpacked to a temporary model directory on demand.
//!
//! Images are channels-last `[H, W, 4]` throughout (RGB and depth in [0, 1]), as
//! read-dataset makes them ([`read_dataset::write_network_image`]); a [`TrainingSet`] made
//! from a dataset reads its batches from the memory-mapped shards.
//! Everything runs on candle's CPU backend.
//!
//! ## Example
//!
//! Train READ on a synthetic reaching task for a few steps and plan:
//!
//! ```
//! use read_nets::Preset;
//! use read_planner::{
//!     DiffusionPlanner, Method, Observation, Planner, PlannerConfig, Progress, RetrievalDatabase,
//!     TrainConfig, synthetic, train,
//! };
//!
//! # fn main() -> Result<(), read_planner::PlannerError> {
//! let set = synthetic::reaching_set(8, [16, 16], 8, 1)?;
//! let config = PlannerConfig { inference_steps: 3, ..PlannerConfig::new(Method::Read, Preset::Tiny) };
//! let schedule = TrainConfig { vae_steps: 3, steps: 3, ..TrainConfig::preset(Preset::Tiny) };
//! let model = train(&set, &config, &schedule, None, Progress::Hidden)?;
//! let database = RetrievalDatabase::build(&model.weights, &set, &config.retrieval)?;
//! let planner = DiffusionPlanner::new(model, database)?;
//!
//! let observation = Observation::new(set.image(2).to_vec(), set.image_size())?;
//! let plan = planner.plan(&observation)?;
//! // A training image retrieves its own demonstration, which is then refined.
//! assert_eq!(plan.retrieved.index, 2);
//! assert_eq!(plan.motion.len(), 8);
//! # Ok(())
//! # }
//! ```
#![deny(missing_docs)]

mod adam;
pub mod augment;
pub mod baselines;
mod config;
mod data;
mod database;
pub mod diagnostics;
#[cfg(feature = "embedded-model")]
pub mod embedded;
mod error;
mod features;
mod forward;
mod method;
mod model;
mod model_dir;
mod objective;
mod options;
mod planner;
mod recipe;
mod reference;
mod refine;
pub mod retired;
pub mod retrieval_loss;
mod safetensors_io;
pub mod synthetic;
mod train;
pub mod training_files;
pub mod validation;

pub use adam::Adam;
pub use config::{
    LrSchedule, MAX_AUGMENT_SHIFT, MAX_BATCH_SIZE, MAX_INFERENCE_STEPS, MAX_NEIGHBOURS, Method,
    NetworkConfigs, PlannerConfig, RetrievalSettings, ReverseSolver, Selection, StepLr,
    TrainConfig, WarmupCosine,
};
pub use data::{IMAGE_CHANNELS, TrainingSet};
pub use database::{DATABASE_VERSION, RetrievalDatabase, Retrieved, SearchIndex};
pub use error::{PlannerError, Result};
pub use features::ImageFeatures;
pub use forward::{latent_forward, marginal, marginal_coefficients, read_forward};
pub use model::{Model, Phase, Weights};
pub use model_dir::{
    CONFIG_FILE, DATABASE_FILE, INDEX_DIR, MODEL_FORMAT_VERSION, ModelDir, ModelInput,
    ModelManifest,
};
pub use objective::pose_loss;
pub use options::{ScheduleKind, TrainOptions, check_something_to_train};
pub use planner::{DiffusionPlanner, Observation, Plan, PlanTiming, Planner, RetrievalMode};
pub use recipe::{RECIPE_VAE_KL_WEIGHT, RECIPE_VAE_STEPS, Recipe};
pub use reference::{ReferenceKind, ReferencePlanner, mean_motion};
pub use train::{CHECKPOINT_VERSION, MIN_TRAIN_TIME, Progress, Trainer, train};
pub use validation::{ValidationHistory, ValidationJudge, ValidationRecord};
