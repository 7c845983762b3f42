//! Reference planners that learn nothing: the rows a learned method has to beat.
//!
//! A success rate means little without the floor under it. These planners answer an
//! observation from the training demonstrations alone, with no network:
//!
//! - [`ReferenceKind::Mean`]: the mean training motion, the same for every observation. It
//!   is what a planner that ignores the image would do best under squared error.
//! - [`ReferenceKind::Random`]: a random training demonstration, drawn from a generator
//!   seeded by the observation's bytes and the planner's seed (as the diffusion planner
//!   seeds its noise), so a plan depends on the observation alone and not on the order
//!   plans were asked for.
//! - [`ReferenceKind::Pixel`]: the demonstration of the training image nearest to the
//!   observation by plain L2 distance over the network input `[H, W, 4]` (exact search,
//!   `read_retrieval::ExactIndex`). If this beats a learned retrieval, the learned encoder
//!   adds nothing the raw pixels do not already hold.

use std::fmt;
use std::str::FromStr;
use std::time::{Duration, Instant};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use read_motion::distance::{FEATURES_PER_POSE, motion_features};
use read_motion::rotation::{matrix_from_rot6d, rot6d_from_matrix};
use read_motion::{Motion, POSE_DIM};
use read_retrieval::{ExactIndex, Metric};

use crate::data::{IMAGE_CHANNELS, TrainingSet};
use crate::database::Retrieved;
use crate::error::{PlannerError, Result};
use crate::planner::{Observation, Plan, PlanTiming, Planner};

/// Which reference planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ReferenceKind {
    /// The mean training motion.
    Mean,
    /// A random training demonstration (seeded, deterministic per observation).
    Random,
    /// The demonstration of the nearest training image by pixel L2 distance.
    Pixel,
}

impl ReferenceKind {
    /// All kinds, in table order.
    pub const ALL: [ReferenceKind; 3] =
        [ReferenceKind::Mean, ReferenceKind::Random, ReferenceKind::Pixel];

    /// The name used on the command line and in file names: `mean`, `random`, `pixel`.
    pub fn name(self) -> &'static str {
        match self {
            ReferenceKind::Mean => "mean",
            ReferenceKind::Random => "random",
            ReferenceKind::Pixel => "pixel",
        }
    }

    /// The method name evaluation reports give it: `reference-mean` and so on.
    pub fn method_name(self) -> String {
        format!("reference-{}", self.name())
    }
}

impl fmt::Display for ReferenceKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ReferenceKind {
    type Err = PlannerError;
    fn from_str(s: &str) -> Result<Self> {
        ReferenceKind::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| {
            PlannerError::InvalidInput {
                name: "reference",
                reason: format!("unknown reference planner `{s}` (mean, random, pixel)"),
            }
        })
    }
}

/// The mean of `set`'s motions, pose by pose over the flat `[S, 10]` arrays, with each
/// pose's averaged 6D rotation re-orthonormalised (Gram-Schmidt, `read_motion::rotation`)
/// so the result is a valid motion. Fails when an averaged rotation is degenerate (the
/// demonstrations' orientations cancel out, as a half turn and its opposite do).
pub fn mean_motion(set: &TrainingSet) -> Result<Motion> {
    let per_motion = set.horizon() * POSE_DIM;
    let mut sum = vec![0.0f64; per_motion];
    for motion in set.motions_flat().chunks_exact(per_motion) {
        for (s, &x) in sum.iter_mut().zip(motion) {
            *s += f64::from(x);
        }
    }
    let n = set.len() as f64;
    let mut mean: Vec<f32> = Vec::with_capacity(per_motion);
    for (i, pose) in sum.chunks_exact(POSE_DIM).enumerate() {
        let pose: Vec<f64> = pose.iter().map(|s| s / n).collect();
        let r6: [f64; 6] = std::array::from_fn(|k| pose[3 + k]);
        let rotation = matrix_from_rot6d(&r6).map_err(|e| {
            PlannerError::InvalidData(format!(
                "the mean rotation of pose {i} over {} demonstrations is degenerate ({e}): \
                 their orientations cancel out",
                set.len()
            ))
        })?;
        let r6 = rot6d_from_matrix(&rotation);
        mean.extend([pose[0], pose[1], pose[2]].iter().map(|&x| x as f32));
        mean.extend(r6.iter().map(|&x| x as f32));
        mean.push(pose[POSE_DIM - 1] as f32);
    }
    Motion::from_flat(&mean, set.horizon())
        .map_err(|e| PlannerError::InvalidData(format!("the mean training motion: {e}")))
}

/// What a reference planner keeps beyond the demonstrations' motions.
#[derive(Debug)]
enum Answer {
    /// The same answer for every observation.
    Fixed(Retrieved),
    /// A seeded draw per observation.
    Random { seed: u64 },
    /// Exact search over the training images.
    Pixel(ExactIndex),
}

/// A planner that answers from the training demonstrations without any network
/// ([`ReferenceKind`]). Its plans are never refined: `Plan::motion` is
/// `Plan::retrieved.motion`, and timing is all retrieval.
///
/// `Plan::retrieved` names the chosen demonstration:
///
/// - Random: its index, with score 0 (nothing was compared).
/// - Pixel: its index, with the Euclidean pixel distance from the observation as score.
/// - Mean: the mean is no demonstration, so `index` names the demonstration nearest to the
///   mean by motion distance (`read_motion::distance`, ties to the lower index) and `score`
///   is that distance, while `motion` is the mean itself. An evaluation's
///   `retrieved_index` thus always points at a real demonstration: the one the mean
///   resembles most.
#[derive(Debug)]
pub struct ReferencePlanner {
    kind: ReferenceKind,
    horizon: usize,
    image_size: [usize; 2],
    motions: Vec<f32>,
    answer: Answer,
}

impl ReferencePlanner {
    /// A reference planner over the demonstrations of `set`; `seed` matters only for
    /// [`ReferenceKind::Random`].
    pub fn new(kind: ReferenceKind, set: &TrainingSet, seed: u64) -> Result<Self> {
        let answer = match kind {
            ReferenceKind::Mean => Answer::Fixed(nearest_demonstration(set, mean_motion(set)?)?),
            ReferenceKind::Random => Answer::Random { seed },
            ReferenceKind::Pixel => {
                let [h, w] = set.image_size();
                let dim = h * w * IMAGE_CHANNELS;
                let mut images = Vec::with_capacity(set.len() * dim);
                for i in 0..set.len() {
                    images.extend_from_slice(&set.image(i));
                }
                Answer::Pixel(ExactIndex::from_vectors(&images, dim, Metric::L2)?)
            }
        };
        Ok(ReferencePlanner {
            kind,
            horizon: set.horizon(),
            image_size: set.image_size(),
            motions: set.motions_flat().to_vec(),
            answer,
        })
    }

    /// Which reference this is.
    pub fn kind(&self) -> ReferenceKind {
        self.kind
    }

    /// Number of demonstrations.
    pub fn len(&self) -> usize {
        self.motions.len() / (self.horizon * POSE_DIM)
    }

    /// Never true: a training set has at least one demonstration.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Poses per motion.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The image size `[H, W]` observations must have.
    pub fn image_size(&self) -> [usize; 2] {
        self.image_size
    }

    fn demonstration(&self, index: usize, score: f32) -> Result<Retrieved> {
        let n = self.horizon * POSE_DIM;
        let flat = self.motions.get(index * n..(index + 1) * n).ok_or_else(|| {
            PlannerError::InvalidInput {
                name: "demonstration index",
                reason: format!("{index} is not below {}", self.len()),
            }
        })?;
        Ok(Retrieved { index, motion: Motion::from_flat_unchecked(flat, self.horizon)?, score })
    }

    fn check(&self, observation: &Observation) -> Result<()> {
        if observation.size() != self.image_size {
            let ([h, w], [eh, ew]) = (observation.size(), self.image_size);
            return Err(PlannerError::InvalidInput {
                name: "image",
                reason: format!("{h}x{w}, the reference planner's demonstrations are {eh}x{ew}"),
            });
        }
        Ok(())
    }
}

/// `motion` as a [`Retrieved`] whose index and score name the demonstration of `set`
/// nearest to it by motion distance.
fn nearest_demonstration(set: &TrainingSet, motion: Motion) -> Result<Retrieved> {
    let index = ExactIndex::from_vectors(
        &set.motion_features()?,
        set.horizon() * FEATURES_PER_POSE,
        Metric::L2,
    )?;
    let nearest = index.search(&motion_features(&motion, set.camera()), 1)?;
    let nearest = nearest
        .first()
        .ok_or_else(|| PlannerError::InvalidData("motion search found nothing".into()))?;
    Ok(Retrieved { index: nearest.index, motion, score: nearest.distance })
}

impl Planner for ReferencePlanner {
    fn plan_batch(&self, observations: &[Observation]) -> Result<Vec<Plan>> {
        if observations.is_empty() {
            return Ok(Vec::new());
        }
        observations.iter().try_for_each(|o| self.check(o))?;
        let started = Instant::now();
        let retrieved: Vec<Retrieved> = match &self.answer {
            Answer::Fixed(answer) => vec![answer.clone(); observations.len()],
            Answer::Random { seed } => observations
                .iter()
                .map(|o| {
                    let mut rng = ChaCha8Rng::seed_from_u64(o.noise_seed(*seed));
                    self.demonstration(rng.random_range(0..self.len()), 0.0)
                })
                .collect::<Result<_>>()?,
            Answer::Pixel(index) => {
                let queries: Vec<f32> =
                    observations.iter().flat_map(|o| o.image().iter().copied()).collect();
                index
                    .search_batch(&queries, 1)?
                    .into_iter()
                    .map(|found| {
                        let best = found.first().ok_or_else(|| {
                            PlannerError::InvalidData("pixel search found nothing".into())
                        })?;
                        self.demonstration(best.index, best.distance)
                    })
                    .collect::<Result<_>>()?
            }
        };
        let share = started.elapsed() / u32::try_from(observations.len()).unwrap_or(u32::MAX);
        let timing = PlanTiming {
            encode: Duration::ZERO,
            retrieval: share,
            refinement: Duration::ZERO,
            network_calls: 0,
        };
        Ok(retrieved
            .into_iter()
            .map(|retrieved| Plan { motion: retrieved.motion.clone(), retrieved, timing })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic;

    /// A pose row at depth 1 with a rotation of `angle` about the camera's z axis.
    fn pose(u: f32, v: f32, angle: f32, grip: f32) -> [f32; POSE_DIM] {
        let (s, c) = angle.sin_cos();
        [u, v, 1.0, c, -s, 0.0, s, c, 0.0, grip]
    }

    /// A set of one-colour 2x2 images (value `levels[i]` everywhere) with the given motions.
    fn set(levels: &[f32], motions: &[Vec<[f32; POSE_DIM]>]) -> TrainingSet {
        let images = levels.iter().flat_map(|&l| vec![l; 2 * 2 * IMAGE_CHANNELS]).collect();
        let horizon = motions[0].len();
        let motions = motions.iter().flat_map(|m| m.iter().flatten().copied()).collect();
        TrainingSet::new(images, motions, [2, 2], horizon, synthetic::camera([2, 2]).unwrap())
            .unwrap()
    }

    fn observation(level: f32) -> Observation {
        Observation::new(vec![level; 2 * 2 * IMAGE_CHANNELS], [2, 2]).unwrap()
    }

    fn close(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6)
    }

    #[test]
    fn the_mean_averages_positions_and_grips_and_reorthonormalises_rotations() {
        // Rotations of +0.6 and -0.6 rad about z average to rows (cos 0.6, 0, 0) and
        // (0, cos 0.6, 0): Gram-Schmidt makes that the identity.
        let a = vec![pose(0.2, -0.4, 0.6, 1.0), pose(0.4, 0.0, 0.6, 0.0)];
        let b = vec![pose(-0.6, 0.2, -0.6, 1.0), pose(0.0, 0.4, -0.6, 1.0)];
        let set = set(&[0.0, 1.0], &[a, b]);
        let mean = mean_motion(&set).unwrap();
        let expected = [
            -0.2, -0.1, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, //
            0.2, 0.2, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.5,
        ];
        assert!(close(&mean.to_flat(), &expected), "{:?}", mean.to_flat());
        mean.validate().unwrap();
    }

    #[test]
    fn the_mean_plan_is_the_mean_and_names_the_nearest_demonstration() {
        // u of 0.0, 0.1 and 0.5 at every pose: the mean u is 0.2, nearest to demonstration 1.
        let motions: Vec<Vec<_>> =
            [0.0, 0.1, 0.5].iter().map(|&u| vec![pose(u, 0.0, 0.0, 1.0); 2]).collect();
        let set = set(&[0.0, 0.5, 1.0], &motions);
        let planner = ReferencePlanner::new(ReferenceKind::Mean, &set, 0).unwrap();
        let plans = planner.plan_batch(&[observation(0.0), observation(1.0)]).unwrap();
        let expected: Vec<f32> = [pose(0.2, 0.0, 0.0, 1.0); 2].iter().flatten().copied().collect();
        for plan in &plans {
            assert!(close(&plan.motion.to_flat(), &expected));
            assert_eq!(plan.motion, plan.retrieved.motion);
            assert_eq!(plan.retrieved.index, 1);
            // Motion distance to demonstration 1: 0.1 in u at depth 1 is 0.1 * (W - 1)
            // / 2 / fx metres in x at both poses.
            let camera = set.camera();
            let dx = 0.1 * (camera.intrinsics.width as f64 - 1.0) / 2.0 / camera.intrinsics.fx;
            let expected_score = (2.0 * dx * dx).sqrt() as f32;
            assert!(
                (plan.retrieved.score - expected_score).abs() < 1e-5,
                "{}",
                plan.retrieved.score
            );
        }
    }

    #[test]
    fn orientations_that_cancel_out_have_no_mean() {
        // A half turn about z and no turn: the mean rows are zero.
        let set = set(
            &[0.0, 1.0],
            &[vec![pose(0.0, 0.0, 0.0, 1.0)], vec![pose(0.0, 0.0, std::f32::consts::PI, 1.0)]],
        );
        let e = ReferencePlanner::new(ReferenceKind::Mean, &set, 0).unwrap_err();
        assert!(e.to_string().contains("mean rotation of pose 0"), "{e}");
    }

    #[test]
    fn the_pixel_neighbour_is_the_nearest_image_by_l2() {
        let motions: Vec<Vec<_>> =
            [0.0, 0.1, 0.5].iter().map(|&u| vec![pose(u, 0.0, 0.0, 1.0)]).collect();
        let set = set(&[0.0, 0.5, 1.0], &motions);
        let planner = ReferencePlanner::new(ReferenceKind::Pixel, &set, 0).unwrap();
        let plans =
            planner.plan_batch(&[observation(0.6), observation(0.9), observation(0.0)]).unwrap();
        let found: Vec<usize> = plans.iter().map(|p| p.retrieved.index).collect();
        assert_eq!(found, [1, 2, 0]);
        // 16 values each 0.1 away from 0.5: sqrt(16 * 0.01) = 0.4; the training image itself is 0 away.
        assert!((plans[0].retrieved.score - 0.4).abs() < 1e-5, "{}", plans[0].retrieved.score);
        assert_eq!(plans[2].retrieved.score, 0.0);
        assert_eq!(plans[0].motion, set.motion(1).unwrap());
    }

    #[test]
    fn a_training_image_finds_its_own_demonstration_by_pixels() {
        let set = synthetic::reaching_set(12, [8, 8], 4, 3).unwrap();
        let planner = ReferencePlanner::new(ReferenceKind::Pixel, &set, 0).unwrap();
        for i in 0..set.len() {
            let o = Observation::new(set.image(i).to_vec(), set.image_size()).unwrap();
            let plan = planner.plan(&o).unwrap();
            assert_eq!((plan.retrieved.index, plan.retrieved.score), (i, 0.0));
        }
    }

    #[test]
    fn random_draws_depend_on_the_observation_and_the_seed_only() {
        let set = synthetic::reaching_set(5, [4, 4], 3, 1).unwrap();
        let observations: Vec<Observation> = (0..200)
            .map(|i| {
                let (image, _) = synthetic::episode(-0.8 + 0.008 * i as f32, 0.1, [4, 4], 3);
                Observation::new(image, [4, 4]).unwrap()
            })
            .collect();
        let planner = ReferencePlanner::new(ReferenceKind::Random, &set, 7).unwrap();
        let picks: Vec<usize> =
            planner.plan_batch(&observations).unwrap().iter().map(|p| p.retrieved.index).collect();
        // One at a time, in reverse order, and from a second planner: the same draws.
        let again = ReferencePlanner::new(ReferenceKind::Random, &set, 7).unwrap();
        for (o, &pick) in observations.iter().zip(&picks).rev() {
            let plan = again.plan(o).unwrap();
            assert_eq!(plan.retrieved.index, pick);
            assert_eq!(plan.motion, set.motion(pick).unwrap());
        }
        // Every demonstration is drawn, each about 40 times in 200.
        for i in 0..set.len() {
            let count = picks.iter().filter(|&&p| p == i).count();
            assert!((20..=60).contains(&count), "demonstration {i} drawn {count} times");
        }
        // Another seed draws differently.
        let other = ReferencePlanner::new(ReferenceKind::Random, &set, 8).unwrap();
        let other_picks: Vec<usize> =
            other.plan_batch(&observations).unwrap().iter().map(|p| p.retrieved.index).collect();
        let same = picks.iter().zip(&other_picks).filter(|(a, b)| a == b).count();
        assert!(same < 100, "{same} of 200 draws agree across seeds");
    }

    #[test]
    fn bad_input_is_refused_with_reasons() {
        let set = synthetic::reaching_set(3, [4, 4], 3, 1).unwrap();
        for kind in ReferenceKind::ALL {
            let planner = ReferencePlanner::new(kind, &set, 0).unwrap();
            assert!(planner.plan_batch(&[]).unwrap().is_empty());
            let wrong = Observation::new(vec![0.5; 8 * 8 * IMAGE_CHANNELS], [8, 8]).unwrap();
            let e = planner.plan(&wrong).unwrap_err();
            assert!(e.to_string().contains("8x8") && e.to_string().contains("4x4"), "{e}");
        }
        let e = "median".parse::<ReferenceKind>().unwrap_err();
        assert!(e.to_string().contains("mean, random, pixel"), "{e}");
        assert_eq!("pixel".parse::<ReferenceKind>().unwrap(), ReferenceKind::Pixel);
        assert_eq!(ReferenceKind::Random.method_name(), "reference-random");
    }
}
