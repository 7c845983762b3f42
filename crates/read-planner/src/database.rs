//! The retrieval database: for each demonstration its motion, the trained encoder's image
//! features sampled along its own uv trajectory, and a global embedding for the shortlist
//! (ALGORITHMS.md section 7).

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};
use read_motion::distance::motion_features;
use read_motion::{Camera, Motion, POSE_DIM};
use read_retrieval::{
    ExactIndex, HnswIndex, Metric, Neighbour, Retriever, SamplerError, TrajectoryDatabase,
    TrajectorySampler, VectorSearch,
};
use serde::{Deserialize, Serialize};

use crate::config::RetrievalSettings;
use crate::data::TrainingSet;
use crate::error::{PlannerError, Result};
use crate::features::ImageFeatures;
use crate::model::Weights;
use crate::safetensors_io::{read_safetensors, write_safetensors};

/// Version of the database file layout.
pub const DATABASE_VERSION: u32 = 1;

/// Images encoded per network call while building a database.
const BUILD_BATCH: usize = 16;

const META_KEY: &str = "read_planner_database";

/// The shortlist index: exact for small databases, HNSW for large ones.
#[derive(Debug)]
pub enum SearchIndex {
    /// Brute force (recall 1).
    Exact(ExactIndex),
    /// Approximate, for tens of thousands of entries and more.
    Hnsw(HnswIndex),
}

impl VectorSearch for SearchIndex {
    fn dim(&self) -> usize {
        match self {
            SearchIndex::Exact(i) => i.dim(),
            SearchIndex::Hnsw(i) => i.dim(),
        }
    }
    fn len(&self) -> usize {
        match self {
            SearchIndex::Exact(i) => i.len(),
            SearchIndex::Hnsw(i) => i.len(),
        }
    }
    fn metric(&self) -> Metric {
        Metric::L2
    }
    fn search(&self, query: &[f32], k: usize) -> read_retrieval::Result<Vec<Neighbour>> {
        match self {
            SearchIndex::Exact(i) => i.search(query, k),
            SearchIndex::Hnsw(i) => i.search(query, k),
        }
    }
}

/// One retrieved demonstration.
#[derive(Debug, Clone, PartialEq)]
pub struct Retrieved {
    /// Its index in the database.
    pub index: usize,
    /// Its motion.
    pub motion: Motion,
    /// The score it won with: the trajectory-aligned feature MSE for image retrieval, the
    /// motion distance for the motion-space ("cheat", i-th NN) retrievals.
    pub score: f32,
}

#[derive(Debug, Serialize, Deserialize)]
struct DatabaseMeta {
    format_version: u32,
    camera: Camera,
}

/// Samples one image's feature map along database trajectories, in batches.
struct MapSampler {
    /// One image's spatial feature map, channels-last `[h, w, c]`, flat.
    map: Vec<f32>,
    dims: [usize; 3],
}

impl MapSampler {
    fn new(features: &ImageFeatures) -> Result<Self> {
        let spatial = features.spatial()?;
        let (b, h, w, c) = spatial.dims4()?;
        if b != 1 {
            return Err(PlannerError::InvalidInput {
                name: "features",
                reason: format!("a batch of {b} images; retrieval takes one"),
            });
        }
        let map = spatial.flatten_all()?.to_dtype(candle_core::DType::F32)?.to_vec1::<f32>()?;
        Ok(MapSampler { map, dims: [h, w, c] })
    }
}

impl TrajectorySampler for MapSampler {
    fn sample_along(&mut self, trajectory_uv: &[f32], out: &mut [f32]) -> Result<(), SamplerError> {
        self.sample_along_batch(&[trajectory_uv], out)
    }

    fn sample_along_batch(
        &mut self,
        trajectories_uv: &[&[f32]],
        out: &mut [f32],
    ) -> Result<(), SamplerError> {
        let total: usize = trajectories_uv.iter().map(|uv| uv.len() / 2).sum();
        if out.len() != total * self.dims[2] {
            return Err(SamplerError::from(format!(
                "{} slots for {total} samples of {} channels",
                out.len(),
                self.dims[2]
            )));
        }
        let mut rest = out;
        for uv in trajectories_uv {
            let (head, tail) = rest.split_at_mut(uv.len() / 2 * self.dims[2]);
            read_nets::sample_bilinear_slice(&self.map, self.dims, uv, head)
                .map_err(|e| SamplerError::from(e.to_string()))?;
            rest = tail;
        }
        Ok(())
    }
}

/// The demonstrations a planner retrieves from.
#[derive(Debug)]
pub struct RetrievalDatabase {
    camera: Camera,
    horizon: usize,
    motions: Vec<f32>,
    embeddings: Vec<f32>,
    feature_dim: usize,
    retriever: Retriever<SearchIndex>,
    motion_space: ExactIndex,
}

impl RetrievalDatabase {
    /// Encodes every image of `set` with the model's trained encoder and stores the
    /// features along each demonstration's own trajectory and the global embedding.
    pub fn build(
        weights: &Weights,
        set: &TrainingSet,
        settings: &RetrievalSettings,
    ) -> Result<Self> {
        let device = Device::Cpu;
        let mut trajectory_features = Vec::new();
        let mut embeddings = Vec::new();
        let mut feature_dim = 0;
        let indices: Vec<usize> = (0..set.len()).collect();
        for chunk in indices.chunks(BUILD_BATCH) {
            let features = ImageFeatures::encode(weights, &set.images_tensor(chunk, &device)?)?;
            let uv = set.motions_tensor(chunk, &device)?.narrow(2, 0, 2)?;
            let along = features.along(&uv)?;
            feature_dim = along.dim(2)?;
            trajectory_features.extend(along.flatten_all()?.to_vec1::<f32>()?);
            embeddings.extend(features.global_embedding()?.flatten_all()?.to_vec1::<f32>()?);
        }
        Self::from_parts(
            *set.camera(),
            set.horizon(),
            set.motions_flat().to_vec(),
            trajectory_features,
            embeddings,
            feature_dim,
            settings,
            None,
        )
    }

    // The parts of a database, as `build` computes them and `load` reads them.
    #[allow(clippy::too_many_arguments)]
    fn from_parts(
        camera: Camera,
        horizon: usize,
        motions: Vec<f32>,
        trajectory_features: Vec<f32>,
        embeddings: Vec<f32>,
        feature_dim: usize,
        settings: &RetrievalSettings,
        saved_index: Option<HnswIndex>,
    ) -> Result<Self> {
        let n = motions.len() / (horizon * POSE_DIM).max(1);
        if n == 0 || feature_dim == 0 {
            return Err(PlannerError::InvalidData("an empty retrieval database".into()));
        }
        let mut uv = Vec::with_capacity(n * horizon * 2);
        let mut features = Vec::with_capacity(n * horizon * 9);
        for m in motions.chunks_exact(horizon * POSE_DIM) {
            for pose in m.chunks_exact(POSE_DIM) {
                uv.extend_from_slice(&pose[..2]);
            }
            features.extend(motion_features(&Motion::from_flat_unchecked(m, horizon)?, &camera));
        }
        let database =
            TrajectoryDatabase::from_flat(horizon, feature_dim, uv, trajectory_features)?;
        let index = if let Some(index) = saved_index {
            SearchIndex::Hnsw(index)
        } else if n >= settings.hnsw_above {
            SearchIndex::Hnsw(HnswIndex::build(
                &embeddings,
                feature_dim,
                Metric::L2,
                settings.hnsw,
            )?)
        } else {
            SearchIndex::Exact(ExactIndex::from_vectors(&embeddings, feature_dim, Metric::L2)?)
        };
        let retriever = Retriever::new(index, database, settings.retriever)?;
        let motion_space = ExactIndex::from_vectors(
            &features,
            horizon * read_motion::distance::FEATURES_PER_POSE,
            Metric::L2,
        )?;
        Ok(RetrievalDatabase {
            camera,
            horizon,
            motions,
            embeddings,
            feature_dim,
            retriever,
            motion_space,
        })
    }

    /// Number of demonstrations.
    pub fn len(&self) -> usize {
        self.motions.len() / (self.horizon * POSE_DIM)
    }

    /// Never true for a built database.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Poses per motion.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// Features per trajectory step (the encoder's channels).
    pub fn feature_dim(&self) -> usize {
        self.feature_dim
    }

    /// The camera of the demonstrations.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// Whether the shortlist goes through an HNSW index.
    pub fn uses_hnsw(&self) -> bool {
        matches!(self.retriever.index(), SearchIndex::Hnsw(_))
    }

    /// Every motion, flat `[N, S, 10]`.
    pub(crate) fn motions_flat(&self) -> &[f32] {
        &self.motions
    }

    /// Motion `index`.
    pub fn motion(&self, index: usize) -> Result<Motion> {
        let n = self.horizon * POSE_DIM;
        let flat = self.motions.get(index * n..(index + 1) * n).ok_or_else(|| {
            PlannerError::InvalidInput {
                name: "database index",
                reason: format!("{index} is not below {}", self.len()),
            }
        })?;
        Ok(Motion::from_flat_unchecked(flat, self.horizon)?)
    }

    /// Image retrieval for one image's features (a batch of one): shortlist by global
    /// embedding, then the trajectory-aligned re-rank; the best entry.
    pub fn retrieve(&self, features: &ImageFeatures) -> Result<Retrieved> {
        let embedding = features.global_embedding()?.flatten_all()?.to_vec1::<f32>()?;
        let mut sampler = MapSampler::new(features)?;
        let best = self.retriever.retrieve(&embedding, &mut sampler, 1)?;
        let n = best
            .first()
            .ok_or_else(|| PlannerError::InvalidData("retrieval found nothing".into()))?;
        Ok(Retrieved { index: n.index, motion: self.motion(n.index)?, score: n.distance })
    }

    /// The `k` entries whose global embeddings are nearest to `embedding` (`[C]`), nearest
    /// first, each with its mean squared embedding difference (VINN's distance: the
    /// authors' mean over the embedding's dimensions). Through the shortlist index, so an
    /// HNSW database answers approximately.
    pub fn nearest_embeddings(&self, embedding: &[f32], k: usize) -> Result<Vec<(usize, f32)>> {
        if embedding.len() != self.feature_dim {
            return Err(PlannerError::InvalidInput {
                name: "embedding",
                reason: format!(
                    "{} values, the database holds {}",
                    embedding.len(),
                    self.feature_dim
                ),
            });
        }
        let found = self.retriever.index().search(embedding, k.min(self.len()))?;
        let mut out: Vec<(usize, f32)> = found
            .iter()
            .map(|n| {
                let stored =
                    &self.embeddings[n.index * self.feature_dim..(n.index + 1) * self.feature_dim];
                let d = stored.iter().zip(embedding).map(|(a, b)| (a - b) * (a - b)).sum::<f32>()
                    / self.feature_dim as f32;
                (n.index, d)
            })
            .collect();
        out.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        Ok(out)
    }

    /// The `rank`-th nearest database motion to `truth` in motion space (rank 1 is the
    /// "Cheat" retrieval of Table 2b; ranks 1, 3, 10 are Table 2a's i-th NN).
    pub fn nearest_in_motion_space(&self, truth: &Motion, rank: usize) -> Result<Retrieved> {
        if rank == 0 || rank > self.len() {
            return Err(PlannerError::InvalidInput {
                name: "rank",
                reason: format!("{rank} is not in 1..={}", self.len()),
            });
        }
        if truth.len() != self.horizon {
            return Err(PlannerError::InvalidInput {
                name: "truth",
                reason: format!("{} poses, the database has {}", truth.len(), self.horizon),
            });
        }
        let found = self.motion_space.search(&motion_features(truth, &self.camera), rank)?;
        let n = found
            .last()
            .ok_or_else(|| PlannerError::InvalidData("motion search found nothing".into()))?;
        Ok(Retrieved { index: n.index, motion: self.motion(n.index)?, score: n.distance })
    }

    /// Writes the database (motions, trajectory features, embeddings; the camera in the
    /// header) to `path`, atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        let device = Device::Cpu;
        let n = self.len();
        let db = self.retriever.database();
        let mut features = Vec::with_capacity(n * db.features_per_entry());
        for i in 0..n {
            features.extend_from_slice(db.features(i).unwrap_or_default());
        }
        let tensors = vec![
            (
                "motions".to_string(),
                Tensor::from_vec(self.motions.clone(), (n, self.horizon, POSE_DIM), &device)?,
            ),
            (
                "trajectory_features".to_string(),
                Tensor::from_vec(features, (n, self.horizon, self.feature_dim), &device)?,
            ),
            (
                "embeddings".to_string(),
                Tensor::from_vec(self.embeddings.clone(), (n, self.feature_dim), &device)?,
            ),
        ];
        let meta = DatabaseMeta { format_version: DATABASE_VERSION, camera: self.camera };
        let json = serde_json::to_string(&meta)
            .map_err(|source| PlannerError::Json { path: path.to_path_buf(), source })?;
        write_safetensors(path, &tensors, Some(HashMap::from([(META_KEY.to_string(), json)])))
    }

    /// Saves the HNSW shortlist index to the directory `path` when the database uses one;
    /// whether it did. [`load_with_index`](Self::load_with_index) reads it back.
    pub fn save_index(&self, path: &Path) -> Result<bool> {
        match self.retriever.index() {
            SearchIndex::Hnsw(index) => {
                index.save(path)?;
                Ok(true)
            }
            SearchIndex::Exact(_) => Ok(false),
        }
    }

    /// Reads a database written by [`RetrievalDatabase::save`], checking its version and
    /// that its tensors have `horizon` poses and `feature_dim` features.
    pub fn load(
        path: &Path,
        horizon: usize,
        feature_dim: usize,
        settings: &RetrievalSettings,
    ) -> Result<Self> {
        Self::load_with_index(path, horizon, feature_dim, settings, None)
    }

    /// [`load`](Self::load), with the HNSW index saved by [`save_index`](Self::save_index)
    /// at `index` instead of building one. The index is checked: its checksums (by
    /// read-retrieval), dimension, metric, size against the database, and build settings
    /// against `settings`.
    pub fn load_with_index(
        path: &Path,
        horizon: usize,
        feature_dim: usize,
        settings: &RetrievalSettings,
        index: Option<&Path>,
    ) -> Result<Self> {
        let (tensors, metadata, _) = read_safetensors(path)?;
        let json = metadata.get(META_KEY).ok_or_else(|| PlannerError::Inconsistent {
            path: path.to_path_buf(),
            reason: "not a read-planner retrieval database (no metadata)".into(),
        })?;
        let value: serde_json::Value = serde_json::from_str(json)
            .map_err(|source| PlannerError::Json { path: path.to_path_buf(), source })?;
        let version = value.get("format_version").and_then(serde_json::Value::as_u64).unwrap_or(0);
        if version != u64::from(DATABASE_VERSION) {
            return Err(PlannerError::WrongVersion {
                path: path.to_path_buf(),
                found: u32::try_from(version).unwrap_or(u32::MAX),
                supported: DATABASE_VERSION,
            });
        }
        let meta: DatabaseMeta = serde_json::from_value(value)
            .map_err(|source| PlannerError::Json { path: path.to_path_buf(), source })?;
        let get = |name: &str, tail: &[usize]| -> Result<Vec<f32>> {
            let t = tensors.get(name).ok_or_else(|| PlannerError::Inconsistent {
                path: path.to_path_buf(),
                reason: format!("missing tensor `{name}`"),
            })?;
            let n = t.dims().first().copied().unwrap_or(0);
            let mut expected = vec![n];
            expected.extend_from_slice(tail);
            if t.dims() != expected.as_slice() {
                return Err(PlannerError::ShapeMismatch {
                    path: path.to_path_buf(),
                    name: name.to_string(),
                    expected,
                    found: t.dims().to_vec(),
                });
            }
            Ok(t.to_dtype(candle_core::DType::F32)?.flatten_all()?.to_vec1::<f32>()?)
        };
        let motions = get("motions", &[horizon, POSE_DIM])?;
        let n = motions.len() / (horizon * POSE_DIM).max(1);
        let features = get("trajectory_features", &[horizon, feature_dim])?;
        let embeddings = get("embeddings", &[feature_dim])?;
        if features.len() != n * horizon * feature_dim || embeddings.len() != n * feature_dim {
            return Err(PlannerError::Inconsistent {
                path: path.to_path_buf(),
                reason:
                    "motions, trajectory features and embeddings hold different numbers of entries"
                        .into(),
            });
        }
        let saved_index = match index {
            None => None,
            Some(index_path) => {
                let index = HnswIndex::load_expecting(index_path, feature_dim, Metric::L2)?;
                let inconsistent = |reason: String| PlannerError::Inconsistent {
                    path: index_path.to_path_buf(),
                    reason,
                };
                if index.len() != n {
                    return Err(inconsistent(format!(
                        "the index holds {} entries, the database {n}",
                        index.len()
                    )));
                }
                if index.config() != settings.hnsw {
                    return Err(inconsistent(format!(
                        "built with {:?}, the model's retrieval settings say {:?}",
                        index.config(),
                        settings.hnsw
                    )));
                }
                Some(index)
            }
        };
        Self::from_parts(
            meta.camera,
            horizon,
            motions,
            features,
            embeddings,
            feature_dim,
            settings,
            saved_index,
        )
    }
}
