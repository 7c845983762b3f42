//! The training set: channels-last network images and camera-frame motions.

use std::borrow::Cow;

use candle_core::{Device, Tensor};
use ndarray::ArrayViewMut3;
use read_dataset::Dataset;
pub use read_dataset::IMAGE_CHANNELS;
use read_motion::distance::motion_features;
use read_motion::{Camera, Motion, POSE_DIM};

use crate::error::{PlannerError, Result};

/// Where a training set's images live.
#[derive(Debug, Clone)]
enum Images {
    /// `[N, H, W, 4]` flat, in memory (synthetic sets, sets built from arrays).
    InMemory(Vec<f32>),
    /// A dataset's memory-mapped shards, normalised when a batch is read: the set costs
    /// no memory beyond the maps, whatever the dataset's size.
    Mapped(Box<Dataset>),
}

/// Demonstrations for training and for the retrieval database: `N` images `[H, W, 4]`
/// (channels-last, RGB and depth in [0, 1], `read_dataset::write_network_image`) and `N`
/// motions `[S, 10]`. The motions are held in memory; the images of a set made from a
/// dataset stay in its memory-mapped shards and are read batch by batch.
#[derive(Debug, Clone)]
pub struct TrainingSet {
    images: Images,
    motions: Vec<f32>,
    image_size: [usize; 2],
    horizon: usize,
    camera: Camera,
    fingerprint: String,
}

impl TrainingSet {
    /// A training set from flat arrays: `images` `[N, H, W, 4]`, `motions` `[N, S, 10]`.
    /// Every value must be finite and every motion valid.
    pub fn new(
        images: Vec<f32>,
        motions: Vec<f32>,
        image_size: [usize; 2],
        horizon: usize,
        camera: Camera,
    ) -> Result<Self> {
        let [h, w] = image_size;
        let per_image = h * w * IMAGE_CHANNELS;
        let per_motion = horizon * POSE_DIM;
        if per_image == 0 || per_motion == 0 {
            return Err(PlannerError::InvalidData(format!(
                "image size {h}x{w} and horizon {horizon} must be positive"
            )));
        }
        if !images.len().is_multiple_of(per_image) || !motions.len().is_multiple_of(per_motion) {
            return Err(PlannerError::InvalidData(format!(
                "{} image values are not a multiple of {per_image} or {} motion values not a multiple of {per_motion}",
                images.len(),
                motions.len()
            )));
        }
        let n = images.len() / per_image;
        if motions.len() / per_motion != n {
            return Err(PlannerError::InvalidData(format!(
                "{n} images but {} motions",
                motions.len() / per_motion
            )));
        }
        let mut fingerprint = Fingerprint::new(image_size, horizon);
        for (i, image) in images.chunks_exact(per_image).enumerate() {
            check_finite(i, image)?;
            fingerprint.add(image);
        }
        let fingerprint = check_motions(&motions, horizon, fingerprint)?;
        Ok(TrainingSet {
            images: Images::InMemory(images),
            motions,
            image_size,
            horizon,
            camera,
            fingerprint,
        })
    }

    /// Every episode of a dataset. The images are not copied: the set keeps the dataset's
    /// memory maps and normalises the images of each batch as it is read. Building it reads
    /// every image once, to check its values and compute the [fingerprint](Self::fingerprint).
    pub fn from_dataset(dataset: &Dataset) -> Result<Self> {
        let size = dataset.image_size();
        let image_size = [size.height, size.width];
        let horizon = dataset.horizon();
        let mut motions = Vec::with_capacity(dataset.len() * horizon * POSE_DIM);
        let mut fingerprint = Fingerprint::new(image_size, horizon);
        let mut image = Vec::new();
        for episode in dataset.episodes() {
            image.clear();
            image.extend(episode.network_image());
            check_finite(episode.index, &image)?;
            fingerprint.add(&image);
            motions.extend(episode.motion.iter().copied());
        }
        if image_size[0] * image_size[1] == 0 || horizon == 0 {
            return Err(PlannerError::InvalidData(format!(
                "image size {}x{} and horizon {horizon} must be positive",
                image_size[0], image_size[1]
            )));
        }
        let fingerprint = check_motions(&motions, horizon, fingerprint)?;
        Ok(TrainingSet {
            images: Images::Mapped(Box::new(dataset.clone())),
            motions,
            image_size,
            horizon,
            camera: *dataset.camera(),
            fingerprint,
        })
    }

    /// Number of episodes.
    pub fn len(&self) -> usize {
        self.motions.len() / (self.horizon * POSE_DIM)
    }

    /// Never true: a training set has at least one episode.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Image `[H, W]`.
    pub fn image_size(&self) -> [usize; 2] {
        self.image_size
    }

    /// Poses per motion.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The camera every image was taken with.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    fn image_len(&self) -> usize {
        self.image_size[0] * self.image_size[1] * IMAGE_CHANNELS
    }

    /// Image `i`, `[H, W, 4]` flat: borrowed from memory, or read and normalised from the
    /// dataset's shards.
    ///
    /// # Panics
    /// When `i` is not below [`len`](Self::len), like slice indexing.
    pub fn image(&self, i: usize) -> Cow<'_, [f32]> {
        let n = self.image_len();
        match &self.images {
            Images::InMemory(images) => Cow::Borrowed(&images[i * n..(i + 1) * n]),
            Images::Mapped(dataset) => {
                assert!(i < self.len(), "image {i} of a training set of {}", self.len());
                let episode = dataset.episode(i).expect("checked above: the index is in range");
                Cow::Owned(episode.network_image())
            }
        }
    }

    /// Motion `i`, `[S, 10]` flat.
    pub fn motion_flat(&self, i: usize) -> &[f32] {
        let n = self.horizon * POSE_DIM;
        &self.motions[i * n..(i + 1) * n]
    }

    /// All motions, `[N, S, 10]` flat.
    pub fn motions_flat(&self) -> &[f32] {
        &self.motions
    }

    /// Motion `i` (validated when the set was built).
    pub fn motion(&self, i: usize) -> Result<Motion> {
        Ok(Motion::from_flat(self.motion_flat(i), self.horizon)?)
    }

    /// The motion-distance features of every motion (`read_motion::distance`), `[N, 9 S]` flat.
    pub fn motion_features(&self) -> Result<Vec<f32>> {
        let mut out = Vec::new();
        for i in 0..self.len() {
            out.extend(motion_features(&self.motion(i)?, &self.camera));
        }
        Ok(out)
    }

    /// The images of `indices` as a `[B, H, W, 4]` tensor (read from the shards for a set
    /// made from a dataset: the only copy of those images is the batch).
    pub fn images_tensor(&self, indices: &[usize], device: &Device) -> Result<Tensor> {
        let [h, w] = self.image_size;
        let n = self.image_len();
        if let Some(&bad) = indices.iter().find(|&&i| i >= self.len()) {
            return Err(PlannerError::InvalidInput {
                name: "indices",
                reason: format!("image {bad} of a training set of {}", self.len()),
            });
        }
        let mut data = vec![0.0f32; indices.len() * n];
        for (out, &i) in data.chunks_exact_mut(n).zip(indices) {
            match &self.images {
                Images::InMemory(images) => out.copy_from_slice(&images[i * n..(i + 1) * n]),
                Images::Mapped(dataset) => {
                    let episode = dataset.episode(i)?;
                    let view = ArrayViewMut3::from_shape((h, w, IMAGE_CHANNELS), out)
                        .map_err(|e| PlannerError::InvalidData(format!("image {i}: {e}")))?;
                    episode.write_network_input(view);
                }
            }
        }
        Ok(Tensor::from_vec(data, (indices.len(), h, w, IMAGE_CHANNELS), device)?)
    }

    /// The motions of `indices` as a `[B, S, 10]` tensor.
    pub fn motions_tensor(&self, indices: &[usize], device: &Device) -> Result<Tensor> {
        let mut data = Vec::with_capacity(indices.len() * self.horizon * POSE_DIM);
        for &i in indices {
            data.extend_from_slice(self.motion_flat(i));
        }
        Ok(Tensor::from_vec(data, (indices.len(), self.horizon, POSE_DIM), device)?)
    }

    /// A fingerprint of the data (count and CRC-32 of sizes, images and motions), stored
    /// in a model directory so that a model can say which data it was trained on. It
    /// depends on the values only: a set read from a dataset and the same values in
    /// memory have the same fingerprint.
    pub fn fingerprint(&self) -> String {
        self.fingerprint.clone()
    }
}

/// The CRC-32 of a training set: sizes, then every image value, then every motion value.
struct Fingerprint(crc32fast::Hasher);

impl Fingerprint {
    fn new(image_size: [usize; 2], horizon: usize) -> Self {
        let mut hasher = crc32fast::Hasher::new();
        for n in [image_size[0], image_size[1], horizon] {
            hasher.update(&(n as u64).to_le_bytes());
        }
        Fingerprint(hasher)
    }

    fn add(&mut self, values: &[f32]) {
        for x in values {
            self.0.update(&x.to_le_bytes());
        }
    }

    fn finish(mut self, motions: &[f32], count: usize) -> String {
        self.add(motions);
        format!("{count}x{:08x}", self.0.finalize())
    }
}

fn check_finite(episode: usize, image: &[f32]) -> Result<()> {
    match image.iter().position(|x| !x.is_finite()) {
        Some(i) => Err(PlannerError::InvalidData(format!(
            "image {episode} has a non-finite value at flat index {i}"
        ))),
        None => Ok(()),
    }
}

/// Checks that there is at least one motion and every motion is valid, and finishes the
/// fingerprint.
fn check_motions(motions: &[f32], horizon: usize, fingerprint: Fingerprint) -> Result<String> {
    let per_motion = horizon * POSE_DIM;
    if motions.is_empty() {
        return Err(PlannerError::InvalidData("no episodes".into()));
    }
    for (i, m) in motions.chunks_exact(per_motion).enumerate() {
        Motion::from_flat(m, horizon)
            .map_err(|e| PlannerError::InvalidData(format!("motion {i}: {e}")))?;
    }
    Ok(fingerprint.finish(motions, motions.len() / per_motion))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_sets_reject_bad_data_with_reasons() {
        let camera = crate::synthetic::camera([4, 4]).unwrap();
        let (image, motion) = crate::synthetic::episode(0.1, 0.2, [4, 4], 3);
        assert!(TrainingSet::new(image.clone(), motion.clone(), [4, 4], 3, camera).is_ok());
        let e =
            TrainingSet::new(image.clone(), motion[..20].to_vec(), [4, 4], 3, camera).unwrap_err();
        assert!(e.to_string().contains("motion"), "{e}");
        let mut bad = motion.clone();
        bad[2] = -1.0; // z behind the camera
        let e = TrainingSet::new(image.clone(), bad, [4, 4], 3, camera).unwrap_err();
        assert!(e.to_string().contains("motion 0"), "{e}");
        let mut nan = image;
        nan[5] = f32::NAN;
        let e = TrainingSet::new(nan, motion, [4, 4], 3, camera).unwrap_err();
        assert!(e.to_string().contains("non-finite"), "{e}");
    }
}
