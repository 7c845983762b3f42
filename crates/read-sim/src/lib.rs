//! read-sim (work in progress).
#![deny(missing_docs)]

mod error;
pub mod execute;
pub mod expert;
pub mod physics;
pub mod render;
pub mod robot;
pub mod scene;
pub mod task;

pub use error::SimError;
