//! Alg. 2, the paper's training procedure, for its three methods: one function per line
//! group, so each can be checked against the paper.
//!
//! ```text
//! Algorithm 2: Training Procedure
//! 1 Sample I, M(0) from D;
//! 2 t ~ uniform[0, 1];
//! 3 M^R <- Motion-based Retrieval(D, M(0));
//! 4 M(t) <- Forward(M(0), M^R, t);
//! 5 M^(0) <- Reverse(M(t), I, t);
//! 6 Update Reverse() on grad Loss(M^(0), M(0));
//! ```
//!
//! Lines 1 to 3 are the trainer's draw of a batch: episodes, times in `[1e-5, 1)` and, for
//! each episode, one of its motion's K nearest other motions (`Trainer::draw_batch`).
//! The functions here are lines 4 to 6 given that draw: READ's forward process runs in the
//! motion VAE's latent and is decoded ([`read_input`]), READ-O's runs in task space
//! ([`direct_input`]), both are scored by the pose loss ([`task_space_loss`]); READ-L
//! runs the whole procedure in the latent ([`direct_input`], [`read_l_loss`]). The departures from Alg. 2
//! (clean starts, image shifts, the retrieval objective) are applied by the trainer
//! around these functions, each only when a run asks for it.

use candle_core::Tensor;
use read_nets::{LatentReverseNet, MotionVae, ReverseNet};
use read_planner::{latent_forward, marginal, pose_loss};
use read_sde::IrSde;

use crate::error::Result;

/// READ, line 4: `M(t) = Dec(z(t))` with `z(t)` the IR-SDE's marginal from `z0 = Enc(M0)`
/// towards `zR = Enc(MR)` at each row's time `t` (Alg. 3), `noise [B, d]` standard normal.
/// The VAE is frozen in this phase, so the input carries no gradient.
pub(crate) fn read_input(
    vae: &MotionVae,
    sde: &IrSde,
    (z0, zr): (&Tensor, &Tensor),
    t: &[f32],
    noise: &Tensor,
) -> Result<Tensor> {
    Ok(latent_forward(vae, sde, z0, zr, t, noise)?.detach())
}

/// READ-O and READ-L, line 4 where the forward process runs in the reverse network's own
/// space: the IR-SDE's marginal from `x0` towards `xR` (READ-O: motions `M0`, `MR` and
/// `noise [B, S, 10]`; READ-L: latents `z0`, `zR` and `noise [B, d]`).
pub(crate) fn direct_input(
    sde: &IrSde,
    (x0, xr): (&Tensor, &Tensor),
    t: &[f32],
    noise: &Tensor,
) -> Result<Tensor> {
    marginal(sde, x0, xr, t, noise)
}

/// READ and READ-O, lines 5 and 6: `M^(0) = Reverse(M(t), I, t)` and the loss, the sum
/// over the pose keys (uv, z, rotation, grip) of each key's mean squared error against
/// `M0`.
pub(crate) fn task_space_loss(
    reverse: &ReverseNet,
    images: &Tensor,
    input: &Tensor,
    t: &Tensor,
    m0: &Tensor,
) -> Result<Tensor> {
    pose_loss(&reverse.forward(images, input, t)?, m0)
}

/// READ-L, lines 5 and 6: `z^(0) = Reverse(z(t), I, t)` and its mean squared error
/// against `z0`.
pub(crate) fn read_l_loss(
    latent: &LatentReverseNet,
    images: &Tensor,
    input: &Tensor,
    t: &Tensor,
    z0: &Tensor,
) -> Result<Tensor> {
    let predicted = latent.forward(images, input, t)?;
    Ok((predicted - z0)?.sqr()?.mean_all()?)
}
