//! The reader: open a dataset directory, check it, and look at its episodes in place.

use std::path::{Path, PathBuf};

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
#[derive(Debug)]
pub struct Dataset {
    dir: PathBuf,
    manifest: Manifest,
    shards: Vec<Shard>,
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
        let mut shards = Vec::with_capacity(manifest.shards.len());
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
    /// The `[4, H, W]` network input: RGB in `[0, 1]`, then depth mapped by the
    /// dataset's near/far to `[0, 1]` and clamped.
    pub fn network_input(&self) -> Array3<f32> {
        let (h, w) = self.depth.dim();
        let mut out = Array3::zeros((4, h, w));
        self.write_network_input(out.view_mut());
        out
    }

    /// Writes the network input into `out`, which must be `[4, H, W]` (a slice of a
    /// batch, say). Contiguous `out` takes a fast path.
    ///
    /// # Panics
    /// When `out` is not `[4, H, W]`: a programming error, not a data error.
    pub fn write_network_input(&self, mut out: ArrayViewMut3<'_, f32>) {
        let (h, w) = self.depth.dim();
        assert_eq!(out.dim(), (4, h, w), "network input must be [4, H, W]");
        let range = self.depth_range;
        // Divide (not multiply by 1/255) so values equal numpy's and PyTorch's `x / 255`.
        const FULL_SCALE: f32 = 255.0;
        if let (Some(out), Some(rgb), Some(depth)) =
            (out.as_slice_mut(), self.rgb.as_slice(), self.depth.as_slice())
        {
            let pixels = h * w;
            let (r, rest) = out.split_at_mut(pixels);
            let (g, rest) = rest.split_at_mut(pixels);
            let (b, d) = rest.split_at_mut(pixels);
            for (i, px) in rgb.chunks_exact(3).enumerate() {
                r[i] = f32::from(px[0]) / FULL_SCALE;
                g[i] = f32::from(px[1]) / FULL_SCALE;
                b[i] = f32::from(px[2]) / FULL_SCALE;
            }
            for (o, &z) in d.iter_mut().zip(depth) {
                *o = range.normalise(z);
            }
            return;
        }
        for c in 0..3 {
            out.index_axis_mut(ndarray::Axis(0), c).zip_mut_with(
                &self.rgb.index_axis(ndarray::Axis(2), c),
                |o, &v| {
                    *o = f32::from(v) / FULL_SCALE;
                },
            );
        }
        out.index_axis_mut(ndarray::Axis(0), 3)
            .zip_mut_with(&self.depth, |o, &z| *o = range.normalise(z));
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
