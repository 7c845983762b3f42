//! Named training recipes: the schedules `cargo xtask ablate`'s profiles train with, and
//! `read-cli train --recipe` gives, defined once here.
//!
//! A recipe fixes everything about *how long and how* a model trains (steps, batch,
//! learning rate and its schedule, weight averaging, validation cadence); the network size
//! is the preset's, the method and the IR-SDE are the planner config's. The values were
//! chosen on the validation splits of read-sim's tasks, never on a test split: the runs and
//! their commands are in docs/results/README.md ("Recipe").

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::config::{LrSchedule, Selection, TrainConfig, WarmupCosine};
use crate::error::{PlannerError, invalid};

/// A named training schedule for the `small` preset on a 2-core CPU.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Recipe {
    /// About 4 minutes per model on one core: `cargo xtask ablate --quick`.
    Quick,
    /// About 4 times the quick budget: the default profile of `cargo xtask ablate`.
    Standard,
    /// The `small` preset's full schedule (about 40 minutes per model on one core):
    /// `cargo xtask ablate --full`.
    Full,
}

impl Recipe {
    /// Every recipe, shortest first.
    pub const ALL: [Recipe; 3] = [Recipe::Quick, Recipe::Standard, Recipe::Full];

    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Recipe::Quick => "quick",
            Recipe::Standard => "standard",
            Recipe::Full => "full",
        }
    }

    /// The training configuration of this recipe (seed 0; set the seed per run).
    ///
    /// All three use learning rate 1e-3 with a linear warm-up over 5 % of each phase and a
    /// cosine decay to 5 % of the rate, and plan with an exponential moving average of the
    /// reverse network's weights; they validate ten times per run when given a validation
    /// set.
    pub fn train_config(self) -> TrainConfig {
        let (vae_steps, steps, batch_size, ema) = match self {
            Recipe::Quick => (600, 1_200, 8, 0.995),
            Recipe::Standard => (1_000, 2_400, 16, 0.998),
            Recipe::Full => (2_000, 5_000, 16, 0.999),
        };
        TrainConfig {
            vae_steps,
            steps,
            batch_size,
            learning_rate: 1e-3,
            schedule: LrSchedule::WarmupCosine(WarmupCosine {
                warmup_steps: steps / 20,
                final_fraction: 0.05,
            }),
            seed: 0,
            checkpoint_every: 500,
            ema_decay: Some(ema),
            validate_every: steps / 10,
            selection: Selection::BestValidation,
            clean_start_fraction: 0.0,
        }
    }

    /// A one-line description for `--help`.
    pub fn describe(self) -> String {
        let t = self.train_config();
        format!(
            "{}: {} VAE + {} reverse-network steps at batch {}, learning rate {} with 5 % \
             warm-up and cosine decay, weight average {}",
            self.name(),
            t.vae_steps,
            t.steps,
            t.batch_size,
            t.learning_rate,
            t.ema_decay.unwrap_or(0.0)
        )
    }
}

impl fmt::Display for Recipe {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Recipe {
    type Err = PlannerError;
    fn from_str(s: &str) -> Result<Self, PlannerError> {
        Recipe::ALL.into_iter().find(|r| r.name() == s).ok_or_else(|| {
            invalid("recipe", format!("unknown recipe `{s}` (quick, standard, full)"))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recipes_are_valid_grow_in_budget_and_parse_by_name() {
        let mut last = 0;
        for r in Recipe::ALL {
            let t = r.train_config();
            t.validate().unwrap();
            let budget = t.steps * t.batch_size as u64;
            assert!(budget > last, "{r} is not longer than the recipe before it");
            last = budget;
            assert_eq!(r.name().parse::<Recipe>().unwrap(), r);
            assert!(r.describe().starts_with(r.name()));
        }
        assert!("fast".parse::<Recipe>().is_err());
    }
}
