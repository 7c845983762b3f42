//! Simulated success on the validation split, as a training run's model-selection judge.

use read_planner::{DiffusionPlanner, PlannerError, ValidationJudge};

use crate::evaluate::{EvalOptions, TestSplit, evaluate};
use crate::scene::SceneCheck;

/// Judges a candidate model by executing its plans on a (validation) split in read-sim.
///
/// The first judgement checks every re-created scene against the stored image; the later
/// ones check the camera only, since the scenes are the same each time.
#[derive(Debug)]
pub struct SimulatedJudge<'a> {
    split: TestSplit<'a>,
    options: EvalOptions,
    judged: usize,
}

impl<'a> SimulatedJudge<'a> {
    /// A judge over `split` with read-sim's standard execution.
    pub fn new(split: TestSplit<'a>) -> Self {
        SimulatedJudge { split, options: EvalOptions::default(), judged: 0 }
    }

    /// How many models it has judged.
    pub fn judged(&self) -> usize {
        self.judged
    }
}

impl ValidationJudge for SimulatedJudge<'_> {
    fn success_rate(&mut self, planner: &DiffusionPlanner) -> Result<f64, PlannerError> {
        let scene_check = if self.judged == 0 { SceneCheck::Render } else { SceneCheck::Camera };
        let options = EvalOptions { scene_check, ..self.options };
        let evaluation = evaluate(planner, &self.split, &options, &mut |_| {})
            .map_err(|e| PlannerError::InvalidData(format!("simulated validation failed: {e}")))?;
        self.judged += 1;
        Ok(evaluation.success_rate)
    }
}
