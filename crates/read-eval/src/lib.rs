//! # read-eval: evaluate a motion planner in the read-sim benchmark
//!
//! A planner is judged by what its motions do, not by how close they are to a
//! demonstration: this crate takes a test split of a read-sim task (a read-dataset
//! directory whose manifest names the task and whose episodes carry the seeds of their
//! scenes), re-creates every episode's scene from its seed, checks that it looks like the
//! stored image, plans a motion from the stored RGB-D image, executes the plan in
//! read-sim's physics, and counts what succeeded. The report ([`Evaluation`]) holds the
//! success rate with its 95 % Wilson interval, the failures by kind, the motion distances
//! of the plans and of the retrieved motions to the expert's, and the plan and simulation
//! times, with every episode's result.
//!
//! Any [`read_planner::Planner`] can be evaluated ([`evaluate`]), including one that was
//! never trained; [`evaluate_diffusion`] also starts READ's refinement from the i-th
//! nearest motion to the truth (the paper's Tables 2a and 2b), and [`evaluate_with`]
//! takes any function of a batch of observations and their expert motions
//! ([`PlanBatch`]); [`SimulatedJudge`] lends
//! the same to a training run, which then chooses its weights by simulated success on the
//! validation split (`read-cli train --validation-success`). `read-cli eval` is a thin
//! command-line front end to this crate.
//!
//! [`diagnostics`] measures, without the simulator, where a READ-family plan's error comes
//! from on held-out episodes: the retrieval, the motion VAE and the reverse network at each
//! time (`read-cli diagnose`).
//!
//! Episodes are planned in order, one at a time by default, so a result does not depend on
//! a batch size it was not asked for, and the whole evaluation is deterministic given the
//! planner; [`EvalOptions::batch_size`] plans several per batch of network calls (1.7
//! times the episodes per second at 16, docs/performance.md), whose plans can differ from
//! single ones in the last bits.
//!
//! ## Example
//!
//! A planner that always proposes the same motion, evaluated on a split:
//!
//! ```no_run
//! use read_dataset::Dataset;
//! use read_eval::{EvalOptions, TestSplit, evaluate};
//! use read_planner::{Observation, Plan, Planner, PlannerError};
//!
//! struct Constant(Plan);
//!
//! impl Planner for Constant {
//!     fn plan_batch(&self, observations: &[Observation]) -> Result<Vec<Plan>, PlannerError> {
//!         Ok(vec![self.0.clone(); observations.len()])
//!     }
//! }
//!
//! # fn constant_plan() -> Plan { unimplemented!() }
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let dataset = Dataset::open("data/RT/test")?;
//! let split = TestSplit::new(&dataset, Some(50))?;
//! let evaluation = evaluate(&Constant(constant_plan()), &split, &EvalOptions::default(), &mut |_| {})?;
//! print!("{}", evaluation.summary());
//! # Ok(())
//! # }
//! ```
//!
//! `tests/evaluate.rs` runs the same with a split built from read-sim's expert.
#![deny(missing_docs)]

pub mod diagnostics;
mod error;
mod evaluate;
mod judge;
mod report;
mod scene;

pub use error::{EvalError, Result, Step};
pub use evaluate::{
    EvalOptions, PlanBatch, TestSplit, evaluate, evaluate_diffusion, evaluate_with,
};
pub use judge::SimulatedJudge;
pub use report::{EpisodeResult, Evaluation, Summary, failure_kind, median};
pub use scene::{SceneCheck, check_scene, same_camera};
