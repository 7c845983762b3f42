//! The crate's one error type.

use thiserror::Error;

/// Everything that can go wrong in the simulator: bad inputs named by what and where.
#[derive(Debug, Error)]
pub enum SimError {
    /// A joint configuration has the wrong length or a non-finite value.
    #[error("joint configuration invalid: {0}")]
    InvalidJoints(String),
    /// A configuration value (resolution, step count, duration, ...) is out of range.
    #[error("invalid config field `{field}`: {reason}")]
    InvalidConfig {
        /// The offending field.
        field: &'static str,
        /// Why it is rejected.
        reason: String,
    },
    /// A task code that is not one of the implemented tasks.
    #[error("unknown task `{0}` (known: RT, PB, PC, PR, RW, OD, SB, SL, CB, TT, PK, IP)")]
    UnknownTask(String),
    /// A motion that cannot be executed at all (too short, wrong shape, non-finite).
    #[error("invalid motion: {0}")]
    InvalidMotion(String),
    /// A camera/pose conversion failed in `read-motion`.
    #[error("motion conversion failed")]
    Motion(#[from] read_motion::MotionError),
    /// The scripted expert could not produce a motion for this scene.
    #[error("expert failed for task {task} seed {seed}: {reason}")]
    ExpertFailed {
        /// Task code.
        task: &'static str,
        /// Scene seed.
        seed: u64,
        /// What went wrong.
        reason: String,
    },
}
