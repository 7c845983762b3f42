//! `diagnostics::diagnose` on tiny trained models: what it measures is wired to the
//! model's own forward process, VAE and reverse network.

use read_eval::diagnostics::diagnose;
use read_nets::Preset;
use read_planner::{
    DiffusionPlanner, Method, PlannerConfig, RetrievalDatabase, TrainingSet, synthetic,
};
use read_train::{Progress, TrainConfig, train};

fn planner(method: Method, set: &TrainingSet) -> DiffusionPlanner {
    let config = PlannerConfig::new(method, Preset::Tiny);
    let schedule = TrainConfig { vae_steps: 6, steps: 6, ..TrainConfig::preset(Preset::Tiny) };
    let model = train(set, &config, &schedule, None, Progress::Hidden).unwrap();
    let database = RetrievalDatabase::build(&model.weights, set, &config.retrieval).unwrap();
    DiffusionPlanner::new(model, database).unwrap()
}

#[test]
fn the_diagnosis_measures_the_models_own_forward_process_vae_and_reverse_network() {
    let set = synthetic::reaching_set(10, [16, 16], 8, 3).unwrap();
    let held_out = synthetic::reaching_set(19, [16, 16], 8, 77).unwrap();
    let times = [1e-5, 0.5, 1.0];
    for method in [Method::Read, Method::ReadO, Method::ReadL] {
        let planner = planner(method, &set);
        let d = diagnose(&planner, &held_out, &times, 4).unwrap();
        assert_eq!((d.method, d.episodes, d.seed), (method, 19, 4));
        assert_eq!(d.denoiser.iter().map(|p| p.t).collect::<Vec<_>>(), times);
        assert_eq!(d.vae.is_some(), method.uses_vae(), "{method}");
        assert!(d.retrieved.distance > 0.0, "{method}: held-out scenes are not in the database");
        // At t -> 0 the forward process keeps the clean motion: in task space (READ-O) the
        // input is the expert's own motion, in the latent (READ, READ-L) its decoding.
        let near_zero = &d.denoiser[0].input;
        match &d.vae {
            Some(vae) => {
                let r = &vae.reconstruction;
                assert!((near_zero.distance - r.distance).abs() < 1e-3 * r.distance.max(1.0));
                assert_eq!(vae.latent.spread.len(), vae.latent.noise.len());
                assert_eq!(vae.kl_weight, 0.01);
            }
            None => assert!(near_zero.distance < 1e-3, "{method}: {near_zero:?}"),
        }
        // Later times mix in the retrieved motion and noise (through a 6-step VAE's
        // decoder, which may not move the decoding much, only somewhere).
        if method.uses_vae() {
            assert_ne!(d.denoiser[2].input, *near_zero, "{method}");
        } else {
            assert!(d.denoiser[2].input.distance > 10.0 * near_zero.distance, "{d:?}");
        }
        for p in &d.denoiser {
            assert!(p.prediction.distance.is_finite() && p.prediction.distance > 0.0);
        }
        // The same seed measures the same; another draws other noise.
        assert_eq!(diagnose(&planner, &held_out, &times, 4).unwrap(), d, "{method}");
        let other = diagnose(&planner, &held_out, &times, 5).unwrap();
        assert_ne!(other.denoiser[1], d.denoiser[1], "{method}");
        assert_eq!((other.retrieved, other.first_call), (d.retrieved, d.first_call));
    }
}

#[test]
fn the_diagnosis_refuses_baselines_bad_times_and_mismatched_splits() {
    let set = synthetic::reaching_set(10, [16, 16], 8, 3).unwrap();
    let read = planner(Method::Read, &set);
    for bad in [0.0, 1.5, f64::NAN] {
        let e = diagnose(&read, &set, &[0.5, bad], 0).unwrap_err().to_string();
        assert!(e.contains("not in (0, 1]"), "{bad}: {e}");
    }
    let longer = synthetic::reaching_set(4, [16, 16], 9, 3).unwrap();
    let e = diagnose(&read, &longer, &[0.5], 0).unwrap_err().to_string();
    assert!(e.contains("9 poses differ"), "{e}");
    let deterministic = planner(Method::Deterministic, &set);
    let e = diagnose(&deterministic, &set, &[0.5], 0).unwrap_err().to_string();
    assert!(e.contains("READ's family"), "{e}");
}
