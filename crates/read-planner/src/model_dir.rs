//! The model directory: everything `infer` needs, written atomically and loaded with checks.
//!
//! ```text
//! MODEL/
//!   config.json                 format version, method, preset, all hyper-parameters,
//!                               network shapes, training-data fingerprint, checksums
//!   vae.safetensors + .json     the motion VAE (READ, READ-L)
//!   reverse.safetensors + .json the task-space reverse network (READ, READ-O, and the
//!                               baselines: R2-Diff, Deterministic, DDPM, VPSDE)
//!   latent_reverse.safetensors + .json   the latent reverse network (READ-L)
//!   guided_reverse.safetensors + .json   the reverse network with a retrieved-motion
//!                               stream (VPSDE+CG)
//!   database.safetensors        retrieval database: motions, trajectory features, embeddings
//!   index.hnsw/                 the database's HNSW shortlist index, when it uses one
//!                               (read-retrieval's saved index, checksummed by it)
//! ```
//!
//! `config.json` also records the input normalisation ([`ModelInput`]: the training data's
//! depth range and camera), which turns a raw RGB-D image into the network input, and the
//! CRC-32 of every other file, checked before anything is loaded, so a flipped byte in the
//! weights is an error instead of a different plan. Weights go through read-nets'
//! checkpoint functions, which check every tensor's name and shape against the network
//! rebuilt from `config.json`, and the method must match the weights present.
//!
//! Saving replaces only what is a model directory: an absent path, an empty directory, or a
//! directory whose `config.json` is a model manifest and that holds nothing but model files.
//! Anything else ([`ModelDir::check_replaceable`]) is refused, since replacing it would
//! delete it.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use candle_core::Device;
use read_dataset::{Dataset, DepthRange};
use read_fs::{open_regular, read_bounded, replace_dir, write_atomic};
use read_motion::Camera;
use read_nets::{
    ByolNet, EnergyNet, GuidedReverseNet, LatentReverseNet, MotionVae, NetsError, Network,
    ReverseNet, Trainable, load_checkpoint, save_checkpoint,
};
use serde::{Deserialize, Serialize};

use crate::config::{Method, NetworkConfigs, PlannerConfig};
use crate::database::RetrievalDatabase;
use crate::error::{PlannerError, Result, io_error};
use crate::model::{Model, TrainingRecord, Weights};
use crate::planner::DiffusionPlanner;

/// Version of the model-directory layout.
pub const MODEL_FORMAT_VERSION: u32 = 2;

/// Name of the configuration file.
pub const CONFIG_FILE: &str = "config.json";
/// Name of the retrieval database file.
pub const DATABASE_FILE: &str = "database.safetensors";
/// Name of the saved HNSW index (a directory), when the database uses one.
pub const INDEX_DIR: &str = "index.hnsw";
/// Where `read-cli` kept the input normalisation before the manifest recorded it; still a
/// model file when an old model directory is replaced.
const LEGACY_TRAINING_DATA_FILE: &str = "training_data.json";
const VAE_STEM: &str = "vae";
const REVERSE_STEM: &str = "reverse";
const LATENT_STEM: &str = "latent_reverse";
const GUIDED_STEM: &str = "guided_reverse";
const ENERGY_STEM: &str = "energy";
const BYOL_STEM: &str = "byol";
/// Every network stem a model directory may hold.
const STEMS: [&str; 6] = [VAE_STEM, REVERSE_STEM, LATENT_STEM, GUIDED_STEM, ENERGY_STEM, BYOL_STEM];
/// The largest `config.json` read: a real one is a few kilobytes.
pub const MAX_CONFIG_BYTES: u64 = 1 << 20;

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
    /// How the model was trained (data: see [`TrainingRecord`]).
    pub train: TrainingRecord,
    /// Network shapes.
    pub networks: NetworkConfigs,
    /// Fingerprint of the training data.
    pub dataset_fingerprint: String,
    /// Entries in the retrieval database.
    pub database_entries: usize,
    /// Features per trajectory step in the database.
    pub database_feature_dim: usize,
    /// How raw images become the network input; absent when the model was saved without
    /// it ([`ModelDir::save`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<ModelInput>,
    /// The saved HNSW index ([`INDEX_DIR`]), when the database uses one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hnsw_index: Option<String>,
    /// CRC-32 of every other plain file of the directory, by file name.
    pub crc32: BTreeMap<String, u32>,
}

/// The input a model was trained on: its task, and the normalisation that turns a raw RGB
/// image and depth map into the network input (`read_dataset::write_network_image`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelInput {
    /// The training data's task (its manifest's), so that data of another task can be
    /// pointed out.
    pub task: String,
    /// Depth (metres) mapped to 0 and 1 in the network input.
    pub depth_range: DepthRange,
    /// The camera every training image was taken with.
    pub camera: Camera,
}

impl ModelInput {
    /// The input normalisation of a dataset's images.
    pub fn of(dataset: &Dataset) -> Self {
        ModelInput {
            task: dataset.manifest().task.clone(),
            depth_range: dataset.depth_range(),
            camera: *dataset.camera(),
        }
    }
}

/// The weight stems `method` uses.
fn stems_of(method: Method) -> &'static [&'static str] {
    match method {
        Method::Read => &[VAE_STEM, REVERSE_STEM],
        Method::ReadO => &[REVERSE_STEM],
        Method::ReadL => &[VAE_STEM, LATENT_STEM],
        // The baselines train READ's task-space reverse network alone.
        Method::R2Diff | Method::Deterministic | Method::Ddpm | Method::Vpsde => &[REVERSE_STEM],
        Method::VpsdeCg => &[GUIDED_STEM],
        Method::DmoEbm => &[ENERGY_STEM],
        Method::Vinn => &[BYOL_STEM],
    }
}

/// CRC-32 of a whole file, read in blocks (weights can be large).
fn file_crc32(path: &Path) -> Result<u32> {
    let mut file = open_regular(path).map_err(|e| match e {
        read_fs::FsError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            PlannerError::MissingFile { path: path.to_path_buf() }
        }
        other => other.into(),
    })?;
    let mut hasher = crc32fast::Hasher::new();
    let mut block = vec![0u8; 1 << 20];
    loop {
        let n = file.read(&mut block).map_err(io_error(path))?;
        if n == 0 {
            return Ok(hasher.finalize());
        }
        hasher.update(&block[..n]);
    }
}

/// A name with no directory part that is not hidden.
fn is_plain_name(name: &str) -> bool {
    !name.is_empty() && !name.starts_with('.') && !name.contains(['/', '\\', '\0'])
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
    /// Writes `model` and `database` to `dir`. Everything is written into a staging
    /// directory beside `dir` and swapped into place, so `dir` is either the old model or
    /// the complete new one. `dir` must be replaceable ([`check_replaceable`]).
    ///
    /// [`check_replaceable`]: Self::check_replaceable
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
        Self::check_replaceable(dir, &[])?;
        replace_dir(dir, |staging| Self::write_into(staging, model, database, input, &[]))
    }

    /// Writes the model into the empty directory `dir`, with `extra` files (name, contents)
    /// covered by its checksums. For a caller that adds more (a nested model directory)
    /// and swaps the whole into place itself ([`read_fs::replace_dir`]).
    pub fn write_into(
        dir: &Path,
        model: &Model,
        database: &RetrievalDatabase,
        input: Option<ModelInput>,
        extra: &[(&str, &[u8])],
    ) -> Result<()> {
        for (name, _) in extra {
            if !is_plain_name(name) || Self::is_model_file(name) {
                return Err(PlannerError::InvalidInput {
                    name: "extra file",
                    reason: format!("{name:?} is not a free plain file name in a model directory"),
                });
            }
        }
        Self::write_contents(dir, model, database, input, extra)
    }

    /// Whether `name` is a file the model itself writes.
    fn is_model_file(name: &str) -> bool {
        name == CONFIG_FILE
            || name == DATABASE_FILE
            || name == LEGACY_TRAINING_DATA_FILE
            || STEMS
                .iter()
                .any(|s| name == format!("{s}.safetensors") || name == format!("{s}.json"))
    }

    /// Fails unless saving a model at `dir` deletes nothing but a model: `dir` is absent,
    /// an empty directory, or a model directory (its `config.json` says so) holding only
    /// model files, the files its manifest lists, and what the caller itself writes there
    /// (`also`: file names, or names of model directories nested inside, checked the same
    /// way).
    pub fn check_replaceable(dir: &Path, also: &[&str]) -> Result<()> {
        let refuse =
            |reason: String| PlannerError::WouldReplace { path: dir.to_path_buf(), reason };
        let meta = match std::fs::symlink_metadata(dir) {
            Ok(meta) => meta,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(source) => return Err(PlannerError::Io { path: dir.to_path_buf(), source }),
        };
        if !meta.is_dir() {
            return Err(refuse(
                "it exists and is not a directory: refusing to replace it with a model".into(),
            ));
        }
        let mut entries = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(io_error(dir))? {
            let entry = entry.map_err(io_error(dir))?;
            let kind = entry.file_type().map_err(io_error(dir))?;
            entries.push((entry.file_name().to_string_lossy().into_owned(), kind));
        }
        if entries.is_empty() {
            return Ok(());
        }
        let config = dir.join(CONFIG_FILE);
        let listed: Option<serde_json::Value> = read_bounded(&config, MAX_CONFIG_BYTES)
            .ok()
            .and_then(|bytes| serde_json::from_slice(&bytes).ok())
            .filter(|v: &serde_json::Value| {
                v.get("format_version").is_some_and(serde_json::Value::is_u64)
                    && v.get("method").is_some()
                    && v.get("networks").is_some()
            });
        let Some(listed) = listed else {
            return Err(refuse(
                "it is a directory holding files but no read-rs model manifest (config.json): \
                 refusing to replace (and so delete) it; choose another directory"
                    .into(),
            ));
        };
        let in_manifest = |name: &str| listed.get("crc32").and_then(|c| c.get(name)).is_some();
        for (name, kind) in entries {
            let known = if kind.is_file() {
                Self::is_model_file(&name) || in_manifest(&name) || also.contains(&name.as_str())
            } else if kind.is_dir() && name == INDEX_DIR {
                true
            } else if kind.is_dir() && also.contains(&name.as_str()) {
                Self::check_replaceable(&dir.join(&name), &[])?;
                true
            } else {
                false
            };
            if !known {
                return Err(refuse(format!(
                    "the model directory also holds `{name}`, which is not part of a model: \
                     refusing to replace (and so delete) it; move it away or choose another \
                     directory"
                )));
            }
        }
        Ok(())
    }

    fn write_contents(
        dir: &Path,
        model: &Model,
        database: &RetrievalDatabase,
        input: Option<ModelInput>,
        extra: &[(&str, &[u8])],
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
            Weights::ReadO { reverse } | Weights::Baseline { reverse, .. } => {
                save_checkpoint::<ReverseNet>(
                    &dir.join(REVERSE_STEM),
                    &model.networks.reverse,
                    &reverse.varmap,
                )?;
            }
            Weights::Guided { reverse } => {
                save_checkpoint::<GuidedReverseNet>(
                    &dir.join(GUIDED_STEM),
                    &model.networks.reverse,
                    &reverse.varmap,
                )?;
            }
            Weights::Energy { energy } => {
                save_checkpoint::<EnergyNet>(
                    &dir.join(ENERGY_STEM),
                    &model.networks.reverse,
                    &energy.varmap,
                )?;
            }
            Weights::Vinn { byol } => {
                save_checkpoint::<ByolNet>(
                    &dir.join(BYOL_STEM),
                    &model.networks.reverse,
                    &byol.varmap,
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
        for (name, bytes) in extra {
            write_atomic(&dir.join(name), bytes)?;
        }
        let mut crc32 = BTreeMap::new();
        for entry in std::fs::read_dir(dir).map_err(io_error(dir))? {
            let entry = entry.map_err(io_error(dir))?;
            let name = entry.file_name().to_string_lossy().into_owned();
            // The index directory is checked by read-retrieval's own checksums.
            if name != CONFIG_FILE && is_plain_name(&name) && entry.path().is_file() {
                crc32.insert(name, file_crc32(&entry.path())?);
            }
        }
        let manifest = ModelManifest {
            format_version: MODEL_FORMAT_VERSION,
            method: model.config.method,
            planner: model.config.clone(),
            train: model.train.clone(),
            networks: model.networks.clone(),
            dataset_fingerprint: model.fingerprint.clone(),
            database_entries: database.len(),
            database_feature_dim: database.feature_dim(),
            input,
            hnsw_index,
            crc32,
        };
        let path = dir.join(CONFIG_FILE);
        let json = serde_json::to_vec_pretty(&manifest).map_err(json_error(&path))?;
        write_atomic(&path, &json)?;
        Ok(())
    }

    /// Reads and checks `dir/config.json` alone.
    pub fn manifest(dir: &Path) -> Result<ModelManifest> {
        let path = dir.join(CONFIG_FILE);
        let text = read_bounded(&path, MAX_CONFIG_BYTES).map_err(|e| match e {
            read_fs::FsError::Io { source, .. } => io_error(&path)(source),
            other => other.into(),
        })?;
        let mut value: serde_json::Value =
            serde_json::from_slice(&text).map_err(json_error(&path))?;
        let version = value.get("format_version").and_then(serde_json::Value::as_u64).unwrap_or(0);
        if version != u64::from(MODEL_FORMAT_VERSION) {
            return Err(PlannerError::WrongVersion {
                path,
                found: u32::try_from(version).unwrap_or(u32::MAX),
                supported: MODEL_FORMAT_VERSION,
            });
        }
        crate::retired::strip(&mut value, "planner")
            .map_err(|reason| PlannerError::Inconsistent { path: path.clone(), reason })?;
        let manifest: ModelManifest = serde_json::from_value(value).map_err(json_error(&path))?;
        manifest.planner.validate()?;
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
        if let Some(name) = manifest.hnsw_index.as_deref().filter(|n| *n != INDEX_DIR) {
            // Only the one name, so a manifest cannot point the loader outside the directory.
            return Err(PlannerError::Inconsistent {
                path,
                reason: format!(
                    "hnsw_index is {name:?}; a model directory's index is {INDEX_DIR:?}"
                ),
            });
        }
        Ok(manifest)
    }

    /// Checks that the directory holds exactly the weights of the manifest's method and
    /// that every file's CRC-32 is the one recorded.
    pub fn verify_files(dir: &Path, manifest: &ModelManifest) -> Result<()> {
        let config = dir.join(CONFIG_FILE);
        let expected = stems_of(manifest.method);
        for stem in STEMS {
            let weights = format!("{stem}.safetensors");
            let used = expected.contains(&stem);
            let present = dir.join(&weights).exists();
            // Both files of a network are read, so both must be checked.
            for file in [weights.clone(), format!("{stem}.json")] {
                if used && !manifest.crc32.contains_key(&file) {
                    return Err(PlannerError::Inconsistent {
                        path: config.clone(),
                        reason: format!(
                            "the method is {} but no checksum is listed for {file}",
                            manifest.method
                        ),
                    });
                }
            }
            if !used && (present || manifest.crc32.contains_key(&weights)) {
                return Err(PlannerError::Inconsistent {
                    path: config.clone(),
                    reason: format!(
                        "the method is {}, but the directory holds {weights}, the weights of another method \
                         (was config.json edited or copied from another model?)",
                        manifest.method
                    ),
                });
            }
        }
        if !manifest.crc32.contains_key(DATABASE_FILE) {
            return Err(PlannerError::Inconsistent {
                path: config,
                reason: format!("no checksum is listed for {DATABASE_FILE}"),
            });
        }
        for (name, &expected) in &manifest.crc32 {
            if !is_plain_name(name) || name == CONFIG_FILE {
                return Err(PlannerError::Inconsistent {
                    path: config,
                    reason: format!("crc32 lists {name:?}, which is not a file of the directory"),
                });
            }
            let path = dir.join(name);
            let found = file_crc32(&path)?;
            if found != expected {
                return Err(PlannerError::Checksum { path, expected, found });
            }
        }
        Ok(())
    }

    /// Loads the model and its database, checking versions, checksums, weight names and
    /// shapes.
    pub fn load(dir: &Path) -> Result<(Model, RetrievalDatabase)> {
        let manifest = Self::manifest(dir)?;
        Self::verify_files(dir, &manifest)?;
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
            Method::VpsdeCg => Weights::Guided {
                reverse: load_net::<GuidedReverseNet>(dir, GUIDED_STEM, &networks.reverse)?,
            },
            Method::DmoEbm => Weights::Energy {
                energy: load_net::<EnergyNet>(dir, ENERGY_STEM, &networks.reverse)?,
            },
            Method::Vinn => {
                Weights::Vinn { byol: load_net::<ByolNet>(dir, BYOL_STEM, &networks.reverse)? }
            }
            method @ (Method::R2Diff | Method::Deterministic | Method::Ddpm | Method::Vpsde) => {
                Weights::Baseline {
                    method,
                    reverse: load_net::<ReverseNet>(dir, REVERSE_STEM, &networks.reverse)?,
                }
            }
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

    /// The input normalisation recorded in `dir/config.json` (`None` for a model saved
    /// without it).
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
