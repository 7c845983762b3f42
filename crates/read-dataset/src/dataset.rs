//! The reader: open a dataset directory, check it, and look at its episodes in place.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use ndarray::{Array3, ArrayView2, ArrayView3, ArrayViewMut3};
use read_motion::{Camera, Motion, MotionError, WorldMotion};

use crate::check::{camera_motion, check_episode_values, world_motion};
use crate::shard::{MOTION, MOTION_WORLD, Shard, ShardAccess};
use crate::{
    DatasetError, DatasetHeader, DepthRange, Episode, EpisodeRecord, ImageSize, Manifest, Result,
};

/// How [`Dataset::open_with`] opens a dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OpenOptions {
    /// Map the shards (the default) or read them into memory.
    pub access: ShardAccess,
    /// Check every shard's CRC-32 against the manifest before any episode is handed out
    /// (the default; one pass over the data at memory speed).
    pub verify_checksums: bool,
}

impl Default for OpenOptions {
    fn default() -> Self {
        OpenOptions { access: ShardAccess::Map, verify_checksums: true }
    }
}

/// An open dataset: the manifest, and every shard mapped and its structure checked.
/// Cloning shares the maps (a training set keeps a clone to read its batches from).
#[derive(Debug, Clone)]
pub struct Dataset {
    dir: PathBuf,
    manifest: Manifest,
    shards: Arc<[Shard]>,
}

impl Dataset {
    /// Opens `dir`: reads and checks the manifest (format, version, counts, shard ranges),
    /// then maps every shard and checks its length, its safetensors header, its four
    /// tensors' dtypes and shapes against the manifest, and its CRC-32, so that no command
    /// uses bytes that changed since they were written. Values are not checked: see
    /// [`validate`](Self::validate).
    pub fn open(dir: impl AsRef<Path>) -> Result<Dataset> {
        Self::open_with(dir, OpenOptions::default())
    }

    /// [`open`](Self::open) with a choice of access and checksum verification.
    pub fn open_with(dir: impl AsRef<Path>, options: OpenOptions) -> Result<Dataset> {
        let dir = dir.as_ref().to_path_buf();
        let manifest = Manifest::load(&dir)?;
        let mut shards: Vec<Shard> = Vec::with_capacity(manifest.shards.len());
        for record in &manifest.shards {
            let shard = Shard::open(
                &dir,
                dir.join(&record.file),
                record.bytes,
                record.episodes,
                manifest.image,
                manifest.horizon,
                options.access,
            )?;
            if options.verify_checksums {
                let found = shard.crc32();
                if found != record.crc32 {
                    return Err(DatasetError::ShardChecksum {
                        file: shard.path.clone(),
                        expected: record.crc32,
                        found,
                    });
                }
            }
            shards.push(shard);
        }
        let shards: Arc<[Shard]> = shards.into();
        Ok(Dataset { dir, manifest, shards })
    }

    /// The dataset directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The manifest as read.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// What every episode shares (to write a dataset like this one).
    pub fn header(&self) -> DatasetHeader {
        self.manifest.header()
    }

    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.manifest.count
    }

    /// Always false for an open dataset (a dataset has at least one episode); here for
    /// symmetry with [`len`](Self::len).
    pub fn is_empty(&self) -> bool {
        self.manifest.count == 0
    }

    /// The fixed camera.
    pub fn camera(&self) -> &Camera {
        &self.manifest.camera
    }

    /// Image height and width.
    pub fn image_size(&self) -> ImageSize {
        self.manifest.image
    }

    /// Poses per motion, `S`.
    pub fn horizon(&self) -> usize {
        self.manifest.horizon
    }

    /// The network input's depth range.
    pub fn depth_range(&self) -> DepthRange {
        self.manifest.depth
    }

    /// Episode `index`, viewed in place.
    pub fn episode(&self, index: usize) -> Result<EpisodeView<'_>> {
        if index >= self.len() {
            return Err(DatasetError::EpisodeOutOfRange { index, count: self.len() });
        }
        let records = &self.manifest.shards;
        // Shards tile 0..count in order (checked at open): the last one starting at or
        // before `index` holds it.
        let s = records.partition_point(|r| r.first_episode <= index) - 1;
        let (shard, local) = (&self.shards[s], index - records[s].first_episode);
        Ok(EpisodeView {
            index,
            record: &self.manifest.episodes[index],
            rgb: shard.rgb().index_axis_move(ndarray::Axis(0), local),
            depth: shard.depth().index_axis_move(ndarray::Axis(0), local),
            motion: shard.motion(MOTION).index_axis_move(ndarray::Axis(0), local),
            motion_world: shard.motion(MOTION_WORLD).index_axis_move(ndarray::Axis(0), local),
            depth_range: self.manifest.depth,
        })
    }

    /// Every episode in index order.
    pub fn episodes(&self) -> impl ExactSizeIterator<Item = EpisodeView<'_>> + '_ {
        (0..self.len()).map(|i| self.episode(i).expect("index below len"))
    }

    /// Reads every byte and reports every problem found: each shard's CRC-32 against the
    /// manifest, then for each episode the first bad depth pixel, the first invalid pose
    /// of each motion, and the first pose where `motion` is not `motion_world` through
    /// the camera. An empty list means the dataset is valid.
    pub fn validate(&self) -> Vec<DatasetError> {
        let mut problems = Vec::new();
        for (shard, record) in self.shards.iter().zip(&self.manifest.shards) {
            let found = shard.crc32();
            if found != record.crc32 {
                problems.push(DatasetError::ShardChecksum {
                    file: shard.path.clone(),
                    expected: record.crc32,
                    found,
                });
            }
        }
        for episode in self.episodes() {
            let file = self.shard_path(episode.index);
            check_episode_values(
                self.camera(),
                file,
                episode.index,
                episode.depth,
                episode.motion,
                episode.motion_world,
                &mut problems,
            );
        }
        problems
    }

    /// The file that holds episode `index` (which must be in range).
    pub(crate) fn shard_path(&self, index: usize) -> &Path {
        let s = self.manifest.shards.partition_point(|r| r.first_episode <= index) - 1;
        &self.shards[s].path
    }
}

/// The outcome of [`validate_dir`]: every problem found, or none.
#[derive(Debug)]
pub struct ValidationReport {
    /// The directory checked.
    pub dir: PathBuf,
    /// Episodes whose values were checked (0 when the dataset could not be opened).
    pub episodes_checked: usize,
    /// Everything wrong, in the order found.
    pub problems: Vec<DatasetError>,
}

impl ValidationReport {
    /// True when nothing is wrong.
    pub fn is_valid(&self) -> bool {
        self.problems.is_empty()
    }
}

/// Opens and fully validates `dir`: a structural error (the manifest, a missing or
/// truncated shard, a bad header) is the one problem reported, since nothing after it
/// can be read; otherwise every content problem is. Shards are read into memory rather
/// than mapped, so a file truncated meanwhile is an error and not a crash.
pub fn validate_dir(dir: impl AsRef<Path>) -> ValidationReport {
    let dir = dir.as_ref().to_path_buf();
    let options = OpenOptions { access: ShardAccess::Read, verify_checksums: false };
    match Dataset::open_with(&dir, options) {
        Ok(dataset) => {
            let problems = dataset.validate();
            ValidationReport { dir, episodes_checked: dataset.len(), problems }
        }
        Err(e) => ValidationReport { dir, episodes_checked: 0, problems: vec![e] },
    }
}

/// One episode of an open [`Dataset`], its arrays viewed in place in the shard's map.
#[derive(Clone, Debug)]
pub struct EpisodeView<'a> {
    /// Position in the dataset.
    pub index: usize,
    /// Seed and description.
    pub record: &'a EpisodeRecord,
    /// `[H, W, 3]` colours.
    pub rgb: ArrayView3<'a, u8>,
    /// `[H, W]` depth, metres.
    pub depth: ArrayView2<'a, f32>,
    /// `[S, 10]` camera-frame motion: `u, v, z, r6, g`.
    pub motion: ArrayView2<'a, f32>,
    /// `[S, 10]` world-frame motion: `x, y, z, r6, g`.
    pub motion_world: ArrayView2<'a, f32>,
    /// The dataset's depth range (for the network input).
    pub depth_range: DepthRange,
}

impl EpisodeView<'_> {
    /// The channels-last `[H, W, 4]` network input: RGB in `[0, 1]`, then depth mapped by
    /// the dataset's near/far to `[0, 1]` and clamped ([`write_network_image`]).
    pub fn network_input(&self) -> Array3<f32> {
        let (h, w) = self.depth.dim();
        let mut out = Array3::zeros((h, w, IMAGE_CHANNELS));
        self.write_network_input(out.view_mut());
        out
    }

    /// Writes the network input into `out`, which must be `[H, W, 4]` (a slice of a
    /// batch, say). Contiguous `out` takes a fast path.
    ///
    /// # Panics
    /// When `out` is not `[H, W, 4]`: a programming error, not a data error.
    pub fn write_network_input(&self, mut out: ArrayViewMut3<'_, f32>) {
        let (h, w) = self.depth.dim();
        assert_eq!(out.dim(), (h, w, IMAGE_CHANNELS), "network input must be [H, W, 4]");
        let range = self.depth_range;
        if let (Some(out), Some(rgb), Some(depth)) =
            (out.as_slice_mut(), self.rgb.as_slice(), self.depth.as_slice())
        {
            write_network_image(rgb, depth, range, out);
            return;
        }
        for ((y, x, c), o) in out.indexed_iter_mut() {
            *o = if c < 3 {
                rgb_input(self.rgb[[y, x, c]])
            } else {
                range.normalise(self.depth[[y, x]])
            };
        }
    }

    /// The network input, `[H, W, 4]` flat (what a planner's observation holds).
    pub fn network_image(&self) -> Vec<f32> {
        let (h, w) = self.depth.dim();
        let mut out = vec![0.0; h * w * IMAGE_CHANNELS];
        self.write_network_input(
            ArrayViewMut3::from_shape((h, w, IMAGE_CHANNELS), &mut out)
                .expect("a buffer of h * w * 4 values"),
        );
        out
    }

    /// The camera-frame motion, every pose validated.
    pub fn camera_motion(&self) -> std::result::Result<Motion, MotionError> {
        camera_motion(self.motion)
    }

    /// The world-frame motion, every pose validated.
    pub fn world_motion(&self) -> std::result::Result<WorldMotion, MotionError> {
        world_motion(self.motion_world)
    }

    /// An owned copy.
    pub fn to_episode(&self) -> Episode {
        Episode {
            rgb: self.rgb.to_owned(),
            depth: self.depth.to_owned(),
            motion: self.motion.to_owned(),
            motion_world: self.motion_world.to_owned(),
            seed: self.record.seed,
            description: self.record.description.clone(),
        }
    }
}

/// Channels of the network input: RGB, then normalised depth.
pub const IMAGE_CHANNELS: usize = 4;

/// A colour value in the network input: `v / 255`. Divided (not multiplied by 1/255) so
/// values equal numpy's and PyTorch's `x / 255`.
fn rgb_input(v: u8) -> f32 {
    const FULL_SCALE: f32 = 255.0;
    f32::from(v) / FULL_SCALE
}

/// The network input of an image: `rgb` `[H, W, 3]` and `depth` `[H, W]` (metres) flat, into
/// `out` `[H, W, 4]` flat (channels-last, pixel by pixel): RGB / 255, then depth mapped by
/// `range` to `[0, 1]` and clamped ([`DepthRange::normalise`]). The one normalisation of
/// read-rs: training batches, retrieval databases and `read-cli infer` all use it.
///
/// # Panics
/// When the lengths disagree (`rgb` 3, `out` 4 values per depth pixel): a programming
/// error, not a data error.
pub fn write_network_image(rgb: &[u8], depth: &[f32], range: DepthRange, out: &mut [f32]) {
    assert!(
        rgb.len() == 3 * depth.len() && out.len() == IMAGE_CHANNELS * depth.len(),
        "network image: {} colour values, {} depths, {} outputs",
        rgb.len(),
        depth.len(),
        out.len()
    );
    for ((o, px), &z) in out.chunks_exact_mut(IMAGE_CHANNELS).zip(rgb.chunks_exact(3)).zip(depth) {
        o[0] = rgb_input(px[0]);
        o[1] = rgb_input(px[1]);
        o[2] = rgb_input(px[2]);
        o[3] = range.normalise(z);
    }
}
