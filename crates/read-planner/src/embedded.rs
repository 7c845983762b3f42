//! The default model and observation compiled into the library (feature `embedded-model`),
//! so that a program can plan with no files at hand: `read-cli infer` with no arguments and
//! the Python package's `Planner.default()`. They are the files under `fixtures/`, made by
//! `cargo xtask fixtures`: a `small` READ model trained on read-sim's reach_target task and
//! a test image of that task it did not train on.

use std::path::{Path, PathBuf};

use crate::error::{PlannerError, Result};

/// What the embedded model is, for messages.
pub const DESCRIPTION: &str =
    "the embedded default model (READ, small preset, read-sim reach_target, 100 demonstrations)";

/// `(file name, contents)` of the model directory.
pub const MODEL_FILES: [(&str, &[u8]); 6] = [
    ("config.json", include_bytes!("../../../fixtures/default-model/config.json")),
    (
        "database.safetensors",
        include_bytes!("../../../fixtures/default-model/database.safetensors"),
    ),
    ("reverse.json", include_bytes!("../../../fixtures/default-model/reverse.json")),
    ("reverse.safetensors", include_bytes!("../../../fixtures/default-model/reverse.safetensors")),
    ("vae.json", include_bytes!("../../../fixtures/default-model/vae.json")),
    ("vae.safetensors", include_bytes!("../../../fixtures/default-model/vae.safetensors")),
];
/// The test observation's RGB image (8-bit PNG).
pub const RGB_PNG: &[u8] = include_bytes!("../../../fixtures/default-observation/rgb.png");
/// The test observation's depth image (16-bit PNG, millimetres).
pub const DEPTH_PNG: &[u8] = include_bytes!("../../../fixtures/default-observation/depth.png");

/// The name the unpacked directories' temporary names derive from.
const UNPACKED_NAME: &str = "read-cli-default-model";

/// The embedded files written out to a fresh temporary directory, removed on drop.
#[derive(Debug)]
pub struct Unpacked {
    root: PathBuf,
}

impl Unpacked {
    /// Writes the model directory and the two images under the system's temporary
    /// directory, after removing the directories that killed runs left there (a drop
    /// does not run on `kill -9`; the name records the process, so only dead ones go).
    pub fn new() -> Result<Unpacked> {
        let temp = std::env::temp_dir();
        // Best effort: a directory that cannot be cleaned only takes space.
        let _ = read_fs::remove_stale_temporaries(&temp, Some(UNPACKED_NAME));
        let root = read_fs::temporary_sibling(&temp.join(UNPACKED_NAME), "tmp");
        let unpacked = Unpacked { root };
        let model = unpacked.model();
        std::fs::create_dir_all(&model).map_err(io_error(&model))?;
        for (name, bytes) in MODEL_FILES {
            write(&model.join(name), bytes)?;
        }
        write(&unpacked.image(), RGB_PNG)?;
        write(&unpacked.depth(), DEPTH_PNG)?;
        Ok(unpacked)
    }

    /// The model directory.
    pub fn model(&self) -> PathBuf {
        self.root.join("model")
    }

    /// The RGB image (8-bit PNG).
    pub fn image(&self) -> PathBuf {
        self.root.join("rgb.png")
    }

    /// The depth image (16-bit PNG, millimetres).
    pub fn depth(&self) -> PathBuf {
        self.root.join("depth.png")
    }
}

impl Drop for Unpacked {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> PlannerError + '_ {
    move |source| PlannerError::Io { path: path.to_path_buf(), source }
}

fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(io_error(path))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_unpacked_model_loads_and_is_removed_on_drop() {
        let unpacked = Unpacked::new().unwrap();
        let root = unpacked.model().parent().unwrap().to_path_buf();
        let planner = crate::ModelDir::load_planner(&unpacked.model()).unwrap();
        assert_eq!(planner.model().config.method, crate::Method::Read);
        assert!(unpacked.image().is_file() && unpacked.depth().is_file());
        drop(unpacked);
        assert!(!root.exists(), "{} is left behind", root.display());
    }
}
