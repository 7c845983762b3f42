//! What every index returns and the trait that lets callers swap exact for approximate search.

use std::cmp::Ordering;

use serde::{Deserialize, Serialize};

use crate::distance::Metric;
use crate::error::Result;

/// One search result: a database entry and its distance to the query.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Neighbour {
    /// Position of the entry in the database (the order vectors were added in).
    pub index: usize,
    /// Distance under the index's metric (Euclidean for [`Metric::L2`], `1 - cos` for
    /// [`Metric::Cosine`], mean squared error for the re-rank).
    pub distance: f32,
}

impl Neighbour {
    /// Total order used everywhere: by distance, then by index, so ties never depend on
    /// thread scheduling or chunking.
    #[inline]
    pub(crate) fn order(&self, other: &Self) -> Ordering {
        self.distance.total_cmp(&other.distance).then(self.index.cmp(&other.index))
    }
}

/// A k-nearest-neighbour index over f32 vectors of one dimension.
///
/// Implemented by [`crate::ExactIndex`] and [`crate::HnswIndex`], so the [`crate::Retriever`]
/// and callers can switch between exact and approximate search.
pub trait VectorSearch: Send + Sync {
    /// Dimension of every vector.
    fn dim(&self) -> usize;
    /// Number of vectors in the index.
    fn len(&self) -> usize;
    /// Whether the index holds no vectors.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// The metric distances are measured in.
    fn metric(&self) -> Metric;
    /// The `min(k, len)` nearest entries to `query`, nearest first.
    fn search(&self, query: &[f32], k: usize) -> Result<Vec<Neighbour>>;
}

/// The k smallest items seen so far, kept sorted (k is small: a linear insert beats a heap).
#[derive(Debug, Clone)]
pub(crate) struct TopK {
    k: usize,
    items: Vec<Neighbour>,
}

impl TopK {
    pub(crate) fn new(k: usize) -> Self {
        Self { k, items: Vec::with_capacity(k + 1) }
    }

    /// The distance an item must beat (or tie, with a smaller index) to enter.
    #[inline]
    fn bound(&self) -> f32 {
        if self.items.len() < self.k { f32::INFINITY } else { self.items[self.k - 1].distance }
    }

    #[inline]
    pub(crate) fn push(&mut self, candidate: Neighbour) {
        if self.k == 0 || candidate.distance > self.bound() {
            return;
        }
        if self.items.len() == self.k && candidate.order(&self.items[self.k - 1]) != Ordering::Less
        {
            return;
        }
        let at = self.items.partition_point(|item| item.order(&candidate) == Ordering::Less);
        self.items.insert(at, candidate);
        self.items.truncate(self.k);
    }

    pub(crate) fn merge(&mut self, other: TopK) {
        for item in other.items {
            self.push(item);
        }
    }

    pub(crate) fn into_sorted(self) -> Vec<Neighbour> {
        self.items
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn ties_are_broken_by_index() {
        let mut top = TopK::new(2);
        for index in [5, 3, 9, 1] {
            top.push(Neighbour { index, distance: 1.0 });
        }
        let got: Vec<usize> = top.into_sorted().iter().map(|n| n.index).collect();
        assert_eq!(got, vec![1, 3]);
    }

    #[test]
    fn zero_k_keeps_nothing() {
        let mut top = TopK::new(0);
        top.push(Neighbour { index: 0, distance: 0.0 });
        assert!(top.into_sorted().is_empty());
    }

    proptest! {
        #[test]
        fn matches_full_sort(distances in proptest::collection::vec(0u8..20, 0..60), k in 0usize..10) {
            let items: Vec<Neighbour> = distances
                .iter()
                .enumerate()
                .map(|(index, &d)| Neighbour { index, distance: f32::from(d) })
                .collect();
            // Split in two halves and merge, as the parallel scans do.
            let (left, right) = items.split_at(items.len() / 2);
            let mut a = TopK::new(k);
            left.iter().for_each(|&n| a.push(n));
            let mut b = TopK::new(k);
            right.iter().for_each(|&n| b.push(n));
            a.merge(b);
            let mut expected = items.clone();
            expected.sort_by(|x, y| x.order(y));
            expected.truncate(k);
            prop_assert_eq!(a.into_sorted(), expected);
        }
    }
}
