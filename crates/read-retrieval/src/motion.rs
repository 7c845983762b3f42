//! Motion-space neighbours for READ's training augmentation (ALGORITHMS.md sections 1, 5).
//!
//! Training pairs each demonstration with one of its K nearest *other* demonstrations under
//! the motion distance: the L2 distance between motion feature vectors (camera-frame xyz of
//! every pose, then 0.1 x the 6D rotation of every pose; `read_motion::distance::
//! motion_features` computes them). The query itself is excluded by index, so exact
//! duplicates of it elsewhere in the database remain valid neighbours.
//!
//! Databases are tens of thousands of motions, so the neighbour lists are computed once,
//! exactly, with the blocked parallel scan of [`ExactIndex`], and kept.

use read_motion::distance::motion_features;
use read_motion::{Camera, Motion};

use crate::distance::Metric;
use crate::error::{Result, RetrievalError};
use crate::exact::ExactIndex;
use crate::search::Neighbour;

/// The K nearest other motions of every database motion, precomputed exactly.
#[derive(Debug, Clone)]
pub struct MotionIndex {
    features: ExactIndex,
    k: usize,
    neighbours: Vec<u32>,
    distances: Vec<f32>,
}

impl MotionIndex {
    /// Builds the index from motion feature vectors (a flat array of rows of `feature_dim`),
    /// computing the `k` nearest other motions of each. Needs at least one motion and
    /// `k < number of motions`.
    pub fn build(features: &[f32], feature_dim: usize, k: usize) -> Result<Self> {
        let features = ExactIndex::from_vectors(features, feature_dim, Metric::L2)?;
        let len = features.len();
        if len > u32::MAX as usize {
            return Err(RetrievalError::InvalidConfig {
                field: "motion count",
                value: len.to_string(),
                reason: "at most u32::MAX motions",
            });
        }
        if len == 0 {
            return Err(RetrievalError::EmptyDatabase { what: "motion index" });
        }
        if k >= len {
            return Err(RetrievalError::NotEnoughEntries {
                requested: k,
                available: len.saturating_sub(1),
            });
        }
        let lists = features.neighbours_of_entries(k);
        let mut neighbours = Vec::with_capacity(len * k);
        let mut distances = Vec::with_capacity(len * k);
        for list in lists {
            debug_assert_eq!(list.len(), k);
            neighbours.extend(list.iter().map(|n| n.index as u32));
            distances.extend(list.iter().map(|n| n.distance));
        }
        Ok(Self { features, k, neighbours, distances })
    }

    /// Builds the index from motions seen by one camera, with features from
    /// [`read_motion::distance::motion_features`]. Every motion must have the same number of
    /// poses.
    pub fn from_motions(motions: &[Motion], camera: &Camera, k: usize) -> Result<Self> {
        let Some(first) = motions.first() else {
            return Err(RetrievalError::EmptyDatabase { what: "motion index" });
        };
        let expected = first.len();
        let mut features = Vec::new();
        for (motion, m) in motions.iter().enumerate() {
            if m.len() != expected {
                return Err(RetrievalError::HorizonMismatch { motion, expected, found: m.len() });
            }
            features.extend(motion_features(m, camera));
        }
        let feature_dim = features.len() / motions.len();
        Self::build(&features, feature_dim, k)
    }

    /// The features of an arbitrary motion, as this index compares them (for
    /// [`nearest_to`](Self::nearest_to)).
    pub fn features_of(motion: &Motion, camera: &Camera) -> Vec<f32> {
        motion_features(motion, camera)
    }

    /// Number of motions.
    pub fn len(&self) -> usize {
        self.features.len()
    }

    /// Whether there are no motions.
    pub fn is_empty(&self) -> bool {
        self.features.is_empty()
    }

    /// Neighbours kept per motion.
    pub fn k(&self) -> usize {
        self.k
    }

    /// Length of a motion feature vector.
    pub fn feature_dim(&self) -> usize {
        self.features.dim()
    }

    /// The `k` nearest other motions of motion `motion`, nearest first.
    pub fn neighbours(&self, motion: usize) -> Result<&[u32]> {
        let range = self.range(motion)?;
        Ok(&self.neighbours[range])
    }

    /// Their motion distances, in the same order.
    pub fn neighbour_distances(&self, motion: usize) -> Result<&[f32]> {
        let range = self.range(motion)?;
        Ok(&self.distances[range])
    }

    /// The nearest database motions to an arbitrary motion (its feature vector), nearest
    /// first: the "cheat" retrieval of the paper's Table 2b (the database motion nearest the
    /// ground truth) and its i-th-nearest variants (Table 2a) are entries of this list.
    pub fn nearest_to(&self, features: &[f32], k: usize) -> Result<Vec<Neighbour>> {
        self.features.search(features, k)
    }

    fn range(&self, motion: usize) -> Result<std::ops::Range<usize>> {
        if motion >= self.len() {
            return Err(RetrievalError::IndexOutOfRange {
                what: "motion",
                index: motion,
                len: self.len(),
            });
        }
        Ok(motion * self.k..(motion + 1) * self.k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};
    use read_motion::Pose;

    fn camera() -> Camera {
        Camera::look_at(
            Point3::new(1.3, 0.0, 0.8),
            Point3::new(0.45, 0.0, 0.1),
            Vector3::z(),
            45.0,
            64,
            64,
        )
        .unwrap()
    }

    /// A straight-line motion of `s` poses from (u0, 0) rightwards at depth `z`, identity-like rotation.
    fn line(u0: f64, z: f64, s: usize) -> Motion {
        let poses = (0..s)
            .map(|i| Pose {
                u: u0 + 0.01 * i as f64,
                v: 0.0,
                z,
                rot6d: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
                grip: 1.0,
            })
            .collect();
        Motion::new(poses).unwrap()
    }

    #[test]
    fn motions_are_compared_by_the_read_motion_distance() {
        let camera = camera();
        let motions = [line(0.0, 1.0, 5), line(0.02, 1.0, 5), line(0.5, 1.0, 5), line(0.0, 1.5, 5)];
        let index = MotionIndex::from_motions(&motions, &camera, 3).unwrap();
        assert_eq!(index.feature_dim(), 5 * 9);
        for i in 0..motions.len() {
            let ids = index.neighbours(i).unwrap();
            let distances = index.neighbour_distances(i).unwrap();
            for (&j, &d) in ids.iter().zip(distances) {
                let expected = read_motion::distance::motion_distance(
                    &motions[i],
                    &motions[j as usize],
                    &camera,
                )
                .unwrap();
                assert!((f64::from(d) - expected).abs() < 1e-5, "{i}->{j}: {d} vs {expected}");
            }
        }
        assert_eq!(index.neighbours(0).unwrap()[0], 1);
        let query = MotionIndex::features_of(&line(0.49, 1.0, 5), &camera);
        assert_eq!(index.nearest_to(&query, 1).unwrap()[0].index, 2);
        let err = MotionIndex::from_motions(&[line(0.0, 1.0, 5), line(0.0, 1.0, 4)], &camera, 1)
            .unwrap_err();
        assert!(
            matches!(err, RetrievalError::HorizonMismatch { motion: 1, expected: 5, found: 4 }),
            "{err}"
        );
    }

    #[test]
    fn neighbours_on_a_line_exclude_the_motion_itself() {
        // Motions at 0, 1, 3, 7 on a line (1-D features).
        let index = MotionIndex::build(&[0.0, 1.0, 3.0, 7.0], 1, 2).unwrap();
        assert_eq!(index.neighbours(0).unwrap(), &[1, 2]);
        assert_eq!(index.neighbours(1).unwrap(), &[0, 2]);
        assert_eq!(index.neighbours(2).unwrap(), &[1, 0]);
        assert_eq!(index.neighbours(3).unwrap(), &[2, 1]);
        assert_eq!(index.neighbour_distances(3).unwrap(), &[4.0, 6.0]);
        for motion in 0..4 {
            assert!(!index.neighbours(motion).unwrap().contains(&(motion as u32)));
        }
    }

    #[test]
    fn duplicates_of_the_query_are_kept() {
        let index = MotionIndex::build(&[2.0, 2.0, 2.0, 9.0, 9.0], 1, 2).unwrap();
        assert_eq!(index.neighbours(0).unwrap(), &[1, 2]);
        assert_eq!(index.neighbour_distances(0).unwrap(), &[0.0, 0.0]);
        assert_eq!(index.neighbours(3).unwrap()[0], 4);
    }

    #[test]
    fn too_many_neighbours_or_bad_index_are_errors() {
        assert!(matches!(
            MotionIndex::build(&[0.0, 1.0], 1, 2),
            Err(RetrievalError::NotEnoughEntries { requested: 2, available: 1 })
        ));
        assert!(matches!(MotionIndex::build(&[], 1, 0), Err(RetrievalError::EmptyDatabase { .. })));
        let index = MotionIndex::build(&[0.0, 1.0], 1, 1).unwrap();
        assert!(matches!(
            index.neighbours(2),
            Err(RetrievalError::IndexOutOfRange { index: 2, len: 2, .. })
        ));
        assert_eq!(index.nearest_to(&[0.9], 2).unwrap()[0].index, 1);
    }
}
