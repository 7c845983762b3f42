//! A training run's options as a user gives them, every one optional: `read-cli train`'s
//! flags and `read_rs.train`'s keyword arguments are both a [`TrainOptions`], resolved the
//! same way into the planner and training configurations over the preset's (or the
//! recipe's) values, and refused the same way where an option would be silently ignored.

use crate::config::{
    Experimental, LrSchedule, Method, PlannerConfig, ReverseSolver, Selection, StepLr, TrainConfig,
    WarmupCosine,
};
use crate::error::{PlannerError, Result};
use crate::recipe::Recipe;
use crate::training_files::Spelling;
use read_nets::Preset;

/// The learning-rate schedule a user asks for by name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScheduleKind {
    /// The authors' StepLR(5000, 0.99).
    Step,
    /// Linear warm-up over [`TrainOptions::warmup_steps`], then cosine decay to
    /// [`TrainOptions::final_lr_fraction`].
    Cosine,
}

/// Every option of a training run; `None` keeps the preset's, the recipe's or the paper's
/// value.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrainOptions {
    /// A named schedule ([`Recipe`]) in place of the preset's.
    pub recipe: Option<Recipe>,
    /// N, reverse-network calls per plan.
    pub inference_steps: Option<usize>,
    /// K, the neighbours each training motion is paired with.
    pub neighbours: Option<usize>,
    /// The IR-SDE's stationary standard deviation.
    pub lambda: Option<f64>,
    /// theta(1) of the IR-SDE.
    pub theta_max: Option<f64>,
    /// theta(0) of the IR-SDE.
    pub theta0: Option<f64>,
    /// READ-O's reverse solver (and with it READ-O's default N).
    pub solver: Option<ReverseSolver>,
    /// Reverse-network training steps.
    pub steps: Option<u64>,
    /// Motion-VAE pretraining steps.
    pub vae_steps: Option<u64>,
    /// Episodes per step.
    pub batch_size: Option<usize>,
    /// Adam's base learning rate.
    pub learning_rate: Option<f64>,
    /// The schedule; warm-up steps or a final fraction alone ask for the cosine one.
    pub lr_schedule: Option<ScheduleKind>,
    /// Warm-up steps of the cosine schedule [default: 5 % of the reverse steps].
    pub warmup_steps: Option<u64>,
    /// The cosine schedule's final rate as a fraction of the base rate [default: 0.05].
    pub final_lr_fraction: Option<f64>,
    /// Decay of an exponential moving average of the denoiser's weights.
    pub ema: Option<f64>,
    /// Reverse steps between validations [default with a validation split: the recipe's,
    /// else a tenth of the steps].
    pub validate_every: Option<u64>,
    /// Which weights become the model.
    pub select: Option<Selection>,
    /// The experiments beyond Alg. 2 ([`Experimental`]: `read-cli train --experimental
    /// KEY=VALUE`, `read_rs.train(experimental={...})`).
    pub experimental: Option<Experimental>,
    /// Weight of the KL term in the motion VAE's loss (READ, READ-L).
    pub vae_kl_weight: Option<f64>,
    /// VPSDE+CG's guidance weight.
    pub guidance_weight: Option<f32>,
    /// Steps between checkpoints.
    pub checkpoint_every: Option<u64>,
    /// Data-parallel shards of each step's batch ([`TrainConfig::shards`]).
    pub shards: Option<usize>,
}

/// Each field of [`TrainConfig`] (its serde key) and the options that set it, named as
/// [`Spelling::option`] takes them: every field has a route from `read-cli train` and from
/// `read_rs.train`, and the tests hold the two to this table.
pub const CONFIG_ROUTES: &[(&str, &[&str])] = &[
    ("batch_size", &["batch_size"]),
    ("checkpoint_every", &["checkpoint_every"]),
    ("ema_decay", &["ema"]),
    ("experimental", &["experimental"]),
    ("learning_rate", &["learning_rate"]),
    ("schedule", &["lr_schedule", "warmup_steps", "final_lr_fraction"]),
    ("seed", &["seed"]),
    ("selection", &["select"]),
    ("shards", &["shards"]),
    ("steps", &["train_steps"]),
    ("vae_kl_weight", &["vae_kl_weight"]),
    ("vae_steps", &["vae_steps"]),
    ("validate_every", &["validate_every"]),
];

impl TrainOptions {
    /// The planner and training configs of `method` at `preset`: the preset's (or the
    /// recipe's) with the options on top, `seed` the run's; `validated`: whether the run
    /// has a validation split (a recipe validates only then). Not yet validated
    /// ([`PlannerConfig::validate`], [`TrainConfig::validate`]).
    pub fn resolve(
        &self,
        method: Method,
        preset: Preset,
        seed: u64,
        validated: bool,
    ) -> (PlannerConfig, TrainConfig) {
        let mut planner = PlannerConfig::new(method, preset);
        if let Some(solver) = self.solver {
            planner.solver = solver;
            planner.inference_steps = PlannerConfig::default_inference_steps(method, solver);
        }
        if let Some(n) = self.inference_steps {
            planner.inference_steps = n;
        }
        if let Some(k) = self.neighbours {
            planner.neighbours = k;
        }
        if let Some(w) = self.guidance_weight {
            planner.baselines.guidance_weight = f64::from(w);
        }
        if let Some(lambda) = self.lambda {
            planner.sde.lambda = lambda;
        }
        if let Some(theta_max) = self.theta_max {
            planner.sde.theta1 = theta_max;
        }
        if let Some(theta0) = self.theta0 {
            planner.sde.theta0 = theta0;
        }
        let base = match self.recipe {
            Some(recipe) => {
                let mut t = recipe.train_config(method);
                if !validated {
                    t.validate_every = 0;
                    t.selection = Selection::Last;
                }
                t
            }
            None => TrainConfig::preset(preset),
        };
        let mut train = TrainConfig { seed, ..base };
        if let Some(steps) = self.steps {
            train.steps = steps;
        }
        if let Some(steps) = self.vae_steps {
            train.vae_steps = steps;
        }
        if let Some(b) = self.batch_size {
            train.batch_size = b;
        }
        if let Some(lr) = self.learning_rate {
            train.learning_rate = lr;
        }
        if let Some(every) = self.checkpoint_every {
            train.checkpoint_every = every;
        }
        let cosine = self.lr_schedule == Some(ScheduleKind::Cosine)
            || (self.lr_schedule.is_none()
                && (self.warmup_steps.is_some() || self.final_lr_fraction.is_some()));
        if cosine {
            train.schedule = LrSchedule::WarmupCosine(WarmupCosine {
                warmup_steps: self.warmup_steps.unwrap_or(train.steps / 20),
                final_fraction: self.final_lr_fraction.unwrap_or(0.05),
            });
        } else if self.lr_schedule == Some(ScheduleKind::Step) {
            train.schedule = LrSchedule::Step(StepLr { step_size: 5_000, gamma: 0.99 });
        }
        if let Some(decay) = self.ema {
            train.ema_decay = Some(decay);
        }
        if let Some(experimental) = self.experimental {
            train.experimental = experimental;
        }
        if let Some(weight) = self.vae_kl_weight {
            train.vae_kl_weight = Some(weight);
        }
        if let Some(shards) = self.shards {
            train.shards = shards;
        }
        if validated {
            train.validate_every = self.validate_every.unwrap_or(if train.validate_every > 0 {
                train.validate_every
            } else {
                (train.steps / 10).max(1)
            });
        } else if let Some(every) = self.validate_every {
            train.validate_every = every;
        }
        if let Some(selection) = self.select {
            train.selection = selection;
        }
        (planner, train)
    }

    /// Refuses options that `method` would silently ignore (`solver` means something only
    /// for READ-O; a baseline has no IR-SDE, neighbours or motion VAE), a best-success
    /// choice without simulated validation, and validation options without a validation
    /// split. `vae_from`: whether a motion VAE is adopted; `validated`: whether the run has
    /// a validation split; `simulated`: whether validations execute their plans. Options
    /// are named as `spelling` writes them.
    pub fn check(
        &self,
        method: Method,
        vae_from: bool,
        validated: bool,
        simulated: bool,
        spelling: Spelling,
    ) -> Result<()> {
        let name = |option: &str| spelling.option(option);
        let refuse = |reason: String| Err(PlannerError::InvalidOption(reason));
        if self.solver.is_some() && method != Method::ReadO {
            return refuse(format!(
                "{} chooses READ-O's reverse loop; {method} has a fixed one",
                name("solver")
            ));
        }
        if self.guidance_weight.is_some() && method != Method::VpsdeCg {
            return refuse(format!(
                "{} is vpsde-cg's classifier-free guidance; {method} has none",
                name("guidance_weight")
            ));
        }
        let (experimental, paper) =
            (self.experimental.unwrap_or_default(), Experimental::default());
        let experiment = |key: &str| spelling.experiment(key);
        if experimental.augment_shift > 0 && matches!(method, Method::Vinn | Method::DmoEbm) {
            return refuse(format!(
                "{} shifts READ's training images; {method} draws its own variations (BYOL's \
                 augmentations, the energy's negatives)",
                experiment("augment_shift")
            ));
        }
        let retrieval_options = [
            ("retrieval_loss_weight", experimental.retrieval_loss_weight != 0.0),
            (
                "retrieval_temperature",
                experimental.retrieval_temperature != paper.retrieval_temperature,
            ),
        ];
        if !matches!(method, Method::Read | Method::ReadO)
            && let Some((option, _)) = retrieval_options.iter().find(|(_, given)| *given)
        {
            return refuse(format!(
                "{} trains the task-space reverse network's image encoder to retrieve (read, \
                 read-o); {method} has none",
                experiment(option)
            ));
        }
        let vae_options = [
            (
                name("vae_kl_weight"),
                self.vae_kl_weight.is_some(),
                "weighs the motion VAE's KL term",
            ),
            (
                experiment("vae_depth_weight"),
                experimental.vae_depth_weight.is_some(),
                "weighs the motion VAE's depth term",
            ),
        ];
        for (option, given, what) in vae_options {
            if given && !method.uses_vae() {
                return refuse(format!(
                    "{option} {what} (read, read-l); {method} has no motion VAE"
                ));
            }
        }
        if self.shards.is_some_and(|s| s > 1)
            && !matches!(method, Method::Read | Method::ReadO | Method::ReadL)
        {
            return refuse(format!(
                "{} shards the steps of the paper's methods (read, read-o, read-l), whose \
                 losses are means over the batch's rows; {method} is trained unsharded",
                name("shards")
            ));
        }
        if method.is_baseline() {
            let given = [
                ("neighbours", self.neighbours.is_some()),
                ("lambda", self.lambda.is_some()),
                ("theta_max", self.theta_max.is_some()),
                ("theta0", self.theta0.is_some()),
                ("vae_from", vae_from),
            ];
            if let Some((option, _)) = given.iter().find(|(_, given)| *given) {
                return refuse(format!(
                    "{} sets READ's IR-SDE, neighbours or motion VAE; {method} has none",
                    name(option)
                ));
            }
        }
        let validates = self.validate_every.is_some_and(|every| every > 0)
            || self.select == Some(Selection::BestValidation);
        if validates && !validated {
            return refuse(format!(
                "{} and {} need {}",
                name("validate_every"),
                spelling.value("select", "best"),
                spelling.value("validation", "DIR")
            ));
        }
        if self.select == Some(Selection::BestSuccess) && !simulated {
            return refuse(format!(
                "{} needs {} (and {})",
                spelling.value("select", "best-success"),
                spelling.flag("validation_success"),
                spelling.value("validation", "DIR")
            ));
        }
        Ok(())
    }
}

/// Fails when `planner` and `train` would train nothing (no reverse steps, and no VAE
/// steps or no VAE): the model would be its random initialisation.
pub fn check_something_to_train(
    planner: &PlannerConfig,
    train: &TrainConfig,
    spelling: Spelling,
) -> Result<()> {
    let uses_vae = planner.method.uses_vae();
    if train.steps == 0 && (train.vae_steps == 0 || !uses_vae) {
        let vae =
            if uses_vae { format!(" and {} 0", spelling.option("vae_steps")) } else { "".into() };
        return Err(PlannerError::InvalidOption(format!(
            "{} 0{vae}: nothing would be trained (the model would be its random initialisation); \
             give at least one training step",
            spelling.option("train_steps")
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Options with the experiments of `pairs` (`KEY=VALUE`).
    fn experiments(pairs: &[&str]) -> TrainOptions {
        let experimental = Experimental::default().with_pairs(pairs).unwrap();
        TrainOptions { experimental: Some(experimental), ..Default::default() }
    }

    #[test]
    fn the_retrieval_options_are_refused_where_no_task_space_encoder_takes_them() {
        let weighted = experiments(&["retrieval_loss_weight=1"]);
        let tempered = experiments(&["retrieval_temperature=0.2"]);
        let zero = experiments(&["retrieval_loss_weight=0"]);
        for method in Method::ALL {
            let check = |o: &TrainOptions| o.check(method, false, false, false, Spelling::Cli);
            if matches!(method, Method::Read | Method::ReadO) {
                check(&weighted).unwrap();
                check(&tempered).unwrap();
            } else {
                let e = check(&weighted).unwrap_err().to_string();
                assert!(e.contains("--experimental retrieval_loss_weight="), "{method}: {e}");
                let e = check(&tempered).unwrap_err().to_string();
                assert!(e.contains("--experimental retrieval_temperature="), "{method}: {e}");
            }
            // A zero weight asks for nothing: the paper's training.
            check(&zero).unwrap();
            let (_, train) = weighted.resolve(method, Preset::Tiny, 0, false);
            assert_eq!(train.experimental.retrieval_loss_weight, 1.0);
        }
    }

    #[test]
    fn the_vae_weights_are_refused_without_a_motion_vae() {
        let kl = TrainOptions { vae_kl_weight: Some(0.001), ..Default::default() };
        let depth = experiments(&["vae_depth_weight=40"]);
        for method in Method::ALL {
            let cases = [(&kl, "--vae-kl-weight"), (&depth, "--experimental vae_depth_weight=")];
            for (options, flag) in cases {
                let checked = options.check(method, false, false, false, Spelling::Cli);
                if method.uses_vae() {
                    checked.unwrap();
                    let (_, train) = options.resolve(method, Preset::Tiny, 0, false);
                    let given = (options.vae_kl_weight, options.experimental.unwrap_or_default());
                    assert_eq!((train.vae_kl_weight, train.experimental), given, "{method}");
                } else {
                    let e = checked.unwrap_err().to_string();
                    assert!(e.contains(flag), "{method}: {e}");
                }
            }
        }
    }

    #[test]
    fn experiments_are_set_by_name_and_refused_by_name() {
        let e = Experimental::default()
            .with_pairs(&["clean_start_fraction=0.25", "augment_shift=2"])
            .unwrap();
        assert_eq!((e.clean_start_fraction, e.augment_shift), (0.25, 2));
        assert_eq!(
            Experimental::default().with_pairs::<&str>(&[]).unwrap(),
            Experimental::default()
        );
        let unknown = Experimental::default().with_pairs(&["contact_loss_weight=1"]).unwrap_err();
        let unknown = unknown.to_string();
        assert!(unknown.contains("experimental.contact_loss_weight"), "{unknown}");
        assert!(
            unknown.contains("augment_shift, clean_start_fraction"),
            "lists the keys: {unknown}"
        );
        let wrong = Experimental::default().with_pairs(&["augment_shift=1.5"]).unwrap_err();
        assert!(wrong.to_string().contains("experimental.augment_shift"), "{wrong}");
        assert!(Experimental::default().with_pairs(&["augment_shift"]).is_err(), "no value");
        assert!(Experimental::default().with_pairs(&["augment_shift=two"]).is_err());
        let keys = Experimental::keys();
        assert_eq!(
            keys,
            [
                "augment_shift",
                "clean_start_fraction",
                "retrieval_loss_weight",
                "retrieval_temperature",
                "vae_depth_weight"
            ]
        );
    }

    #[test]
    fn shards_reach_the_paper_methods_config_and_are_refused_for_the_baselines() {
        let sharded = TrainOptions { shards: Some(2), ..Default::default() };
        for method in Method::ALL {
            let checked = sharded.check(method, false, false, false, Spelling::Cli);
            if matches!(method, Method::Read | Method::ReadO | Method::ReadL) {
                checked.unwrap();
                let (_, train) = sharded.resolve(method, Preset::Small, 0, false);
                assert_eq!(train.shards, 2, "{method}");
            } else {
                let e = checked.unwrap_err().to_string();
                assert!(e.contains("--shards") && e.contains("unsharded"), "{method}: {e}");
            }
            let single = TrainOptions { shards: Some(1), ..Default::default() };
            single.check(method, false, false, false, Spelling::Cli).unwrap();
        }
        let (_, train) = TrainOptions::default().resolve(Method::Read, Preset::Small, 0, false);
        assert_eq!(train.shards, 1, "unsharded unless asked");
    }

    #[test]
    fn every_training_config_field_has_a_route() {
        // Every optional field given, so that every key is written.
        let config = TrainConfig {
            ema_decay: Some(0.9),
            vae_kl_weight: Some(0.01),
            shards: 2,
            ..TrainConfig::preset(Preset::Tiny)
        };
        let keys: Vec<String> = match serde_json::to_value(config).unwrap() {
            serde_json::Value::Object(map) => map.keys().cloned().collect(),
            other => panic!("{other}"),
        };
        let mut keys = keys;
        keys.sort_unstable();
        let routed: Vec<&str> = CONFIG_ROUTES.iter().map(|(field, _)| *field).collect();
        assert_eq!(keys, routed, "a TrainConfig field without a route in CONFIG_ROUTES");
    }
}
