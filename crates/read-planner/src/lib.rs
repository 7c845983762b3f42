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
//! This crate plans; read-train trains. A user who only plans compiles no training code:
//!
//! - [`PlannerConfig`], [`Method`] (`read`, `read-o`, `read-l`, and the baselines
//!   `r2-diff`, `deterministic`, `ddpm`, `vpsde`, `vpsde-cg`, `vinn`, `dmo-ebm`) and
//!   [`ReverseSolver`]: serde configs with the paper's defaults, validated field by field.
//! - [`Model`] and [`Weights`]: a model in memory; [`ModelDir`]: the model directory
//!   `read-cli infer` loads, written atomically and checked on load (missing files,
//!   versions, shapes). Its training record ([`TrainingRecord`]) is data planning never
//!   reads, so models from any training version load.
//! - [`RetrievalDatabase`]: trajectory-aligned features and global embeddings of every
//!   demonstration; image retrieval (exact or HNSW shortlist, then re-rank), and the
//!   motion-space "Cheat" and i-th-NN retrievals of the paper's ablations.
//! - [`marginal`], [`read_forward`], [`latent_forward`]: the forward processes as batched
//!   candle ops whose coefficients come from [`read_sde::IrSde`].
//! - [`Planner`] and [`DiffusionPlanner`]: Alg. 1 for READ, Euler-Maruyama (or the
//!   cold-diffusion loop) in task space for READ-O, Euler-Maruyama in latent space for
//!   READ-L, and each baseline's sampler ([`baselines`]). Image features are computed once
//!   per plan and reused by retrieval and all N steps; N = 0 is retrieval alone.
//!   [`DiffusionPlanner::plan_samples`] draws several plans of one scene from the
//!   diffusion's noise in one batch (draw k is the plan of noise seed `seed + k`).
//! - [`ReferencePlanner`]: the rows a learned method must beat, with no network at all: the
//!   mean training motion, a random training demonstration, and the demonstration of the
//!   nearest training image by pixel distance ([`ReferenceKind`]).
//! - [`refine`]: the reverse loops and the networks as denoisers, for code that measures
//!   them (read-eval's diagnostics) or adds a sampler.
//! - [`retired`]: the options the project measured and removed, which old files and flags
//!   are checked against.
//! - `embedded` (feature `embedded-model`): the default model of `fixtures/` compiled in,
//!   unpacked to a temporary model directory on demand.
//!
//! Images are channels-last `[H, W, 4]` throughout (RGB and depth in [0, 1]), as
//! read-dataset makes them ([`read_dataset::write_network_image`]); a [`TrainingSet`] made
//! from a dataset reads its images and motions from the memory-mapped shards.
//! Everything runs on candle's CPU backend.
//!
//! ## Example
//!
//! Load the default model of `fixtures/` and plan its test observation:
//!
//! ```
//! use read_planner::{ModelDir, Observation, Planner};
//!
//! # fn main() -> Result<(), read_planner::PlannerError> {
//! let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures");
//! let planner = ModelDir::load_planner(&fixtures.join("default-model"))?;
//! let size = planner.model().networks.image_size();
//! let observation = Observation::new(vec![0.5; size[0] * size[1] * 4], size)?;
//! let plan = planner.plan(&observation)?;
//! assert_eq!(plan.motion.len(), planner.model().networks.horizon());
//! # Ok(())
//! # }
//! ```
#![deny(missing_docs)]

pub mod baselines;
mod config;
mod data;
mod database;
#[cfg(feature = "embedded-model")]
pub mod embedded;
pub mod error;
mod features;
mod forward;
mod method;
mod model;
mod model_dir;
mod objective;
mod planner;
mod reference;
pub mod refine;
pub mod retired;
pub mod safetensors_io;
pub mod synthetic;

pub use config::{
    MAX_INFERENCE_STEPS, MAX_NEIGHBOURS, Method, NetworkConfigs, PlannerConfig, RetrievalSettings,
    ReverseSolver,
};
pub use data::{IMAGE_CHANNELS, TrainingSet};
pub use database::{DATABASE_VERSION, RetrievalDatabase, Retrieved, SearchIndex};
pub use error::{PlannerError, Result};
pub use features::ImageFeatures;
pub use forward::{latent_forward, marginal, marginal_coefficients, read_forward};
pub use model::{Model, Phase, TrainingRecord, Weights, stored_tensor};
pub use model_dir::{
    CONFIG_FILE, DATABASE_FILE, INDEX_DIR, MODEL_FORMAT_VERSION, ModelDir, ModelInput,
    ModelManifest,
};
pub use objective::pose_loss;
pub use planner::{
    DiffusionPlanner, Observation, Plan, PlanTiming, Planner, RetrievalMode, ValidationJudge,
};
pub use reference::{ReferenceKind, ReferencePlanner, mean_motion};
