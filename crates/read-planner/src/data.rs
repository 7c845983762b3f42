//! The in-memory training set: channels-last network images and camera-frame motions.

use candle_core::{Device, Tensor};
use ndarray::ArrayView3;
use read_dataset::{Dataset, EpisodeView};
use read_motion::distance::motion_features;
use read_motion::{Camera, Motion, POSE_DIM};

use crate::error::{PlannerError, Result};

/// Network input channels: RGB and normalised depth.
pub const IMAGE_CHANNELS: usize = 4;

/// Converts read-dataset's channels-first `[4, H, W]` network input to the channels-last
/// `[H, W, 4]` layout the networks take.
pub fn channels_last(chw: ArrayView3<'_, f32>) -> Vec<f32> {
    let (c, h, w) = chw.dim();
    let mut out = vec![0.0f32; h * w * c];
    for ((ci, y, x), &value) in chw.indexed_iter() {
        out[(y * w + x) * c + ci] = value;
    }
    out
}

/// The channels-last `[H, W, 4]` network image of a dataset episode.
pub fn episode_image(episode: &EpisodeView<'_>) -> Vec<f32> {
    channels_last(episode.network_input().view())
}

/// Demonstrations held in memory for training and for the retrieval database:
/// `N` images `[H, W, 4]` (channels-last, RGB and depth in [0, 1]) and `N` motions `[S, 10]`.
#[derive(Debug, Clone)]
pub struct TrainingSet {
    images: Vec<f32>,
    motions: Vec<f32>,
    image_size: [usize; 2],
    horizon: usize,
    camera: Camera,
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
        if n == 0 {
            return Err(PlannerError::InvalidData("no episodes".into()));
        }
        if let Some(i) = images.iter().position(|x| !x.is_finite()) {
            return Err(PlannerError::InvalidData(format!(
                "image {} has a non-finite value at flat index {}",
                i / per_image,
                i % per_image
            )));
        }
        for (i, m) in motions.chunks_exact(per_motion).enumerate() {
            Motion::from_flat(m, horizon)
                .map_err(|e| PlannerError::InvalidData(format!("motion {i}: {e}")))?;
        }
        Ok(TrainingSet { images, motions, image_size, horizon, camera })
    }

    /// Every episode of a dataset (images converted to channels-last).
    pub fn from_dataset(dataset: &Dataset) -> Result<Self> {
        let size = dataset.image_size();
        let mut images =
            Vec::with_capacity(dataset.len() * size.height * size.width * IMAGE_CHANNELS);
        let mut motions = Vec::with_capacity(dataset.len() * dataset.horizon() * POSE_DIM);
        for episode in dataset.episodes() {
            images.extend(episode_image(&episode));
            motions.extend(episode.motion.iter().copied());
        }
        TrainingSet::new(
            images,
            motions,
            [size.height, size.width],
            dataset.horizon(),
            *dataset.camera(),
        )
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

    /// Image `i`, `[H, W, 4]` flat.
    pub fn image(&self, i: usize) -> &[f32] {
        let n = self.image_len();
        &self.images[i * n..(i + 1) * n]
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

    /// The images of `indices` as a `[B, H, W, 4]` tensor.
    pub fn images_tensor(&self, indices: &[usize], device: &Device) -> Result<Tensor> {
        let [h, w] = self.image_size;
        let mut data = Vec::with_capacity(indices.len() * self.image_len());
        for &i in indices {
            data.extend_from_slice(self.image(i));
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
    /// in a model directory so that a model can say which data it was trained on.
    pub fn fingerprint(&self) -> String {
        let mut hasher = crc32fast::Hasher::new();
        for n in [self.image_size[0], self.image_size[1], self.horizon] {
            hasher.update(&(n as u64).to_le_bytes());
        }
        for x in self.images.iter().chain(&self.motions) {
            hasher.update(&x.to_le_bytes());
        }
        format!("{}x{:08x}", self.len(), hasher.finalize())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array3;
    use proptest::prelude::*;

    proptest! {
        /// Every value lands at `(y W + x) C + c` and nothing is lost or duplicated.
        #[test]
        fn channels_last_is_a_permutation(c in 1usize..5, h in 1usize..6, w in 1usize..6) {
            let chw = Array3::from_shape_fn((c, h, w), |(ci, y, x)| ((ci * h + y) * w + x) as f32);
            let hwc = channels_last(chw.view());
            prop_assert_eq!(hwc.len(), c * h * w);
            for ((ci, y, x), &v) in chw.indexed_iter() {
                prop_assert_eq!(hwc[(y * w + x) * c + ci], v);
            }
        }
    }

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

    #[test]
    fn channels_last_moves_the_channel_axis() {
        let chw = Array3::from_shape_fn((4, 2, 3), |(c, y, x)| (100 * c + 10 * y + x) as f32);
        let hwc = channels_last(chw.view());
        // Pixel (y = 1, x = 2), channel 3.
        assert_eq!(hwc[(3 + 2) * 4 + 3], 312.0);
        assert_eq!(hwc[0..4], [0.0, 100.0, 200.0, 300.0]);
    }
}
