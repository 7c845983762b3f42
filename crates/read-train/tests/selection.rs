//! The recipe tools of training on the tiny preset: the weight average, validation on a
//! held-out set, the choice of the best validation's weights, and their exact resume.

use read_nets::Preset;
use read_planner::{Method, PlannerConfig, TrainingSet, synthetic};
use read_train::{
    Experimental, LrSchedule, Progress, Selection, TrainConfig, Trainer, WarmupCosine,
};

fn sets() -> (TrainingSet, TrainingSet) {
    // Different generator seeds: the validation scenes are not the training scenes.
    (
        synthetic::reaching_set(12, [16, 16], 8, 7).unwrap(),
        synthetic::reaching_set(5, [16, 16], 8, 99).unwrap(),
    )
}

fn schedule() -> TrainConfig {
    TrainConfig {
        vae_steps: 4,
        steps: 8,
        batch_size: 3,
        learning_rate: 3e-3,
        checkpoint_every: 3,
        seed: 11,
        schedule: LrSchedule::WarmupCosine(WarmupCosine { warmup_steps: 2, final_fraction: 0.1 }),
        ema_decay: Some(0.9),
        validate_every: 2,
        selection: Selection::BestValidation,
        experimental: Experimental::default(),
        vae_kl_weight: None,
        shards: 1,
    }
}

fn bits(model: &read_planner::Model) -> Vec<(String, Vec<u32>)> {
    model
        .weights
        .named_tensors()
        .unwrap()
        .into_iter()
        .map(|(n, t)| {
            let v = t.flatten_all().unwrap().to_vec1::<f32>().unwrap();
            (n, v.iter().map(|x| x.to_bits()).collect())
        })
        .collect()
}

#[test]
fn validation_records_every_k_steps_and_the_model_is_the_best_ones_weights() {
    let (set, val) = sets();
    for method in [Method::Read, Method::ReadO] {
        let config =
            PlannerConfig { inference_steps: 2, ..PlannerConfig::new(method, Preset::Tiny) };
        let mut t =
            Trainer::new(&set, &config, &schedule()).unwrap().with_validation(&val).unwrap();
        t.run(u64::MAX, None, Progress::Hidden).unwrap();
        let history = t.validation_history().clone();
        let steps: Vec<u64> = history.records.iter().map(|r| r.step).collect();
        assert_eq!(steps, [2, 4, 6, 8], "{method}");
        assert_eq!(history.episodes, 5);
        for r in &history.records {
            assert!(r.loss.is_finite() && r.loss > 0.0, "{method}: {r:?}");
            assert!(r.plan_distance > 0.0 && r.retrieval_distance > 0.0, "{method}: {r:?}");
        }
        // The training loss beside each validation is the mean of the two steps before it.
        let losses = t.losses();
        let denoiser = &losses[losses.len() - 8..];
        for (r, pair) in history.records.iter().zip(denoiser.chunks(2)) {
            let mean = (pair[0] + pair[1]) / 2.0;
            assert!((r.train_loss.unwrap() - mean).abs() < 1e-6, "{method}: {r:?} vs {pair:?}");
        }
        let best = *history.best().unwrap();
        let last = t.last_model().unwrap();
        let (model, history) = t.finish_with_history().unwrap();
        let chosen = history.chosen.clone().unwrap();
        assert_eq!((chosen.selection, chosen.step), (Selection::BestValidation, best.step));
        // The chosen model, validated again, measures what its record says.
        let (plans, _) = read_train::validation::plan_distances(model, &set, &val).unwrap();
        let mean = plans.iter().sum::<f64>() / plans.len() as f64;
        assert!((mean - best.plan_distance).abs() < 1e-6, "{method}: {mean} vs {best:?}");
        let (plans, _) = read_train::validation::plan_distances(last, &set, &val).unwrap();
        let mean = plans.iter().sum::<f64>() / plans.len() as f64;
        let recorded = history.records.last().unwrap().plan_distance;
        assert!((mean - recorded).abs() < 1e-6, "{method}: last {mean} vs {recorded}");
    }
}

#[test]
fn the_weight_average_differs_from_the_last_weights_and_tracks_them() {
    let (set, _) = sets();
    let config = PlannerConfig::new(Method::ReadO, Preset::Tiny);
    let plain = TrainConfig {
        ema_decay: None,
        validate_every: 0,
        selection: Selection::Last,
        ..schedule()
    };
    let averaged = TrainConfig { ema_decay: Some(0.9), ..plain };
    let run = |c: &TrainConfig| {
        let mut t = Trainer::new(&set, &config, c).unwrap();
        t.run(u64::MAX, None, Progress::Hidden).unwrap();
        let losses = t.losses().to_vec();
        (losses, t.finish().unwrap())
    };
    let (plain_losses, plain_model) = run(&plain);
    let (avg_losses, avg_model) = run(&averaged);
    // The average does not change the optimisation, only which weights are handed out.
    assert_eq!(plain_losses, avg_losses);
    let (a, b) = (bits(&plain_model), bits(&avg_model));
    assert_ne!(a, b, "the averaged weights must differ from the last step's");
    // ...but stay close to them: an average of recent iterates, not of the initialisation.
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        let (x, y): (Vec<f32>, Vec<f32>) = (
            x.iter().map(|&u| f32::from_bits(u)).collect(),
            y.iter().map(|&u| f32::from_bits(u)).collect(),
        );
        let diff = x.iter().zip(&y).map(|(p, q)| (p - q).abs()).fold(0.0, f32::max);
        assert!(diff < 0.1, "{name}: average {diff} away from the last weights");
    }
}

#[test]
fn a_resumed_run_with_validation_an_average_and_image_shifts_ends_bit_identical() {
    let (set, val) = sets();
    let config =
        PlannerConfig { inference_steps: 2, ..PlannerConfig::new(Method::Read, Preset::Tiny) };
    let schedule = TrainConfig {
        experimental: Experimental { augment_shift: 2, ..Experimental::default() },
        ..schedule()
    };
    let (whole, whole_history) = {
        let mut t = Trainer::new(&set, &config, &schedule).unwrap().with_validation(&val).unwrap();
        t.run(u64::MAX, None, Progress::Hidden).unwrap();
        t.finish_with_history().unwrap()
    };
    let dir = tempfile::tempdir().unwrap();
    let checkpoint = dir.path().join("run.safetensors");
    {
        // Stops at step 10: VAE 4 + denoiser 6, after the third validation; the last
        // checkpoint is at step 9.
        let mut t = Trainer::new(&set, &config, &schedule).unwrap().with_validation(&val).unwrap();
        t.run(10, Some(&checkpoint), Progress::Hidden).unwrap();
    }
    let mut t = Trainer::resume(&set, &config, &schedule, &checkpoint)
        .unwrap()
        .with_validation(&val)
        .unwrap();
    assert_eq!(t.step(), 9);
    t.run(u64::MAX, Some(&checkpoint), Progress::Hidden).unwrap();
    let (resumed, resumed_history) = t.finish_with_history().unwrap();
    assert_eq!(bits(&whole), bits(&resumed));
    assert_eq!(whole_history, resumed_history);
    // A different validation set is refused on resume.
    let other = synthetic::reaching_set(5, [16, 16], 8, 100).unwrap();
    let t = Trainer::resume(&set, &config, &schedule, &checkpoint).unwrap();
    let e = t.with_validation(&other).unwrap_err();
    assert!(e.to_string().contains("fingerprint"), "{e}");
}

#[test]
fn validating_without_a_validation_set_is_an_error_not_a_silent_skip() {
    let (set, _) = sets();
    let config = PlannerConfig::new(Method::ReadO, Preset::Tiny);
    let mut t = Trainer::new(&set, &config, &schedule()).unwrap();
    let e = t.run(u64::MAX, None, Progress::Hidden).unwrap_err();
    assert!(e.to_string().contains("validation"), "{e}");
}

#[test]
fn read_l_with_reads_vae_is_bit_identical_to_read_l_trained_alone() {
    let (set, _) = sets();
    let schedule = TrainConfig { validate_every: 0, selection: Selection::Last, ..schedule() };
    let run = |method: Method| {
        let mut t =
            Trainer::new(&set, &PlannerConfig::new(method, Preset::Tiny), &schedule).unwrap();
        t.run(u64::MAX, None, Progress::Hidden).unwrap();
        t.finish().unwrap()
    };
    let read = run(Method::Read);
    let alone = run(Method::ReadL);
    let mut t =
        Trainer::new(&set, &PlannerConfig::new(Method::ReadL, Preset::Tiny), &schedule).unwrap();
    t.adopt_vae(&read).unwrap();
    assert_eq!(t.step(), schedule.vae_steps);
    t.run(u64::MAX, None, Progress::Hidden).unwrap();
    let adopted = t.finish().unwrap();
    assert_eq!(bits(&alone), bits(&adopted));
    // A VAE trained with another seed is not the one this run would train.
    let other = TrainConfig { seed: 12, ..schedule };
    let mut t =
        Trainer::new(&set, &PlannerConfig::new(Method::ReadL, Preset::Tiny), &other).unwrap();
    let e = t.adopt_vae(&read).unwrap_err();
    assert!(e.to_string().contains("VAE schedule"), "{e}");
    // READ-O has no VAE to adopt into.
    let mut t =
        Trainer::new(&set, &PlannerConfig::new(Method::ReadO, Preset::Tiny), &schedule).unwrap();
    assert!(t.adopt_vae(&read).is_err());
}

#[test]
fn a_read_variant_with_reads_vae_is_bit_identical_to_the_variant_trained_alone() {
    // `cargo xtask ablate` lets READ's Table 3 variants adopt the default READ's VAE: none of
    // their settings (neighbours, the SDE, clean starts, the retrieval objective) may
    // change the VAE or the reverse phase's randomness.
    let (set, _) = sets();
    let schedule = TrainConfig { validate_every: 0, selection: Selection::Last, ..schedule() };
    let read_config = PlannerConfig::new(Method::Read, Preset::Tiny);
    let mut t = Trainer::new(&set, &read_config, &schedule).unwrap();
    t.run(u64::MAX, None, Progress::Hidden).unwrap();
    let read = t.finish().unwrap();
    let mut variant = read_config.clone();
    variant.neighbours = 1;
    variant.sde.lambda = 0.1;
    let variant_schedule = TrainConfig {
        experimental: Experimental {
            clean_start_fraction: 0.25,
            retrieval_loss_weight: 0.3,
            ..Experimental::default()
        },
        ..schedule
    };
    let mut t = Trainer::new(&set, &variant, &variant_schedule).unwrap();
    t.run(u64::MAX, None, Progress::Hidden).unwrap();
    let alone = t.finish().unwrap();
    let mut t = Trainer::new(&set, &variant, &variant_schedule).unwrap();
    t.adopt_vae(&read).unwrap();
    t.run(u64::MAX, None, Progress::Hidden).unwrap();
    let adopted = t.finish().unwrap();
    assert_eq!(bits(&alone), bits(&adopted));
    assert_ne!(bits(&read), bits(&adopted), "the variant trains its own reverse network");
}

#[test]
fn clean_starts_feed_the_retrieved_motion_itself_at_t_one() {
    // With every sample a clean start, the network sees (image, MR, t = 1) whatever the
    // forward process: its loss cannot depend on the noise scale lambda. With none, it does.
    let (set, _) = sets();
    for method in [Method::Read, Method::ReadO, Method::ReadL] {
        let loss = |lambda: f64, fraction: f64| {
            let mut config = PlannerConfig::new(method, Preset::Tiny);
            config.sde.lambda = lambda;
            let schedule = TrainConfig {
                validate_every: 0,
                selection: Selection::Last,
                experimental: Experimental {
                    clean_start_fraction: fraction,
                    ..Experimental::default()
                },
                ..schedule()
            };
            let t = Trainer::new(&set, &config, &schedule).unwrap();
            t.evaluation_loss(2).unwrap()
        };
        assert_eq!(loss(0.5, 1.0), loss(1.5, 1.0), "{method}: clean starts saw the noise");
        assert_ne!(loss(0.5, 0.0), loss(1.5, 0.0), "{method}: the paper's objective must");
    }
}

/// A judge that answers a fixed success rate per call and counts its calls.
struct Scripted {
    rates: Vec<f64>,
    calls: std::sync::Arc<std::sync::atomic::AtomicUsize>,
}

impl read_planner::ValidationJudge for Scripted {
    fn success_rate(
        &mut self,
        planner: &read_planner::DiffusionPlanner,
    ) -> Result<f64, read_planner::PlannerError> {
        assert_eq!(planner.model().config.inference_steps, 2, "it judges the model's N");
        let i = self.calls.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        Ok(self.rates[i])
    }
}

#[test]
fn best_success_chooses_the_validation_whose_plans_succeeded_most() {
    let (set, val) = sets();
    let config =
        PlannerConfig { inference_steps: 2, ..PlannerConfig::new(Method::Read, Preset::Tiny) };
    let schedule = TrainConfig { selection: Selection::BestSuccess, ..schedule() };
    let calls = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let judge = Scripted { rates: vec![0.2, 0.8, 0.5, 0.4], calls: calls.clone() };
    let mut t = Trainer::new(&set, &config, &schedule)
        .unwrap()
        .with_validation(&val)
        .unwrap()
        .with_judge(Box::new(judge));
    t.run(u64::MAX, None, Progress::Hidden).unwrap();
    assert_eq!(calls.load(std::sync::atomic::Ordering::Relaxed), 4, "one judgement per validation");
    let (model, history) = t.finish_with_history().unwrap();
    let successes: Vec<Option<f64>> = history.records.iter().map(|r| r.success).collect();
    assert_eq!(successes, [Some(0.2), Some(0.8), Some(0.5), Some(0.4)]);
    assert_eq!(history.criterion, read_train::validation::SUCCESS_CRITERION);
    let chosen = history.chosen.clone().unwrap();
    assert_eq!((chosen.selection, chosen.step), (Selection::BestSuccess, 4));
    assert!(chosen.reason.contains("highest validation success rate, 0.800"), "{}", chosen.reason);
    // The model holds step 4's weights: validated again, it measures step 4's record.
    let (plans, _) = read_train::validation::plan_distances(model, &set, &val).unwrap();
    let mean = plans.iter().sum::<f64>() / plans.len() as f64;
    let step4 = history.records[1].plan_distance;
    assert!((mean - step4).abs() < 1e-6, "{mean} vs {step4}");
    assert_ne!(step4, history.records[3].plan_distance, "steps 4 and 8 must be told apart");
}

#[test]
fn best_success_without_a_judge_is_an_error_naming_it() {
    let (set, val) = sets();
    let config = PlannerConfig::new(Method::ReadO, Preset::Tiny);
    let schedule = TrainConfig { selection: Selection::BestSuccess, ..schedule() };
    let mut t = Trainer::new(&set, &config, &schedule).unwrap().with_validation(&val).unwrap();
    let err = t.run(u64::MAX, None, Progress::Hidden).unwrap_err().to_string();
    assert!(err.contains("validation judge"), "{err}");
}

#[test]
fn image_shifts_change_the_training_draws_but_validation_sees_the_images_unshifted() {
    let (set, val) = sets();
    // DDPM and R2-Diff draw their training samples as Deterministic and VPSDE do, and
    // their validations plan with 1000 calls: left out to keep this test fast.
    // VINN (BYOL's own augmentations) and DMO-EBM (negatives drawn from other motions)
    // refuse shifts.
    for method in [Method::Vinn, Method::DmoEbm] {
        let config = PlannerConfig::new(method, Preset::Tiny);
        let schedule = TrainConfig {
            experimental: Experimental { augment_shift: 2, ..Experimental::default() },
            ..schedule()
        };
        let e = Trainer::new(&set, &config, &schedule).unwrap_err().to_string();
        assert!(e.contains("augment_shift"), "{method}: {e}");
    }
    let shifted_methods = Method::ALL
        .into_iter()
        .filter(|m| !matches!(m, Method::Ddpm | Method::R2Diff | Method::Vinn | Method::DmoEbm));
    for method in shifted_methods {
        let mut config = PlannerConfig::new(method, Preset::Tiny);
        if !method.is_baseline() {
            config.inference_steps = 2;
        }
        // A learning rate so small that Adam's steps vanish in f32 rounding: both runs keep
        // their initial weights, so any difference between them comes from the draws.
        let run = |shift: u32| {
            let schedule = TrainConfig {
                learning_rate: 1e-30,
                ema_decay: None,
                selection: Selection::Last,
                experimental: Experimental { augment_shift: shift, ..Experimental::default() },
                ..schedule()
            };
            let mut t =
                Trainer::new(&set, &config, &schedule).unwrap().with_validation(&val).unwrap();
            t.run(u64::MAX, None, Progress::Hidden).unwrap();
            let held_out: Vec<f32> =
                t.validation_history().records.iter().map(|r| r.loss).collect();
            let vae_steps = if method.uses_vae() { schedule.vae_steps as usize } else { 0 };
            (t.losses()[vae_steps..].to_vec(), held_out)
        };
        let (plain, plain_held_out) = run(0);
        let (shifted, shifted_held_out) = run(3);
        let moved = plain.iter().zip(&shifted).any(|(a, b)| (a - b).abs() > 1e-4 * a.abs());
        assert!(moved, "{method}: shifted draws left the training loss at {plain:?}");
        assert_eq!(plain_held_out.len(), 4, "{method}");
        for (a, b) in plain_held_out.iter().zip(&shifted_held_out) {
            assert!((a - b).abs() <= 1e-6 * a.abs(), "{method}: validation {a} against {b}");
        }
    }
}

#[test]
fn the_retrieval_objective_adds_to_the_task_space_training_loss_and_is_refused_elsewhere() {
    let (set, _) = sets();
    for method in Method::ALL {
        let config = PlannerConfig::new(method, Preset::Tiny);
        let trainer = |weight: f64| {
            let schedule = TrainConfig {
                vae_steps: 0,
                steps: 3,
                validate_every: 0,
                selection: Selection::Last,
                experimental: Experimental {
                    retrieval_loss_weight: weight,
                    ..Experimental::default()
                },
                ..schedule()
            };
            Trainer::new(&set, &config, &schedule)
        };
        if matches!(method, Method::Read | Method::ReadO) {
            let run = |weight| {
                let mut t = trainer(weight).unwrap();
                // The evaluation loss is the reverse objective's alone, whatever the weight.
                let before = t.evaluation_loss(1).unwrap();
                t.run(u64::MAX, None, Progress::Hidden).unwrap();
                (before, t.losses().to_vec(), bits(&t.finish().unwrap()))
            };
            let (plain_before, plain_losses, plain_bits) = run(0.0);
            let (before, losses, weights) = run(1.0);
            assert_eq!(before, plain_before, "{method}");
            // The first step's batch and weights are the same: the InfoNCE term (positive)
            // is on top of the same pose loss.
            assert!(losses[0] > plain_losses[0], "{method}: {losses:?} against {plain_losses:?}");
            assert_ne!(weights, plain_bits, "{method}: the objective changed nothing");
            assert_eq!(run(1.0).2, weights, "{method}: not reproducible");
        } else {
            let e = trainer(1.0).unwrap_err().to_string();
            assert!(e.contains("retrieval_loss_weight"), "{method}: {e}");
        }
    }
    let bad = TrainConfig {
        experimental: Experimental { retrieval_temperature: 0.0, ..Experimental::default() },
        ..schedule()
    };
    assert!(bad.validate().unwrap_err().to_string().contains("retrieval_temperature"));
}

/// A motion-VAE loss weight of `TrainConfig` (`set`) reaches the VAE's loss and the model's
/// VAE config (`recorded`, `preset` without one) and is refused for a method without a VAE.
fn check_vae_weight(
    field: &str,
    set_weight: fn(&mut TrainConfig, Option<f64>),
    recorded: fn(&read_nets::MotionVaeConfig) -> f64,
    preset: f64,
) {
    let (set, _) = sets();
    for method in Method::ALL {
        let config = PlannerConfig::new(method, Preset::Tiny);
        let trainer = |weight: Option<f64>| {
            let mut schedule = TrainConfig {
                vae_steps: 3,
                steps: 0,
                validate_every: 0,
                selection: Selection::Last,
                ..schedule()
            };
            set_weight(&mut schedule, weight);
            Trainer::new(&set, &config, &schedule)
        };
        if method.uses_vae() {
            let run = |weight| {
                let mut t = trainer(weight).unwrap();
                t.run(u64::MAX, None, Progress::Hidden).unwrap();
                let losses = t.losses().to_vec();
                let model = t.finish().unwrap();
                (losses, model)
            };
            let (plain_losses, plain) = run(None);
            let (losses, model) = run(Some(10.0));
            assert_eq!(recorded(&plain.networks.vae), preset, "{method}: the preset's {field}");
            assert_eq!(recorded(&model.networks.vae), 10.0, "{method}: the model records it");
            // The same first batch and weights: only the term's weight differs, and a
            // fresh VAE's KL and depth error are positive.
            assert!(losses[0] > plain_losses[0], "{method}: {losses:?} against {plain_losses:?}");
            assert_ne!(bits(&model), bits(&plain), "{method}: the weight changed nothing");
        } else {
            let e = trainer(Some(0.001)).unwrap_err().to_string();
            assert!(e.contains(field), "{method}: {e}");
        }
    }
    let mut bad = schedule();
    set_weight(&mut bad, Some(f64::NAN));
    assert!(bad.validate().unwrap_err().to_string().contains(field));
}

#[test]
fn the_vae_kl_weight_reaches_the_vae_loss_and_the_model_and_is_refused_without_a_vae() {
    check_vae_weight("vae_kl_weight", |t, w| t.vae_kl_weight = w, |v| v.kl_weight, 0.01);
}

#[test]
fn the_vae_depth_weight_reaches_the_vae_loss_and_the_model_and_is_refused_without_a_vae() {
    check_vae_weight(
        "vae_depth_weight",
        |t, w| t.experimental.vae_depth_weight = w,
        |v| v.depth_weight,
        1.0,
    );
}
