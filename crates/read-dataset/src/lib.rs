//! # read-dataset: the one on-disk format of read-rs
//!
//! READ learns to map an RGB-D image of a scene to a robot motion. Every tool of the
//! project exchanges that data in one format, described in full in
//! `docs/dataset-format.md`, and users bring their own demonstrations in it (a short
//! Python example there writes one with numpy and `safetensors`).
//!
//! A dataset is a directory:
//!
//! - `manifest.json`: format name and version, task, split, episode count, image size,
//!   the camera ([`read_motion::Camera`]: intrinsics and `world_from_camera`), the depth
//!   range `near`/`far` of the network input, the horizon `S`, the shard list (file,
//!   first episode, episode count, length, CRC-32) and one record per episode (index,
//!   seed, free-form description).
//! - one or more safetensors shards holding `rgb` `[N, H, W, 3]` u8, `depth` `[N, H, W]`
//!   f32 metres, `motion` `[N, S, 10]` f32 (camera frame: `u, v, z, r6, g`) and
//!   `motion_world` `[N, S, 10]` f32 (world position, world 6D rotation, grip).
//!
//! ## Why it looks like this
//!
//! Shards bound memory for the writer (it holds one shard's worth) and let the reader
//! map files instead of loading them: [`Dataset`] opens a directory, memory-maps each
//! shard and hands out [`ndarray`] views ([`EpisodeView`]) with no copy. Safetensors is
//! plain (an 8-byte length, a JSON header, raw little-endian arrays), so numpy, PyTorch
//! and this crate read the same files. The manifest is written last and every file goes
//! through a temporary name and a rename, so an interrupted build never leaves a
//! directory that looks complete.
//!
//! Nothing invalid goes in or comes out unnoticed. [`DatasetWriter::push`] and
//! [`Dataset::validate`] run the same checks: finite non-negative depth, valid poses
//! (finite, grip in `[0, 1]`, non-degenerate 6D rotation, in front of the camera) and a
//! camera-frame `motion` that is `motion_world` seen through the manifest's camera.
//! [`Dataset::open`] checks structure (manifest, version, shard lengths, safetensors
//! headers, dtypes and shapes); [`Dataset::validate`] then reads every byte (CRC-32 and
//! values). Every error is a [`DatasetError`] naming the file, tensor and episode.
//!
//! Training reads [`Batches`]: a seeded shuffle per epoch ([`Order::Shuffled`]) and the
//! network input of ALGORITHMS.md section 1, channels-last `[B, H, W, 4]` (the layout the
//! networks take) with RGB in `[0, 1]` and depth mapped by `near`/`far` to `[0, 1]`
//! ([`DepthRange::normalise`]). [`write_network_image`] is that normalisation, the one
//! used for training, for retrieval databases and for images from outside a dataset.
//!
//! ## Example
//!
//! ```
//! use nalgebra::{Point3, Rotation3, Vector3};
//! use ndarray::{Array2, Array3};
//! use read_dataset::{
//!     BatchOptions, Dataset, DatasetHeader, DatasetWriter, DepthRange, Episode, Split,
//!     WriterOptions,
//! };
//! use read_motion::{Camera, WorldMotion, WorldPose};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let camera = Camera::look_at(
//!     Point3::new(1.3, 0.0, 0.8), Point3::new(0.45, 0.0, 0.1), Vector3::z(), 45.0, 16, 12,
//! )?;
//! let header = DatasetHeader {
//!     task: "reach_target".into(),
//!     split: Split::Train,
//!     camera,
//!     depth_range: DepthRange { near: 0.1, far: 3.0 },
//!     horizon: 5,
//! };
//! let dir = tempfile::tempdir()?;
//! let options = WriterOptions { shard_episodes: 2, ..WriterOptions::default() };
//! let mut writer = DatasetWriter::create(dir.path(), header, options)?;
//! for seed in 0..3u64 {
//!     // A straight reach towards the table, gripper open.
//!     let poses = (0..5)
//!         .map(|i| {
//!             let x = 0.3 + 0.05 * i as f64 + 0.01 * seed as f64;
//!             WorldPose::new(Point3::new(x, 0.0, 0.3), Rotation3::identity(), 1.0)
//!         })
//!         .collect();
//!     let rgb = Array3::from_elem((12, 16, 3), 128u8);
//!     let depth = Array2::from_elem((12, 16), 1.2f32);
//!     let episode = Episode::from_world_motion(&camera, rgb, depth, &WorldMotion::new(poses), seed, "one red sphere")?;
//!     writer.push(&episode)?;
//! }
//! let manifest = writer.finish()?;
//! assert_eq!(manifest.shards.len(), 2); // 2 + 1 episodes
//!
//! let dataset = Dataset::open(dir.path())?;
//! assert!(dataset.validate().is_empty());
//! let episode = dataset.episode(2)?;
//! assert_eq!(episode.record.seed, 2);
//! assert_eq!(episode.motion.dim(), (5, 10));
//!
//! let batches: Vec<_> = dataset.batches(&BatchOptions::training(2, 7), 0)?.collect();
//! assert_eq!(batches.len(), 1); // the short last batch is dropped in training
//! assert_eq!(batches[0].images.dim(), (2, 12, 16, 4));
//! // Depth 1.2 m in [0.1, 3.0] m is 1.1 / 2.9 of the way; RGB 128 is 128 / 255.
//! assert!((batches[0].images[[0, 0, 0, 3]] - 1.1 / 2.9).abs() < 1e-6);
//! assert!((batches[0].images[[0, 0, 0, 0]] - 128.0 / 255.0).abs() < 1e-6);
//! # Ok(())
//! # }
//! ```
#![deny(missing_docs)]

mod batch;
mod check;
mod dataset;
mod error;
mod json;
mod manifest;
mod shard;
mod writer;

pub use batch::{Batch, BatchOptions, Batches, Order, Remainder, epoch_order};
pub use check::{
    FRAME_TOLERANCE_GRIP, FRAME_TOLERANCE_ROT6D, FRAME_TOLERANCE_UV, FRAME_TOLERANCE_Z,
};
pub use dataset::{
    Dataset, EpisodeView, IMAGE_CHANNELS, OpenOptions, ValidationReport, validate_dir,
    write_network_image,
};
pub use error::{DatasetError, Result, ValueProblem};
pub use manifest::{
    DatasetHeader, DepthRange, EpisodeRecord, FORMAT_NAME, FORMAT_VERSION, ImageSize,
    MANIFEST_FILE, MAX_HORIZON, MAX_IMAGE_SIDE, MAX_MANIFEST_BYTES, Manifest, ShardRecord, Split,
};
pub use shard::{DEPTH, MOTION, MOTION_WORLD, RGB, ShardAccess};
pub use writer::{DatasetWriter, Episode, ExistingFiles, WriterOptions, episode_bytes};
