//! How long a run will take, printed before it starts.
//!
//! The per-sample costs are one-thread figures measured on the 2-core development machine
//! with two trainings or evaluations sharing the cores: the Table 1 run of
//! docs/results/baselines (`--tasks RT,PB,RW --methods` all ten, commit `8cb8597`, load
//! average 3-5), from `read-cli train`'s wall times at the `small` preset, batch 8: READ-O's
//! 1200 steps with five validations of 50 plans at N = 100 took 110-126 s and DDPM's, at
//! 1000 calls, 409-418 s, which gives about 1.3 ms per reverse call per plan in a batch and
//! 14 reverse-network steps/s; READ's 600 VAE steps took the rest of its 96-107 s (about 40
//! VAE steps/s). A 64x64 image encodes in about 2 ms; executing a plan in read-sim takes
//! about 60 ms. They scale with the image area for other resolutions. The estimate is a
//! guide, not a promise: a loaded machine is slower.

use read_planner::{Method, PlannerConfig, ReverseSolver};

use super::Settings;
use super::experiments::{EvalSpec, Start, Training, Variant};
use super::runner::Job;

/// Seconds per training sample of one reverse-network step (one thread, 64x64).
const REVERSE_SAMPLE_S: f64 = 1.0 / (14.0 * 8.0);
/// Seconds per training sample of one VAE step.
const VAE_SAMPLE_S: f64 = 1.0 / (40.0 * 8.0);
/// Seconds to encode one 64x64 image.
const ENCODE_S: f64 = 0.002;
/// Seconds of one reverse-network call per plan, in a batch.
const CALL_S: f64 = 0.0013;
/// Seconds to execute one plan in the simulator.
const EXECUTE_S: f64 = 0.06;
/// Network calls of one VPSDE plan, whose adaptive solver picks its own steps (N = 0):
/// 80, measured on a tiny model trained 30 steps on 20 PB demonstrations (docs/performance.md);
/// a well-trained model's flow may need more or fewer.
const VPSDE_CALLS: f64 = 80.0;

/// DMO-EBM's training step against a reverse-network step: 16 candidate motions per image
/// through the transformer (the same run: 1200 steps with five validations in 1032-1033 s,
/// 0.76 s per step once the validations' share is taken out, against 0.071 s).
const EBM_STEP_COST: f64 = 10.7;

/// A READ step with the retrieval objective against one without: the partners' images
/// through the encoder too (READ's quick-recipe jobs on the default profile's data, two
/// side by side, commit `672a4db`: 242-274 s against 132-164 s, VAE and validations
/// included, which leaves about twice the reverse steps' time).
const RETRIEVAL_LOSS_STEP_COST: f64 = 2.0;

/// Network calls per plan of `method` evaluated at `steps`, in single-motion calls.
fn calls(method: Method, steps: usize) -> f64 {
    match method {
        // VPSDE+CG at the default guidance weight 1 makes one call per evaluation too.
        Method::Vpsde | Method::VpsdeCg => VPSDE_CALLS,
        // VINN encodes the image and averages its neighbours.
        Method::Vinn => 0.0,
        // Each descent step scores 16 candidates.
        Method::DmoEbm => (steps + 1) as f64 * 16.0,
        _ => steps as f64,
    }
}

/// One training step of `t` in reverse-network steps.
fn step_cost(t: Training) -> f64 {
    match (t.method, t.variant) {
        (Method::DmoEbm, _) => EBM_STEP_COST,
        (_, Variant::RetrievalLoss(_)) => RETRIEVAL_LOSS_STEP_COST,
        _ => 1.0,
    }
}

/// The estimated one-thread seconds of training `t` for one task and seed; `read_trained`
/// says whether READ is trained in the same run (READ-L and READ's variants then reuse its
/// VAE).
pub fn training_seconds(s: &Settings, t: Training, read_trained: bool) -> f64 {
    let area = area(s);
    let n = calls(
        t.method,
        PlannerConfig::default_inference_steps(t.method, ReverseSolver::EulerMaruyama),
    );
    let batch = s.batch_size as f64;
    let mut cost = s.steps as f64 * batch * REVERSE_SAMPLE_S * area * step_cost(t);
    // READ-L and READ's variants reuse READ's VAE when READ is trained too; the baselines
    // have none.
    let own_vae = t.method.uses_vae() && !(t.adopts_reads_vae() && read_trained);
    if own_vae {
        cost += s.vae_steps as f64 * batch * VAE_SAMPLE_S;
    }
    let validations = (s.steps / s.validate_every.max(1)) as f64;
    cost + validations
        * (s.train as f64 * ENCODE_S * area + s.validation as f64 * n * CALL_S * area)
}

/// The estimated one-thread seconds of evaluation `e` on one task's test split.
pub fn eval_seconds(s: &Settings, e: EvalSpec) -> f64 {
    // Image retrieval re-ranks a shortlist; a truth neighbour is a motion-space lookup.
    let retrieval = if matches!(e.start, Start::TruthNeighbour(_)) { 0.0 } else { 0.01 };
    let n = calls(e.training.method, e.steps);
    s.test as f64 * (n * CALL_S * area(s) + EXECUTE_S + retrieval)
}

/// The jobs an earlier run has not done yet, and their estimated wall time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Remaining {
    pub jobs: usize,
    /// On the run's workers, in minutes. Datasets, overlays and the reference rows, which
    /// take seconds, count as nothing.
    pub minutes: f64,
}

/// What is left of `jobs` on `workers` workers (each job's record read once).
pub fn remaining(jobs: &[Job], workers: usize) -> Remaining {
    let done = super::runner::reusable(jobs);
    let left: Vec<&Job> = jobs.iter().zip(done).filter(|(_, done)| !done).map(|(j, _)| j).collect();
    // A fold from +0, not `sum` (whose empty sum is -0, printed "-0 min").
    let seconds = left.iter().fold(0.0, |total, j| total + j.estimate_s);
    Remaining { jobs: left.len(), minutes: seconds / workers.max(1) as f64 / 60.0 }
}

/// The image area against the 64x64 at which the costs were measured.
fn area(s: &Settings) -> f64 {
    f64::from(s.resolution * s.resolution) / (64.0 * 64.0)
}
