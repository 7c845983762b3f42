//! # read-train: training READ, its variants and the paper's baselines
//!
//! A READ model is two networks trained one after the other. First the motion VAE learns a
//! latent space where interpolating between two motions gives a plausible motion. Then the
//! reverse network learns Alg. 2: from a motion carried part of the way towards a
//! neighbouring demonstration by the IR-SDE (in that latent space, decoded), predict the
//! clean motion, conditioned on the image. READ-O runs the same objective in task space;
//! READ-L predicts the clean latent; each baseline has its own objective on the same
//! networks. This crate runs those trainings and writes the model directories read-planner
//! plans with:
//!
//! - [`TrainConfig`]: the schedule (steps, batch, learning rate and its [`LrSchedule`],
//!   weight averaging, validation) with the paper's defaults, validated field by field,
//!   and the experiments that depart from Alg. 2, each off by default; [`Recipe`]: the
//!   named schedules the benchmark trains with.
//! - [`TrainOptions`]: a run's options as a user gives them (`read-cli train`'s flags,
//!   `read_rs.train`'s keywords), resolved over a preset or a recipe and refused where a
//!   method would ignore them.
//! - [`Trainer`]: motion-VAE pretraining, then the denoiser's objective, with a
//!   hand-written [`Adam`] whose moments go into atomic checkpoints, and per-step
//!   randomness derived from `(seed, step)`, so a resumed run ends with exactly the weights
//!   of an uninterrupted one.
//! - [`validation`]: held-out validation and the choice of the model ([`Selection`]);
//!   [`training_files`]: the rules a run keeps around it (what its output may replace, the
//!   locks, the checkpoint, saving the chosen model), shared by `read-cli train` and
//!   `read_rs.train`.
//! - [`augment`] (image shifts with the motions shifted alike) and [`retrieval_loss`] (an
//!   InfoNCE objective on the retrieval score): experiments beyond the paper.
//!
//! ## Example
//!
//! Train READ on a synthetic reaching task for a few steps and plan:
//!
//! ```
//! use read_nets::Preset;
//! use read_planner::{
//!     DiffusionPlanner, Method, Observation, Planner, PlannerConfig, RetrievalDatabase,
//!     synthetic,
//! };
//! use read_train::{Progress, TrainConfig, train};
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
mod config;
mod error;
mod objective;
mod options;
mod recipe;
pub mod retrieval_loss;
mod train;
pub mod training_files;
pub mod validation;

pub use adam::Adam;
pub use config::{
    Experimental, LrSchedule, MAX_AUGMENT_SHIFT, MAX_BATCH_SIZE, Selection, StepLr, TrainConfig,
    WarmupCosine,
};
pub use options::{CONFIG_ROUTES, ScheduleKind, TrainOptions, check_something_to_train};
pub use recipe::{RECIPE_VAE_KL_WEIGHT, RECIPE_VAE_STEPS, Recipe};
pub use train::{CHECKPOINT_VERSION, MIN_TRAIN_TIME, Progress, Trainer, train};
pub use validation::{ValidationHistory, ValidationRecord};
