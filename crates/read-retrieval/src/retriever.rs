//! The two-stage retriever of READ's inference (ALGORITHMS.md section 7): a vector index over
//! global image embeddings shortlists `m` candidates, the trajectory-aligned re-rank picks
//! the best of them.
//!
//! The authors' code re-ranks the whole database, one network call per entry, which does not
//! scale; the shortlist bounds the work at `m` trajectory samplings per query. With
//! [`Shortlist::All`], or `m` at least the database size, the index is skipped and the result
//! is exactly the exhaustive re-rank.

use serde::{Deserialize, Serialize};

use crate::error::{Result, RetrievalError};
use crate::rerank::{TrajectoryDatabase, TrajectorySampler, rerank};
use crate::search::{Neighbour, VectorSearch};

/// How many candidates the first stage passes to the re-rank.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Shortlist {
    /// Every database entry: the authors' exhaustive retrieval.
    All,
    /// The `m` nearest entries by global embedding.
    Nearest(usize),
}

/// Retriever parameters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RetrieverConfig {
    /// Candidates for the re-rank.
    pub shortlist: Shortlist,
    /// Trajectories per sampler call (one batched feature-sampling pass).
    pub rerank_batch: usize,
}

impl RetrieverConfig {
    /// For tests: 8 candidates, batches of 8.
    pub fn tiny() -> Self {
        Self { shortlist: Shortlist::Nearest(8), rerank_batch: 8 }
    }

    /// For a CPU: 64 candidates in one batch.
    pub fn small() -> Self {
        Self { shortlist: Shortlist::Nearest(64), rerank_batch: 64 }
    }

    /// As the authors' code: re-rank every entry.
    pub fn paper() -> Self {
        Self { shortlist: Shortlist::All, rerank_batch: 64 }
    }

    /// Checks the fields.
    pub fn validate(&self) -> Result<()> {
        if self.shortlist == Shortlist::Nearest(0) {
            return Err(RetrievalError::InvalidConfig {
                field: "shortlist",
                value: "nearest(0)".to_string(),
                reason: "must keep at least one candidate",
            });
        }
        if self.rerank_batch == 0 {
            return Err(RetrievalError::InvalidConfig {
                field: "rerank_batch",
                value: "0".to_string(),
                reason: "must be positive",
            });
        }
        Ok(())
    }
}

impl Default for RetrieverConfig {
    fn default() -> Self {
        Self::small()
    }
}

/// Global-embedding shortlist plus trajectory-aligned re-rank over one database.
#[derive(Debug)]
pub struct Retriever<I> {
    index: I,
    database: TrajectoryDatabase,
    config: RetrieverConfig,
}

impl<I: VectorSearch> Retriever<I> {
    /// Joins an index over the entries' global embeddings with their trajectory data; entry
    /// `i` of the index must be entry `i` of the database.
    pub fn new(index: I, database: TrajectoryDatabase, config: RetrieverConfig) -> Result<Self> {
        config.validate()?;
        if index.len() != database.len() {
            return Err(RetrievalError::LengthMismatch {
                what: "embedding index versus trajectory database",
                left: index.len(),
                right: database.len(),
            });
        }
        Ok(Self { index, database, config })
    }

    /// The `k` best entries for a query image: shortlist by `global_embedding`, re-rank with
    /// `sampler` (which samples the query image's features), smallest error first.
    pub fn retrieve<S: TrajectorySampler + ?Sized>(
        &self,
        global_embedding: &[f32],
        sampler: &mut S,
        k: usize,
    ) -> Result<Vec<Neighbour>> {
        let candidates = self.shortlist(global_embedding)?;
        rerank(&self.database, &candidates, sampler, k, self.config.rerank_batch)
    }

    /// The first stage alone: the candidate entries for a global embedding.
    pub fn shortlist(&self, global_embedding: &[f32]) -> Result<Vec<usize>> {
        if global_embedding.len() != self.index.dim() {
            return Err(RetrievalError::ShapeMismatch {
                what: "global embedding",
                expected: self.index.dim(),
                found: global_embedding.len(),
            });
        }
        match self.config.shortlist {
            Shortlist::Nearest(m) if m < self.database.len() => {
                Ok(self.index.search(global_embedding, m)?.into_iter().map(|n| n.index).collect())
            }
            _ => Ok((0..self.database.len()).collect()),
        }
    }

    /// The embedding index.
    pub fn index(&self) -> &I {
        &self.index
    }

    /// The trajectory database.
    pub fn database(&self) -> &TrajectoryDatabase {
        &self.database
    }

    /// The configuration.
    pub fn config(&self) -> RetrieverConfig {
        self.config
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{ExactIndex, Metric, SamplerError};

    /// Entries on a line: embedding `[i]`, trajectory constant at u = v = i / 10, own feature
    /// `i`; the query "image" has feature value `q` everywhere, so entry `round(q)` wins.
    fn retriever(config: RetrieverConfig) -> Retriever<ExactIndex> {
        let n = 20;
        let embeddings: Vec<f32> = (0..n).map(|i| i as f32).collect();
        let index = ExactIndex::from_vectors(&embeddings, 1, Metric::L2).unwrap();
        let mut db = TrajectoryDatabase::new(2, 1).unwrap();
        for i in 0..n {
            let c = i as f32 / 10.0;
            db.push(&[c, c, c, c], &[i as f32, i as f32]).unwrap();
        }
        Retriever::new(index, db, config).unwrap()
    }

    fn constant(q: f32) -> impl FnMut(&[f32], &mut [f32]) -> Result<(), SamplerError> {
        move |_: &[f32], out: &mut [f32]| {
            out.fill(q);
            Ok(())
        }
    }

    #[test]
    fn shortlist_limits_the_candidates() {
        let r = retriever(RetrieverConfig { shortlist: Shortlist::Nearest(3), rerank_batch: 2 });
        assert_eq!(r.shortlist(&[0.2]).unwrap(), vec![0, 1, 2]);
        // The re-rank alone would pick entry 7, but it is not shortlisted by embedding 0.2.
        let got = r.retrieve(&[0.2], &mut constant(7.0), 1).unwrap();
        assert_eq!(got[0].index, 2);
        let got = r.retrieve(&[6.6], &mut constant(7.0), 2).unwrap();
        assert_eq!(got.iter().map(|n| n.index).collect::<Vec<_>>(), vec![7, 6]);
    }

    #[test]
    fn covering_shortlist_is_the_exhaustive_rerank() {
        for config in [
            RetrieverConfig::paper(),
            RetrieverConfig { shortlist: Shortlist::Nearest(20), rerank_batch: 3 },
        ] {
            let r = retriever(config);
            assert_eq!(r.shortlist(&[0.0]).unwrap(), (0..20).collect::<Vec<_>>());
            let got = r.retrieve(&[0.0], &mut constant(13.2), 1).unwrap();
            assert_eq!(got[0].index, 13);
            assert!((got[0].distance - 0.04).abs() < 1e-5);
        }
    }

    #[test]
    fn mismatches_are_errors() {
        let r = retriever(RetrieverConfig::tiny());
        assert!(matches!(r.shortlist(&[0.0, 1.0]), Err(RetrievalError::ShapeMismatch { .. })));
        let index = ExactIndex::from_vectors(&[0.0, 1.0], 1, Metric::L2).unwrap();
        let db = TrajectoryDatabase::new(2, 1).unwrap();
        assert!(matches!(
            Retriever::new(index.clone(), db.clone(), RetrieverConfig::tiny()),
            Err(RetrievalError::LengthMismatch { left: 2, right: 0, .. })
        ));
        let bad = RetrieverConfig { shortlist: Shortlist::Nearest(0), rerank_batch: 1 };
        assert!(matches!(
            Retriever::new(index, db, bad),
            Err(RetrievalError::InvalidConfig { .. })
        ));
    }
}
