//! The streaming writer: episodes in, shards out, manifest last.

use std::path::{Path, PathBuf};

use ndarray::{Array2, Array3, ArrayView2, ArrayView3};
use read_motion::{Camera, POSE_DIM, WorldMotion};
use serde::{Deserialize, Serialize};

use crate::check::check_episode_values;
use crate::manifest::{FORMAT_NAME, FORMAT_VERSION, MANIFEST_FILE};
use crate::shard::{DEPTH, MOTION, MOTION_WORLD, RGB, ShardBuffers, shard_file_name, write_shard};
use crate::{
    DatasetError, DatasetHeader, EpisodeRecord, EpisodeView, Manifest, Result, ShardRecord,
};

/// One episode, owned: what the simulator (or a user's converter) hands to the writer.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// `[H, W, 3]` colours.
    pub rgb: Array3<u8>,
    /// `[H, W]` camera-frame depth in metres (0 where there is no reading).
    pub depth: Array2<f32>,
    /// `[S, 10]` camera-frame motion: `u, v, z, r6, g`.
    pub motion: Array2<f32>,
    /// `[S, 10]` world-frame motion: `x, y, z, r6, g`.
    pub motion_world: Array2<f32>,
    /// The scene's seed.
    pub seed: u64,
    /// Free-form description of the scene.
    pub description: String,
}

impl Episode {
    /// An episode from its image and its world-frame motion; the camera-frame motion is
    /// computed through `camera` ([`WorldMotion::to_camera`]), so the two agree by
    /// construction. This is how a simulator streams episodes into a [`DatasetWriter`].
    ///
    /// # Errors
    /// A pose behind the camera, as [`DatasetError::InvalidMotion`] on `motion_world`
    /// (episode index 0 and no file: the episode belongs to no dataset yet).
    pub fn from_world_motion(
        camera: &Camera,
        rgb: Array3<u8>,
        depth: Array2<f32>,
        world: &WorldMotion,
        seed: u64,
        description: impl Into<String>,
    ) -> Result<Episode> {
        let s = world.len();
        let camera_motion =
            world.to_camera(camera).map_err(|source| DatasetError::InvalidMotion {
                file: PathBuf::new(),
                tensor: MOTION_WORLD,
                episode: 0,
                source,
            })?;
        let as_array = |flat: Vec<f32>| {
            Array2::from_shape_vec((s, POSE_DIM), flat).expect("S poses of 10 numbers")
        };
        Ok(Episode {
            rgb,
            depth,
            motion: as_array(camera_motion.to_flat()),
            motion_world: as_array(world.to_flat()),
            seed,
            description: description.into(),
        })
    }
}

/// What to do when the target directory already holds files.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum ExistingFiles {
    /// Fail with [`DatasetError::AlreadyExists`] unless the directory is empty or absent.
    #[default]
    Refuse,
    /// Replace a previous dataset: the new one is written into a staging directory
    /// beside it and swapped into place by [`DatasetWriter::finish`], so until then (and
    /// if the build is interrupted) the old dataset stays complete and readable. A
    /// directory holding anything but a dataset's files still makes `create` fail: the
    /// writer never deletes what it did not write.
    Replace,
}

/// How the writer cuts and places shards.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct WriterOptions {
    /// Episodes per shard; the writer holds at most this many in memory.
    pub shard_episodes: usize,
    /// What to do with files already in the directory.
    pub existing: ExistingFiles,
}

impl Default for WriterOptions {
    /// 128 episodes per shard (about 60 MB at 256 x 256), refusing to overwrite.
    fn default() -> Self {
        WriterOptions { shard_episodes: 128, existing: ExistingFiles::Refuse }
    }
}

impl WriterOptions {
    /// Shards of at most about `max_bytes` (and at least one episode) for `header`'s
    /// image size and horizon.
    pub fn with_shard_bytes(header: &DatasetHeader, max_bytes: u64) -> Self {
        let per_episode = episode_bytes(header) as u64;
        let shard_episodes = (max_bytes / per_episode).max(1);
        WriterOptions {
            shard_episodes: usize::try_from(shard_episodes).unwrap_or(usize::MAX),
            ..WriterOptions::default()
        }
    }
}

/// Bytes one episode takes in a shard.
pub fn episode_bytes(header: &DatasetHeader) -> usize {
    let image = header.image_size();
    let pixels = image.height * image.width;
    pixels * 3 + pixels * 4 + 2 * header.horizon * POSE_DIM * 4
}

/// Streams episodes into shards of a new dataset directory.
///
/// Each shard is written when it is full (so memory stays at one shard's worth), under a
/// temporary name, synced and renamed; the manifest is written the same way by
/// [`finish`](Self::finish), last. A writer dropped before `finish` leaves shards but no
/// manifest, which every reader reports as an incomplete dataset.
#[derive(Debug)]
pub struct DatasetWriter {
    dir: PathBuf,
    /// Where the files go until `finish`: `dir` itself, or a staging directory beside it
    /// when an existing dataset is being replaced.
    write_dir: PathBuf,
    /// Whether `finish` swaps `write_dir` into the place of an existing `dir`.
    replacing: bool,
    /// Set by `finish`; a writer dropped before it removes its staging directory.
    finished: bool,
    header: DatasetHeader,
    options: WriterOptions,
    buffers: ShardBuffers,
    episodes: Vec<EpisodeRecord>,
    shards: Vec<ShardRecord>,
}

impl DatasetWriter {
    /// Creates `dir` (and its parents) for a dataset described by `header`.
    ///
    /// # Errors
    /// An invalid header or options, a directory with files in it (see
    /// [`ExistingFiles`]), or an I/O error.
    pub fn create(
        dir: impl AsRef<Path>,
        header: DatasetHeader,
        options: WriterOptions,
    ) -> Result<DatasetWriter> {
        let dir = dir.as_ref().to_path_buf();
        header.validate()?;
        if options.shard_episodes == 0 {
            return Err(DatasetError::InvalidOptions("shard_episodes must be at least 1".into()));
        }
        std::fs::create_dir_all(&dir).map_err(DatasetError::io(&dir))?;
        if let (Some(parent), Some(name)) = (dir.parent(), dir.file_name().and_then(|n| n.to_str()))
        {
            // Staging directories of builds that were killed: they hold nothing anyone can
            // use (no manifest is ever written there before the swap).
            let _ = read_fs::remove_stale_temporaries(parent, Some(name));
        }
        let empty = std::fs::read_dir(&dir).map_err(DatasetError::io(&dir))?.next().is_none();
        let replacing = !empty;
        if replacing {
            if options.existing == ExistingFiles::Refuse {
                return Err(DatasetError::AlreadyExists { path: dir });
            }
            check_previous_dataset(&dir)?;
        }
        let write_dir = if replacing {
            let staging = read_fs::temporary_sibling(&dir, "staging");
            std::fs::create_dir(&staging).map_err(DatasetError::io(&staging))?;
            staging
        } else {
            dir.clone()
        };
        Ok(DatasetWriter {
            dir,
            write_dir,
            replacing,
            finished: false,
            header,
            options,
            buffers: ShardBuffers::default(),
            episodes: Vec::new(),
            shards: Vec::new(),
        })
    }

    /// The dataset directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The header every episode must fit.
    pub fn header(&self) -> &DatasetHeader {
        &self.header
    }

    /// Episodes accepted so far.
    pub fn len(&self) -> usize {
        self.episodes.len()
    }

    /// True before the first episode.
    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }

    /// Appends one episode and returns its index. The episode is checked first (shapes,
    /// finite non-negative depth, valid poses, `motion` equal to `motion_world` through
    /// the camera); a rejected episode leaves the writer as it was.
    pub fn push(&mut self, episode: &Episode) -> Result<usize> {
        self.push_parts(
            episode.rgb.view(),
            episode.depth.view(),
            episode.motion.view(),
            episode.motion_world.view(),
            episode.seed,
            &episode.description,
        )
    }

    /// Appends a copy of an episode of another dataset (to subset, merge or re-shard).
    pub fn push_view(&mut self, episode: &EpisodeView<'_>) -> Result<usize> {
        self.push_parts(
            episode.rgb,
            episode.depth,
            episode.motion,
            episode.motion_world,
            episode.record.seed,
            &episode.record.description,
        )
    }

    fn push_parts(
        &mut self,
        rgb: ArrayView3<'_, u8>,
        depth: ArrayView2<'_, f32>,
        motion: ArrayView2<'_, f32>,
        motion_world: ArrayView2<'_, f32>,
        seed: u64,
        description: &str,
    ) -> Result<usize> {
        let index = self.episodes.len();
        let image = self.header.image_size();
        let (h, w, s) = (image.height, image.width, self.header.horizon);
        let shape_checks: [(&'static str, &[usize], Vec<usize>); 4] = [
            (RGB, rgb.shape(), vec![h, w, 3]),
            (DEPTH, depth.shape(), vec![h, w]),
            (MOTION, motion.shape(), vec![s, POSE_DIM]),
            (MOTION_WORLD, motion_world.shape(), vec![s, POSE_DIM]),
        ];
        for (tensor, found, expected) in shape_checks {
            if found != expected.as_slice() {
                return Err(DatasetError::EpisodeShape {
                    episode: index,
                    tensor,
                    expected,
                    found: found.to_vec(),
                });
            }
        }
        let file = self.dir.join(shard_file_name(self.shards.len()));
        let mut problems = Vec::new();
        check_episode_values(
            &self.header.camera,
            &file,
            index,
            depth,
            motion,
            motion_world,
            &mut problems,
        );
        if let Some(problem) = problems.into_iter().next() {
            return Err(problem);
        }
        // `iter()` walks in logical (row-major) order whatever the views' strides.
        self.buffers.rgb.extend(rgb.iter());
        self.buffers.depth.extend(depth.iter());
        self.buffers.motion.extend(motion.iter());
        self.buffers.motion_world.extend(motion_world.iter());
        self.buffers.episodes += 1;
        self.episodes.push(EpisodeRecord { index, seed, description: description.to_owned() });
        if self.buffers.episodes == self.options.shard_episodes {
            self.flush_shard()?;
        }
        Ok(index)
    }

    fn flush_shard(&mut self) -> Result<()> {
        if self.buffers.episodes == 0 {
            return Ok(());
        }
        let file = shard_file_name(self.shards.len());
        let (bytes, crc32) = write_shard(
            &self.write_dir,
            &file,
            &self.buffers,
            self.header.image_size(),
            self.header.horizon,
        )?;
        let first_episode = self.shards.last().map_or(0, |s| s.first_episode + s.episodes);
        self.shards.push(ShardRecord {
            file,
            first_episode,
            episodes: self.buffers.episodes,
            bytes,
            crc32,
        });
        self.buffers.clear();
        Ok(())
    }

    /// Writes the last shard and then the manifest, and returns the manifest.
    ///
    /// # Errors
    /// [`DatasetError::Empty`] when no episode was pushed, or an I/O error.
    pub fn finish(mut self) -> Result<Manifest> {
        if self.episodes.is_empty() {
            return Err(DatasetError::Empty { path: self.dir.clone() });
        }
        self.flush_shard()?;
        let header = &self.header;
        let manifest = Manifest {
            format: FORMAT_NAME.to_owned(),
            version: FORMAT_VERSION,
            task: header.task.clone(),
            split: header.split,
            count: self.episodes.len(),
            image: header.image_size(),
            camera: header.camera,
            depth: header.depth_range,
            horizon: header.horizon,
            shards: std::mem::take(&mut self.shards),
            episodes: std::mem::take(&mut self.episodes),
        };
        let json = serde_json::to_vec_pretty(&manifest).map_err(|source| {
            DatasetError::ManifestSyntax { path: self.dir.join(MANIFEST_FILE), source }
        })?;
        read_fs::write_atomic(&self.write_dir.join(MANIFEST_FILE), &json)?;
        if self.replacing {
            read_fs::swap_dir(&self.write_dir, &self.dir, true)?;
        }
        self.finished = true;
        Ok(manifest)
    }
}

impl Drop for DatasetWriter {
    /// An unfinished replacement leaves the old dataset as it was: its staging directory
    /// goes (a killed process's is removed by the next `create` instead).
    fn drop(&mut self) {
        if self.replacing && !self.finished {
            let _ = std::fs::remove_dir_all(&self.write_dir);
        }
    }
}

/// Fails unless `dir` holds only what a dataset writer writes (the manifest, shards and
/// temporaries), so that replacing it deletes no one else's file.
fn check_previous_dataset(dir: &Path) -> Result<()> {
    for entry in std::fs::read_dir(dir).map_err(DatasetError::io(dir))? {
        let entry = entry.map_err(DatasetError::io(dir))?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let ours = (name.starts_with("shard-") && name.ends_with(".safetensors"))
            || name == MANIFEST_FILE
            || read_fs::is_temporary_name(&name).is_some();
        let regular = entry.file_type().map_err(DatasetError::io(entry.path()))?.is_file();
        if !ours || !regular {
            return Err(DatasetError::NotADataset {
                path: dir.to_path_buf(),
                file: name.into_owned(),
            });
        }
    }
    Ok(())
}
