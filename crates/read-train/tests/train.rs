//! Training on the tiny preset: the loss falls, and a run resumed from a checkpoint ends
//! with exactly the weights of an uninterrupted run.

use read_nets::Preset;
use read_planner::{Method, PlannerConfig, PlannerError, TrainingSet, synthetic};
use read_train::{Experimental, Progress, TrainConfig, Trainer, train};

fn tiny_set() -> TrainingSet {
    synthetic::reaching_set(10, [16, 16], 8, 7).unwrap()
}

fn tiny_train() -> TrainConfig {
    TrainConfig {
        vae_steps: 5,
        steps: 5,
        batch_size: 3,
        checkpoint_every: 3,
        seed: 11,
        ..TrainConfig::preset(Preset::Tiny)
    }
}

fn weights_bits(trainer_model: &read_planner::Model) -> Vec<(String, Vec<u32>)> {
    trainer_model
        .weights
        .named_tensors()
        .unwrap()
        .into_iter()
        .map(|(name, t)| {
            (
                name,
                t.flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
                    .iter()
                    .map(|x| x.to_bits())
                    .collect(),
            )
        })
        .collect()
}

/// Interrupts a run after `stop` steps (the last checkpoint is at or before it), resumes
/// from the checkpoint and compares the final weights and loss history bit for bit.
fn check_resume(method: Method, stop: u64, expected_resume_step: u64) {
    let set = tiny_set();
    let config = PlannerConfig::new(method, Preset::Tiny);
    let schedule = tiny_train();
    let uninterrupted = {
        let mut t = Trainer::new(&set, &config, &schedule).unwrap();
        t.run(u64::MAX, None, Progress::Hidden).unwrap();
        (t.losses().to_vec(), t.finish().unwrap())
    };

    let dir = tempfile::tempdir().unwrap();
    let checkpoint = dir.path().join("run.safetensors");
    {
        let mut t = Trainer::new(&set, &config, &schedule).unwrap();
        t.run(stop, Some(&checkpoint), Progress::Hidden).unwrap();
        assert_eq!(t.step(), stop);
        // Dropped here: the steps after the last checkpoint are lost, as in a crash.
    }
    let mut resumed = Trainer::resume(&set, &config, &schedule, &checkpoint).unwrap();
    assert_eq!(resumed.step(), expected_resume_step, "{method}");
    resumed.run(u64::MAX, Some(&checkpoint), Progress::Hidden).unwrap();
    let losses = resumed.losses().to_vec();
    let resumed = resumed.finish().unwrap();

    assert_eq!(losses.len(), uninterrupted.0.len());
    assert_eq!(
        losses.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        uninterrupted.0.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
        "{method}: loss history differs"
    );
    let (a, b) = (weights_bits(&resumed), weights_bits(&uninterrupted.1));
    assert_eq!(a.len(), b.len());
    for ((na, wa), (nb, wb)) in a.iter().zip(&b) {
        assert_eq!(na, nb);
        assert!(wa == wb, "{method}: weights of `{na}` differ after resuming");
    }
}

#[test]
fn read_resumed_in_the_denoiser_phase_matches_an_uninterrupted_run() {
    // 5 VAE steps then 5 denoiser steps; checkpoints at 3, 5 (phase end), 6, 9, 10.
    check_resume(Method::Read, 8, 6);
}

#[test]
fn read_l_resumed_in_the_vae_phase_matches_an_uninterrupted_run() {
    check_resume(Method::ReadL, 4, 3);
}

#[test]
fn read_o_resumed_matches_an_uninterrupted_run() {
    // READ-O has no VAE: 5 steps, checkpoints at 3 and 5.
    check_resume(Method::ReadO, 4, 3);
}

#[test]
fn resume_refuses_a_different_config_or_dataset() {
    let set = tiny_set();
    let config = PlannerConfig::new(Method::ReadO, Preset::Tiny);
    let schedule = tiny_train();
    let dir = tempfile::tempdir().unwrap();
    let checkpoint = dir.path().join("run.safetensors");
    let mut t = Trainer::new(&set, &config, &schedule).unwrap();
    t.run(3, Some(&checkpoint), Progress::Hidden).unwrap();

    let other = TrainConfig { seed: 12, ..schedule };
    let e = Trainer::resume(&set, &config, &other, &checkpoint).unwrap_err();
    assert!(matches!(e, PlannerError::Inconsistent { .. }), "{e}");
    let other_set = synthetic::reaching_set(10, [16, 16], 8, 8).unwrap();
    let e = Trainer::resume(&other_set, &config, &schedule, &checkpoint).unwrap_err();
    assert!(e.to_string().contains("fingerprint"), "{e}");
    let e = Trainer::resume(&set, &config, &schedule, &dir.path().join("absent.safetensors"))
        .unwrap_err();
    assert!(matches!(e, PlannerError::MissingFile { .. }), "{e}");
    // An unfinished run has no model yet.
    assert!(matches!(t.finish(), Err(PlannerError::Unfinished { step: 3, total: 5 })));
}

#[test]
fn a_flipped_bit_in_a_checkpoint_is_found_before_resuming() {
    let set = tiny_set();
    let config = PlannerConfig::new(Method::ReadO, Preset::Tiny);
    let schedule = tiny_train();
    let dir = tempfile::tempdir().unwrap();
    let checkpoint = dir.path().join("run.safetensors");
    let mut t = Trainer::new(&set, &config, &schedule).unwrap();
    t.run(3, Some(&checkpoint), Progress::Hidden).unwrap();
    assert!(Trainer::resume(&set, &config, &schedule, &checkpoint).is_ok());
    // The last bytes hold tensor data (Adam's moments, weights or the loss history).
    let mut bytes = std::fs::read(&checkpoint).unwrap();
    let last = bytes.len() - 5;
    bytes[last] ^= 0x01;
    std::fs::write(&checkpoint, &bytes).unwrap();
    let e = Trainer::resume(&set, &config, &schedule, &checkpoint).unwrap_err();
    assert!(matches!(e, PlannerError::Checksum { .. }), "{e}");
    assert!(e.to_string().contains("the file is corrupt or was changed"), "{e}");
}

#[test]
fn too_few_episodes_for_k_neighbours_is_a_typed_error() {
    let set = synthetic::reaching_set(3, [16, 16], 8, 1).unwrap();
    let config = PlannerConfig::new(Method::Read, Preset::Tiny);
    let e = Trainer::new(&set, &config, &tiny_train()).unwrap_err();
    assert!(matches!(e, PlannerError::InvalidData(_)), "{e}");
}

/// Mean of the first and the last `window` losses.
fn ends(losses: &[f32], window: usize) -> (f32, f32) {
    let mean = |s: &[f32]| s.iter().sum::<f32>() / s.len() as f32;
    (mean(&losses[..window]), mean(&losses[losses.len() - window..]))
}

/// `steps` VAE and denoiser steps at a rate that shows progress within them.
fn loss_schedule(steps: u64) -> TrainConfig {
    TrainConfig {
        vae_steps: steps,
        steps,
        batch_size: 8,
        learning_rate: 3e-3,
        checkpoint_every: 0,
        seed: 5,
        ..TrainConfig::preset(Preset::Tiny)
    }
}

#[test]
fn the_losses_decrease_on_the_tiny_fixture() {
    let set = synthetic::reaching_set(16, [16, 16], 8, 3).unwrap();
    for method in [Method::Read, Method::ReadO, Method::ReadL] {
        let config = PlannerConfig::new(method, Preset::Tiny);
        let schedule = loss_schedule(40);
        let mut t = Trainer::new(&set, &config, &schedule).unwrap();
        if method.uses_vae() {
            t.run(40, None, Progress::Hidden).unwrap();
            let (first, last) = ends(&t.losses()[..40], 8);
            assert!(last < 0.8 * first, "{method}: VAE loss {first} -> {last}");
        }
        // The denoiser objective on fixed evaluation batches, before and after training.
        let before = t.evaluation_loss(4).unwrap();
        t.run(u64::MAX, None, Progress::Hidden).unwrap();
        let after = t.evaluation_loss(4).unwrap();
        assert!(after < 0.85 * before, "{method}: evaluation loss {before} -> {after}");
        let model = t.finish().unwrap();
        assert_eq!(model.weights.method(), method);
    }
    // The convenience function runs a whole schedule.
    let config = PlannerConfig::new(Method::ReadO, Preset::Tiny);
    let model =
        train(&set, &config, &TrainConfig { steps: 2, ..tiny_train() }, None, Progress::Hidden)
            .unwrap();
    assert_eq!(model.config.method, Method::ReadO);
}

#[test]
fn the_pose_loss_is_the_sum_of_the_four_keys_mean_squared_errors() {
    use candle_core::{Device, Tensor};
    use read_planner::pose_loss;
    let values = |seed: f32| -> Vec<f32> {
        (0..2 * 3 * 10).map(|i| (i as f32 * 0.37 + seed).sin() * 0.5).collect()
    };
    let (p, q) = (values(0.0), values(1.3));
    let predicted = Tensor::from_vec(p.clone(), (2, 3, 10), &Device::Cpu).unwrap();
    let target = Tensor::from_vec(q.clone(), (2, 3, 10), &Device::Cpu).unwrap();
    // By hand: uv is columns 0-1, z 2, the 6D rotation 3-8, the grip 9.
    let mse = |columns: std::ops::Range<usize>| {
        let n = 6 * columns.len();
        (0..6)
            .flat_map(|i| columns.clone().map(move |c| i * 10 + c))
            .map(|k| f64::from(p[k] - q[k]).powi(2))
            .sum::<f64>()
            / n as f64
    };
    let expected = mse(0..2) + mse(2..3) + mse(3..9) + mse(9..10);
    let got = f64::from(pose_loss(&predicted, &target).unwrap().to_scalar::<f32>().unwrap());
    assert!((got - expected).abs() < 1e-6, "{got} vs {expected}");
}

#[test]
fn each_baselines_evaluation_loss_falls_with_training() {
    let set = synthetic::reaching_set(16, [16, 16], 8, 3).unwrap();
    // The largest ratio of the loss after 80 steps to the loss before. R2-Diff's fitted
    // schedule noises a motion only as far as its nearest neighbour (here alpha_bar stays
    // above 0.9: 0.947), so its noise is nearly invisible in its input and can only be predicted
    // once the clean motion is known precisely from the image: its loss falls slowest
    // (measured: 0.23 -> 0.07, 4.08 -> 2.39, 4.08 -> 2.97, 4.08 -> 3.82; VPSDE+CG 4.11 -> 2.69).
    for (method, ratio) in [
        (Method::Deterministic, 0.5),
        (Method::Ddpm, 0.8),
        (Method::Vpsde, 0.85),
        (Method::R2Diff, 0.97),
        (Method::VpsdeCg, 0.85),
        // BYOL's loss (measured 3.75 -> 1.78; before its projector normalised over the batch
        // it fell to 0.13 here, and to 4e-6 on PB, by collapsing) and DMO-EBM's InfoNCE over
        // 16 candidates (from ln 16 = 2.77 to 1.68).
        (Method::Vinn, 0.6),
        (Method::DmoEbm, 0.75),
    ] {
        let config = PlannerConfig::new(method, Preset::Tiny);
        let schedule = loss_schedule(80);
        let mut t = Trainer::new(&set, &config, &schedule).unwrap();
        assert_eq!(t.total_steps(), 80, "{method}: no VAE phase");
        let before = t.evaluation_loss(4).unwrap();
        t.run(u64::MAX, None, Progress::Hidden).unwrap();
        let after = t.evaluation_loss(4).unwrap();
        assert!(after < ratio * before, "{method}: evaluation loss {before} -> {after}");
        let model = t.finish().unwrap();
        assert_eq!(model.weights.method(), method);
        assert_eq!(model.config.baselines.r2diff.fitted.is_some(), method == Method::R2Diff);
        if let Some(fitted) = model.config.baselines.r2diff.fitted {
            let last = *read_sde::DdpmSchedule::new(fitted).unwrap().alpha_bars().last().unwrap();
            assert!(last > 0.9, "r2-diff's final alpha_bar {last}");
        }
    }
}

#[test]
fn baselines_resumed_match_an_uninterrupted_run() {
    // R2-Diff's fitted schedule is part of the config the checkpoint is checked against.
    check_resume(Method::R2Diff, 4, 3);
    check_resume(Method::Deterministic, 4, 3);
    check_resume(Method::VpsdeCg, 4, 3);
    // VINN's BYOL target is the weight average, restored from the checkpoint.
    check_resume(Method::Vinn, 4, 3);
    check_resume(Method::DmoEbm, 4, 3);
}

#[test]
fn a_baseline_refuses_clean_starts() {
    let set = tiny_set();
    let schedule = TrainConfig {
        experimental: Experimental { clean_start_fraction: 0.5, ..Experimental::default() },
        ..tiny_train()
    };
    let e = Trainer::new(&set, &PlannerConfig::new(Method::Ddpm, Preset::Tiny), &schedule)
        .unwrap_err()
        .to_string();
    assert!(e.contains("clean_start_fraction"), "{e}");
}

fn run_in_pool(threads: usize, method: Method, schedule: &TrainConfig) -> read_planner::Model {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| {
        let set = tiny_set();
        let config = PlannerConfig::new(method, Preset::Tiny);
        let mut t = Trainer::new(&set, &config, schedule).unwrap();
        t.run(u64::MAX, None, Progress::Hidden).unwrap();
        t.finish().unwrap()
    })
}

#[test]
fn a_sharded_run_is_bit_identical_on_one_thread_and_on_two() {
    for method in [Method::Read, Method::ReadO, Method::ReadL] {
        // Batch 3 in 2 shards: an uneven split (1 + 2 rows), both phases.
        let schedule = TrainConfig { shards: 2, ..tiny_train() };
        let one = weights_bits(&run_in_pool(1, method, &schedule));
        let two = weights_bits(&run_in_pool(2, method, &schedule));
        assert!(one == two, "{method}: the weights depend on the thread count");
        let unsharded = weights_bits(&run_in_pool(1, method, &tiny_train()));
        assert!(one != unsharded, "{method}: the shards changed nothing");
    }
}

#[test]
fn shards_are_refused_where_they_would_change_the_objective() {
    let set = tiny_set();
    let read = PlannerConfig::new(Method::Read, Preset::Tiny);
    let refused = |config: &PlannerConfig, schedule: TrainConfig| {
        Trainer::new(&set, config, &schedule).unwrap_err().to_string()
    };
    for shards in [0, 4] {
        let e = refused(&read, TrainConfig { shards, ..tiny_train() });
        assert!(e.contains("train.shards") && e.contains("batch size (3)"), "{e}");
    }
    let e = refused(
        &read,
        TrainConfig {
            experimental: Experimental { retrieval_loss_weight: 0.3, ..Experimental::default() },
            shards: 2,
            ..tiny_train()
        },
    );
    assert!(e.contains("train.shards") && e.contains("retrieval objective"), "{e}");
    let ddpm = PlannerConfig::new(Method::Ddpm, Preset::Tiny);
    let e = refused(&ddpm, TrainConfig { shards: 2, ..tiny_train() });
    assert!(e.contains("train.shards") && e.contains("ddpm"), "{e}");
    // One shard is every method's step.
    Trainer::new(&set, &ddpm, &TrainConfig { shards: 1, ..tiny_train() }).unwrap();
}
