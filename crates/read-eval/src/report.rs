//! What an evaluation reports: every episode's result and the statistics over them.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use read_sim::{SuccessRate, Verdict};
use serde::{Deserialize, Serialize};

/// One episode's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Position in the test split.
    pub episode: usize,
    /// The scene seed.
    pub seed: u64,
    /// Whether the executed plan succeeded.
    pub success: bool,
    /// The verdict in words (`read_sim::Outcome::reason`).
    pub reason: String,
    /// The verdict.
    pub verdict: Verdict,
    /// Poses of the plan the simulator skipped as invalid.
    pub invalid_poses: usize,
    /// The database index the plan started from.
    pub retrieved_index: usize,
    /// Its retrieval score.
    pub retrieved_score: f32,
    /// Motion distance (`read_motion::distance`) from the plan to the expert motion.
    pub plan_distance: f64,
    /// The same for the retrieved motion the plan started from.
    pub retrieved_distance: f64,
    /// Planning time, milliseconds.
    pub plan_ms: f64,
    /// Network calls the plan made after encoding the image (`PlanTiming::network_calls`;
    /// 0 in reports written before it was recorded).
    #[serde(default)]
    pub network_calls: usize,
    /// Simulation time, milliseconds.
    pub execute_ms: f64,
}

/// Median, mean and maximum of a set of values (durations, distances).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The median (mean of the two middle values for an even count).
    pub median: f64,
    /// The mean.
    pub mean: f64,
    /// The maximum (0 for no values).
    pub max: f64,
}

impl Summary {
    /// The summary of `values` (all zero for none).
    pub fn of(values: &[f64]) -> Summary {
        Summary {
            median: median(values),
            mean: values.iter().sum::<f64>() / values.len().max(1) as f64,
            max: values.iter().copied().fold(0.0, f64::max),
        }
    }
}

/// The median of `values` (mean of the two middle ones for an even count); 0 for none.
pub fn median(values: &[f64]) -> f64 {
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    match sorted.len() {
        0 => 0.0,
        n if !n.is_multiple_of(2) => sorted[n / 2],
        n => 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]),
    }
}

/// The failure category of a verdict (`None` for a success): collisions by part and
/// obstacle, then out of control and condition not met.
pub fn failure_kind(verdict: &Verdict) -> Option<String> {
    match verdict {
        Verdict::Success { .. } => None,
        Verdict::Collision { part, obstacle, .. } => {
            Some(format!("collision ({part} with {obstacle})"))
        }
        Verdict::OutOfControl { .. } => Some("out of control".into()),
        Verdict::ConditionNotMet => Some("condition not met".into()),
    }
}

/// The result of evaluating a planner on a test split: the statistics, then every
/// episode. `read-cli eval --json` writes it with a description of the model in front.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// The read-sim task.
    pub task: String,
    /// Episodes evaluated.
    pub episodes: usize,
    /// Episodes whose plan succeeded.
    pub successes: usize,
    /// `successes / episodes`.
    pub success_rate: f64,
    /// The 95 % Wilson score interval of the success rate.
    pub wilson95: [f64; 2],
    /// Failed episodes by [`failure_kind`].
    pub failures: BTreeMap<String, usize>,
    /// Planning time per episode, milliseconds.
    pub plan_time_ms: Summary,
    /// Network calls per plan (VPSDE's adaptive solver makes a different number per plan).
    #[serde(default)]
    pub network_calls: Summary,
    /// Motion distance from the plans to the expert motions.
    pub plan_distance: Summary,
    /// Motion distance from the retrieved motions to the expert motions.
    pub retrieved_distance: Summary,
    /// Simulation time per episode, milliseconds.
    pub execute_time_ms: Summary,
    /// Every episode, in split order.
    pub results: Vec<EpisodeResult>,
}

impl Evaluation {
    /// The statistics of `results` on `task`.
    pub fn from_results(task: &str, results: Vec<EpisodeResult>) -> Evaluation {
        let count = results.len();
        let successes = results.iter().filter(|r| r.success).count();
        let mut failures = BTreeMap::new();
        for r in &results {
            if let Some(kind) = failure_kind(&r.verdict) {
                *failures.entry(kind).or_insert(0) += 1;
            }
        }
        let summary =
            |f: fn(&EpisodeResult) -> f64| Summary::of(&results.iter().map(f).collect::<Vec<_>>());
        Evaluation {
            task: task.into(),
            episodes: count,
            successes,
            success_rate: successes as f64 / count.max(1) as f64,
            wilson95: SuccessRate { successes, trials: count }.wilson95(),
            failures,
            plan_time_ms: summary(|r| r.plan_ms),
            network_calls: summary(|r| r.network_calls as f64),
            plan_distance: summary(|r| r.plan_distance),
            retrieved_distance: summary(|r| r.retrieved_distance),
            execute_time_ms: summary(|r| r.execute_ms),
            results,
        }
    }

    /// The success rate with its interval.
    pub fn success(&self) -> SuccessRate {
        SuccessRate { successes: self.successes, trials: self.episodes }
    }

    /// The human-readable statistics, one line each: success with its interval, each
    /// failure kind, plan and execution time, motion distances.
    pub fn summary(&self) -> String {
        let mut out = String::new();
        let _ = writeln!(
            out,
            "success    {}/{} = {:.1}%  (95% Wilson interval {:.1}% .. {:.1}%)",
            self.successes,
            self.episodes,
            100.0 * self.success_rate,
            100.0 * self.wilson95[0],
            100.0 * self.wilson95[1]
        );
        for (kind, n) in &self.failures {
            let _ = writeln!(out, "failure    {n:>4}  {kind}");
        }
        let t = self.plan_time_ms;
        let _ = writeln!(
            out,
            "plan time  median {:.1} ms, mean {:.1} ms, max {:.1} ms per episode",
            t.median, t.mean, t.max
        );
        let c = self.network_calls;
        let _ = writeln!(
            out,
            "network    median {:.0}, mean {:.1}, max {:.0} calls per plan",
            c.median, c.mean, c.max
        );
        let _ = writeln!(
            out,
            "execution  median {:.1} ms per episode (simulation)",
            self.execute_time_ms.median
        );
        let _ = writeln!(
            out,
            "distance   median {:.3} from the plan to the expert motion, {:.3} from the retrieved one",
            self.plan_distance.median, self.retrieved_distance.median
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_of_odd_and_even_counts() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 3.0, 2.0]), 2.5);
        assert_eq!(median(&[]), 0.0);
    }

    #[test]
    fn failures_are_grouped_by_kind() {
        assert_eq!(failure_kind(&Verdict::Success { pose: None }), None);
        let collision =
            Verdict::Collision { pose: 3, part: "hand".into(), obstacle: "wall".into() };
        assert_eq!(failure_kind(&collision).unwrap(), "collision (hand with wall)");
        assert_eq!(failure_kind(&Verdict::OutOfControl { invalid: 11 }).unwrap(), "out of control");
    }

    fn result(episode: usize, verdict: Verdict, plan_ms: f64) -> EpisodeResult {
        EpisodeResult {
            episode,
            seed: 100 + episode as u64,
            success: matches!(verdict, Verdict::Success { .. }),
            reason: String::new(),
            verdict,
            invalid_poses: 0,
            retrieved_index: 0,
            retrieved_score: 0.0,
            plan_distance: episode as f64,
            retrieved_distance: 2.0 * episode as f64,
            plan_ms,
            network_calls: 10,
            execute_ms: 1.0,
        }
    }

    #[test]
    fn statistics_count_successes_failures_and_summaries() {
        let wall = || Verdict::Collision { pose: 1, part: "hand".into(), obstacle: "wall".into() };
        let results = vec![
            result(0, Verdict::Success { pose: Some(3) }, 10.0),
            result(1, wall(), 20.0),
            result(2, wall(), 30.0),
            result(3, Verdict::ConditionNotMet, 40.0),
        ];
        let e = Evaluation::from_results("RT", results);
        assert_eq!((e.episodes, e.successes, e.success_rate), (4, 1, 0.25));
        assert_eq!(e.wilson95, SuccessRate { successes: 1, trials: 4 }.wilson95());
        assert!(e.wilson95[0] < 0.25 && 0.25 < e.wilson95[1]);
        assert_eq!(e.failures["collision (hand with wall)"], 2);
        assert_eq!(e.failures["condition not met"], 1);
        assert_eq!(e.plan_time_ms, Summary { median: 25.0, mean: 25.0, max: 40.0 });
        assert_eq!(e.retrieved_distance.max, 6.0);
        let text = e.summary();
        assert!(text.starts_with("success    1/4 = 25.0%"), "{text}");
        assert!(text.contains("failure       2  collision (hand with wall)"), "{text}");
        // The report survives JSON (what xtask ablate reads back).
        let back: Evaluation = serde_json::from_str(&serde_json::to_string(&e).unwrap()).unwrap();
        assert_eq!(back, e);
    }
}
