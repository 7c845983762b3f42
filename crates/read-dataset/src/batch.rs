//! Mini-batches: a seeded shuffle per epoch, stacked network inputs and motions.

use ndarray::{Array3, Array4, Axis};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use read_motion::POSE_DIM;
use serde::{Deserialize, Serialize};

use crate::{Dataset, DatasetError, IMAGE_CHANNELS, Result};

/// The order episodes are visited in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Order {
    /// Index order.
    Sequential,
    /// A permutation drawn from `ChaCha8Rng` seeded with `seed`, on stream `epoch`: the
    /// same seed and epoch always give the same order, each epoch a different one.
    Shuffled {
        /// The run's seed.
        seed: u64,
    },
}

/// What to do with a last batch smaller than the batch size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Remainder {
    /// Yield it (evaluation: every episode once).
    Keep,
    /// Skip it (training: every batch full).
    Drop,
}

/// How to cut an epoch into batches.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BatchOptions {
    /// Episodes per batch.
    pub batch_size: usize,
    /// Visiting order.
    pub order: Order,
    /// The last, short batch.
    pub remainder: Remainder,
}

impl BatchOptions {
    /// Training batches: shuffled with `seed`, only full batches.
    pub fn training(batch_size: usize, seed: u64) -> Self {
        BatchOptions { batch_size, order: Order::Shuffled { seed }, remainder: Remainder::Drop }
    }

    /// Evaluation batches: index order, every episode once.
    pub fn evaluation(batch_size: usize) -> Self {
        BatchOptions { batch_size, order: Order::Sequential, remainder: Remainder::Keep }
    }
}

/// The episode indices of `count` episodes in `order` for `epoch`.
pub fn epoch_order(count: usize, order: Order, epoch: u64) -> Vec<usize> {
    let mut indices: Vec<usize> = (0..count).collect();
    if let Order::Shuffled { seed } = order {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(epoch);
        indices.shuffle(&mut rng);
    }
    indices
}

/// A mini-batch, stacked along a leading batch axis `B`.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    /// Dataset indices of the episodes, in batch order.
    pub indices: Vec<usize>,
    /// `[B, H, W, 4]` network inputs (see [`EpisodeView::network_input`](crate::EpisodeView::network_input)).
    pub images: Array4<f32>,
    /// `[B, S, 10]` camera-frame motions.
    pub motions: Array3<f32>,
    /// `[B, S, 10]` world-frame motions.
    pub motions_world: Array3<f32>,
}

/// Iterator over one epoch's batches; see [`Dataset::batches`].
#[derive(Debug)]
pub struct Batches<'a> {
    dataset: &'a Dataset,
    order: Vec<usize>,
    batch_size: usize,
    next: usize,
    end: usize,
}

impl Dataset {
    /// One epoch of batches over every episode.
    ///
    /// # Errors
    /// A zero batch size.
    pub fn batches(&self, options: &BatchOptions, epoch: u64) -> Result<Batches<'_>> {
        self.batches_over((0..self.len()).collect(), options, epoch)
    }

    /// One epoch of batches over the episodes `indices` (a split of this dataset); the
    /// shuffle permutes `indices`.
    ///
    /// # Errors
    /// A zero batch size or an index out of range.
    pub fn batches_over(
        &self,
        indices: Vec<usize>,
        options: &BatchOptions,
        epoch: u64,
    ) -> Result<Batches<'_>> {
        if options.batch_size == 0 {
            return Err(DatasetError::InvalidOptions("batch_size must be at least 1".into()));
        }
        if let Some(&index) = indices.iter().find(|&&i| i >= self.len()) {
            return Err(DatasetError::EpisodeOutOfRange { index, count: self.len() });
        }
        let order: Vec<usize> = epoch_order(indices.len(), options.order, epoch)
            .into_iter()
            .map(|i| indices[i])
            .collect();
        let end = match options.remainder {
            Remainder::Keep => order.len(),
            Remainder::Drop => order.len() - order.len() % options.batch_size,
        };
        Ok(Batches { dataset: self, order, batch_size: options.batch_size, next: 0, end })
    }

    /// Stacks the episodes `indices` into one batch.
    ///
    /// # Errors
    /// An index out of range.
    pub fn batch(&self, indices: &[usize]) -> Result<Batch> {
        let image = self.image_size();
        let b = indices.len();
        let mut batch = Batch {
            indices: indices.to_vec(),
            images: Array4::zeros((b, image.height, image.width, IMAGE_CHANNELS)),
            motions: Array3::zeros((b, self.horizon(), POSE_DIM)),
            motions_world: Array3::zeros((b, self.horizon(), POSE_DIM)),
        };
        for (k, &index) in indices.iter().enumerate() {
            let episode = self.episode(index)?;
            episode.write_network_input(batch.images.index_axis_mut(Axis(0), k));
            batch.motions.index_axis_mut(Axis(0), k).assign(&episode.motion);
            batch.motions_world.index_axis_mut(Axis(0), k).assign(&episode.motion_world);
        }
        Ok(batch)
    }
}

impl Iterator for Batches<'_> {
    type Item = Batch;

    fn next(&mut self) -> Option<Batch> {
        if self.next >= self.end {
            return None;
        }
        let stop = (self.next + self.batch_size).min(self.end);
        let indices = &self.order[self.next..stop];
        self.next = stop;
        // Every index was checked against the dataset when the iterator was made.
        Some(self.dataset.batch(indices).expect("indices checked in batches_over"))
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = (self.end - self.next).div_ceil(self.batch_size);
        (n, Some(n))
    }
}

impl ExactSizeIterator for Batches<'_> {}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    proptest! {
        #[test]
        fn every_epoch_order_is_a_permutation(count in 0usize..200, seed: u64, epoch in 0u64..5) {
            let mut order = epoch_order(count, Order::Shuffled { seed }, epoch);
            prop_assert_eq!(&order, &epoch_order(count, Order::Shuffled { seed }, epoch));
            order.sort_unstable();
            prop_assert_eq!(order, (0..count).collect::<Vec<_>>());
        }
    }

    #[test]
    fn epochs_and_seeds_change_the_order_and_sequential_does_not_shuffle() {
        let a = epoch_order(50, Order::Shuffled { seed: 3 }, 0);
        assert_ne!(a, epoch_order(50, Order::Shuffled { seed: 3 }, 1));
        assert_ne!(a, epoch_order(50, Order::Shuffled { seed: 4 }, 0));
        assert_ne!(a, (0..50).collect::<Vec<_>>());
        assert_eq!(epoch_order(5, Order::Sequential, 9), vec![0, 1, 2, 3, 4]);
    }
}
