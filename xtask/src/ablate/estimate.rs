//! How long a run will take, printed before it starts.
//!
//! The per-sample costs are one-thread figures measured on the 2-core development machine
//! (docs/performance.md: `read-cli train` on the `small` preset at batch 8 ran 6.9
//! reverse-network and 10.4 VAE steps/s per process with two trainings sharing the cores;
//! a 64x64 image encodes in about 2 ms and one reverse call on a batch of plans costs
//! about 2 ms per plan; executing a plan in read-sim about 60 ms). They scale with the
//! image area for other resolutions. The estimate is a guide, not a promise: a loaded
//! machine is slower.

use read_planner::{Method, PlannerConfig, ReverseSolver};

use super::Settings;
use super::experiments::{Requirements, Start};

/// Seconds per training sample of one reverse-network step (one thread, 64x64).
const REVERSE_SAMPLE_S: f64 = 1.0 / (6.9 * 8.0);
/// Seconds per training sample of one VAE step.
const VAE_SAMPLE_S: f64 = 1.0 / (10.4 * 8.0);
/// Seconds to encode one 64x64 image.
const ENCODE_S: f64 = 0.002;
/// Seconds of one reverse-network call per plan, in a batch.
const CALL_S: f64 = 0.002;
/// Seconds to execute one plan in the simulator.
const EXECUTE_S: f64 = 0.06;
/// Network calls of one VPSDE plan, whose adaptive solver picks its own steps (N = 0):
/// 80, measured on a tiny model trained 30 steps on 20 PB demonstrations (docs/performance.md);
/// a well-trained model's flow may need more or fewer.
const VPSDE_CALLS: f64 = 80.0;

/// DMO-EBM's training step against a reverse-network step: 16 candidate motions per image
/// through the transformer (measured 1.16 against 6.9 steps/s at batch 8, `read-cli train`).
const EBM_STEP_COST: f64 = 6.0;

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

/// One training step of `method` in reverse-network steps.
fn step_cost(method: Method) -> f64 {
    if method == Method::DmoEbm { EBM_STEP_COST } else { 1.0 }
}

/// The estimated wall time of the trainings and evaluations of `needs` on `s.jobs`
/// workers, in minutes (datasets, which take seconds, are left out).
pub fn minutes(s: &Settings, needs: &Requirements) -> f64 {
    let area = f64::from(s.resolution * s.resolution) / (64.0 * 64.0);
    let seeds = s.seeds.len() as f64;
    let mut seconds = 0.0;
    let read_trained = needs.trainings.iter().any(|t| t.method == Method::Read);
    for t in &needs.trainings {
        let n = calls(
            t.method,
            PlannerConfig::default_inference_steps(t.method, ReverseSolver::EulerMaruyama),
        );
        let batch = s.batch_size as f64;
        let mut cost = s.steps as f64 * batch * REVERSE_SAMPLE_S * area * step_cost(t.method);
        // READ-L reuses READ's VAE when READ is trained too; the baselines have none.
        let own_vae = t.method == Method::Read || (t.method == Method::ReadL && !read_trained);
        if own_vae {
            cost += s.vae_steps as f64 * batch * VAE_SAMPLE_S;
        }
        let validations = (s.steps / s.validate_every.max(1)) as f64;
        cost += validations
            * (s.train as f64 * ENCODE_S * area + s.validation as f64 * n * CALL_S * area);
        seconds += cost * seeds;
    }
    for e in &needs.evals {
        // Image retrieval re-ranks a shortlist; a truth neighbour is a motion-space lookup.
        let retrieval = if matches!(e.start, Start::Image) { 0.01 } else { 0.0 };
        let n = calls(e.training.method, e.steps);
        seconds += seeds * s.test as f64 * (n * CALL_S * area + EXECUTE_S + retrieval);
    }
    seconds * s.tasks.len() as f64 / s.jobs.max(1) as f64 / 60.0
}
