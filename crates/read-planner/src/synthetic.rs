//! A synthetic reaching task for tests, examples and benchmarks: each image shows a bright
//! blob at a target, and the motion moves from a fixed start to that target and closes the
//! gripper. Image and motion are tied together, so a planner can learn the task.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use read_motion::{Camera, POSE_DIM};

use crate::data::{IMAGE_CHANNELS, TrainingSet};
use crate::error::Result;

/// The camera of the synthetic task: 1 m above the table, looking down, 60 degree field of view.
pub fn camera(size: [usize; 2]) -> Result<Camera> {
    let width = u32::try_from(size[1]).unwrap_or(u32::MAX);
    let height = u32::try_from(size[0]).unwrap_or(u32::MAX);
    Ok(Camera::look_at(
        [0.0, 0.0, 1.0].into(),
        [0.0, 0.0, 0.0].into(),
        [0.0, 1.0, 0.0].into(),
        60.0,
        width,
        height,
    )?)
}

/// The image and motion of one synthetic episode with its target at `(u, v)` in [-0.8, 0.8].
pub fn episode(u: f32, v: f32, size: [usize; 2], horizon: usize) -> (Vec<f32>, Vec<f32>) {
    let [h, w] = size;
    let mut image = vec![0.0f32; h * w * IMAGE_CHANNELS];
    for y in 0..h {
        for x in 0..w {
            let un = x as f32 / (w.max(2) - 1) as f32 * 2.0 - 1.0;
            let vn = y as f32 / (h.max(2) - 1) as f32 * 2.0 - 1.0;
            let blob = (-((un - u).powi(2) + (vn - v).powi(2)) / 0.05).exp();
            let px = &mut image[(y * w + x) * IMAGE_CHANNELS..(y * w + x + 1) * IMAGE_CHANNELS];
            px[0] = blob;
            px[1] = 0.2;
            px[2] = 1.0 - blob;
            px[3] = 0.8 - 0.3 * blob;
        }
    }
    let mut motion = Vec::with_capacity(horizon * POSE_DIM);
    for i in 0..horizon {
        let s = i as f32 / (horizon - 1).max(1) as f32;
        let grip = if s < 0.75 { 1.0 } else { 0.0 };
        motion.extend_from_slice(&[
            s * u,
            s * v,
            1.0 - 0.2 * s,
            1.0,
            0.0,
            0.0,
            0.0,
            1.0,
            0.0,
            grip,
        ]);
    }
    (image, motion)
}

/// `count` synthetic episodes with targets drawn uniformly from `[-0.8, 0.8]^2` by a
/// generator seeded with `seed`.
pub fn reaching_set(
    count: usize,
    size: [usize; 2],
    horizon: usize,
    seed: u64,
) -> Result<TrainingSet> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut images = Vec::new();
    let mut motions = Vec::new();
    for _ in 0..count {
        let (u, v) = (rng.random_range(-0.8f32..0.8), rng.random_range(-0.8f32..0.8));
        let (image, motion) = episode(u, v, size, horizon);
        images.extend(image);
        motions.extend(motion);
    }
    TrainingSet::new(images, motions, size, horizon, camera(size)?)
}
