//! The default model and observation compiled into the binary, so that `read-cli infer`
//! with no arguments plans a motion anywhere: read-planner's `embedded` module (the files
//! under `fixtures/`, made by `cargo xtask fixtures`).

pub use read_planner::embedded::{DESCRIPTION, Unpacked};
