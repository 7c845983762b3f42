//! Where a READ-family plan's error comes from, measured on held-out episodes without the
//! simulator.
//!
//! A plan is the reverse network's correction of a decoded motion, so its precision is
//! bounded by three things this module measures apart:
//!
//! - **the retrieval**: the retrieved motion's error against the expert's;
//! - **the motion VAE** (READ, READ-L): `Dec(Enc(M0))` against `M0`, the error every later
//!   reverse call starts from, and how many latent dimensions carry the motion at all
//!   (a posterior whose spread across motions is below its own noise is a dimension the
//!   decoder cannot read: a KL term too strong for the motions' units collapses them);
//! - **the reverse network at each t**: Alg. 2's training input `Forward(M0, MR, t)` (with
//!   `MR` the retrieved motion, as inference pairs them) and the network's prediction from
//!   it, against `M0`. Where the prediction is no nearer the expert than its input, the
//!   network does not remove the noise at that t, and Alg. 1's calls there undo the plan.
//!
//! Errors are split as the motion distance is ([`read_motion::distance`]): the position
//! part (metres of the camera-frame xyz) and the weighted rotation part, with the per-pose
//! root-mean-square of `(u, v)`, depth and grip beside them.

use candle_core::{DType, Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use read_motion::distance::motion_features;
use read_motion::{Camera, Motion, MotionError};
use read_nets::{POSE_DIM, standard_normal};
use serde::{Deserialize, Serialize};

use read_planner::refine::{Denoiser, LatentReverse, TaskSpaceReverse, to_motions};
use read_planner::{
    DiffusionPlanner, ImageFeatures, Method, PlannerError, Result, TrainingSet, marginal,
};

/// Episodes encoded and denoised per batch.
const BATCH: usize = 16;

/// The times [`diagnose`] measures the reverse network at by default.
pub const DEFAULT_TIMES: [f64; 8] = [0.02, 0.1, 0.2, 0.3, 0.5, 0.7, 0.9, 1.0];

/// Mean errors of a set of motions against the expert's, over episodes.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionErrors {
    /// The motion distance.
    pub distance: f64,
    /// Its position part: the L2 norm of the camera-frame xyz differences of every pose.
    pub position: f64,
    /// Its rotation part: the L2 norm of the weighted 6D-rotation differences.
    pub rotation: f64,
    /// Per-pose root-mean-square of the `(u, v)` difference (normalised image coordinates).
    pub uv_rms: f64,
    /// Per-pose root-mean-square of the depth difference, metres.
    pub depth_rms: f64,
    /// Per-pose root-mean-square of the grip difference.
    pub grip_rms: f64,
}

impl MotionErrors {
    /// The errors of `motions` against `truths` (pairwise, same horizon), seen by `camera`.
    pub fn between(motions: &[Motion], truths: &[Motion], camera: &Camera) -> Result<Self> {
        let mut sums = Sums::default();
        sums.add(motions, truths, camera)?;
        Ok(sums.mean())
    }
}

/// Running sums of [`MotionErrors`] over batches.
#[derive(Debug, Default, Clone, Copy)]
struct Sums {
    episodes: usize,
    poses: usize,
    distance: f64,
    position: f64,
    rotation: f64,
    uv_sq: f64,
    depth_sq: f64,
    grip_sq: f64,
}

impl Sums {
    fn add(&mut self, motions: &[Motion], truths: &[Motion], camera: &Camera) -> Result<()> {
        if motions.len() != truths.len() {
            return Err(PlannerError::InvalidInput {
                name: "motions",
                reason: format!(
                    "{} motions against {} expert motions",
                    motions.len(),
                    truths.len()
                ),
            });
        }
        for (m, truth) in motions.iter().zip(truths) {
            if m.len() != truth.len() {
                return Err(
                    MotionError::HorizonMismatch { left: m.len(), right: truth.len() }.into()
                );
            }
            // The motion distance's feature vector, split at its rotation part: the distance
            // is the norm of the whole, so it follows from the two parts' norms.
            let (a, b) = (motion_features(m, camera), motion_features(truth, camera));
            let split = 3 * m.len();
            let squares = |x: &[f32], y: &[f32]| {
                x.iter().zip(y).map(|(x, y)| f64::from(x - y).powi(2)).sum::<f64>()
            };
            let (position, rotation) =
                (squares(&a[..split], &b[..split]), squares(&a[split..], &b[split..]));
            self.distance += (position + rotation).sqrt();
            self.position += position.sqrt();
            self.rotation += rotation.sqrt();
            for (p, q) in m.poses().iter().zip(truth.poses()) {
                self.uv_sq += (p.u - q.u).powi(2) + (p.v - q.v).powi(2);
                self.depth_sq += (p.z - q.z).powi(2);
                self.grip_sq += (p.grip - q.grip).powi(2);
            }
            self.episodes += 1;
            self.poses += m.len();
        }
        Ok(())
    }

    fn mean(&self) -> MotionErrors {
        let (e, p) = (self.episodes.max(1) as f64, self.poses.max(1) as f64);
        MotionErrors {
            distance: self.distance / e,
            position: self.position / e,
            rotation: self.rotation / e,
            uv_rms: (self.uv_sq / p).sqrt(),
            depth_rms: (self.depth_sq / p).sqrt(),
            grip_rms: (self.grip_sq / p).sqrt(),
        }
    }
}

/// How the motion VAE's latent is used, dimension by dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LatentUsage {
    /// Per dimension: the standard deviation of the posterior mean across the episodes.
    pub spread: Vec<f64>,
    /// Per dimension: the mean posterior standard deviation.
    pub noise: Vec<f64>,
}

impl LatentUsage {
    /// Per dimension: `spread / noise`, how far apart motions sit in units of the noise
    /// the decoder was trained to ignore.
    pub fn signal_to_noise(&self) -> Vec<f64> {
        self.spread.iter().zip(&self.noise).map(|(s, n)| s / n.max(f64::MIN_POSITIVE)).collect()
    }

    /// Dimensions whose signal-to-noise ratio is at least 1: those that tell motions apart.
    pub fn informative(&self) -> usize {
        self.signal_to_noise().iter().filter(|&&r| r >= 1.0).count()
    }
}

/// The motion VAE's part of the error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VaeDiagnosis {
    /// `Dec(Enc(M0))` against `M0`.
    pub reconstruction: MotionErrors,
    /// The latent's use.
    pub latent: LatentUsage,
    /// The KL weight the VAE was trained with.
    pub kl_weight: f64,
}

/// The reverse network at one time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DenoiserPoint {
    /// The time.
    pub t: f64,
    /// Alg. 2's input at `t`, `Forward(M0, MR, t)`, against `M0`.
    pub input: MotionErrors,
    /// The network's clean prediction from it, against `M0`.
    pub prediction: MotionErrors,
}

/// Everything [`diagnose`] measures.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Diagnosis {
    /// The model's method.
    pub method: Method,
    /// Episodes measured.
    pub episodes: usize,
    /// The seed of the forward process's noise.
    pub seed: u64,
    /// The retrieved motions against the expert's.
    pub retrieved: MotionErrors,
    /// Alg. 1's first call, `Reverse(I, MR, 1)` (READ-L: its latent network on `Enc(MR)`
    /// at t = 1, decoded), against the expert's.
    pub first_call: MotionErrors,
    /// The motion VAE (READ, READ-L).
    pub vae: Option<VaeDiagnosis>,
    /// The reverse network at each measured time, in the order asked.
    pub denoiser: Vec<DenoiserPoint>,
}

/// Measures `planner`'s model on every episode of `split` (held-out episodes with their
/// expert motions, retrieving from the planner's database) at the times `times` (each in
/// `(0, 1]`), with the forward noise drawn from `seed`. READ, READ-O and READ-L only: the
/// baselines have no IR-SDE forward process to measure.
pub fn diagnose(
    planner: &DiffusionPlanner,
    split: &TrainingSet,
    times: &[f64],
    seed: u64,
) -> Result<Diagnosis> {
    let model = planner.model();
    let method = model.config.method;
    if !matches!(method, Method::Read | Method::ReadO | Method::ReadL) {
        return Err(PlannerError::InvalidInput {
            name: "model",
            reason: format!(
                "diagnosis measures READ's family (read, read-o, read-l): their IR-SDE forward \
                 process and reverse network; {method} has neither"
            ),
        });
    }
    if let Some(&bad) = times.iter().find(|t| !(t.is_finite() && **t > 0.0 && **t <= 1.0)) {
        return Err(PlannerError::InvalidInput {
            name: "times",
            reason: format!("{bad} is not in (0, 1]"),
        });
    }
    if split.is_empty() {
        return Err(PlannerError::InvalidData("the split has no episodes to diagnose".into()));
    }
    if split.horizon() != model.networks.horizon()
        || split.image_size() != model.networks.image_size()
    {
        return Err(PlannerError::InvalidData(format!(
            "the split's {}x{} images and {} poses differ from the model's {}x{} and {}",
            split.image_size()[0],
            split.image_size()[1],
            split.horizon(),
            model.networks.image_size()[0],
            model.networks.image_size()[1],
            model.networks.horizon()
        )));
    }
    let sde = model.config.irsde()?;
    let weights = &model.weights;
    let vae = weights.vae();
    let (s, device) = (split.horizon(), Device::Cpu);
    let camera = *split.camera();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut retrieved_sums, mut first_sums, mut recon_sums) =
        (Sums::default(), Sums::default(), Sums::default());
    let mut inputs = vec![Sums::default(); times.len()];
    let mut predictions = vec![Sums::default(); times.len()];
    let (mut mus, mut sigmas): (Vec<Vec<f32>>, Vec<Vec<f32>>) = (Vec::new(), Vec::new());
    let indices: Vec<usize> = (0..split.len()).collect();
    for chunk in indices.chunks(BATCH) {
        let b = chunk.len();
        let truths = chunk.iter().map(|&i| split.motion(i)).collect::<Result<Vec<_>>>()?;
        let m0 = split.motions_tensor(chunk, &device)?;
        let features = ImageFeatures::encode(weights, &split.images_tensor(chunk, &device)?)?;
        let retrieved = (0..b)
            .map(|i| planner.retrieve(&features.narrow(i, 1)?).map(|r| r.motion))
            .collect::<Result<Vec<_>>>()?;
        retrieved_sums.add(&retrieved, &truths, &camera)?;
        let flat: Vec<f32> = retrieved.iter().flat_map(Motion::to_flat).collect();
        let mr = Tensor::from_vec(flat, (b, s, POSE_DIM), &device)?;
        let ones = Tensor::ones(b, DType::F32, &device)?;
        let latents = match vae {
            Some(vae) => {
                let (mu, logvar) = vae.encode_distribution(&m0)?;
                let (mu, logvar) = (mu.detach(), logvar.detach());
                let sigma = (logvar * 0.5)?.exp()?;
                mus.extend(mu.to_vec2::<f32>()?);
                sigmas.extend(sigma.to_vec2::<f32>()?);
                recon_sums.add(&to_motions(&vae.decode(&mu)?.detach(), s)?, &truths, &camera)?;
                Some((mu, vae.encode(&mr)?.detach()))
            }
            None => None,
        };
        let denoiser: Box<dyn Denoiser + '_> = match (&features, weights.latent()) {
            (ImageFeatures::Tokens { tokens, .. }, Some(network)) => {
                Box::new(LatentReverse { network, tokens })
            }
            (ImageFeatures::Map(map), None) => {
                let network = weights.reverse().ok_or_else(|| {
                    PlannerError::InvalidData("no task-space reverse network".into())
                })?;
                Box::new(TaskSpaceReverse { network, features: map })
            }
            _ => {
                return Err(PlannerError::InvalidData(format!(
                    "{method}'s features and network differ"
                )));
            }
        };
        // Everything in the denoiser's own space: READ-L's latents, the others' motions.
        let decode = |x: &Tensor| -> Result<Vec<Motion>> {
            match (method, vae) {
                (Method::ReadL, Some(vae)) => to_motions(&vae.decode(x)?.detach(), s),
                _ => to_motions(x, s),
            }
        };
        let start = match (method, &latents) {
            (Method::ReadL, Some((_, zr))) => zr.clone(),
            _ => mr.clone(),
        };
        first_sums.add(&decode(&denoiser.predict_clean(&start, &ones)?)?, &truths, &camera)?;
        for (k, &t) in times.iter().enumerate() {
            let tv = vec![t as f32; b];
            let tt = Tensor::from_vec(tv.clone(), b, &device)?;
            let (input, noisy) = match (method, vae, &latents) {
                (Method::Read, Some(vae), Some((z0, zr))) => {
                    let noise = standard_normal(z0.dims(), &mut rng, &device)?;
                    let decoded = vae.decode(&marginal(&sde, z0, zr, &tv, &noise)?)?.detach();
                    (to_motions(&decoded, s)?, decoded)
                }
                (Method::ReadL, Some(_), Some((z0, zr))) => {
                    let noise = standard_normal(z0.dims(), &mut rng, &device)?;
                    let z = marginal(&sde, z0, zr, &tv, &noise)?;
                    (decode(&z)?, z)
                }
                _ => {
                    let noise = standard_normal(m0.dims(), &mut rng, &device)?;
                    let x = marginal(&sde, &m0, &mr, &tv, &noise)?;
                    (to_motions(&x, s)?, x)
                }
            };
            inputs[k].add(&input, &truths, &camera)?;
            predictions[k].add(
                &decode(&denoiser.predict_clean(&noisy, &tt)?)?,
                &truths,
                &camera,
            )?;
        }
    }
    let vae_diagnosis = vae.map(|vae| VaeDiagnosis {
        reconstruction: recon_sums.mean(),
        latent: latent_usage(&mus, &sigmas),
        kl_weight: vae.config().kl_weight,
    });
    Ok(Diagnosis {
        method,
        episodes: split.len(),
        seed,
        retrieved: retrieved_sums.mean(),
        first_call: first_sums.mean(),
        vae: vae_diagnosis,
        denoiser: times
            .iter()
            .zip(inputs.iter().zip(&predictions))
            .map(|(&t, (i, p))| DenoiserPoint { t, input: i.mean(), prediction: p.mean() })
            .collect(),
    })
}

/// Per-dimension spread of the posterior means and mean posterior noise.
fn latent_usage(mus: &[Vec<f32>], sigmas: &[Vec<f32>]) -> LatentUsage {
    let n = mus.len().max(1) as f64;
    let dims = mus.first().map_or(0, Vec::len);
    let column = |rows: &[Vec<f32>], d: usize| -> Vec<f64> {
        rows.iter().map(|r| f64::from(r[d])).collect()
    };
    let spread = (0..dims)
        .map(|d| {
            let values = column(mus, d);
            let mean = values.iter().sum::<f64>() / n;
            (values.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt()
        })
        .collect();
    let noise = (0..dims).map(|d| column(sigmas, d).iter().sum::<f64>() / n).collect();
    LatentUsage { spread, noise }
}

#[cfg(test)]
mod tests {
    use super::*;
    use read_planner::synthetic;

    fn motion(z_offset: f32, grip: f32) -> Motion {
        let flat: Vec<f32> = (0..5)
            .flat_map(|i| {
                let s = i as f32 / 4.0;
                [
                    0.2 * s - 0.1,
                    0.1 - 0.3 * s,
                    1.0 + 0.1 * s + z_offset,
                    1.0,
                    0.0,
                    0.0,
                    0.0,
                    1.0,
                    0.0,
                    grip,
                ]
            })
            .collect();
        Motion::from_flat(&flat, 5).unwrap()
    }

    #[test]
    fn a_depth_shift_is_all_depth_and_position_and_no_rotation() {
        let camera = synthetic::camera([16, 16]).unwrap();
        let truth = [motion(0.0, 0.0)];
        let same = MotionErrors::between(&truth, &truth, &camera).unwrap();
        assert_eq!(same, MotionErrors::default());
        let deeper = MotionErrors::between(&[motion(0.01, 0.0)], &truth, &camera).unwrap();
        assert!((deeper.depth_rms - 0.01).abs() < 1e-6, "{deeper:?}");
        assert_eq!((deeper.uv_rms, deeper.grip_rms, deeper.rotation), (0.0, 0.0, 0.0));
        assert!((deeper.distance - deeper.position).abs() < 1e-9, "{deeper:?}");
        // The depth alone moves each of the 5 poses by 1 cm along the camera axis.
        assert!(deeper.position >= 0.01 * 5f64.sqrt() - 1e-6, "{deeper:?}");
        let opened = MotionErrors::between(&[motion(0.0, 1.0)], &truth, &camera).unwrap();
        assert_eq!((opened.grip_rms, opened.distance), (1.0, 0.0), "the grip is not a distance");
        let e = MotionErrors::between(&truth, &[], &camera).unwrap_err().to_string();
        assert!(e.contains("1 motions against 0"), "{e}");
    }

    #[test]
    fn latent_usage_counts_the_dimensions_whose_spread_exceeds_their_noise() {
        let usage = latent_usage(
            &[vec![0.0, 1.0, 0.0], vec![2.0, 1.0, 0.2]],
            &[vec![0.5, 1.0, 0.5], vec![0.5, 1.0, 0.5]],
        );
        assert_eq!(usage.spread, [1.0, 0.0, 0.10000000149011612]);
        assert_eq!(usage.noise, [0.5, 1.0, 0.5]);
        let ratios = usage.signal_to_noise();
        assert_eq!(ratios[..2], [2.0, 0.0]);
        assert!((ratios[2] - 0.2).abs() < 1e-6);
        assert_eq!(usage.informative(), 1);
    }
}
