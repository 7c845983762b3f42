//! Training shares read-planner's error type: a run's errors are a planner's (configs, data,
//! files) plus the few of a run's own (divergence, an unfinished run, a held lock), so
//! `read-cli` and `read_rs` report both one way.

pub(crate) use read_planner::error::{invalid, io_error};
pub use read_planner::{PlannerError, Result};
