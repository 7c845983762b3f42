//! The trajectory-aligned re-rank: READ's image retrieval as the authors implement it.
//!
//! The authors' `Image_Based_Retrieval_SPE` scores database entry `i` for a query image by
//! sampling the *query* image's feature map along entry `i`'s own uv trajectory and
//! comparing, by mean squared error, with entry `i`'s image features sampled along the same
//! trajectory; the entry with the smallest error is retrieved. Two images are judged similar
//! where it matters for the motion: along the path the gripper would take.
//!
//! This module is generic: features are plain f32 slices and the query image is reached
//! through the [`TrajectorySampler`] trait, so it needs no tensor library. A network crate
//! implements the trait with its feature extractor (bilinear sampling of Enc^I features at
//! each pose's (u, v)); a closure works too.

use crate::error::{Result, RetrievalError, SamplerError};
use crate::search::{Neighbour, TopK};

/// Per-entry data of the re-rank: each entry's uv trajectory (`steps` pairs `u, v` in the
/// [-1, 1] align-corners convention) and its own image features sampled along it (`steps` x
/// `feature_dim` values, step-major).
#[derive(Debug, Clone)]
pub struct TrajectoryDatabase {
    steps: usize,
    feature_dim: usize,
    trajectories: Vec<f32>,
    features: Vec<f32>,
}

impl TrajectoryDatabase {
    /// An empty database with `steps` poses per trajectory and `feature_dim` features per step.
    pub fn new(steps: usize, feature_dim: usize) -> Result<Self> {
        if steps == 0 {
            return Err(RetrievalError::ZeroDimension { what: "trajectory steps" });
        }
        if feature_dim == 0 {
            return Err(RetrievalError::ZeroDimension { what: "trajectory feature dimension" });
        }
        Ok(Self { steps, feature_dim, trajectories: Vec::new(), features: Vec::new() })
    }

    /// A database from flat arrays: `trajectories` is `[N, steps, 2]`, `features` is
    /// `[N, steps, feature_dim]`.
    pub fn from_flat(
        steps: usize,
        feature_dim: usize,
        trajectories: Vec<f32>,
        features: Vec<f32>,
    ) -> Result<Self> {
        let mut db = Self::new(steps, feature_dim)?;
        check_rows("trajectories", &trajectories, 2 * steps)?;
        check_rows("entry features", &features, steps * feature_dim)?;
        let (left, right) =
            (trajectories.len() / (2 * steps), features.len() / (steps * feature_dim));
        if left != right {
            return Err(RetrievalError::LengthMismatch {
                what: "trajectories versus entry features",
                left,
                right,
            });
        }
        db.trajectories = trajectories;
        db.features = features;
        Ok(db)
    }

    /// Appends one entry and returns its index.
    pub fn push(&mut self, trajectory_uv: &[f32], features: &[f32]) -> Result<usize> {
        if trajectory_uv.len() != 2 * self.steps {
            return Err(RetrievalError::ShapeMismatch {
                what: "trajectory",
                expected: 2 * self.steps,
                found: trajectory_uv.len(),
            });
        }
        if features.len() != self.steps * self.feature_dim {
            return Err(RetrievalError::ShapeMismatch {
                what: "entry features",
                expected: self.steps * self.feature_dim,
                found: features.len(),
            });
        }
        check_rows("trajectory", trajectory_uv, 2 * self.steps)?;
        check_rows("entry features", features, self.steps * self.feature_dim)?;
        let index = self.len();
        self.trajectories.extend_from_slice(trajectory_uv);
        self.features.extend_from_slice(features);
        Ok(index)
    }

    /// Number of entries.
    pub fn len(&self) -> usize {
        self.trajectories.len() / (2 * self.steps)
    }

    /// Whether the database is empty.
    pub fn is_empty(&self) -> bool {
        self.trajectories.is_empty()
    }

    /// Poses per trajectory.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Features per step.
    pub fn feature_dim(&self) -> usize {
        self.feature_dim
    }

    /// Values per entry's feature block: `steps * feature_dim`.
    pub fn features_per_entry(&self) -> usize {
        self.steps * self.feature_dim
    }

    /// Entry `index`'s trajectory, `[steps, 2]` (u, v), or `None` out of range.
    pub fn trajectory(&self, index: usize) -> Option<&[f32]> {
        self.trajectories.get(index * 2 * self.steps..(index + 1) * 2 * self.steps)
    }

    /// Entry `index`'s features along its trajectory, `[steps, feature_dim]`.
    pub fn features(&self, index: usize) -> Option<&[f32]> {
        let block = self.features_per_entry();
        self.features.get(index * block..(index + 1) * block)
    }
}

fn check_rows(what: &'static str, values: &[f32], row: usize) -> Result<()> {
    if !values.len().is_multiple_of(row) {
        return Err(RetrievalError::RaggedInput { what, len: values.len(), dim: row });
    }
    if let Some((i, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(RetrievalError::NonFinite { what, row: i / row, component: i % row, value });
    }
    Ok(())
}

/// Samples the *query* image's features along given uv trajectories.
///
/// `trajectory_uv` is `[steps, 2]` (u, v in [-1, 1], align-corners); `out` is
/// `[steps, feature_dim]`, step-major, matching the database's entry features. Implemented
/// for closures `FnMut(&[f32], &mut [f32]) -> Result<(), SamplerError>`.
pub trait TrajectorySampler {
    /// Samples along one trajectory.
    fn sample_along(&mut self, trajectory_uv: &[f32], out: &mut [f32]) -> Result<(), SamplerError>;

    /// Samples along several trajectories at once (`out` holds one block per trajectory, in
    /// order). Override to batch the work, e.g. into one network call; the default loops.
    fn sample_along_batch(
        &mut self,
        trajectories_uv: &[&[f32]],
        out: &mut [f32],
    ) -> Result<(), SamplerError> {
        let block = out.len() / trajectories_uv.len().max(1);
        for (trajectory, out) in trajectories_uv.iter().zip(out.chunks_exact_mut(block.max(1))) {
            self.sample_along(trajectory, out)?;
        }
        Ok(())
    }
}

impl<F> TrajectorySampler for F
where
    F: FnMut(&[f32], &mut [f32]) -> Result<(), SamplerError>,
{
    fn sample_along(&mut self, trajectory_uv: &[f32], out: &mut [f32]) -> Result<(), SamplerError> {
        self(trajectory_uv, out)
    }
}

/// Scores `candidates` (database indices; duplicates count once) by the mean squared error
/// between the query's features sampled along each candidate's trajectory and the
/// candidate's own features, and returns the `k` best, smallest error first (ties by index).
/// The sampler is called on batches of at most `batch` trajectories.
pub fn rerank<S: TrajectorySampler + ?Sized>(
    database: &TrajectoryDatabase,
    candidates: &[usize],
    sampler: &mut S,
    k: usize,
    batch: usize,
) -> Result<Vec<Neighbour>> {
    if batch == 0 {
        return Err(RetrievalError::InvalidConfig {
            field: "rerank batch",
            value: batch.to_string(),
            reason: "must be positive",
        });
    }
    let len = database.len();
    if let Some(&index) = candidates.iter().find(|&&i| i >= len) {
        return Err(RetrievalError::IndexOutOfRange { what: "re-rank candidate", index, len });
    }
    let mut unique = candidates.to_vec();
    unique.sort_unstable();
    unique.dedup();

    let block = database.features_per_entry();
    let mut top = TopK::new(k);
    let mut sampled = Vec::new();
    for group in unique.chunks(batch) {
        let trajectories: Vec<&[f32]> = group
            .iter()
            .map(|&i| database.trajectory(i).expect("candidates checked above"))
            .collect();
        sampled.clear();
        sampled.resize(group.len() * block, 0.0);
        sampler.sample_along_batch(&trajectories, &mut sampled).map_err(|source| {
            RetrievalError::Sampler { entry: group[0], batch: group.len(), source }
        })?;
        for (&entry, query_features) in group.iter().zip(sampled.chunks_exact(block)) {
            if let Some((i, &value)) =
                query_features.iter().enumerate().find(|(_, v)| !v.is_finite())
            {
                return Err(RetrievalError::NonFinite {
                    what: "sampled query features",
                    row: entry,
                    component: i,
                    value,
                });
            }
            let own = database.features(entry).expect("candidates checked above");
            let mse = crate::distance::squared_l2(query_features, own) / block as f32;
            top.push(Neighbour { index: entry, distance: mse });
        }
    }
    Ok(top.into_sorted())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A query "image" whose feature at (u, v) is `[u + v, u * v]`, and a database whose
    /// entries were sampled from slightly different images.
    fn image_features(offset: f32) -> impl FnMut(&[f32], &mut [f32]) -> Result<(), SamplerError> {
        move |uv: &[f32], out: &mut [f32]| {
            for (p, o) in uv.chunks_exact(2).zip(out.chunks_exact_mut(2)) {
                o[0] = p[0] + p[1] + offset;
                o[1] = p[0] * p[1];
            }
            Ok(())
        }
    }

    fn database() -> TrajectoryDatabase {
        let mut db = TrajectoryDatabase::new(3, 2).unwrap();
        let trajectories = [
            [0.0, 0.0, 0.5, 0.5, 1.0, 1.0],
            [-1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            [0.2, -0.4, 0.1, 0.3, -0.9, 0.9],
        ];
        // Entry i's own image is the query image shifted by offsets[i].
        let offsets = [0.3f32, 0.05, -0.2];
        for (t, &offset) in trajectories.iter().zip(&offsets) {
            let mut own = vec![0.0; 6];
            image_features(offset)(t, &mut own).unwrap();
            db.push(t, &own).unwrap();
        }
        db
    }

    #[test]
    fn scores_are_the_mse_along_each_entry_trajectory() {
        let db = database();
        let mut sampler = image_features(0.0);
        let got = rerank(&db, &[0, 1, 2], &mut sampler, 3, 2).unwrap();
        let ids: Vec<usize> = got.iter().map(|n| n.index).collect();
        assert_eq!(ids, vec![1, 2, 0]);
        // Only the first feature differs, by the offset, at each of 3 steps: MSE = d^2 / 2.
        assert!((got[0].distance - 0.05f32.powi(2) / 2.0).abs() < 1e-7);
        assert!((got[1].distance - 0.2f32.powi(2) / 2.0).abs() < 1e-7);
        assert!((got[2].distance - 0.3f32.powi(2) / 2.0).abs() < 1e-7);
    }

    #[test]
    fn candidates_restrict_the_answer_and_duplicates_count_once() {
        let db = database();
        let mut sampler = image_features(0.0);
        let got = rerank(&db, &[0, 2, 2, 0], &mut sampler, 5, 1).unwrap();
        assert_eq!(got.iter().map(|n| n.index).collect::<Vec<_>>(), vec![2, 0]);
    }

    #[test]
    fn sampler_failures_and_bad_output_are_typed_errors() {
        let db = database();
        let mut failing =
            |_: &[f32], _: &mut [f32]| -> Result<(), SamplerError> { Err("no image".into()) };
        let err = rerank(&db, &[1, 2], &mut failing, 1, 8).unwrap_err();
        assert!(matches!(err, RetrievalError::Sampler { entry: 1, batch: 2, .. }), "{err}");
        let mut nan = |_: &[f32], out: &mut [f32]| -> Result<(), SamplerError> {
            out.fill(f32::NAN);
            Ok(())
        };
        assert!(matches!(
            rerank(&db, &[0], &mut nan, 1, 8),
            Err(RetrievalError::NonFinite { row: 0, .. })
        ));
        let mut ok = image_features(0.0);
        assert!(matches!(
            rerank(&db, &[3], &mut ok, 1, 8),
            Err(RetrievalError::IndexOutOfRange { index: 3, len: 3, .. })
        ));
        assert!(matches!(
            rerank(&db, &[0], &mut ok, 1, 0),
            Err(RetrievalError::InvalidConfig { .. })
        ));
    }

    #[test]
    fn database_shapes_are_checked() {
        let mut db = TrajectoryDatabase::new(2, 3).unwrap();
        assert!(matches!(
            db.push(&[0.0; 3], &[0.0; 6]),
            Err(RetrievalError::ShapeMismatch { expected: 4, .. })
        ));
        assert!(matches!(
            db.push(&[0.0; 4], &[0.0; 5]),
            Err(RetrievalError::ShapeMismatch { expected: 6, .. })
        ));
        assert!(matches!(
            TrajectoryDatabase::from_flat(2, 3, vec![0.0; 8], vec![0.0; 6]),
            Err(RetrievalError::LengthMismatch { left: 2, right: 1, .. })
        ));
        let db = TrajectoryDatabase::from_flat(2, 3, vec![0.0; 8], vec![1.0; 12]).unwrap();
        assert_eq!(db.len(), 2);
        assert_eq!(db.features(1).unwrap().len(), 6);
        assert!(db.trajectory(2).is_none());
    }
}
