//! `manifest.json`: what a dataset holds, and where.

use std::collections::HashSet;
use std::fmt;
use std::path::Path;

use read_motion::Camera;
use serde::{Deserialize, Serialize};

use crate::{DatasetError, Result};

/// The `format` field of every manifest.
pub const FORMAT_NAME: &str = "read-dataset";

/// The newest format version this crate reads, and the one it writes.
pub const FORMAT_VERSION: u32 = 1;

/// The manifest's file name inside a dataset directory.
pub const MANIFEST_FILE: &str = "manifest.json";

/// The largest manifest read: about 400 000 episode records. Parsing takes several times
/// the file's size in memory, so a bound keeps a corrupt or hostile manifest from
/// exhausting it; a larger dataset would split into several directories.
pub const MAX_MANIFEST_BYTES: u64 = 64 << 20;

/// The largest image side accepted, in pixels (the paper uses 256).
pub const MAX_IMAGE_SIDE: usize = 8192;

/// The largest horizon accepted, in poses (the paper uses 101).
pub const MAX_HORIZON: usize = 100_000;

/// Which part of an experiment a dataset serves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// Training data (and the retrieval database).
    Train,
    /// Held out for model selection.
    Validation,
    /// Held out for the final evaluation.
    Test,
}

impl fmt::Display for Split {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Split::Train => "train",
            Split::Validation => "validation",
            Split::Test => "test",
        })
    }
}

/// Image size in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImageSize {
    /// Rows.
    pub height: usize,
    /// Columns.
    pub width: usize,
}

/// The depth range, in metres, that the network input maps to `[0, 1]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthRange {
    /// Depth mapped to 0.
    pub near: f32,
    /// Depth mapped to 1 (and the simulator's background depth).
    pub far: f32,
}

impl DepthRange {
    /// Checks `0 <= near < far`, both finite.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.near.is_finite() && self.far.is_finite() && 0.0 <= self.near && self.near < self.far
        {
            Ok(())
        } else {
            Err(format!(
                "depth range near {} / far {} must be finite with 0 <= near < far",
                self.near, self.far
            ))
        }
    }

    /// `depth` mapped linearly to `[0, 1]` (near to 0, far to 1), clamped.
    pub fn normalise(&self, depth: f32) -> f32 {
        ((depth - self.near) / (self.far - self.near)).clamp(0.0, 1.0)
    }
}

/// What every episode of a dataset shares: everything the writer needs up front.
#[derive(Clone, Debug, PartialEq)]
pub struct DatasetHeader {
    /// The task's name (e.g. `reach_target`).
    pub task: String,
    /// Train, validation or test.
    pub split: Split,
    /// The fixed camera of every image; its intrinsics give the image size.
    pub camera: Camera,
    /// Depth range for the network input.
    pub depth_range: DepthRange,
    /// Poses per motion, `S`.
    pub horizon: usize,
}

impl DatasetHeader {
    /// Image size from the camera's intrinsics.
    pub fn image_size(&self) -> ImageSize {
        ImageSize {
            height: self.camera.intrinsics.height as usize,
            width: self.camera.intrinsics.width as usize,
        }
    }

    /// Checks what the writer relies on: a task name, a camera, a depth range, `S >= 2`.
    pub fn validate(&self) -> Result<()> {
        let bad = |s: String| Err(DatasetError::InvalidHeader(s));
        if self.task.trim().is_empty() {
            return bad("task name is empty".into());
        }
        if let Err(e) = self.camera.intrinsics.validate() {
            return bad(e.to_string());
        }
        if let Err(e) = self.depth_range.validate() {
            return bad(e);
        }
        if self.horizon < 2 {
            return bad(format!("horizon {} must be at least 2 poses", self.horizon));
        }
        Ok(())
    }
}

/// One shard file and the episodes it holds.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardRecord {
    /// File name inside the dataset directory (no directories).
    pub file: String,
    /// Index of the shard's first episode in the dataset.
    pub first_episode: usize,
    /// Number of episodes in the shard.
    pub episodes: usize,
    /// File length in bytes.
    pub bytes: u64,
    /// CRC-32 (IEEE, as zlib's `crc32`) of the whole file.
    pub crc32: u32,
}

/// One episode's record.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeRecord {
    /// Position in the dataset, `0..count`.
    pub index: usize,
    /// The seed that generated the scene (for simulated data; any number otherwise).
    pub seed: u64,
    /// Free-form description of the scene.
    pub description: String,
}

/// The whole `manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`FORMAT_NAME`].
    pub format: String,
    /// Format version, at most [`FORMAT_VERSION`].
    pub version: u32,
    /// The task's name.
    pub task: String,
    /// Train, validation or test.
    pub split: Split,
    /// Number of episodes.
    pub count: usize,
    /// Image size; equal to the camera's.
    pub image: ImageSize,
    /// The fixed camera.
    pub camera: Camera,
    /// Depth range for the network input.
    pub depth: DepthRange,
    /// Poses per motion, `S`.
    pub horizon: usize,
    /// The shard files, in episode order.
    pub shards: Vec<ShardRecord>,
    /// One record per episode, in index order.
    pub episodes: Vec<EpisodeRecord>,
}

impl Manifest {
    /// Reads and checks `dir/manifest.json`: format name and version first (so that a
    /// newer version is reported as such, not as an unknown field), then the fields,
    /// then [`Manifest::check`].
    pub fn load(dir: &Path) -> Result<Manifest> {
        let path = dir.join(MANIFEST_FILE);
        let text = match read_fs::read_bounded(&path, MAX_MANIFEST_BYTES) {
            Ok(text) => text,
            Err(read_fs::FsError::Io { source, .. })
                if source.kind() == std::io::ErrorKind::NotFound =>
            {
                if !dir.is_dir() {
                    return Err(DatasetError::MissingDirectory { path: dir.to_path_buf() });
                }
                return Err(DatasetError::MissingManifest { path });
            }
            Err(e) => return Err(e.into()),
        };
        let value: serde_json::Value = serde_json::from_slice(&text)
            .map_err(|source| DatasetError::ManifestSyntax { path: path.clone(), source })?;
        crate::json::check_unique_keys(&text)
            .map_err(|detail| DatasetError::DuplicateKey { path: path.clone(), detail })?;
        let format = value.get("format").and_then(|f| f.as_str()).unwrap_or("");
        if format != FORMAT_NAME {
            return Err(DatasetError::WrongFormat { path, found: format.to_owned() });
        }
        if let Some(found) = value.get("version").and_then(|v| v.as_u64())
            && found > u64::from(FORMAT_VERSION)
        {
            return Err(DatasetError::UnsupportedVersion {
                path,
                found,
                supported: FORMAT_VERSION,
            });
        }
        let manifest: Manifest = serde_json::from_value(value)
            .map_err(|source| DatasetError::ManifestSyntax { path: path.clone(), source })?;
        manifest.check().map_err(|problem| DatasetError::InconsistentManifest { path, problem })?;
        Ok(manifest)
    }

    /// The header every episode shares.
    pub fn header(&self) -> DatasetHeader {
        DatasetHeader {
            task: self.task.clone(),
            split: self.split,
            camera: self.camera,
            depth_range: self.depth,
            horizon: self.horizon,
        }
    }

    /// Checks that the manifest agrees with itself; the message says what disagrees.
    pub fn check(&self) -> std::result::Result<(), String> {
        if self.version == 0 {
            return Err("version 0 does not exist; the first version is 1".into());
        }
        if self.count == 0 {
            return Err("count is 0: a dataset needs at least one episode".into());
        }
        if self.episodes.len() != self.count {
            return Err(format!(
                "count is {} but {} episode records are listed",
                self.count,
                self.episodes.len()
            ));
        }
        if let Some((i, e)) = self.episodes.iter().enumerate().find(|(i, e)| e.index != *i) {
            return Err(format!("episode record {i} has index {}, expected {i}", e.index));
        }
        if self.image.height.max(self.image.width) > MAX_IMAGE_SIDE {
            return Err(format!(
                "image is {}x{} (height x width); the largest side accepted is {MAX_IMAGE_SIDE} pixels",
                self.image.height, self.image.width
            ));
        }
        let k = &self.camera.intrinsics;
        if (self.image.height, self.image.width) != (k.height as usize, k.width as usize) {
            return Err(format!(
                "image is {}x{} (height x width) but the camera's intrinsics are {}x{}",
                self.image.height, self.image.width, k.height, k.width
            ));
        }
        self.depth.validate()?;
        if self.horizon < 2 || self.horizon > MAX_HORIZON {
            return Err(format!(
                "horizon {} must be at least 2 poses (and at most {MAX_HORIZON})",
                self.horizon
            ));
        }
        if self.task.trim().is_empty() {
            return Err("task name is empty".into());
        }
        let mut next = 0;
        let mut names = HashSet::new();
        for (i, shard) in self.shards.iter().enumerate() {
            if !is_plain_file_name(&shard.file) {
                return Err(format!(
                    "shard {i}: file {:?} must be a plain file name inside the dataset directory",
                    shard.file
                ));
            }
            if !names.insert(shard.file.as_str()) {
                return Err(format!("shard {i}: file {:?} is listed twice", shard.file));
            }
            if shard.first_episode != next {
                return Err(format!(
                    "shard {i} ({}) starts at episode {}, expected {next}",
                    shard.file, shard.first_episode
                ));
            }
            if shard.episodes == 0 {
                return Err(format!("shard {i} ({}) holds no episodes", shard.file));
            }
            // Counts come from the file: checked, so a huge value is an error, not a wrap.
            next = next.checked_add(shard.episodes).ok_or_else(|| {
                format!(
                    "shard {i} ({}) holds {} episodes from {}: the total overflows",
                    shard.file, shard.episodes, shard.first_episode
                )
            })?;
        }
        if next != self.count {
            return Err(format!("the shards hold {next} episodes but count is {}", self.count));
        }
        Ok(())
    }
}

/// A name with no directory part, not hidden, not `.`/`..`, not the manifest.
fn is_plain_file_name(name: &str) -> bool {
    !name.is_empty()
        && !name.starts_with('.')
        && !name.contains(['/', '\\', '\0'])
        && name != MANIFEST_FILE
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_normalisation_maps_near_far_to_unit_and_clamps() {
        let range = DepthRange { near: 0.5, far: 2.5 };
        assert_eq!(range.normalise(0.5), 0.0);
        assert_eq!(range.normalise(2.5), 1.0);
        assert_eq!(range.normalise(1.0), 0.25);
        assert_eq!(range.normalise(0.0), 0.0);
        assert_eq!(range.normalise(9.0), 1.0);
        assert!(DepthRange { near: 1.0, far: 1.0 }.validate().is_err());
        assert!(DepthRange { near: -0.1, far: 1.0 }.validate().is_err());
        assert!(DepthRange { near: 0.0, far: f32::INFINITY }.validate().is_err());
    }

    #[test]
    fn split_serialises_lowercase() {
        assert_eq!(serde_json::to_string(&Split::Validation).unwrap(), "\"validation\"");
        assert_eq!(serde_json::from_str::<Split>("\"test\"").unwrap(), Split::Test);
        assert!(serde_json::from_str::<Split>("\"Train\"").is_err());
    }

    #[test]
    fn file_names_must_stay_inside_the_directory() {
        assert!(is_plain_file_name("shard-00000.safetensors"));
        for bad in ["", "../x", "a/b", ".hidden", "..", "manifest.json", "c:\\x"] {
            assert!(!is_plain_file_name(bad), "{bad}");
        }
    }
}
