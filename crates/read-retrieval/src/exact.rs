//! Exact (brute-force) k-nearest-neighbour search: the recall reference for the HNSW index
//! and the right choice for databases of up to some tens of thousands of entries.
//!
//! The scan is blocked for cache reuse and split over rayon threads: a block of queries is
//! compared against a tile of database rows that fits in L1, so each row is read from memory
//! once per query block rather than once per query. The work is a grid of (query block x
//! database chunk) tasks, sized so even a single query keeps every thread busy; per-chunk
//! top-k lists are merged with a total order (distance, then index), so the answer does not
//! depend on the number of threads.

use rayon::prelude::*;

use crate::distance::{
    self, Metric, prepare_in_place, prepare_rows, validate_rows, validate_vector,
};
use crate::error::{Result, RetrievalError};
use crate::search::{Neighbour, TopK, VectorSearch};

/// Queries compared together against each database tile.
const QUERY_BLOCK: usize = 8;
/// Database rows per tile (64 rows of dimension 256 are 64 KiB: one L2-resident tile).
const TILE_ROWS: usize = 64;
/// Smallest database chunk worth a task of its own.
const MIN_CHUNK_ROWS: usize = 2048;

/// Exact k-NN over f32 vectors under [`Metric::L2`] or [`Metric::Cosine`].
///
/// Vectors are stored flat, row after row, in their prepared form (unit length for cosine).
#[derive(Debug, Clone)]
pub struct ExactIndex {
    dim: usize,
    metric: Metric,
    vectors: Vec<f32>,
}

impl ExactIndex {
    /// An empty index for vectors of dimension `dim`.
    pub fn new(dim: usize, metric: Metric) -> Result<Self> {
        if dim == 0 {
            return Err(RetrievalError::ZeroDimension { what: "exact index" });
        }
        Ok(Self { dim, metric, vectors: Vec::new() })
    }

    /// An index over `vectors`, a flat array of rows of dimension `dim`; entry `i` is row `i`.
    pub fn from_vectors(vectors: &[f32], dim: usize, metric: Metric) -> Result<Self> {
        validate_rows("exact index vectors", vectors, dim, metric)?;
        Ok(Self { dim, metric, vectors: prepare_rows(vectors, dim, metric) })
    }

    /// Appends one vector and returns its index.
    pub fn add(&mut self, vector: &[f32]) -> Result<usize> {
        validate_vector("added vector", vector, self.dim, self.metric)?;
        let index = self.len();
        let start = self.vectors.len();
        self.vectors.extend_from_slice(vector);
        prepare_in_place(&mut self.vectors[start..], self.metric);
        Ok(index)
    }

    /// Dimension of every vector.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Number of vectors.
    pub fn len(&self) -> usize {
        self.vectors.len() / self.dim
    }

    /// Whether the index is empty.
    pub fn is_empty(&self) -> bool {
        self.vectors.is_empty()
    }

    /// The metric.
    pub fn metric(&self) -> Metric {
        self.metric
    }

    /// Entry `index` in its stored form (unit length under cosine), or `None` out of range.
    pub fn vector(&self, index: usize) -> Option<&[f32]> {
        self.vectors.get(index * self.dim..(index + 1) * self.dim)
    }

    /// All stored vectors, row after row.
    pub fn vectors(&self) -> &[f32] {
        &self.vectors
    }

    /// The `min(k, len)` nearest entries to `query`, nearest first.
    pub fn search(&self, query: &[f32], k: usize) -> Result<Vec<Neighbour>> {
        let query = self.prepare_query("query", query)?;
        Ok(self.scan(&query, k, |_| None).pop().unwrap_or_default())
    }

    /// As [`search`](Self::search), but entry `excluded` is never returned (the query's own
    /// entry when the query is a database member). Only that index is skipped: other entries
    /// at distance zero (duplicates) are still neighbours.
    pub fn search_excluding(
        &self,
        query: &[f32],
        k: usize,
        excluded: usize,
    ) -> Result<Vec<Neighbour>> {
        let query = self.prepare_query("query", query)?;
        Ok(self.scan(&query, k, |_| Some(excluded)).pop().unwrap_or_default())
    }

    /// The nearest entries to each of several queries (a flat array of rows), in query order.
    pub fn search_batch(&self, queries: &[f32], k: usize) -> Result<Vec<Vec<Neighbour>>> {
        validate_rows("query batch", queries, self.dim, self.metric)?;
        let queries = prepare_rows(queries, self.dim, self.metric);
        Ok(self.scan(&queries, k, |_| None))
    }

    /// The `k` nearest other entries of every entry (entry `i` excluded from its own list).
    pub(crate) fn neighbours_of_entries(&self, k: usize) -> Vec<Vec<Neighbour>> {
        self.scan(&self.vectors, k, Some)
    }

    fn prepare_query(&self, what: &'static str, query: &[f32]) -> Result<Vec<f32>> {
        validate_vector(what, query, self.dim, self.metric)?;
        let mut query = query.to_vec();
        prepare_in_place(&mut query, self.metric);
        Ok(query)
    }

    /// The blocked, parallel scan behind every search. `queries` are prepared rows;
    /// `excluded(q)` names the entry query `q` must skip.
    fn scan(
        &self,
        queries: &[f32],
        k: usize,
        excluded: impl Fn(usize) -> Option<usize> + Sync,
    ) -> Vec<Vec<Neighbour>> {
        let dim = self.dim;
        let n_queries = queries.len() / dim;
        let n_rows = self.len();
        let k = k.min(n_rows);
        if n_queries == 0 {
            return Vec::new();
        }
        let query_blocks = n_queries.div_ceil(QUERY_BLOCK);
        let threads = rayon::current_num_threads().max(1);
        let max_chunks = n_rows.div_ceil(MIN_CHUNK_ROWS).max(1);
        let chunks = (4 * threads).div_ceil(query_blocks).clamp(1, max_chunks);
        let chunk_rows = n_rows.div_ceil(chunks).max(1);
        let use_avx2 = distance::has_avx2();

        let partial: Vec<Vec<TopK>> = (0..query_blocks * chunks)
            .into_par_iter()
            .map(|task| {
                let (block, chunk) = (task / chunks, task % chunks);
                let q_start = block * QUERY_BLOCK;
                let q_end = (q_start + QUERY_BLOCK).min(n_queries);
                let block_queries = &queries[q_start * dim..q_end * dim];
                let skip: Vec<Option<usize>> = (q_start..q_end).map(&excluded).collect();
                let r_start = (chunk * chunk_rows).min(n_rows);
                let r_end = (r_start + chunk_rows).min(n_rows);
                let rows = &self.vectors[r_start * dim..r_end * dim];
                let mut tops: Vec<TopK> = (q_start..q_end).map(|_| TopK::new(k)).collect();
                scan_rows(use_avx2, dim, block_queries, &skip, rows, r_start, &mut tops);
                tops
            })
            .collect();

        let mut results = Vec::with_capacity(n_queries);
        for block in partial.chunks(chunks) {
            let mut merged = block[0].clone();
            for other in &block[1..] {
                for (top, part) in merged.iter_mut().zip(other.iter().cloned()) {
                    top.merge(part);
                }
            }
            for top in merged {
                let mut list = top.into_sorted();
                for n in &mut list {
                    n.distance = self.metric.from_squared_l2(n.distance);
                }
                results.push(list);
            }
        }
        results
    }
}

impl VectorSearch for ExactIndex {
    fn dim(&self) -> usize {
        self.dim
    }
    fn len(&self) -> usize {
        ExactIndex::len(self)
    }
    fn metric(&self) -> Metric {
        self.metric
    }
    fn search(&self, query: &[f32], k: usize) -> Result<Vec<Neighbour>> {
        ExactIndex::search(self, query, k)
    }
}

fn scan_rows(
    use_avx2: bool,
    dim: usize,
    queries: &[f32],
    skip: &[Option<usize>],
    rows: &[f32],
    first_row: usize,
    tops: &mut [TopK],
) {
    #[cfg(target_arch = "x86_64")]
    if use_avx2 {
        // SAFETY: `use_avx2` comes from runtime detection of AVX2 on this CPU.
        unsafe { scan_rows_avx2(dim, queries, skip, rows, first_row, tops) };
        return;
    }
    let _ = use_avx2;
    scan_rows_portable(dim, queries, skip, rows, first_row, tops);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn scan_rows_avx2(
    dim: usize,
    queries: &[f32],
    skip: &[Option<usize>],
    rows: &[f32],
    first_row: usize,
    tops: &mut [TopK],
) {
    scan_tiles(dim, queries, skip, rows, first_row, tops, |q, r| distance::squared_l2_avx2(q, r));
}

fn scan_rows_portable(
    dim: usize,
    queries: &[f32],
    skip: &[Option<usize>],
    rows: &[f32],
    first_row: usize,
    tops: &mut [TopK],
) {
    scan_tiles(dim, queries, skip, rows, first_row, tops, distance::squared_l2_portable);
}

/// Squared distances of every query in the block to every row, tile by tile. Distances stay
/// squared here; the caller converts them once at the end.
#[inline(always)]
fn scan_tiles(
    dim: usize,
    queries: &[f32],
    skip: &[Option<usize>],
    rows: &[f32],
    first_row: usize,
    tops: &mut [TopK],
    kernel: impl Fn(&[f32], &[f32]) -> f32,
) {
    for (tile_number, tile) in rows.chunks(TILE_ROWS * dim).enumerate() {
        let tile_first = first_row + tile_number * TILE_ROWS;
        for ((query, top), &skip) in queries.chunks_exact(dim).zip(tops.iter_mut()).zip(skip) {
            for (offset, row) in tile.chunks_exact(dim).enumerate() {
                let index = tile_first + offset;
                let distance = kernel(query, row);
                if Some(index) != skip {
                    top.push(Neighbour { index, distance });
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The obvious algorithm: every distance, full sort.
    fn reference(
        db: &[f32],
        dim: usize,
        metric: Metric,
        query: &[f32],
        k: usize,
    ) -> Vec<Neighbour> {
        let mut all: Vec<Neighbour> = db
            .chunks_exact(dim)
            .enumerate()
            .map(|(index, row)| Neighbour { index, distance: metric.distance(query, row) })
            .collect();
        all.sort_by(|a, b| a.order(b));
        all.truncate(k);
        all
    }

    #[test]
    fn l2_golden_answer() {
        let db = [0.0, 0.0, 3.0, 4.0, 1.0, 0.0, -1.0, 0.0];
        let index = ExactIndex::from_vectors(&db, 2, Metric::L2).unwrap();
        let got = index.search(&[0.9, 0.1], 3).unwrap();
        let ids: Vec<usize> = got.iter().map(|n| n.index).collect();
        assert_eq!(ids, vec![2, 0, 3]);
        assert!((got[0].distance - (0.01f32 + 0.01).sqrt()).abs() < 1e-6);
        assert!((got[1].distance - (0.81f32 + 0.01).sqrt()).abs() < 1e-6);
    }

    #[test]
    fn cosine_ignores_length() {
        let db = [10.0, 0.0, 0.0, 0.1, -3.0, -3.0];
        let index = ExactIndex::from_vectors(&db, 2, Metric::Cosine).unwrap();
        let got = index.search(&[0.001, 0.0], 3).unwrap();
        assert_eq!(got[0].index, 0);
        assert!(got[0].distance.abs() < 1e-6);
        assert!((got[1].distance - 1.0).abs() < 1e-6);
        assert!((got[2].distance - (1.0 + 0.5f32.sqrt())).abs() < 1e-6);
    }

    #[test]
    fn k_larger_than_database_and_empty_database() {
        let mut index = ExactIndex::new(3, Metric::L2).unwrap();
        assert!(index.search(&[0.0; 3], 5).unwrap().is_empty());
        index.add(&[1.0, 2.0, 3.0]).unwrap();
        assert_eq!(index.search(&[0.0; 3], 5).unwrap().len(), 1);
        assert!(index.search(&[0.0; 3], 0).unwrap().is_empty());
    }

    #[test]
    fn exclusion_skips_only_the_named_entry() {
        // Entries 0 and 1 are identical: excluding 0 must still return its duplicate.
        let db = [1.0, 1.0, 1.0, 1.0, 5.0, 5.0];
        let index = ExactIndex::from_vectors(&db, 2, Metric::L2).unwrap();
        let got = index.search_excluding(&[1.0, 1.0], 2, 0).unwrap();
        assert_eq!(got.iter().map(|n| n.index).collect::<Vec<_>>(), vec![1, 2]);
        assert_eq!(got[0].distance, 0.0);
    }

    #[test]
    fn bad_queries_are_typed_errors() {
        let index = ExactIndex::from_vectors(&[1.0, 2.0], 2, Metric::L2).unwrap();
        assert!(matches!(
            index.search(&[1.0], 1),
            Err(RetrievalError::ShapeMismatch { expected: 2, found: 1, .. })
        ));
        assert!(matches!(
            index.search(&[1.0, f32::INFINITY], 1),
            Err(RetrievalError::NonFinite { .. })
        ));
        assert!(matches!(
            index.search_batch(&[1.0, 2.0, 3.0], 1),
            Err(RetrievalError::RaggedInput { .. })
        ));
    }

    #[test]
    fn batch_over_many_chunks_matches_reference() {
        // Enough rows for several chunks and tiles, enough queries for several blocks.
        let dim = 5;
        let rows = 3 * MIN_CHUNK_ROWS + 17;
        let db: Vec<f32> = (0..rows * dim).map(|i| ((i * 7919) % 1000) as f32 / 100.0).collect();
        let queries: Vec<f32> =
            (0..19 * dim).map(|i| ((i * 104_729) % 1000) as f32 / 100.0).collect();
        let index = ExactIndex::from_vectors(&db, dim, Metric::L2).unwrap();
        let batch = index.search_batch(&queries, 7).unwrap();
        assert_eq!(batch.len(), 19);
        for (q, got) in queries.chunks_exact(dim).zip(&batch) {
            let want = reference(&db, dim, Metric::L2, q, 7);
            let got_ids: Vec<usize> = got.iter().map(|n| n.index).collect();
            let want_ids: Vec<usize> = want.iter().map(|n| n.index).collect();
            assert_eq!(got_ids, want_ids);
            assert_eq!(index.search(q, 7).unwrap(), *got);
        }
    }

    proptest! {
        #[test]
        fn search_matches_reference(
            rows in proptest::collection::vec(proptest::collection::vec(-5.0f32..5.0, 3), 1..80),
            query in proptest::collection::vec(-5.0f32..5.0, 3),
            k in 0usize..12,
            cosine in any::<bool>(),
        ) {
            let metric = if cosine { Metric::Cosine } else { Metric::L2 };
            let db: Vec<f32> = rows.concat();
            prop_assume!(metric == Metric::L2 || (rows.iter().all(|r| r.iter().any(|v| v.abs() > 1e-2))
                && query.iter().any(|v| v.abs() > 1e-2)));
            let index = ExactIndex::from_vectors(&db, 3, metric).unwrap();
            let got = index.search(&query, k).unwrap();
            let want = reference(&db, 3, metric, &query, k);
            prop_assert_eq!(got.len(), want.len());
            for (g, w) in got.iter().zip(&want) {
                // Same distances (ids may swap only between near-equal distances).
                prop_assert!((g.distance - w.distance).abs() < 1e-4, "{:?} vs {:?}", got, want);
            }
        }
    }
}
