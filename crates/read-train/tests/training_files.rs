//! The rules around a training run that `read-cli train` and `read_rs.train` share: what
//! the output may replace, the locks, the checkpoint, the held-out split, saving the chosen
//! model; and the options, resolved and refused the same way for both spellings.

use std::path::Path;

use read_dataset::Dataset;
use read_nets::Preset;
use read_planner::{Method, ModelDir, ModelInput, PlannerConfig, PlannerError, TrainingSet};
use read_train::training_files::{
    BEST_MODEL_DIR, CheckpointUse, LAST_MODEL_DIR, Spelling, VALIDATION_FILE, default_checkpoint,
    open_validation, prepare_output, save_trained,
};
use read_train::{
    Experimental, LrSchedule, Progress, Recipe, ScheduleKind, Selection, TrainConfig, TrainOptions,
    Trainer, check_something_to_train,
};

mod common;

fn prepare(
    out: &Path,
    inputs: &[(&str, &Path)],
    use_: CheckpointUse,
    spelling: Spelling,
) -> read_planner::Result<read_train::training_files::OutputGuard> {
    prepare_output(out, &default_checkpoint(out), inputs, use_, spelling)
}

#[test]
fn an_output_that_would_delete_an_input_is_refused_in_the_users_words() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    std::fs::create_dir(&data).unwrap();
    for (spelling, flag) in [(Spelling::Cli, "--out"), (Spelling::Python, "out")] {
        let e = prepare(dir.path(), &[("the data", &data)], CheckpointUse::Fresh, spelling)
            .unwrap_err();
        assert!(matches!(e, PlannerError::Output(_)), "{e}");
        let text = e.to_string();
        assert!(
            text.starts_with(&format!("{flag} ")) && text.contains("would replace the data"),
            "{text}"
        );
        let e = prepare(Path::new(".."), &[], CheckpointUse::Fresh, spelling).unwrap_err();
        assert!(e.to_string().contains("give the model directory a name"), "{e}");
    }
    // A directory holding something else than a model is left alone.
    let busy = dir.path().join("busy");
    std::fs::create_dir(&busy).unwrap();
    std::fs::write(busy.join("notes.txt"), "mine").unwrap();
    let e = prepare(&busy, &[], CheckpointUse::Fresh, Spelling::Cli).unwrap_err();
    assert!(matches!(e, PlannerError::WouldReplace { .. }), "{e}");
}

#[test]
fn one_run_at_a_time_writes_an_output_and_a_checkpoint_is_never_lost_unasked() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m");
    let guard = prepare(&out, &[], CheckpointUse::Fresh, Spelling::Cli).unwrap();
    let e = prepare(&out, &[], CheckpointUse::Fresh, Spelling::Python).unwrap_err();
    assert!(matches!(e, PlannerError::Busy { .. }), "{e}");
    assert!(e.to_string().contains("another training writes the same out"), "{e}");
    drop(guard);

    let e = prepare(&out, &[], CheckpointUse::Resume, Spelling::Python).unwrap_err();
    assert!(e.to_string().contains("resume=True: there is no checkpoint"), "{e}");
    let checkpoint = default_checkpoint(&out);
    assert_eq!(checkpoint, dir.path().join(".m.checkpoint.safetensors"));
    std::fs::write(&checkpoint, "an interrupted run").unwrap();
    for (spelling, resume, discard) in [
        (Spelling::Cli, "--resume (same flags)", "--discard-checkpoint"),
        (Spelling::Python, "resume=True (same options)", "discard_checkpoint=True"),
    ] {
        let e = prepare(&out, &[], CheckpointUse::Fresh, spelling).unwrap_err();
        assert!(matches!(e, PlannerError::CheckpointExists { .. }), "{e}");
        let text = e.to_string();
        assert!(text.contains(resume) && text.contains(discard), "{text}");
    }
    assert!(checkpoint.exists(), "a refused run leaves the checkpoint");
    let guard = prepare(&out, &[], CheckpointUse::Resume, Spelling::Cli).unwrap();
    assert!(guard.notes().is_empty());
    drop(guard);
    let guard = prepare(&out, &[], CheckpointUse::Discard, Spelling::Cli).unwrap();
    assert!(!checkpoint.exists());
    assert_eq!(guard.notes().len(), 1, "{:?}", guard.notes());
    assert!(guard.notes()[0].starts_with("--discard-checkpoint: removed"));
}

#[test]
fn a_validation_split_must_be_the_same_task_and_held_out() {
    let dir = tempfile::tempdir().unwrap();
    let (train, same_seeds, other_task, held_out) = (
        dir.path().join("train"),
        dir.path().join("same"),
        dir.path().join("other"),
        dir.path().join("held"),
    );
    common::write_dataset(&train, 6, "synthetic_reach", 0);
    common::write_dataset(&same_seeds, 3, "synthetic_reach", 5);
    common::write_dataset(&other_task, 3, "synthetic_push", 100);
    common::write_dataset(&held_out, 3, "synthetic_reach", 100);
    let training = Dataset::open(&train).unwrap();
    let e = open_validation(&same_seeds, &training, "--validation").unwrap_err();
    assert!(
        e.to_string().contains("--validation") && e.to_string().contains("shares seed 5"),
        "{e}"
    );
    let e = open_validation(&other_task, &training, "validation").unwrap_err();
    assert!(e.to_string().contains("is task `synthetic_push`"), "{e}");
    let (dataset, set) = open_validation(&held_out, &training, "--validation").unwrap();
    assert_eq!((dataset.len(), set.len()), (3, 3));
}

#[test]
fn a_validated_run_saves_the_chosen_model_the_other_one_and_the_record() {
    let dir = tempfile::tempdir().unwrap();
    let (train, held_out, out) =
        (dir.path().join("train"), dir.path().join("held"), dir.path().join("m"));
    common::write_dataset(&train, 6, "synthetic_reach", 0);
    common::write_dataset(&held_out, 3, "synthetic_reach", 100);
    let training = Dataset::open(&train).unwrap();
    let set = TrainingSet::from_dataset(&training).unwrap();
    let (_, validation) = open_validation(&held_out, &training, "--validation").unwrap();
    let options = TrainOptions {
        steps: Some(4),
        vae_steps: Some(2),
        batch_size: Some(2),
        inference_steps: Some(2),
        validate_every: Some(1),
        select: Some(Selection::BestValidation),
        ..TrainOptions::default()
    };
    let (config, schedule) = options.resolve(Method::Read, Preset::Tiny, 3, true);
    let checkpoint = default_checkpoint(&out);
    let guard =
        prepare_output(&out, &checkpoint, &[], CheckpointUse::Fresh, Spelling::Cli).unwrap();
    let mut trainer =
        Trainer::new(&set, &config, &schedule).unwrap().with_validation(&validation).unwrap();
    trainer.run(u64::MAX, Some(&checkpoint), Progress::Hidden).unwrap();
    let history = trainer.validation_history().clone();
    let best = history.best_by(Selection::BestValidation).unwrap().step;
    let saved =
        save_trained(trainer, &set, &config, true, &out, &ModelInput::of(&training), &checkpoint)
            .unwrap();
    drop(guard);
    assert!(saved.chosen.is_some());
    assert_eq!(saved.database_len, 6);
    assert!(out.join(VALIDATION_FILE).is_file());
    assert!(!checkpoint.exists(), "a saved run's checkpoint is removed");
    let (model, database) = ModelDir::load(&out).unwrap();
    let seed = read_train::TrainConfig::from_record(&model.train).unwrap().seed;
    assert_eq!((seed, database.len()), (3, 6));
    if best == 4 {
        assert_eq!(saved.other, None, "the best is the last step: nothing beside it");
    } else {
        assert_eq!(saved.other, Some(LAST_MODEL_DIR));
        ModelDir::load(&out.join(LAST_MODEL_DIR)).unwrap();
    }
    assert!(!out.join(BEST_MODEL_DIR).exists());
}

#[test]
fn options_resolve_over_the_preset_and_the_recipe() {
    let none = TrainOptions::default();
    let (planner, train) = none.resolve(Method::Read, Preset::Small, 0, false);
    assert_eq!(planner, PlannerConfig::new(Method::Read, Preset::Small));
    assert_eq!(train, TrainConfig::preset(Preset::Small));

    // A recipe validates only with a validation split; without one it keeps the last step.
    let quick = TrainOptions { recipe: Some(Recipe::Quick), ..TrainOptions::default() };
    let (_, alone) = quick.resolve(Method::Read, Preset::Small, 2, false);
    let (_, validated) = quick.resolve(Method::Read, Preset::Small, 2, true);
    assert_eq!((alone.validate_every, alone.selection, alone.seed), (0, Selection::Last, 2));
    assert_eq!(validated.validate_every, Recipe::Quick.train_config(Method::Read).validate_every);
    assert_eq!((alone.steps, alone.learning_rate), (1200, 1e-3));
    // The recipe's KL weight reaches READ's VAE, and a method without a VAE gets none (the
    // trainer refuses a KL weight without a VAE).
    assert_eq!(alone.vae_kl_weight, Some(read_train::RECIPE_VAE_KL_WEIGHT));
    let (_, read_o) = quick.resolve(Method::ReadO, Preset::Small, 2, false);
    assert_eq!(read_o.vae_kl_weight, None);

    // Warm-up steps alone ask for the cosine schedule, 5 % of the steps by default.
    let warm = TrainOptions { warmup_steps: Some(7), ..TrainOptions::default() };
    let (_, t) = warm.resolve(Method::Read, Preset::Tiny, 0, false);
    assert!(
        matches!(t.schedule, LrSchedule::WarmupCosine(c) if c.warmup_steps == 7 && c.final_fraction == 0.05)
    );
    let cosine = TrainOptions {
        lr_schedule: Some(ScheduleKind::Cosine),
        steps: Some(400),
        ..TrainOptions::default()
    };
    let (_, t) = cosine.resolve(Method::Read, Preset::Tiny, 0, false);
    assert!(matches!(t.schedule, LrSchedule::WarmupCosine(c) if c.warmup_steps == 20));
    // With validation and no cadence, a tenth of the steps.
    let (_, t) = cosine.resolve(Method::Read, Preset::Tiny, 0, true);
    assert_eq!(t.validate_every, 40);
}

#[test]
fn options_a_method_would_ignore_are_refused_in_the_users_words() {
    let solver = TrainOptions {
        solver: Some(read_planner::ReverseSolver::ColdDiffusion),
        ..TrainOptions::default()
    };
    assert!(solver.check(Method::ReadO, false, false, false, Spelling::Cli).is_ok());
    let e = solver.check(Method::Read, false, false, false, Spelling::Cli).unwrap_err();
    assert!(e.to_string().starts_with("--solver chooses"), "{e}");
    let lambda = TrainOptions { lambda: Some(0.3), ..TrainOptions::default() };
    let e = lambda.check(Method::Ddpm, false, false, false, Spelling::Python).unwrap_err();
    assert!(e.to_string().starts_with("lambda_ sets READ's IR-SDE"), "{e}");
    let e = TrainOptions::default()
        .check(Method::Vpsde, true, false, false, Spelling::Cli)
        .unwrap_err();
    assert!(e.to_string().starts_with("--vae-from"), "{e}");
    let experimental = Experimental { augment_shift: 2, ..Experimental::default() };
    let shift = TrainOptions { experimental: Some(experimental), ..TrainOptions::default() };
    assert!(shift.check(Method::Read, false, false, false, Spelling::Cli).is_ok());
    for method in [Method::Vinn, Method::DmoEbm] {
        let e = shift.check(method, false, false, false, Spelling::Cli).unwrap_err();
        assert!(
            e.to_string().starts_with("--experimental augment_shift=... shifts"),
            "{method}: {e}"
        );
    }
    let best = TrainOptions { select: Some(Selection::BestValidation), ..TrainOptions::default() };
    let e = best.check(Method::Read, false, false, false, Spelling::Cli).unwrap_err();
    assert!(e.to_string().contains("need --validation DIR"), "{e}");
    assert!(best.check(Method::Read, false, true, false, Spelling::Cli).is_ok());
    let success = TrainOptions { select: Some(Selection::BestSuccess), ..TrainOptions::default() };
    let e = success.check(Method::Read, false, true, false, Spelling::Python).unwrap_err();
    assert!(e.to_string().contains("select=\"best-success\" needs validation_success=True"), "{e}");

    let (planner, mut train) =
        TrainOptions::default().resolve(Method::ReadO, Preset::Tiny, 0, false);
    train.steps = 0;
    let e = check_something_to_train(&planner, &train, Spelling::Python).unwrap_err();
    assert!(
        e.to_string().starts_with("steps 0: nothing would be trained"),
        "READ-O has no VAE: {e}"
    );
    let (planner, mut train) =
        TrainOptions::default().resolve(Method::Read, Preset::Tiny, 0, false);
    (train.steps, train.vae_steps) = (0, 0);
    let e = check_something_to_train(&planner, &train, Spelling::Cli).unwrap_err();
    assert!(e.to_string().starts_with("--train-steps 0 and --vae-steps 0"), "{e}");
    train.vae_steps = 1;
    assert!(check_something_to_train(&planner, &train, Spelling::Cli).is_ok());
}
