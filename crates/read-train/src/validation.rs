//! Held-out validation during training, without the simulator: the metrics a run is
//! judged by, and the record of which weights became the model and why.
//!
//! A validation measures the model as it would plan (EMA weights when the run keeps an
//! average): it builds the retrieval database from the *training* set with the current
//! encoder, plans every validation image at the model's N, and compares the plans (and the
//! retrieved motions they started from) with the validation split's expert motions by the
//! motion distance of ALGORITHMS.md section 1. The denoiser loss on the validation split is
//! recorded beside them. The test split is never seen: choosing weights here is model
//! selection on held-out data.
//!
//! A [`read_planner::ValidationJudge`] adds what the motion distance cannot see: whether the plans
//! *succeed*. Training knows no simulator; its user (read-cli, with read-eval and read-sim)
//! passes one in, and [`Selection::BestSuccess`] chooses by it.

use read_motion::Motion;
use read_motion::distance::motion_distance;
use serde::{Deserialize, Serialize};

use crate::config::Selection;
use crate::error::{PlannerError, Result};
use read_planner::Model;
use read_planner::RetrievalDatabase;
use read_planner::TrainingSet;
use read_planner::{DiffusionPlanner, Observation, Planner};

/// Validation images planned per batch.
const PLAN_BATCH: usize = 16;

/// What [`Selection::BestValidation`] minimises, in words (recorded in every history).
pub const SELECTION_CRITERION: &str = "the lowest mean motion distance from the plans (at the \
    model's N, retrieving from the training set) to the validation split's expert motions";

/// What [`Selection::BestSuccess`] maximises, in words.
pub const SUCCESS_CRITERION: &str = "the highest success rate of the plans (at the model's N, \
    retrieving from the training set) executed on the validation split, the lower mean plan \
    distance among equals";

/// One validation of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationRecord {
    /// Denoiser steps done when it was measured.
    pub step: u64,
    /// The denoiser loss (Alg. 2's objective) on the validation split, paired with
    /// training-set neighbours as inference would be.
    pub loss: f32,
    /// The mean training loss of the steps since the previous validation (the same
    /// objective on the training batches): beside `loss`, the gap shows overfitting.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_loss: Option<f32>,
    /// Mean motion distance from the plans to the expert motions.
    pub plan_distance: f64,
    /// Median of the same.
    pub plan_distance_median: f64,
    /// Mean motion distance from the retrieved motions (N = 0) to the expert motions.
    pub retrieval_distance: f64,
    /// Median of the same.
    pub retrieval_distance_median: f64,
    /// The success rate of the plans executed on the validation split, when the run has a
    /// [`read_planner::ValidationJudge`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub success: Option<f64>,
}

/// Which weights a finished run handed out, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChosenWeights {
    /// The rule that chose them.
    pub selection: Selection,
    /// The denoiser step of the chosen weights.
    pub step: u64,
    /// In words.
    pub reason: String,
}

/// Every validation of a run, in order, and the choice made at its end.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValidationHistory {
    /// Validation episodes.
    pub episodes: usize,
    /// Fingerprint of the validation set ([`TrainingSet::fingerprint`]).
    pub fingerprint: String,
    /// The criterion of the run's selection ([`SELECTION_CRITERION`], or
    /// [`SUCCESS_CRITERION`] for [`Selection::BestSuccess`]).
    pub criterion: String,
    /// The validations, in step order.
    pub records: Vec<ValidationRecord>,
    /// Filled in when the run finishes.
    pub chosen: Option<ChosenWeights>,
}

impl ValidationHistory {
    /// The record with the lowest mean plan distance (the first of equals).
    pub fn best(&self) -> Option<&ValidationRecord> {
        self.records.iter().fold(None, |best: Option<&ValidationRecord>, r| match best {
            Some(b) if b.plan_distance <= r.plan_distance => Some(b),
            _ => Some(r),
        })
    }

    /// The record with the highest success rate, the lower plan distance among equals, the
    /// first of full equals (`None` without any judged record).
    pub fn best_success(&self) -> Option<&ValidationRecord> {
        let judged = self.records.iter().filter_map(|r| r.success.map(|s| (s, r)));
        judged
            .fold(None, |best: Option<(f64, &ValidationRecord)>, (s, r)| match best {
                Some((bs, b)) if bs > s || (bs == s && b.plan_distance <= r.plan_distance) => {
                    Some((bs, b))
                }
                _ => Some((s, r)),
            })
            .map(|(_, r)| r)
    }

    /// The best record by `selection`'s criterion (the plan distance for
    /// [`Selection::Last`], whose "best" candidate is kept beside the model).
    pub fn best_by(&self, selection: Selection) -> Option<&ValidationRecord> {
        match selection {
            Selection::BestSuccess => self.best_success(),
            Selection::Last | Selection::BestValidation => self.best(),
        }
    }
}

/// The motion distances of `model`'s plans and retrievals on `validation`, retrieving from
/// `training`: `(plan distances, retrieval distances)`, one per validation episode.
pub fn plan_distances(
    model: Model,
    training: &TrainingSet,
    validation: &TrainingSet,
) -> Result<(Vec<f64>, Vec<f64>)> {
    let planner = validation_planner(model, training, validation)?;
    planned_distances(&planner, validation)
}

/// The planner a validation measures: `model` retrieving from `training`.
pub(crate) fn validation_planner(
    model: Model,
    training: &TrainingSet,
    validation: &TrainingSet,
) -> Result<DiffusionPlanner> {
    check_compatible(training, validation)?;
    let database = RetrievalDatabase::build(&model.weights, training, &model.config.retrieval)?;
    DiffusionPlanner::new(model, database)
}

/// [`plan_distances`] with a planner already built.
pub(crate) fn planned_distances(
    planner: &DiffusionPlanner,
    validation: &TrainingSet,
) -> Result<(Vec<f64>, Vec<f64>)> {
    let camera = *validation.camera();
    let (mut plans, mut retrievals) = (Vec::new(), Vec::new());
    let indices: Vec<usize> = (0..validation.len()).collect();
    for chunk in indices.chunks(PLAN_BATCH) {
        let observations = chunk
            .iter()
            .map(|&i| Observation::new(validation.image(i).to_vec(), validation.image_size()))
            .collect::<Result<Vec<_>>>()?;
        for (plan, &i) in planner.plan_batch(&observations)?.iter().zip(chunk) {
            let truth: Motion = validation.motion(i)?;
            plans.push(motion_distance(&plan.motion, &truth, &camera)?);
            retrievals.push(motion_distance(&plan.retrieved.motion, &truth, &camera)?);
        }
    }
    Ok((plans, retrievals))
}

/// A validation set must have the training set's image size and horizon.
pub(crate) fn check_compatible(training: &TrainingSet, validation: &TrainingSet) -> Result<()> {
    if validation.image_size() != training.image_size()
        || validation.horizon() != training.horizon()
    {
        return Err(PlannerError::InvalidData(format!(
            "the validation set's {}x{} images and {} poses differ from the training set's \
             {}x{} and {}",
            validation.image_size()[0],
            validation.image_size()[1],
            validation.horizon(),
            training.image_size()[0],
            training.image_size()[1],
            training.horizon()
        )));
    }
    Ok(())
}

/// Mean and median of `values` (0 for none).
pub(crate) fn mean_and_median(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (0.0, 0.0);
    }
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len();
    let median = if n % 2 == 1 { sorted[n / 2] } else { 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]) };
    (mean, median)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(step: u64, plan_distance: f64) -> ValidationRecord {
        ValidationRecord {
            step,
            loss: 0.0,
            train_loss: None,
            plan_distance,
            plan_distance_median: plan_distance,
            retrieval_distance: 0.0,
            retrieval_distance_median: 0.0,
            success: None,
        }
    }

    #[test]
    fn the_best_record_has_the_lowest_mean_plan_distance_first_of_equals() {
        let mut h = ValidationHistory::default();
        assert!(h.best().is_none());
        h.records = vec![record(10, 0.9), record(20, 0.5), record(30, 0.7), record(40, 0.5)];
        assert_eq!(h.best().unwrap().step, 20);
    }

    #[test]
    fn the_best_success_is_the_highest_rate_then_the_lower_distance_then_the_first() {
        let mut h = ValidationHistory {
            records: vec![record(10, 0.9), record(20, 0.5)],
            ..ValidationHistory::default()
        };
        assert!(h.best_success().is_none(), "no record was judged");
        let judged = |step, d, s| ValidationRecord { success: Some(s), ..record(step, d) };
        h.records = vec![
            judged(10, 0.9, 0.4),
            judged(20, 0.5, 0.6),
            judged(30, 0.7, 0.8),
            judged(40, 0.6, 0.8),
            judged(50, 0.6, 0.8),
            record(60, 0.1),
        ];
        assert_eq!(h.best_success().unwrap().step, 40);
        assert_eq!(h.best_by(Selection::BestSuccess).unwrap().step, 40);
        assert_eq!(h.best_by(Selection::BestValidation).unwrap().step, 60);
        assert_eq!(h.best_by(Selection::Last).unwrap().step, 60);
    }

    #[test]
    fn mean_and_median_of_odd_and_even_counts() {
        assert_eq!(mean_and_median(&[3.0, 1.0, 2.0]), (2.0, 2.0));
        assert_eq!(mean_and_median(&[4.0, 1.0, 3.0, 2.0]), (2.5, 2.5));
        assert_eq!(mean_and_median(&[1.0, 1.0, 10.0]), (4.0, 1.0));
        assert_eq!(mean_and_median(&[]), (0.0, 0.0));
    }
}
