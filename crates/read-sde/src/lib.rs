//! Noise schedules and solvers for READ, in plain `f64` over slices.
//!
//! # What
//!
//! READ (Retrieval-Enhanced Asymmetric Diffusion, Oba et al., CVPR 2024) plans a robot
//! motion by starting from a *retrieved* demonstration instead of pure noise. Its forward
//! process is an IR-SDE, a mean-reverting SDE whose path runs from the clean motion's latent
//! `z0` towards the retrieved motion's latent `zR`:
//!
//! `dz = theta(t) (zR - z) dt + lambda sqrt(2 theta(t)) dW`,  t in [0, 1],
//!
//! with the closed-form marginal
//! `z(t) = zR + (z0 - zR) e^{-thetabar(t)} + lambda sqrt(1 - e^{-2 thetabar(t)}) eps`.
//! This crate holds that process ([`IrSde`]), the baselines' processes (the linear-beta
//! [`VpSde`] with its probability-flow ODE, and the discrete [`DdpmSchedule`]), the reverse
//! time grids ([`TimeGrid`]), Euler-Maruyama reverse steps, and the adaptive
//! Runge-Kutta-Fehlberg 4(5) solver ([`Rkf45`]) the VPSDE baseline integrates with.
//!
//! # Why this shape
//!
//! The schedules are a few lines of arithmetic, but every method in the project (READ,
//! READ-O, READ-L, DDPM, VPSDE, R2-Diff) depends on getting them exactly right, so they
//! live here once, tested against integrals, Monte Carlo runs and hand-computed values.
//! They work on `&[f64]` rather than tensors so that any backend (candle on a GPU, ndarray,
//! a plain `Vec`) can use them and so the tests need no ML stack. The library draws no random
//! numbers: every stochastic operation takes its standard normal noise as a slice, which
//! keeps results reproducible from the caller's seed.
//!
//! Conventions: diffusion time is continuous in `[0, 1]` for the SDEs and a step index for
//! DDPM. Scalar schedule functions (`theta`, `std`, ...) are total; operations on slices
//! check lengths and times and return [`SdeError`], writing into an `out` slice (or updating
//! the state in place, for reverse steps). Where the paper and the authors' code disagree the
//! configuration exposes both, defaulting to the paper: [`IrSdeConfig::paper`] runs `theta`
//! from 0.01 to 2.0 with `lambda = 0.5`, [`IrSdeConfig::authors_code`] sets `theta0 = lambda`.
//!
//! # Example: noise a latent towards a retrieved one, and back
//!
//! ```
//! use rand::SeedableRng;
//! use rand_chacha::ChaCha8Rng;
//! use rand_distr::{Distribution, StandardNormal};
//! use read_sde::{IrSde, IrSdeConfig, TimeGrid};
//!
//! let sde = IrSde::new(IrSdeConfig::paper())?;
//! let clean = [0.8, -0.3, 1.2, 0.0]; // z0, the latent of the motion to recover
//! let retrieved = [0.5, 0.1, 0.9, -0.4]; // zR, the latent of the retrieved motion
//! let mut rng = ChaCha8Rng::seed_from_u64(7);
//! let mut noise = [0.0; 4];
//! let mut draw = |noise: &mut [f64]| {
//!     noise.iter_mut().for_each(|e| *e = StandardNormal.sample(&mut rng));
//! };
//!
//! // Forward to t = 1: 37% of z0 - zR survives, under noise of std 0.47.
//! draw(&mut noise);
//! let mut z = [0.0; 4];
//! sde.sample_marginal(1.0, &clean, &retrieved, &noise, &mut z)?;
//! assert!((sde.mean_coefficient(1.0) - 0.366).abs() < 1e-3);
//!
//! // Back to t = 0 by Euler-Maruyama on the reverse SDE. The score comes from a prediction of
//! // the clean latent; a trained network would make it from (image, z, t), and here an
//! // oracle that knows z0 stands in for it.
//! let times = TimeGrid::Uniform.times(200)?;
//! let mut score = [0.0; 4];
//! for step in times.windows(2) {
//!     let (t, t_next) = (step[0], step[1]);
//!     sde.score_from_clean(t, &z, &clean, &retrieved, &mut score)?;
//!     draw(&mut noise);
//!     sde.reverse_step(t, t_next, &mut z, &retrieved, &score, &noise)?;
//! }
//! let gap = z.iter().zip(&clean).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
//! assert!(gap < 0.05, "recovered {z:?}, wanted {clean:?}");
//! # Ok::<(), read_sde::SdeError>(())
//! ```
//!
//! # Modules
//!
//! - [`irsde`]: the IR-SDE, its configuration and presets.
//! - [`vpsde`]: the VP-SDE with linear beta and its probability-flow drift.
//! - [`ddpm`]: the discrete DDPM schedule and posterior.
//! - [`grid`]: reverse time grids.
//! - [`ode`]: the adaptive RKF45 solver.
//! - [`error`]: the crate's one error type, [`SdeError`].

#![deny(missing_docs)]

pub mod ddpm;
pub mod error;
pub mod grid;
pub mod irsde;
pub mod ode;
pub mod vpsde;

pub use ddpm::{DdpmConfig, DdpmSchedule};
pub use error::SdeError;
pub use grid::{AUTHORS_END_TIME, TimeGrid, linspace};
pub use irsde::{IrSde, IrSdeConfig};
pub use ode::{OdeStats, Rkf45, Rkf45Config};
pub use vpsde::{VpSde, VpSdeConfig};
