//! # read-py: the `read_rs` Python package
//!
//! The people who drive robots, simulators and data pipelines do it from Python. This crate
//! gives them read-rs with numpy at the surface and the Rust libraries inside: a thin
//! layer of PyO3 bindings, built by maturin into one abi3 wheel (`read_rs`, any CPython
//! from 3.9). Every computation is the library crates'; what lives here is the conversion
//! of arguments (numpy arrays checked for dtype and shape, with errors that name the
//! argument) and of results (new arrays, or read-only views of a dataset's mapped shards).
//!
//! - [`planner`]: `Planner.load(model_dir)`, `Planner.default()` (read-planner's embedded
//!   model), `plan`, `plan_batch`, `set_database`; `Plan` with both frames and the timing.
//! - [`dataset`]: `Dataset` (read-dataset's validating mmap reader), `DatasetWriter` (its
//!   streaming writer), `validate_dataset`.
//! - [`camera`]: `Camera` (read-motion's pinhole camera) and the 6D rotation helpers.
//! - [`train`]: `train(method, data, out, ...)`, resumable from its checkpoint.
//! - [`sim`]: `read_rs.sim.Scene` (read-sim): render, demonstrate, execute.
//! - [`error`]: `read_rs.Error`, `InvalidInputError` (a `ValueError`) and `FileError` (an
//!   `OSError`), carrying the Rust message with its causes.
//!
//! Long calls release the GIL (`Python::detach`). The crate is a `cdylib` with PyO3's
//! `extension-module` feature, so it builds without Python's development files and never
//! links libpython; its tests are the pytest suite in `crates/read-py/tests`, run against
//! the installed wheel (`.ci/run` builds it with maturin). The Python side of the package
//! (`python/read_rs`) holds the re-exports, the type stubs and nothing else.
//!
//! Build and install into the active virtual environment:
//!
//! ```text
//! pip install maturin && maturin develop --release -m crates/read-py/Cargo.toml
//! ```
#![deny(missing_docs)]

mod arrays;
pub mod camera;
pub mod dataset;
pub mod error;
mod json;
pub mod planner;
pub mod sim;
pub mod train;

use pyo3::prelude::*;

/// The native module `read_rs._read_rs`, re-exported by `read_rs/__init__.py`.
#[pymodule]
fn _read_rs(m: &Bound<'_, PyModule>) -> PyResult<()> {
    // As read-cli, unless the caller set glibc's allocator (docs/performance.md, "The
    // allocator"): training frees and allocates the same tensors every step.
    read_nets::retain_freed_memory();
    error::register(m)?;
    camera::register(m)?;
    dataset::register(m)?;
    planner::register(m)?;
    m.add_function(wrap_pyfunction!(train::train, m)?)?;
    m.add_function(wrap_pyfunction!(train::train_config_routes, m)?)?;
    sim::register(m)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
