//! Planning with tiny trained models: retrieval, refinement, determinism and the model
//! directory round trip.

use read_nets::Preset;
use read_planner::baselines::BaselineSettings;
use read_planner::{
    DiffusionPlanner, INDEX_DIR, Method, ModelDir, ModelInput, Observation, Planner, PlannerConfig,
    PlannerError, RetrievalDatabase, RetrievalMode, ReverseSolver, TrainingSet, synthetic,
};
use read_train::{Progress, TrainConfig, train};

fn set() -> TrainingSet {
    synthetic::reaching_set(12, [16, 16], 8, 21).unwrap()
}

fn planner(method: Method, set: &TrainingSet) -> DiffusionPlanner {
    let mut config = PlannerConfig::new(method, Preset::Tiny);
    config.inference_steps = 4;
    if method.is_baseline() {
        config.baselines = BaselineSettings::tiny();
        config.inference_steps = config.baselines.default_inference_steps(method);
    }
    let schedule = TrainConfig {
        vae_steps: 4,
        steps: 4,
        batch_size: 4,
        seed: 2,
        ..TrainConfig::preset(Preset::Tiny)
    };
    let model = train(set, &config, &schedule, None, Progress::Hidden).unwrap();
    let database = RetrievalDatabase::build(&model.weights, set, &config.retrieval).unwrap();
    DiffusionPlanner::new(model, database).unwrap()
}

fn observation(set: &TrainingSet, i: usize) -> Observation {
    Observation::new(set.image(i).to_vec(), set.image_size()).unwrap()
}

fn flat(m: &read_motion::Motion) -> Vec<f32> {
    m.to_flat()
}

#[test]
fn a_database_image_retrieves_itself_with_zero_error() {
    let set = set();
    for method in Method::ALL {
        let p = planner(method, &set);
        for i in [0, 5, 11] {
            let plan = p.plan(&observation(&set, i)).unwrap();
            // Its own features along its own trajectory match (up to the rounding of a
            // batch-of-one encoder call against the database's batched one).
            assert_eq!(plan.retrieved.index, i, "{method}");
            assert!(plan.retrieved.score < 1e-9, "{method}: {}", plan.retrieved.score);
            assert_eq!(flat(&plan.retrieved.motion), set.motion_flat(i), "{method}");
        }
    }
}

#[test]
fn plans_are_deterministic_refined_and_batched_like_single_plans() {
    let set = set();
    for method in Method::ALL {
        let p = planner(method, &set);
        let obs: Vec<Observation> = (0..3).map(|i| observation(&set, i)).collect();
        let a = p.plan(&obs[1]).unwrap();
        let b = p.plan(&obs[1]).unwrap();
        assert_eq!(a.motion, b.motion, "{method}: same observation, same plan");
        assert_ne!(
            flat(&a.motion),
            flat(&a.retrieved.motion),
            "{method}: refinement changes the motion"
        );
        assert_eq!(a.motion.len(), 8);
        assert!(a.motion.poses().iter().all(|p| (0.0..=1.0).contains(&p.grip)));
        let batch = p.plan_batch(&obs).unwrap();
        assert_eq!(batch.len(), 3);
        for (x, y) in flat(&batch[1].motion).iter().zip(flat(&a.motion)) {
            assert!((x - y).abs() < 1e-4, "{method}: batched {x} vs single {y}");
        }
        assert!(a.timing.total() > std::time::Duration::ZERO);
    }
}

#[test]
fn samples_are_the_plans_of_consecutive_noise_seeds() {
    let set = set();
    for method in Method::ALL {
        let mut p = planner(method, &set);
        p.set_noise_seed(5);
        let obs = observation(&set, 3);
        let draws = p.plan_samples(&obs, 3).unwrap();
        assert_eq!(draws.len(), 3, "{method}");
        for (k, draw) in draws.iter().enumerate() {
            p.set_noise_seed(5 + k as u64);
            let single = p.plan(&obs).unwrap();
            assert_eq!(draw.retrieved.index, single.retrieved.index, "{method}");
            for (x, y) in flat(&draw.motion).iter().zip(flat(&single.motion)) {
                assert!((x - y).abs() < 1e-4, "{method}: draw {k} {x} vs seed {} {y}", 5 + k);
            }
        }
        if matches!(method, Method::Deterministic | Method::Vinn) {
            // Regression and nearest-neighbour averaging draw no noise.
            assert_eq!(draws[0].motion, draws[1].motion, "{method} draws no noise");
        } else {
            assert_ne!(draws[0].motion, draws[1].motion, "{method}: draws differ");
        }
    }
}

#[test]
fn zero_steps_is_retrieval_alone() {
    let set = set();
    let mut p = planner(Method::Read, &set);
    // READ's loop is fixed by the method: asking for a solver is an error, not ignored.
    let e = p.set_solver(ReverseSolver::EulerMaruyama).unwrap_err();
    assert!(matches!(e, PlannerError::InvalidConfig { .. }), "{e}");
    p.set_inference_steps(0).unwrap();
    let plan = p.plan(&observation(&set, 4)).unwrap();
    assert_eq!(plan.motion, plan.retrieved.motion);
    assert_eq!(flat(&plan.motion), set.motion_flat(4));
}

#[test]
fn a_later_start_time_changes_the_plan_and_a_start_of_one_restores_it() {
    let set = set();
    for method in [Method::Read, Method::ReadO, Method::ReadL] {
        let mut p = planner(method, &set);
        let o = observation(&set, 6);
        let paper = p.plan(&o).unwrap();
        p.set_start_time(0.3).unwrap();
        assert_eq!(p.model().config.time_grid.start(), 0.3, "{method}");
        let late = p.plan(&o).unwrap();
        assert_eq!(late.retrieved.index, paper.retrieved.index, "{method}: same retrieval");
        assert_ne!(late.motion, paper.motion, "{method}: the grid's times reach the network");
        assert!(flat(&late.motion).iter().all(|v| v.is_finite()), "{method}");
        // Bad start times are refused and leave the planner as it was.
        for bad in [0.0, 1e-3, 1.5, f64::NAN] {
            let e = p.set_start_time(bad).unwrap_err();
            assert!(matches!(e, PlannerError::InvalidConfig { .. }), "{method} {bad}: {e}");
        }
        assert_eq!(p.plan(&o).unwrap().motion, late.motion, "{method}");
        p.set_start_time(1.0).unwrap();
        assert_eq!(p.plan(&o).unwrap().motion, paper.motion, "{method}: back to Alg. 1");
    }
    for method in Method::ALL.into_iter().filter(|m| m.is_baseline()) {
        let e = planner(method, &set).set_start_time(0.5).unwrap_err();
        assert!(e.to_string().contains("no start time"), "{method}: {e}");
    }
}

#[test]
fn the_decoded_start_is_reads_alone_and_changes_its_plan() {
    let set = set();
    let option = "decoded start";
    let set_option = DiffusionPlanner::set_decoded_start;
    {
        let mut p = planner(Method::Read, &set);
        let o = observation(&set, 7);
        let paper = p.plan(&o).unwrap();
        set_option(&mut p, true).unwrap();
        let changed = p.plan(&o).unwrap();
        assert_eq!(changed.retrieved.index, paper.retrieved.index, "{option}");
        assert_ne!(changed.motion, paper.motion, "{option}: the calls read other inputs");
        set_option(&mut p, false).unwrap();
        assert_eq!(p.plan(&o).unwrap().motion, paper.motion, "{option}: back to Alg. 1");
        for method in [Method::ReadO, Method::ReadL, Method::R2Diff] {
            let e = set_option(&mut planner(method, &set), true).unwrap_err();
            assert!(e.to_string().contains("no VAE decoding"), "{option}, {method}: {e}");
        }
    }
}

#[test]
fn read_o_solvers_differ_and_both_run() {
    let set = set();
    let mut p = planner(Method::ReadO, &set);
    let o = observation(&set, 2);
    let em = p.plan(&o).unwrap();
    p.set_solver(ReverseSolver::ColdDiffusion).unwrap();
    let cd = p.plan(&o).unwrap();
    assert_ne!(em.motion, cd.motion);
}

#[test]
fn cheat_and_ith_nearest_retrievals_come_from_motion_space() {
    let set = set();
    let p = planner(Method::Read, &set);
    let truth = set.motion(3).unwrap();
    let db = p.database();
    let first = db.nearest_in_motion_space(&truth, 1).unwrap();
    assert_eq!((first.index, first.score), (3, 0.0));
    let second = db.nearest_in_motion_space(&truth, 2).unwrap();
    let third = db.nearest_in_motion_space(&truth, 3).unwrap();
    assert_ne!(second.index, 3);
    assert!(second.score <= third.score && second.score > 0.0);
    assert!(db.nearest_in_motion_space(&truth, 0).is_err());
    assert!(db.nearest_in_motion_space(&truth, 13).is_err());
    let plans = p
        .plan_with(
            &[observation(&set, 0)],
            RetrievalMode::NearestToTruth { rank: 2 },
            std::slice::from_ref(&truth),
        )
        .unwrap();
    assert_eq!(plans[0].retrieved.index, second.index);
    assert!(
        p.plan_with(&[observation(&set, 0)], RetrievalMode::NearestToTruth { rank: 1 }, &[])
            .is_err()
    );
}

#[test]
fn bad_observations_are_typed_errors() {
    let set = set();
    let p = planner(Method::ReadO, &set);
    assert!(matches!(
        Observation::new(vec![0.0; 10], [16, 16]),
        Err(PlannerError::InvalidInput { .. })
    ));
    let mut image = set.image(0).to_vec();
    image[7] = f32::NAN;
    assert!(matches!(Observation::new(image, [16, 16]), Err(PlannerError::InvalidInput { .. })));
    let small = Observation::new(vec![0.5; 8 * 8 * 4], [8, 8]).unwrap();
    assert!(matches!(p.plan(&small), Err(PlannerError::InvalidInput { name: "image", .. })));
}

#[test]
fn the_model_directory_round_trips_and_reports_what_is_wrong() {
    let set = set();
    let dir = tempfile::tempdir().unwrap();
    for method in Method::ALL {
        let p = planner(method, &set);
        let path = dir.path().join(method.name());
        let o = observation(&set, 6);
        let before = p.plan(&o).unwrap();
        let model = p.model();
        ModelDir::save(&path, model, p.database()).unwrap();
        // Saving again over an existing model replaces it.
        ModelDir::save(&path, model, p.database()).unwrap();
        let loaded = ModelDir::load_planner(&path).unwrap();
        assert_eq!(loaded.plan(&o).unwrap().motion, before.motion, "{method}");
        assert_eq!(ModelDir::manifest(&path).unwrap().dataset_fingerprint, set.fingerprint());
    }

    let path = dir.path().join("read");
    let config = path.join("config.json");
    let text = std::fs::read_to_string(&config).unwrap();

    let version = format!("\"format_version\": {}", read_planner::MODEL_FORMAT_VERSION);
    std::fs::write(&config, text.replace(&version, "\"format_version\": 99")).unwrap();
    assert!(matches!(ModelDir::load(&path), Err(PlannerError::WrongVersion { found: 99, .. })));

    let mut value: serde_json::Value = serde_json::from_str(&text).unwrap();
    value["database_feature_dim"] = serde_json::json!(7);
    std::fs::write(&config, serde_json::to_string(&value).unwrap()).unwrap();
    let e = ModelDir::load(&path).unwrap_err();
    assert!(
        matches!(e, PlannerError::ShapeMismatch { ref name, .. } if name == "trajectory_features"),
        "{e}"
    );

    std::fs::write(&config, &text).unwrap();
    std::fs::remove_file(path.join("reverse.safetensors")).unwrap();
    assert!(matches!(ModelDir::load(&path), Err(PlannerError::MissingFile { .. })));
    assert!(matches!(
        ModelDir::load(&dir.path().join("absent")),
        Err(PlannerError::MissingFile { .. })
    ));

    // A save never replaces (and so deletes) what is not a model.
    let p = planner(Method::ReadO, &set);
    let mine = dir.path().join("mine");
    std::fs::create_dir(&mine).unwrap();
    std::fs::write(mine.join("thesis.tex"), b"years of work").unwrap();
    let e = ModelDir::save(&mine, p.model(), p.database()).unwrap_err();
    assert!(matches!(e, PlannerError::WouldReplace { .. }), "{e}");
    assert!(mine.join("thesis.tex").is_file());
    let model = dir.path().join("read-o");
    std::fs::write(model.join("thesis.tex"), b"years of work").unwrap();
    let e = ModelDir::save(&model, p.model(), p.database()).unwrap_err();
    assert!(e.to_string().contains("`thesis.tex`, which is not part of a model"), "{e}");
}

#[test]
fn what_a_tool_adds_to_a_model_directory_is_checksummed_and_replaced_with_it() {
    let set = set();
    let p = planner(Method::ReadO, &set);
    let dir = tempfile::tempdir().unwrap();

    // Extra files written with the model are covered by its checksums.
    let path = dir.path().join("m");
    std::fs::create_dir(&path).unwrap();
    let extra: [(&str, &[u8]); 1] = [("validation.json", b"[1]")];
    ModelDir::write_into(&path, p.model(), p.database(), None, &extra).unwrap();
    assert!(ModelDir::manifest(&path).unwrap().crc32.contains_key("validation.json"));
    ModelDir::load(&path).unwrap();
    std::fs::write(path.join("validation.json"), b"[2]").unwrap();
    assert!(matches!(ModelDir::load(&path), Err(PlannerError::Checksum { .. })));
    let e = ModelDir::write_into(&path, p.model(), p.database(), None, &[("vae.json", b"")]);
    assert!(matches!(e, Err(PlannerError::InvalidInput { .. })), "{e:?}");

    // A nested model directory is replaceable only when the caller names it, and only
    // when it is a model directory itself.
    ModelDir::save(&path.join("best"), p.model(), p.database()).unwrap();
    let e = ModelDir::check_replaceable(&path, &[]).unwrap_err();
    assert!(e.to_string().contains("`best`, which is not part of a model"), "{e}");
    ModelDir::check_replaceable(&path, &["best"]).unwrap();
    std::fs::write(path.join("best").join("notes.txt"), b"mine").unwrap();
    let e = ModelDir::check_replaceable(&path, &["best"]).unwrap_err();
    assert!(e.to_string().contains("`notes.txt`, which is not part of a model"), "{e}");
}

#[test]
fn an_hnsw_shortlist_still_finds_a_database_image() {
    let set = set();
    let p = planner(Method::ReadO, &set);
    let mut settings = p.model().config.retrieval;
    settings.hnsw_above = 4;
    settings.retriever.shortlist = read_retrieval::Shortlist::Nearest(3);
    let database = RetrievalDatabase::build(&p.model().weights, &set, &settings).unwrap();
    assert!(database.uses_hnsw());
    assert!(!p.database().uses_hnsw());
    let mut p = p;
    p.set_database(database).unwrap();
    for i in [1, 7] {
        // The image's own embedding is at distance 0, so it survives the shortlist.
        assert_eq!(p.plan(&observation(&set, i)).unwrap().retrieved.index, i);
    }
}

#[test]
fn a_model_directory_keeps_its_hnsw_index_and_its_input_normalisation() {
    let set = set();
    let mut config = PlannerConfig::new(Method::ReadO, Preset::Tiny);
    config.inference_steps = 2;
    config.retrieval.hnsw_above = 4;
    config.retrieval.retriever.shortlist = read_retrieval::Shortlist::Nearest(3);
    let schedule = TrainConfig {
        vae_steps: 2,
        steps: 2,
        batch_size: 4,
        seed: 2,
        ..TrainConfig::preset(Preset::Tiny)
    };
    let model = train(&set, &config, &schedule, None, Progress::Hidden).unwrap();
    let database = RetrievalDatabase::build(&model.weights, &set, &config.retrieval).unwrap();
    assert!(database.uses_hnsw());
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model");
    let input = ModelInput {
        task: "reach_target".into(),
        depth_range: read_dataset::DepthRange { near: 0.2, far: 1.2 },
        camera: *set.camera(),
    };
    ModelDir::save_with_input(&path, &model, &database, Some(input.clone())).unwrap();
    let manifest = ModelDir::manifest(&path).unwrap();
    assert_eq!(manifest.hnsw_index.as_deref(), Some(INDEX_DIR));
    // The camera goes through JSON as a 4x4 matrix whose rotation round-trips through a
    // quaternion: equal to rounding, not bit for bit.
    let same = |stored: Option<ModelInput>| {
        let stored = stored.expect("the manifest records the input normalisation");
        let (a, b) = (stored.camera, input.camera);
        assert_eq!((&stored.task, stored.depth_range), (&input.task, input.depth_range));
        assert_eq!(a.intrinsics, b.intrinsics);
        let (ma, mb) = (a.world_from_camera.to_homogeneous(), b.world_from_camera.to_homogeneous());
        assert!(ma.iter().zip(mb.iter()).all(|(x, y)| (x - y).abs() < 1e-12), "{ma} vs {mb}");
    };
    same(manifest.input);
    same(ModelDir::input(&path).unwrap());
    assert!(path.join(INDEX_DIR).is_dir());

    let planner = DiffusionPlanner::new(model, database).unwrap();
    let loaded = ModelDir::load_planner(&path).unwrap();
    assert!(loaded.database().uses_hnsw());
    for i in [1, 7] {
        let o = observation(&set, i);
        let (a, b) = (loaded.plan(&o).unwrap(), planner.plan(&o).unwrap());
        assert_eq!((a.motion, a.retrieved), (b.motion, b.retrieved));
    }

    // A damaged index is an error, not silently rebuilt.
    let graph = std::fs::read_dir(path.join(INDEX_DIR))
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.to_string_lossy().ends_with(".hnsw.graph"))
        .unwrap();
    let mut bytes = std::fs::read(&graph).unwrap();
    let middle = bytes.len() / 2;
    bytes[middle] ^= 0xff;
    std::fs::write(&graph, bytes).unwrap();
    let e = ModelDir::load(&path).unwrap_err();
    assert!(matches!(e, PlannerError::Retrieval(_)), "{e}");
    // So is a missing one that the manifest names.
    std::fs::remove_dir_all(path.join(INDEX_DIR)).unwrap();
    assert!(ModelDir::load(&path).is_err());
}
