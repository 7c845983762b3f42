//! The paper's seven baselines (Table 1): Deterministic, DDPM, VPSDE, R2-Diff and VPSDE+CG
//! on READ's image-conditioned reverse network, VINN and DMO-EBM on its image encoder
//! (and, for DMO-EBM, its STE and transformer) with heads of their own.
//!
//! The first four use [`read_nets::ReverseNet`] unchanged: the ConvNeXt UNet image encoder, STE
//! (image features sampled under each input pose), the transformer and the per-key heads
//! with their skip connection. So a row of Table 1 measures the method (objective and
//! sampler), not a different network. What changes is what the network is asked for:
//!
//! - **Deterministic** regresses the motion directly (READ's pose loss, no diffusion, no
//!   retrieval). Its input motion is a fixed query: the mean motion of the training set at
//!   training time and of the retrieval database at planning time (the same motions when
//!   the database is the training set, as `read-cli train` builds it), at t = 1, so STE
//!   samples the image along the average path. The authors' network instead pools the
//!   image features to 16x16 tokens and decodes a learned query; ours keeps STE so that
//!   the comparison with READ is about the objective.
//! - **DDPM** predicts the noise of the discrete 1000-step linear schedule (Ho et al.,
//!   betas 1e-4 to 0.02) in task space and samples ancestrally from Gaussian noise, 1000
//!   network calls per plan. The noise prediction is read off the reverse network as
//!   `eps^ = Reverse(I, x_k, (k + 1) / K) - x_k` (the heads' output without the skip), so
//!   the network is the same module with the same weights layout.
//! - **VPSDE** predicts the noise of the continuous VP-SDE (beta 0.01 -> 2.0, the authors'
//!   setting), `eps^ = Reverse(I, x_t, t) - x_t`, and samples by integrating the
//!   probability-flow ODE from t = 1 to 1e-3 with read-sde's adaptive RKF45
//!   (rtol = atol = 1e-5), one ODE per plan so that a plan does not depend on its batch.
//!   The number of network calls is the solver's and is reported per plan
//!   ([`crate::PlanTiming::network_calls`]). Note that with beta_max = 2 the marginal at
//!   t = 1 is not N(0, I) (its mean keeps e^{-0.5025} = 0.60 of the clean motion), yet the
//!   sampler starts from N(0, I), as the authors' does.
//! - **R2-Diff** (SDEdit from the retrieved motion): a DDPM whose linear schedule runs from
//!   beta 1e-5 over 1000 steps to an end beta fitted on the training data so that
//!   `alpha_bar_K = sigma^2 / (sigma^2 + d)`, with `sigma = 2` and `d` the largest squared
//!   uv or z gap between a training motion and its nearest other motion (the authors'
//!   `calculate_end`, `TARGET_MODE: max`, `MAX_RANK: 1`; they fit the end beta by gradient
//!   descent on their product, read-sde by bisection). Where the training motions are so
//!   alike that a constant 1e-5 already noises further than that (RW at 200
//!   demonstrations), the schedule is the constant beta that ends at the target instead.
//!   Planning retrieves MR, noises it to
//!   step N (default: all K steps) and denoises ancestrally with the image-conditioned
//!   noise predictor; N = 0 is the retrieved motion alone, as for READ.
//!
//! - **VPSDE+CG**: VPSDE conditioned on the retrieved motion with classifier-free guidance.
//!   Its network ([`read_nets::GuidedReverseNet`]) is the reverse network with a third
//!   token stream, the retrieved motion MR embedded pose by pose (the only network that
//!   differs: a condition needs an input). Training pairs each motion with one of its K = 3
//!   nearest other motions as MR (READ's pairing) and keeps the condition in a batch with
//!   probability 0.9 ([`BaselineSettings::condition_rate`], the authors' rate), dropping
//!   the MR stream otherwise. Planning integrates VPSDE's probability-flow ODE from N(0, I)
//!   with `eps = w eps(x | I, MR) + (1 - w) eps(x | I)`, `w` =
//!   [`BaselineSettings::guidance_weight`] (`read-cli train --guidance-weight`, default 1,
//!   the value the authors evaluate with). Two departures from the authors' code, on
//!   purpose: their guided branch at sampling time feeds MR *without* the image tokens, a
//!   combination their training never shows the network (it always keeps the image), and
//!   they combine as `w a - (1 - w) b`; here the conditional branch is the trained one
//!   (image and MR) and the combination the standard one. Their variant ignores the image
//!   at w = 1, which may be why it is the paper's weakest row (14.6 %); ours is not
//!   expected to reproduce that.
//!
//! For Deterministic, DDPM and VPSDE the planner still retrieves a demonstration: the
//! model directory format holds a database for every method, and the retrieved motion is
//! reported beside the plan as a diagnostic, but the plan does not use it. Its cost is in
//! [`crate::PlanTiming::retrieval`], apart from encoding and refinement.
//!
//! - **VINN** (Pari et al.): a self-supervised image embedding and locally weighted
//!   regression. The network ([`read_nets::ByolNet`]) is READ's image encoder with BYOL's
//!   projector and predictor; the representation is the pixel mean of the encoder's map.
//!   It is trained by BYOL on the database images alone (no motion enters the loss): two
//!   augmented views per image ([`augmented_view`]: the authors' random resized crop of
//!   scale 0.6 to 1, colour jitter 0.8 with probability 0.3, greyscale 0.2, 3x3 blur 0.2; the
//!   jitter has no hue term), the online prediction of one view against the target
//!   projection of the other, symmetrised. The target network is the trainer's weight
//!   average (read-train's `TrainConfig::ema_decay`, [`VinnSettings::target_decay`] 0.99 when
//!   the run gives none), and that average is what the model keeps. Planning embeds the
//!   image, finds the k = 5 nearest database images by mean squared embedding difference
//!   and returns the mean of their motions weighted by `softmax(-d)` ([`locally_weighted_mean`];
//!   the pose values, the 6D rotation included, averaged as they are). The retrieved motion
//!   reported beside the plan is the nearest one. Departures: the authors' embedding is an
//!   ImageNet-pretrained ResNet-50 on RGB (this machine cannot download weights; ours is
//!   trained from scratch on RGB-D), and their code's k is 1.
//! - **DMO-EBM** (Oba and Ukita): an energy model `E(I, M)` ([`read_nets::EnergyNet`]: READ's
//!   image encoder, STE, pose embedding and transformer, the pose tokens' mean through a
//!   scalar head) trained by InfoNCE: for each training image its own motion against 7
//!   other training motions and 8 smooth perturbations of it (offsets drawn at the first,
//!   middle and last pose and interpolated, scale log-uniform in 0.01 to 0.3); the authors
//!   use 31 and 32, with the perturbations decoded from a motion VAE's posterior.
//!   Planning retrieves MR as READ does (trajectory-aligned, on the energy network's image
//!   features) and descends the energy from it for N steps (default 20, N = 0 is MR alone)
//!   by derivative-free search ([`EbmSettings`]: 16 smooth perturbations scored per step,
//!   kept only when lower, scale from 0.1 shrinking by 0.7), because STE is differentiable
//!   in the image features and not in the pixel coordinates, so the energy's gradient
//!   would ignore where the path meets the scene. The authors instead rank every training
//!   motion by the energy and refine the best eight with a separately trained regression
//!   network (their "DMO"), keeping the lowest-energy result; we build the energy model and
//!   its descent, as ALGORITHMS.md describes the method, not that second network.

mod ebm;
mod objective;
mod sample;
mod settings;
mod vinn;

use crate::error::{PlannerError, Result};

pub use ebm::EbmSettings;
pub(crate) use ebm::descend;
pub use ebm::{contrastive_loss, other_motions};
pub use objective::{fit_r2diff_schedule, guided_loss, loss};
pub(crate) use sample::{GuidedPredictor, plan, plan_guided};
pub use settings::{BaselineSettings, DMO_EBM_DESCENT_STEPS, R2DiffSettings};
pub use vinn::{VinnSettings, augmented_view, locally_weighted_mean};
pub use vinn::{byol_objective, two_views};

/// The mean of flat motions of `per_motion` values each (Deterministic's query).
pub fn mean_of(motions: &[f32], per_motion: usize) -> Result<Vec<f32>> {
    let n = motions.len() / per_motion.max(1);
    if n == 0 || motions.len() != n * per_motion {
        return Err(PlannerError::InvalidData(format!(
            "{} motion values are not a whole number of {per_motion}-value motions",
            motions.len()
        )));
    }
    let mut sum = vec![0.0f64; per_motion];
    for motion in motions.chunks_exact(per_motion) {
        for (s, &x) in sum.iter_mut().zip(motion) {
            *s += f64::from(x);
        }
    }
    Ok(sum.iter().map(|s| (s / n as f64) as f32).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::method::Method;

    #[test]
    fn each_baseline_accepts_only_its_own_number_of_network_calls() {
        let s = BaselineSettings::default();
        for method in [Method::Deterministic, Method::Ddpm, Method::Vpsde, Method::R2Diff] {
            s.validate(method, s.default_inference_steps(method)).unwrap();
        }
        assert_eq!(s.default_inference_steps(Method::Ddpm), 1000);
        let e = s.validate(Method::Ddpm, 10).unwrap_err().to_string();
        assert!(e.contains("inference_steps") && e.contains("1000"), "{e}");
        assert!(s.validate(Method::Vpsde, 5).unwrap_err().to_string().contains("adaptive"));
        assert!(s.validate(Method::Deterministic, 0).is_err());
        s.validate(Method::R2Diff, 300).unwrap();
        assert!(s.validate(Method::R2Diff, 1001).is_err());
        s.validate(Method::R2Diff, 0).unwrap();
    }

    #[test]
    fn bad_settings_name_the_field() {
        let mut s = BaselineSettings::default();
        s.r2diff.sigma = -1.0;
        assert!(s.validate(Method::R2Diff, 1000).unwrap_err().to_string().contains("sigma"));
        let s = BaselineSettings { ode_end_time: 0.0, ..Default::default() };
        assert!(s.validate(Method::Vpsde, 0).unwrap_err().to_string().contains("ode_end_time"));
        let s = BaselineSettings::default();
        assert!(s.schedule(Method::R2Diff).unwrap_err().to_string().contains("fitted"));
        assert_eq!(s.schedule(Method::Ddpm).unwrap().steps(), 1000);
    }

    #[test]
    fn mean_of_averages_motion_by_motion() {
        assert_eq!(mean_of(&[1.0, 2.0, 3.0, 6.0], 2).unwrap(), vec![2.0, 4.0]);
        assert!(mean_of(&[1.0, 2.0, 3.0], 2).is_err());
        assert!(mean_of(&[], 2).is_err());
    }
}
