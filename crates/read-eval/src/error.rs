//! The crate's error type.

use std::path::PathBuf;

use read_dataset::DatasetError;
use read_motion::MotionError;
use read_planner::PlannerError;
use read_sim::SimError;

/// Why an evaluation could not run (a failed episode is a result, not an error).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    /// The dataset's task is not one of read-sim's.
    #[error("{dir}: task `{task}` is not a read-sim task")]
    NotASimTask {
        /// The dataset directory.
        dir: PathBuf,
        /// The manifest's task name.
        task: String,
        /// What read-sim said.
        #[source]
        source: SimError,
    },
    /// read-sim renders square images only.
    #[error("{dir}: read-sim renders square images, this dataset's are {width}x{height}")]
    NotSquare {
        /// The dataset directory.
        dir: PathBuf,
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
    },
    /// Nothing to evaluate.
    #[error("{dir}: no episodes to evaluate")]
    NoEpisodes {
        /// The dataset directory.
        dir: PathBuf,
    },
    /// The dataset's camera is not the camera read-sim re-creates the scene with.
    #[error(
        "episode {episode} (seed {seed}): the dataset's camera is not read-sim's front camera \
         at this resolution"
    )]
    CameraMismatch {
        /// The episode index.
        episode: usize,
        /// Its scene seed.
        seed: u64,
    },
    /// The scene re-created from the seed does not render like the stored image.
    #[error(
        "episode {episode} (seed {seed}): the scene re-created from the seed does not look like \
         the stored image (colour differs by up to {rgb_diff}/255, depth by up to \
         {depth_diff:.4} m): the dataset was not made by this read-sim from these seeds \
         (--scene-check camera skips this test)"
    )]
    SceneMismatch {
        /// The episode index.
        episode: usize,
        /// Its scene seed.
        seed: u64,
        /// The largest colour difference, in 1/255.
        rgb_diff: u8,
        /// The largest depth difference, metres.
        depth_diff: f32,
    },
    /// One step of one episode failed.
    #[error("episode {episode} (seed {seed}): {step}")]
    Episode {
        /// The episode index.
        episode: usize,
        /// Its scene seed.
        seed: u64,
        /// What was being done.
        step: Step,
        /// Why it failed.
        #[source]
        source: Box<EvalError>,
    },
    /// The planner failed.
    #[error(transparent)]
    Planner(#[from] PlannerError),
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The dataset could not be read.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// A motion is not valid.
    #[error(transparent)]
    Motion(#[from] MotionError),
    /// The planner returned a different number of plans than it was asked for.
    #[error("the planner returned {got} plans for {asked} observations")]
    PlanCount {
        /// Plans returned.
        got: usize,
        /// Observations given.
        asked: usize,
    },
    /// A retrieval rank of 0 (ranks count from 1, the nearest motion).
    #[error("the nearest-to-truth rank counts from 1 (the nearest motion), not 0")]
    ZeroRank,
    /// A batch size of 0.
    #[error("episodes are planned in batches of at least 1, not 0")]
    ZeroBatch,
}

/// The part of an episode's evaluation that failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Step {
    /// Re-creating and checking its scene.
    Scene,
    /// Reading its expert motion.
    ExpertMotion,
    /// Planning.
    Planning,
    /// Executing the plan in read-sim.
    Executing,
    /// The motion distance to the expert.
    MotionDistance,
}

impl std::fmt::Display for Step {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Step::Scene => "its scene",
            Step::ExpertMotion => "its expert motion",
            Step::Planning => "planning",
            Step::Executing => "executing the plan",
            Step::MotionDistance => "motion distance",
        })
    }
}

/// `Result` with [`EvalError`].
pub type Result<T, E = EvalError> = std::result::Result<T, E>;
