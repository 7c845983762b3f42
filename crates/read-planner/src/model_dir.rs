//! The model directory: everything `infer` needs, written atomically and loaded with checks.
//!
//! ```text
//! MODEL/
//!   config.json                 format version, method, preset, all hyper-parameters,
//!                               network shapes, training-data fingerprint
//!   vae.safetensors + .json     the motion VAE (READ, READ-L)
//!   reverse.safetensors + .json the task-space reverse network (READ, READ-O)
//!   latent_reverse.safetensors + .json   the latent reverse network (READ-L)
//!   database.safetensors        retrieval database: motions, trajectory features, embeddings
//!   index.hnsw/                 the database's HNSW shortlist index, when it uses one
//!                               (read-retrieval's saved index, checksummed)
//! ```
//!
//! `config.json` also records the input normalisation ([`ModelInput`]: the training data's
//! depth range and camera), which turns a raw RGB-D image into the network input.
//!
//! Weights go through read-nets' checkpoint functions, which check every tensor's name and
//! shape against the network rebuilt from `config.json`.

use std::path::{Path, PathBuf};

use candle_core::Device;
use read_dataset::{Dataset, DepthRange};
use read_motion::Camera;
use read_nets::{
    LatentReverseNet, MotionVae, NetsError, Network, ReverseNet, Trainable, load_checkpoint,
    save_checkpoint, write_atomic,
};
use serde::{Deserialize, Serialize};

use crate::config::{Method, NetworkConfigs, PlannerConfig, TrainConfig};
use crate::database::RetrievalDatabase;
use crate::error::{PlannerError, Result, io_error};
use crate::model::{Model, Weights};
use crate::planner::DiffusionPlanner;

/// Version of the model-directory layout.
pub const MODEL_FORMAT_VERSION: u32 = 1;

/// Name of the configuration file.
pub const CONFIG_FILE: &str = "config.json";
/// Name of the retrieval database file.
pub const DATABASE_FILE: &str = "database.safetensors";
/// Name of the saved HNSW index (a directory), when the database uses one.
pub const INDEX_DIR: &str = "index.hnsw";
const VAE_STEM: &str = "vae";
const REVERSE_STEM: &str = "reverse";
const LATENT_STEM: &str = "latent_reverse";

/// The contents of `config.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelManifest {
    /// [`MODEL_FORMAT_VERSION`].
    pub format_version: u32,
    /// The method (repeated from `planner` for people reading the file).
    pub method: Method,
    /// Method, preset and inference settings.
    pub planner: PlannerConfig,
    /// The training schedule.
    pub train: TrainConfig,
    /// Network shapes.
    pub networks: NetworkConfigs,
    /// Fingerprint of the training data.
    pub dataset_fingerprint: String,
    /// Entries in the retrieval database.
    pub database_entries: usize,
    /// Features per trajectory step in the database.
    pub database_feature_dim: usize,
    /// How raw images become the network input; absent in model directories written
    /// before it was recorded here (`read-cli` kept it in `training_data.json`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<ModelInput>,
    /// The saved HNSW index ([`INDEX_DIR`]), when the database uses one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hnsw_index: Option<String>,
}

/// The input normalisation of a model: what turns a raw RGB image and depth map into the
/// network input it was trained on (`read_dataset::write_network_image`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelInput {
    /// Depth (metres) mapped to 0 and 1 in the network input.
    pub depth_range: DepthRange,
    /// The camera every training image was taken with.
    pub camera: Camera,
}

impl ModelInput {
    /// The input normalisation of a dataset's images.
    pub fn of(dataset: &Dataset) -> Self {
        ModelInput { depth_range: dataset.depth_range(), camera: *dataset.camera() }
    }
}

/// Saving and loading model directories.
#[derive(Debug, Clone, Copy)]
pub struct ModelDir;

fn json_error(path: &Path) -> impl FnOnce(serde_json::Error) -> PlannerError + '_ {
    move |source| PlannerError::Json { path: path.to_path_buf(), source }
}

/// Turns read-nets' checkpoint errors into this crate's typed ones where they mean the same.
fn checkpoint_error(error: NetsError) -> PlannerError {
    match error {
        NetsError::Io { path, source } if source.kind() == std::io::ErrorKind::NotFound => {
            PlannerError::MissingFile { path }
        }
        NetsError::TensorShape { path, name, expected, found } => {
            PlannerError::ShapeMismatch { path, name, expected, found }
        }
        other => PlannerError::Nets(other),
    }
}

fn load_net<N: Network>(dir: &Path, stem: &str, cfg: &N::Config) -> Result<Trainable<N>> {
    load_checkpoint::<N>(&dir.join(stem), &Device::Cpu, Some(cfg)).map_err(checkpoint_error)
}

impl ModelDir {
    /// Writes `model` and `database` to `dir`. Everything is written into a temporary
    /// directory beside `dir` and renamed into place, so `dir` is either the old model or
    /// the complete new one.
    pub fn save(dir: &Path, model: &Model, database: &RetrievalDatabase) -> Result<()> {
        Self::save_with_input(dir, model, database, None)
    }

    /// [`save`](Self::save), recording the input normalisation the model was trained with.
    pub fn save_with_input(
        dir: &Path,
        model: &Model,
        database: &RetrievalDatabase,
        input: Option<ModelInput>,
    ) -> Result<()> {
        let name = dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "model".into());
        let parent = dir.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
        std::fs::create_dir_all(parent).map_err(io_error(parent))?;
        let tmp = parent.join(format!(".{name}.tmp-{}", std::process::id()));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(io_error(&tmp))?;
        }
        std::fs::create_dir_all(&tmp).map_err(io_error(&tmp))?;
        Self::write_contents(&tmp, model, database, input)?;
        let old = parent.join(format!(".{name}.old-{}", std::process::id()));
        if dir.exists() {
            std::fs::rename(dir, &old).map_err(io_error(dir))?;
        }
        std::fs::rename(&tmp, dir).map_err(io_error(dir))?;
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(io_error(&old))?;
        }
        Ok(())
    }

    fn write_contents(
        dir: &Path,
        model: &Model,
        database: &RetrievalDatabase,
        input: Option<ModelInput>,
    ) -> Result<()> {
        match &model.weights {
            Weights::Read { vae, reverse } => {
                save_checkpoint::<MotionVae>(
                    &dir.join(VAE_STEM),
                    &model.networks.vae,
                    &vae.varmap,
                )?;
                save_checkpoint::<ReverseNet>(
                    &dir.join(REVERSE_STEM),
                    &model.networks.reverse,
                    &reverse.varmap,
                )?;
            }
            Weights::ReadO { reverse } => {
                save_checkpoint::<ReverseNet>(
                    &dir.join(REVERSE_STEM),
                    &model.networks.reverse,
                    &reverse.varmap,
                )?;
            }
            Weights::ReadL { vae, latent } => {
                save_checkpoint::<MotionVae>(
                    &dir.join(VAE_STEM),
                    &model.networks.vae,
                    &vae.varmap,
                )?;
                save_checkpoint::<LatentReverseNet>(
                    &dir.join(LATENT_STEM),
                    &model.networks.latent,
                    &latent.varmap,
                )?;
            }
        }
        database.save(&dir.join(DATABASE_FILE))?;
        // The shortlist index is saved beside the database, so loading does not rebuild it.
        let hnsw_index = database.save_index(&dir.join(INDEX_DIR))?.then(|| INDEX_DIR.to_string());
        let manifest = ModelManifest {
            format_version: MODEL_FORMAT_VERSION,
            method: model.config.method,
            planner: model.config.clone(),
            train: model.train,
            networks: model.networks.clone(),
            dataset_fingerprint: model.fingerprint.clone(),
            database_entries: database.len(),
            database_feature_dim: database.feature_dim(),
            input,
            hnsw_index,
        };
        let path = dir.join(CONFIG_FILE);
        let json = serde_json::to_vec_pretty(&manifest).map_err(json_error(&path))?;
        write_atomic(&path, &json)?;
        Ok(())
    }

    /// Reads and checks `dir/config.json` alone.
    pub fn manifest(dir: &Path) -> Result<ModelManifest> {
        let path = dir.join(CONFIG_FILE);
        let text = std::fs::read(&path).map_err(io_error(&path))?;
        let value: serde_json::Value = serde_json::from_slice(&text).map_err(json_error(&path))?;
        let version = value.get("format_version").and_then(serde_json::Value::as_u64).unwrap_or(0);
        if version != u64::from(MODEL_FORMAT_VERSION) {
            return Err(PlannerError::WrongVersion {
                path,
                found: u32::try_from(version).unwrap_or(u32::MAX),
                supported: MODEL_FORMAT_VERSION,
            });
        }
        let manifest: ModelManifest = serde_json::from_value(value).map_err(json_error(&path))?;
        manifest.planner.validate()?;
        manifest.train.validate()?;
        manifest.networks.validate()?;
        if manifest.method != manifest.planner.method {
            return Err(PlannerError::Inconsistent {
                path,
                reason: format!(
                    "method {} differs from planner.method {}",
                    manifest.method, manifest.planner.method
                ),
            });
        }
        Ok(manifest)
    }

    /// Loads the model and its database, checking versions, weight names and shapes.
    pub fn load(dir: &Path) -> Result<(Model, RetrievalDatabase)> {
        let manifest = Self::manifest(dir)?;
        let networks = &manifest.networks;
        let weights = match manifest.method {
            Method::Read => Weights::Read {
                vae: load_net::<MotionVae>(dir, VAE_STEM, &networks.vae)?,
                reverse: load_net::<ReverseNet>(dir, REVERSE_STEM, &networks.reverse)?,
            },
            Method::ReadO => Weights::ReadO {
                reverse: load_net::<ReverseNet>(dir, REVERSE_STEM, &networks.reverse)?,
            },
            Method::ReadL => Weights::ReadL {
                vae: load_net::<MotionVae>(dir, VAE_STEM, &networks.vae)?,
                latent: load_net::<LatentReverseNet>(dir, LATENT_STEM, &networks.latent)?,
            },
        };
        let database_path = dir.join(DATABASE_FILE);
        let index_path = manifest.hnsw_index.as_deref().map(|name| dir.join(name));
        let database = RetrievalDatabase::load_with_index(
            &database_path,
            networks.horizon(),
            manifest.database_feature_dim,
            &manifest.planner.retrieval,
            index_path.as_deref(),
        )?;
        if database.len() != manifest.database_entries {
            return Err(PlannerError::Inconsistent {
                path: database_path,
                reason: format!(
                    "{} entries, config.json says {}",
                    database.len(),
                    manifest.database_entries
                ),
            });
        }
        let model = Model {
            config: manifest.planner,
            train: manifest.train,
            networks: manifest.networks,
            fingerprint: manifest.dataset_fingerprint,
            weights,
        };
        Ok((model, database))
    }

    /// The input normalisation recorded in `dir/config.json` (`None` for a model directory
    /// written before it was recorded).
    pub fn input(dir: &Path) -> Result<Option<ModelInput>> {
        Ok(Self::manifest(dir)?.input)
    }

    /// Loads a ready planner.
    pub fn load_planner(dir: &Path) -> Result<DiffusionPlanner> {
        let (model, database) = Self::load(dir)?;
        DiffusionPlanner::new(model, database)
    }

    /// The path of a model directory's database file.
    pub fn database_path(dir: &Path) -> PathBuf {
        dir.join(DATABASE_FILE)
    }
}
