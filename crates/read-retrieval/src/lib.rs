//! # read-retrieval: the nearest-neighbour search READ depends on
//!
//! READ (Retrieval-Enhanced Asymmetric Diffusion) starts every plan from a *retrieved*
//! motion: the demonstration whose scene looks most like the current one. Training needs a
//! second kind of neighbour: for each demonstration, its nearest demonstrations in motion
//! space, which the forward process interpolates towards. This crate provides both, without
//! depending on a tensor library: vectors and features arrive as `f32` slices.
//!
//! * [`ExactIndex`] is brute-force k-NN under [`Metric::L2`] or [`Metric::Cosine`],
//!   blocked for cache reuse, parallel over rayon and auto-vectorised (with an AVX2 copy
//!   picked at run time). It is the recall reference and the right index below some tens of
//!   thousands of entries.
//! * [`HnswIndex`] wraps hnsw_rs 0.3.5 for large databases: parallel build, search with an
//!   `ef` knob, and save/load into a checked, versioned directory (corrupt or mismatched
//!   files are typed [`RetrievalError`]s, never a panic or a stray line on stdout). Both
//!   indexes implement [`VectorSearch`].
//! * [`MotionIndex`] precomputes, exactly, the K nearest *other* motions of every training
//!   motion under the motion distance (L2 over `read_motion::distance::motion_features`).
//! * [`rerank`] is the authors' trajectory-aligned retrieval: the query image's features
//!   sampled along each candidate's own uv trajectory (through a [`TrajectorySampler`]) are
//!   compared by mean squared error with the candidate's features along that trajectory.
//! * [`Retriever`] chains the two stages: a global-embedding index shortlists `m`
//!   candidates, the re-rank picks the best; with [`Shortlist::All`] it is the exhaustive
//!   search of the authors' code.
//!
//! Every distance reduces to one kernel, [`squared_l2`]; cosine search runs it on unit
//! vectors. Results are [`Neighbour`]s ordered by distance and then index, so answers do not
//! depend on thread count. Measured build times, latencies and recall are in
//! `docs/performance.md`.
//!
//! ## Features
//!
//! `motion` is on by default; a plain k-NN user can turn it off
//! (`default-features = false`) and build neither nalgebra nor the rand crates:
//!
//! * `motion`: `MotionIndex` (needs read-motion, hence nalgebra);
//! * `synthetic` (off by default: test data): `ClusteredGaussian` and `recall_at_k`, seeded
//!   test data and recall (needs rand, rand_chacha and rand_distr).
//!
//! ## Build it optimised, also in your dev profile
//!
//! HNSW construction is about ten times slower unoptimised: building an index of 10 000
//! vectors took 133 s in a debug build against 13 s optimised. A crate that depends on
//! this one should optimise it even in its dev profile:
//!
//! ```toml
//! [profile.dev.package.read-retrieval]
//! opt-level = 3
//! [profile.dev.package.hnsw_rs]
//! opt-level = 3
//! ```
//!
//! ## Example
//!
//! ```
//! use read_retrieval::{
//!     ClusteredGaussian, ExactIndex, HnswConfig, HnswIndex, Metric, Retriever,
//!     RetrieverConfig, SamplerError, TrajectoryDatabase, recall_at_k,
//! };
//!
//! # fn main() -> Result<(), read_retrieval::RetrievalError> {
//! // 500 clustered embeddings of dimension 16 and 20 queries from the same mixture.
//! let mixture = ClusteredGaussian::new(16, 10, 0.2, 42);
//! let embeddings = mixture.sample(500, 0);
//! let queries = mixture.sample(20, 1);
//!
//! let exact = ExactIndex::from_vectors(&embeddings, 16, Metric::L2)?;
//! let hnsw = HnswIndex::build(&embeddings, 16, Metric::L2, HnswConfig::tiny())?;
//! let truth = exact.search_batch(&queries, 5)?;
//! let approx = hnsw.search_batch(&queries, 5)?;
//! assert!(recall_at_k(&approx, &truth, 1) >= 0.9);
//!
//! // Save and load give the same answers.
//! let dir = std::env::temp_dir().join(format!("read-retrieval-doc-{}", std::process::id()));
//! hnsw.save(&dir)?;
//! let reloaded = HnswIndex::load_expecting(&dir, 16, Metric::L2)?;
//! assert_eq!(reloaded.search_batch(&queries, 5)?, approx);
//! # std::fs::remove_dir_all(&dir).ok();
//!
//! // Two-stage retrieval: each entry has a 3-step uv trajectory and 1 feature per step.
//! let mut database = TrajectoryDatabase::new(3, 1)?;
//! for i in 0..500 {
//!     let u = (i % 7) as f32 / 7.0;
//!     database.push(&[u, 0.0, u, 0.5, u, 1.0], &[u, u, u])?;
//! }
//! let retriever = Retriever::new(hnsw, database, RetrieverConfig::tiny())?;
//! // The query "image" has feature u + v at (u, v): along entry i's path that is u, u+.5, u+1.
//! let mut sampler = |uv: &[f32], out: &mut [f32]| -> Result<(), SamplerError> {
//!     for (p, o) in uv.chunks_exact(2).zip(out.iter_mut()) {
//!         *o = p[0] + p[1];
//!     }
//!     Ok(())
//! };
//! let best = retriever.retrieve(&queries[..16], &mut sampler, 1)?;
//! assert_eq!(best.len(), 1);
//! # Ok(())
//! # }
//! ```
#![deny(missing_docs)]

mod checksum;
mod distance;
mod error;
mod exact;
mod hnsw;
#[cfg(feature = "motion")]
mod motion;
mod rerank;
mod retriever;
mod search;
#[cfg(feature = "synthetic")]
mod synthetic;

pub use distance::{Metric, SquaredL2, squared_l2};
pub use error::{Result, RetrievalError, SamplerError};
pub use exact::ExactIndex;
pub use hnsw::{HNSW_FORMAT, HNSW_FORMAT_VERSION, HnswConfig, HnswIndex, Insertion};
#[cfg(feature = "motion")]
pub use motion::MotionIndex;
pub use rerank::{TrajectoryDatabase, TrajectorySampler, rerank};
pub use retriever::{Retriever, RetrieverConfig, Shortlist};
pub use search::{Neighbour, VectorSearch};
#[cfg(feature = "synthetic")]
pub use synthetic::{ClusteredGaussian, recall_at_k};
