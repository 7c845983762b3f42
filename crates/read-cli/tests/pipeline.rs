//! `read-cli train`, `infer` and `eval` end to end on the tiny preset: read-sim experts
//! make a small reach_target dataset, a tiny model is trained for a few steps, and every
//! command is run as a user runs it. Bad inputs exit non-zero with a message, never a panic.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use ndarray::{Array2, Array3};
use read_dataset::{
    Dataset, DatasetHeader, DatasetWriter, DepthRange, Episode, Split, WriterOptions,
};
use read_sim::{ExpertConfig, RenderConfig, Scene, SimError, Task, demonstrate, render_scene};

mod common;
use common::*;

/// Image size of the test datasets (the tiny encoder's smallest).
const RESOLUTION: u32 = 16;

/// A dataset of `count` reach_target episodes from read-sim's expert, seeds from `first_seed`
/// (seeds whose expert fails are skipped, as `cargo xtask datasets` does).
fn write_sim_dataset(dir: &Path, split: Split, first_seed: u64, count: usize) {
    let render = RenderConfig::standard();
    let header = DatasetHeader {
        task: Task::RT.name().into(),
        split,
        camera: read_sim::front_camera(RESOLUTION).unwrap(),
        depth_range: DepthRange { near: 0.3, far: render.far_depth },
        horizon: read_motion::DEFAULT_HORIZON,
    };
    let mut writer = DatasetWriter::create(dir, header, WriterOptions::default()).unwrap();
    let mut seed = first_seed;
    while writer.len() < count {
        assert!(seed < first_seed + 4 * count as u64, "the expert fails too often");
        let scene = Scene::sample(Task::RT, seed, RESOLUTION).unwrap();
        match demonstrate(&scene, &ExpertConfig::standard()) {
            Ok(demo) => {
                let obs = render_scene(&scene, &render);
                let n = RESOLUTION as usize;
                let rgb = Array3::from_shape_vec((n, n, 3), obs.rgb).unwrap();
                let depth = Array2::from_shape_vec((n, n), obs.depth).unwrap();
                let episode = Episode::from_world_motion(
                    &scene.camera,
                    rgb,
                    depth,
                    &demo.motion,
                    seed,
                    scene.describe(),
                )
                .unwrap();
                writer.push(&episode).unwrap();
            }
            Err(SimError::ExpertFailed { .. }) => {}
            Err(e) => panic!("{e}"),
        }
        seed += 1;
    }
    writer.finish().unwrap();
}

/// Datasets and a trained tiny model, made once for all tests.
struct Fixture {
    _dir: tempfile::TempDir,
    root: PathBuf,
    train: PathBuf,
    test: PathBuf,
    model: PathBuf,
}

fn fixture() -> &'static Fixture {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    FIXTURE.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().to_path_buf();
        let (train, test, model) = (root.join("train"), root.join("test"), root.join("model"));
        write_sim_dataset(&train, Split::Train, 0, 4);
        write_sim_dataset(&test, Split::Test, 1000, 2);
        let out = ok(&[
            "train".as_ref(),
            "--method".as_ref(),
            "read".as_ref(),
            "--data".as_ref(),
            train.as_os_str(),
            "--preset".as_ref(),
            "tiny".as_ref(),
            "--out".as_ref(),
            model.as_os_str(),
            "--steps".as_ref(),
            "3".as_ref(),
            "--vae-steps".as_ref(),
            "3".as_ref(),
            "--batch-size".as_ref(),
            "2".as_ref(),
            "-n".as_ref(),
            "2".as_ref(),
            "--quiet".as_ref(),
        ]);
        assert!(out.contains("read model, 4 database entries, N = 2"), "{out}");
        Fixture { _dir: dir, root, train, test, model }
    })
}

fn json(s: &str) -> serde_json::Value {
    serde_json::from_str(s).unwrap_or_else(|e| panic!("not JSON ({e}): {s}"))
}

fn rows(value: &serde_json::Value) -> Vec<Vec<f64>> {
    value
        .as_array()
        .unwrap()
        .iter()
        .map(|row| row.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
        .collect()
}

#[test]
fn train_writes_a_complete_model_directory() {
    let f = fixture();
    for file in ["config.json", "database.safetensors", "vae.safetensors", "reverse.safetensors"] {
        assert!(f.model.join(file).is_file(), "{file} missing");
    }
    // The input normalisation is in the manifest; no separate training-data file.
    assert!(!f.model.join("training_data.json").exists());
    let config = json(&std::fs::read_to_string(f.model.join("config.json")).unwrap());
    assert_eq!(config["input"]["depth_range"]["near"], 0.3);
    assert!(config["input"]["camera"]["intrinsics"]["fx"].as_f64().unwrap() > 0.0);
    assert!(config.get("hnsw_index").is_none(), "4 entries use the exact index");
    assert_eq!(config["planner"]["inference_steps"], 2);
    assert_eq!(config["train"]["steps"], 3);
    // No staging directory or finished-run checkpoint is left behind.
    let leftovers: Vec<String> = std::fs::read_dir(&f.root)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn train_shards_a_batch_for_the_paper_methods_and_records_it() {
    let f = fixture();
    // Its own directory: the fixture's root is checked for leftover staging files.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("model-sharded");
    let train = |method: &str, shards: &str, out: &Path| {
        let mut args: Vec<std::ffi::OsString> = [
            "train",
            "--method",
            method,
            "--preset",
            "tiny",
            "--steps",
            "2",
            "--vae-steps",
            "2",
            "--batch-size",
            "2",
            "--shards",
            shards,
            "--quiet",
        ]
        .iter()
        .map(Into::into)
        .collect();
        for (flag, path) in [("--data", f.train.as_path()), ("--out", out)] {
            args.push(flag.into());
            args.push(path.into());
        }
        args
    };
    ok(&train("read", "2", &out));
    let config = json(&std::fs::read_to_string(out.join("config.json")).unwrap());
    assert_eq!(config["train"]["shards"], 2);
    // An unsharded model's config does not name the field (older readers stay able to read it).
    let unsharded = json(&std::fs::read_to_string(f.model.join("config.json")).unwrap());
    assert!(unsharded["train"].get("shards").is_none(), "{}", unsharded["train"]);
    exits(&train("read", "3", &dir.path().join("m3")), 1, "between 1 and the batch size (2)");
    exits(&train("ddpm", "2", &dir.path().join("m4")), 1, "--shards");
}

#[test]
fn validation_success_executes_each_validations_plans_and_best_success_chooses_by_it() {
    let f = fixture();
    // Its own directory: the fixture's root is checked for leftover staging files.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("model-best-success");
    let train = |extra: &[&str]| {
        let mut args: Vec<std::ffi::OsString> = [
            "train",
            "--method",
            "read",
            "--preset",
            "tiny",
            "--steps",
            "4",
            "--vae-steps",
            "2",
            "--batch-size",
            "2",
            "-n",
            "2",
            "--validate-every",
            "2",
            "--quiet",
        ]
        .iter()
        .map(Into::into)
        .collect();
        for (flag, path) in [("--data", &f.train), ("--validation", &f.test), ("--out", &out)] {
            args.push(flag.into());
            args.push(path.into());
        }
        args.extend(extra.iter().map(Into::into));
        args
    };
    exits(&train(&["--select", "best-success"]), 1, "needs --validation-success");
    ok(&train(&["--validation-success", "--select", "best-success"]));
    let history = json(&std::fs::read_to_string(out.join("validation.json")).unwrap());
    let records = history["records"].as_array().unwrap();
    assert_eq!(records.len(), 2);
    for r in records {
        let success = r["success"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&success), "{r}");
    }
    assert_eq!(history["chosen"]["selection"], "best-success");
    assert!(history["criterion"].as_str().unwrap().contains("success rate"), "{history}");
}

#[test]
fn infer_on_an_episode_prints_both_frames_and_draws_the_overlay() {
    let f = fixture();
    let overlay = f.root.join("overlay-episode.png");
    let out = ok(&[
        "infer".as_ref(),
        "--model".as_ref(),
        f.model.as_os_str(),
        "--dataset".as_ref(),
        f.test.as_os_str(),
        "--episode".as_ref(),
        "1".as_ref(),
        "--overlay".as_ref(),
        overlay.as_os_str(),
    ]);
    let report = json(&out);
    assert_eq!(report["method"], "read");
    assert_eq!(report["inference_steps"], 2);
    assert_eq!(report["input"]["dataset"]["episode"], 1);
    let camera = rows(&report["motion"]["camera"]);
    assert_eq!(camera.len(), read_motion::DEFAULT_HORIZON);
    assert!(camera.iter().all(|r| r.len() == 10));
    assert_eq!(report["motion"]["world"].as_array().unwrap().len(), camera.len());
    let index = report["retrieved"]["index"].as_u64().unwrap();
    assert!(index < 4);
    // The retrieved motion printed is that training episode's demonstration.
    let train = Dataset::open(&f.train).unwrap();
    let truth = train.episode(index as usize).unwrap();
    let retrieved = rows(&report["retrieved"]["camera"]);
    for (k, row) in retrieved.iter().enumerate() {
        for (c, x) in row.iter().enumerate() {
            assert!((x - f64::from(truth.motion[[k, c]])).abs() < 1e-6, "pose {k} field {c}");
        }
    }
    let img = image::open(&overlay).unwrap();
    assert_eq!((img.width(), img.height()), (4 * RESOLUTION, 4 * RESOLUTION));
}

#[test]
fn with_no_steps_the_plan_is_the_retrieved_motion_and_csv_has_both() {
    let f = fixture();
    let out = ok(&[
        "infer".as_ref(),
        "--model".as_ref(),
        f.model.as_os_str(),
        "--dataset".as_ref(),
        f.test.as_os_str(),
        "--steps".as_ref(),
        "0".as_ref(),
        "--format".as_ref(),
        "csv".as_ref(),
        "--retrieve-from".as_ref(),
        f.train.as_os_str(),
    ]);
    let lines: Vec<&str> = out.lines().collect();
    let horizon = read_motion::DEFAULT_HORIZON;
    assert_eq!(lines.len(), 1 + 2 * horizon);
    assert!(lines[0].starts_with("motion,pose,camera_u,camera_v"), "{}", lines[0]);
    for k in 0..horizon {
        let retrieved = lines[1 + k].split_once(',').unwrap();
        let refined = lines[1 + horizon + k].split_once(',').unwrap();
        assert_eq!((retrieved.0, refined.0), ("retrieved", "refined"));
        assert_eq!(retrieved.1, refined.1, "pose {k}: N = 0 must return the retrieved motion");
    }
}

#[test]
fn infer_on_png_images_matches_the_model_size_and_rejects_others() {
    let f = fixture();
    let test = Dataset::open(&f.test).unwrap();
    let episode = test.episode(0).unwrap();
    let n = RESOLUTION;
    let rgb = image::RgbImage::from_fn(n, n, |x, y| {
        let (x, y) = (x as usize, y as usize);
        image::Rgb([episode.rgb[[y, x, 0]], episode.rgb[[y, x, 1]], episode.rgb[[y, x, 2]]])
    });
    let depth = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(n, n, |x, y| {
        image::Luma([(episode.depth[[y as usize, x as usize]] * 1000.0).round() as u16])
    });
    let (rgb_path, depth_path) = (f.root.join("rgb.png"), f.root.join("depth.png"));
    rgb.save(&rgb_path).unwrap();
    depth.save(&depth_path).unwrap();
    let overlay = f.root.join("overlay-png.png");
    let report = json(&ok(&[
        "infer".as_ref(),
        "--model".as_ref(),
        f.model.as_os_str(),
        "--image".as_ref(),
        rgb_path.as_os_str(),
        "--depth".as_ref(),
        depth_path.as_os_str(),
        "--overlay".as_ref(),
        overlay.as_os_str(),
    ]));
    assert_eq!(report["input"]["image"]["depth_near"], 0.3);
    assert_eq!(rows(&report["motion"]["camera"]).len(), read_motion::DEFAULT_HORIZON);
    assert!(overlay.is_file());

    let small = f.root.join("small.png");
    image::RgbImage::new(8, 8).save(&small).unwrap();
    exits(
        &[
            "infer".as_ref(),
            "--model".as_ref(),
            f.model.as_os_str(),
            "--image".as_ref(),
            small.as_os_str(),
            "--depth".as_ref(),
            depth_path.as_os_str(),
        ],
        1,
        "the image is 8x8 (width x height) but the model takes 16x16",
    );
    exits(
        &[
            "infer".as_ref(),
            "--model".as_ref(),
            f.model.as_os_str(),
            "--image".as_ref(),
            rgb_path.as_os_str(),
            "--depth".as_ref(),
            rgb_path.as_os_str(),
        ],
        1,
        "must be a single-channel 16-bit PNG",
    );
}

/// `read-cli eval` of the fixture's model on its test split with `extra` flags: the
/// printed summary and the `--json` report (written to `name` in the fixture's root).
fn eval_fixture(f: &Fixture, name: &str, extra: &[&str]) -> (String, serde_json::Value) {
    let path = f.root.join(name);
    let mut args: Vec<&std::ffi::OsStr> = vec![
        "eval".as_ref(),
        "--model".as_ref(),
        f.model.as_os_str(),
        "--data".as_ref(),
        f.test.as_os_str(),
        "--json".as_ref(),
        path.as_os_str(),
        "--quiet".as_ref(),
    ];
    args.extend(extra.iter().map(std::ffi::OsStr::new));
    let out = ok(&args);
    (out, json(&std::fs::read_to_string(&path).unwrap()))
}

#[test]
fn eval_executes_every_plan_and_writes_the_report() {
    let f = fixture();
    let (out, report) = eval_fixture(f, "report.json", &[]);
    assert!(out.contains("95% Wilson interval"), "{out}");
    assert_eq!(report["task"], "reach_target");
    assert_eq!(report["episodes"], 2);
    let successes = report["successes"].as_u64().unwrap();
    let results = report["results"].as_array().unwrap();
    assert_eq!(results.len(), 2);
    assert_eq!(results.iter().filter(|r| r["success"] == true).count() as u64, successes);
    let failures: u64 =
        report["failures"].as_object().unwrap().values().map(|v| v.as_u64().unwrap()).sum();
    assert_eq!(successes + failures, 2);
    let rate = report["success_rate"].as_f64().unwrap();
    let [lo, hi] = [0, 1].map(|i| report["wilson95"][i].as_f64().unwrap());
    assert!(lo <= rate && rate <= hi && lo < hi, "{lo} {rate} {hi}");
    // The seeds are the test dataset's.
    let test = Dataset::open(&f.test).unwrap();
    for (r, record) in results.iter().zip(&test.manifest().episodes) {
        assert_eq!(r["seed"].as_u64().unwrap(), record.seed);
        assert!(r["plan_ms"].as_f64().unwrap() > 0.0);
    }
    assert_eq!(report["batch_size"], 1);
    assert_eq!(report["start_time"], 1.0, "the paper's Alg. 1 starts at 1");
    assert_eq!(report["decoded_start"], false, "and from the retrieved motion itself");

    // Begun part-way, or from the VAE's decoding: recorded, the same retrievals, other
    // plans.
    for (extra, said, field, value) in [
        (&["--start-time", "0.4"][..], "start time 0.4", "start_time", serde_json::json!(0.4)),
        (&["--decoded-start"][..], "decoded start", "decoded_start", serde_json::json!(true)),
    ] {
        let (out, other) = eval_fixture(f, "report-start.json", extra);
        assert!(out.contains(said), "{out}");
        assert_eq!(other[field], value);
        let other_results = other["results"].as_array().unwrap();
        for (a, b) in results.iter().zip(other_results) {
            assert_eq!(a["retrieved_index"], b["retrieved_index"]);
        }
        assert!(
            results
                .iter()
                .zip(other_results)
                .any(|(a, b)| a["plan_distance"] != b["plan_distance"]),
            "{extra:?} changes the plans"
        );
    }
    for bad in ["0", "1.5", "nan", "soon"] {
        let args = ["eval", "--model", "m", "--data", "d", "--start-time", bad];
        exits(&args, 2, "--start-time");
    }

    // Planned as one batch: the same episodes in order, the plans equal up to the last
    // bits of a batched call.
    let (_, batched) = eval_fixture(f, "report-batched.json", &["--batch-size", "2"]);
    assert_eq!(batched["batch_size"], 2);
    for (a, b) in results.iter().zip(batched["results"].as_array().unwrap()) {
        assert_eq!(a["seed"], b["seed"]);
        assert_eq!(a["retrieved_index"], b["retrieved_index"]);
        let (x, y) = (a["plan_distance"].as_f64().unwrap(), b["plan_distance"].as_f64().unwrap());
        assert!((x - y).abs() < 1e-3, "plan distance {x} one at a time, {y} batched");
    }
}

fn episode_motion(dataset: &Dataset, index: usize) -> read_motion::Motion {
    let view = dataset.episode(index).unwrap();
    let flat: Vec<f32> = view.motion.iter().copied().collect();
    read_motion::Motion::from_flat(&flat, view.motion.nrows()).unwrap()
}

#[test]
fn eval_from_the_truths_neighbours_starts_at_the_motion_space_ranks() {
    let f = fixture();
    let (train, test) = (Dataset::open(&f.train).unwrap(), Dataset::open(&f.test).unwrap());
    // Database motions sorted by motion distance to each test episode's expert motion.
    let ranked: Vec<Vec<usize>> = (0..test.len())
        .map(|t| {
            let truth = episode_motion(&test, t);
            let mut order: Vec<(f64, usize)> = (0..train.len())
                .map(|i| {
                    let d = read_motion::distance::motion_distance(
                        &truth,
                        &episode_motion(&train, i),
                        train.camera(),
                    )
                    .unwrap();
                    (d, i)
                })
                .collect();
            order.sort_by(|a, b| a.0.total_cmp(&b.0));
            order.into_iter().map(|(_, i)| i).collect()
        })
        .collect();
    for rank in [1usize, 2] {
        let report_path = f.root.join(format!("truth-{rank}.json"));
        ok(&[
            "eval".as_ref(),
            "--model".as_ref(),
            f.model.as_os_str(),
            "--data".as_ref(),
            f.test.as_os_str(),
            "--truth-neighbour".as_ref(),
            rank.to_string().as_ref(),
            "--steps".as_ref(),
            "0".as_ref(),
            "--json".as_ref(),
            report_path.as_os_str(),
            "--quiet".as_ref(),
        ]);
        let report = json(&std::fs::read_to_string(&report_path).unwrap());
        assert_eq!(report["retrieval"], format!("truth-neighbour-{rank}"));
        assert_eq!(report["inference_steps"], 0);
        for (t, r) in report["results"].as_array().unwrap().iter().enumerate() {
            assert_eq!(r["retrieved_index"].as_u64().unwrap() as usize, ranked[t][rank - 1]);
        }
    }
    exits(
        &[
            "eval".as_ref(),
            "--model".as_ref(),
            f.model.as_os_str(),
            "--data".as_ref(),
            f.test.as_os_str(),
            "--truth-neighbour".as_ref(),
            "0".as_ref(),
        ],
        1,
        "counts from 1",
    );
    // READ's loop is fixed by the method: a solver is refused, not silently ignored.
    exits(
        &[
            "eval".as_ref(),
            "--model".as_ref(),
            f.model.as_os_str(),
            "--data".as_ref(),
            f.test.as_os_str(),
            "--solver".as_ref(),
            "cold-diffusion".as_ref(),
        ],
        1,
        "only read-o does",
    );
}

#[test]
fn eval_of_a_reference_planner_answers_from_the_training_set() {
    let f = fixture();
    let (train, test) = (Dataset::open(&f.train).unwrap(), Dataset::open(&f.test).unwrap());
    // The nearest training image to each test image by L2 over the network input.
    let pixel_nearest: Vec<usize> = (0..test.len())
        .map(|t| {
            let query = test.episode(t).unwrap().network_image();
            let distance = |i: usize| -> f64 {
                let image = train.episode(i).unwrap().network_image();
                image.iter().zip(&query).map(|(a, b)| f64::from(a - b).powi(2)).sum()
            };
            (0..train.len()).min_by(|&a, &b| distance(a).total_cmp(&distance(b))).unwrap()
        })
        .collect();
    let eval = |kind: &str, source: [&std::ffi::OsStr; 2], name: &str| {
        let report_path = f.root.join(name);
        let mut args: Vec<&std::ffi::OsStr> = vec!["eval".as_ref(), "--reference".as_ref()];
        args.extend([kind.as_ref(), source[0], source[1], "--data".as_ref(), f.test.as_os_str()]);
        args.extend(["--json".as_ref(), report_path.as_os_str(), "--quiet".as_ref()]);
        let out = ok(&args);
        assert!(out.contains(&format!("reference-{kind}")), "{out}");
        json(&std::fs::read_to_string(&report_path).unwrap())
    };
    for kind in ["mean", "random", "pixel"] {
        let direct = eval(kind, ["--database".as_ref(), f.train.as_os_str()], "ref-direct.json");
        for report in [&direct] {
            assert_eq!(report["method"], format!("reference-{kind}"));
            assert_eq!(report["retrieval"], kind);
            assert_eq!(report["inference_steps"], 0);
            assert!(report["solver"].is_null());
            assert_eq!(report["database"].as_str().unwrap(), f.train.to_str().unwrap());
            let results = report["results"].as_array().unwrap();
            assert_eq!(results.len(), test.len());
            for (t, r) in results.iter().enumerate() {
                // Nothing is refined: the plan is the chosen motion.
                assert_eq!(r["plan_distance"], r["retrieved_distance"]);
                if kind == "pixel" {
                    assert_eq!(r["retrieved_index"].as_u64().unwrap() as usize, pixel_nearest[t]);
                }
            }
        }
        assert!(direct["model"].is_null());
        assert_eq!(
            direct["reference_seed"],
            if kind == "random" { 0.into() } else { serde_json::Value::Null }
        );
    }
    exits(
        &[
            "eval".as_ref(),
            "--database".as_ref(),
            f.train.as_os_str(),
            "--data".as_ref(),
            f.test.as_os_str(),
        ],
        2,
        "--reference",
    );
    exits(
        &[
            "eval".as_ref(),
            "--reference".as_ref(),
            "pixel".as_ref(),
            "--model".as_ref(),
            f.model.as_os_str(),
            "--steps".as_ref(),
            "3".as_ref(),
            "--data".as_ref(),
            f.test.as_os_str(),
        ],
        2,
        "cannot be used with",
    );
    let missing = f.root.join("no-such-data");
    exits(
        &[
            "eval".as_ref(),
            "--reference".as_ref(),
            "mean".as_ref(),
            "--database".as_ref(),
            missing.as_os_str(),
            "--data".as_ref(),
            f.test.as_os_str(),
        ],
        1,
        "cannot open the training dataset",
    );
}

#[test]
fn eval_refuses_a_dataset_whose_scenes_do_not_match_their_seeds() {
    let f = fixture();
    // The training episodes relabelled with other seeds: same task, wrong scenes.
    let dir = f.root.join("relabelled");
    let train = Dataset::open(&f.train).unwrap();
    let mut writer = DatasetWriter::create(&dir, train.header(), WriterOptions::default()).unwrap();
    for view in train.episodes() {
        let mut episode = view.to_episode();
        episode.seed += 500;
        writer.push(&episode).unwrap();
    }
    writer.finish().unwrap();
    exits(
        &[
            "eval".as_ref(),
            "--model".as_ref(),
            f.model.as_os_str(),
            "--data".as_ref(),
            dir.as_os_str(),
            "--quiet".as_ref(),
        ],
        1,
        "does not look like the stored image",
    );
}

#[test]
fn bad_inputs_exit_non_zero_with_a_clear_message() {
    let f = fixture();
    let missing = f.root.join("no-such-model");
    exits(
        &[
            "infer".as_ref(),
            "--model".as_ref(),
            missing.as_os_str(),
            "--dataset".as_ref(),
            f.test.as_os_str(),
        ],
        1,
        "does not exist",
    );
    exits(
        &[
            "eval".as_ref(),
            "--model".as_ref(),
            missing.as_os_str(),
            "--data".as_ref(),
            f.test.as_os_str(),
        ],
        1,
        "does not exist",
    );
    exits(
        &[
            "train".as_ref(),
            "--method".as_ref(),
            "read-x".as_ref(),
            "--data".as_ref(),
            f.train.as_os_str(),
            "--out".as_ref(),
            missing.as_os_str(),
        ],
        2,
        "invalid value 'read-x'",
    );
    exits(
        &[
            "infer".as_ref(),
            "--model".as_ref(),
            f.model.as_os_str(),
            "--dataset".as_ref(),
            f.test.as_os_str(),
            "--episode".as_ref(),
            "7".as_ref(),
        ],
        1,
        "--episode 7 does not exist",
    );
    exits(
        &[
            "train".as_ref(),
            "--method".as_ref(),
            "read-o".as_ref(),
            "--data".as_ref(),
            f.train.as_os_str(),
            "--preset".as_ref(),
            "tiny".as_ref(),
            "--out".as_ref(),
            missing.as_os_str(),
            "--resume".as_ref(),
        ],
        1,
        "there is no checkpoint",
    );
    exits(
        &[
            "train".as_ref(),
            "--method".as_ref(),
            "read".as_ref(),
            "--data".as_ref(),
            f.train.as_os_str(),
            "--preset".as_ref(),
            "tiny".as_ref(),
            "--out".as_ref(),
            missing.as_os_str(),
            "--lambda=-1".as_ref(),
        ],
        1,
        "lambda",
    );
    assert!(!missing.exists());
}

#[test]
fn infer_with_no_arguments_plans_with_the_embedded_default_model() {
    let out = read_cli(&["infer"]);
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("embedded default model"), "{stderr}");
    let report = json(&text(&out.stdout));
    assert_eq!(report["model"], "(embedded default model)");
    assert_eq!(report["method"], "read");
    assert_eq!(rows(&report["motion"]["camera"]).len(), read_motion::DEFAULT_HORIZON);
    // Half an invocation is an error, not the default.
    exits(&["infer", "--image", "x.png", "--depth", "y.png"], 1, "--model is needed");
    let f = fixture();
    exits(&["infer".as_ref(), "--model".as_ref(), f.model.as_os_str()], 1, "give an observation");
}

#[test]
fn infer_seed_draws_another_plan_and_the_same_seed_the_same_one() {
    let f = fixture();
    let plan = |seed: Option<&str>| -> Vec<Vec<f64>> {
        let mut args: Vec<&std::ffi::OsStr> = vec![
            "infer".as_ref(),
            "--model".as_ref(),
            f.model.as_os_str(),
            "--data".as_ref(),
            f.test.as_os_str(),
            "--episode".as_ref(),
            "0".as_ref(),
        ];
        if let Some(seed) = seed {
            args.push("--seed".as_ref());
            args.push(seed.as_ref());
        }
        rows(&json(&ok(&args))["motion"]["camera"])
    };
    // The model's seed is 0: no flag and --seed 0 are the same draw.
    assert_eq!(plan(None), plan(Some("0")));
    assert_eq!(plan(Some("7")), plan(Some("7")));
    assert_ne!(plan(Some("7")), plan(Some("0")), "the noise seed did not reach the plan");
}

#[test]
fn samples_are_the_plans_of_consecutive_seeds_in_infer_and_plan() {
    let f = fixture();
    let infer = |extra: &[&str]| -> serde_json::Value {
        let mut args: Vec<&std::ffi::OsStr> = vec![
            "infer".as_ref(),
            "--model".as_ref(),
            f.model.as_os_str(),
            "--data".as_ref(),
            f.test.as_os_str(),
        ];
        args.extend(extra.iter().map(std::ffi::OsStr::new));
        json(&ok(&args))
    };
    let close = |a: &[Vec<f64>], b: &[Vec<f64>]| {
        a.len() == b.len()
            && a.iter().flatten().zip(b.iter().flatten()).all(|(x, y)| (x - y).abs() < 1e-4)
    };
    let drawn = infer(&["--samples", "3", "--seed", "7"]);
    let samples = drawn["samples"].as_array().expect("--samples 3 lists the draws");
    assert_eq!(samples.len(), 3);
    assert_eq!(rows(&samples[0]["camera"]), rows(&drawn["motion"]["camera"]), "motion is draw 0");
    for (k, sample) in samples.iter().enumerate() {
        assert_eq!(sample["sample"], k);
        assert_eq!(sample["seed"], 7 + k as u64);
        let single = infer(&["--seed", &(7 + k).to_string()]);
        assert!(
            close(&rows(&sample["camera"]), &rows(&single["motion"]["camera"])),
            "draw {k} is not the plan of seed {}",
            7 + k
        );
    }
    assert_ne!(rows(&samples[0]["camera"]), rows(&samples[1]["camera"]), "draws differ");
    assert!(infer(&[]).get("samples").is_none(), "one plan has no samples list");
    exits(
        &[
            "infer".as_ref(),
            "--model".as_ref(),
            f.model.as_os_str(),
            "--samples".as_ref(),
            "0".as_ref(),
        ],
        2,
        "outside 1..=1000",
    );

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("plans.jsonl");
    ok(&[
        "plan".as_ref(),
        "--model".as_ref(),
        f.model.as_os_str(),
        "--data".as_ref(),
        f.test.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--limit".as_ref(),
        "2".as_ref(),
        "--samples".as_ref(),
        "2".as_ref(),
        "--seed".as_ref(),
        "7".as_ref(),
    ]);
    let lines: Vec<serde_json::Value> =
        std::fs::read_to_string(&out).unwrap().lines().map(json).collect();
    let order: Vec<(u64, u64, u64)> = lines
        .iter()
        .map(|l| {
            (
                l["episode"].as_u64().unwrap(),
                l["sample"].as_u64().unwrap(),
                l["noise_seed"].as_u64().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        order,
        [(0, 0, 7), (0, 1, 8), (1, 0, 7), (1, 1, 8)],
        "episode by episode, draw by draw"
    );
    assert!(
        close(&rows(&lines[1]["motion"]["camera"]), &rows(&samples[1]["camera"])),
        "plan's draw 1 of episode 0 is infer's"
    );
}

#[test]
fn diagnose_reports_the_retrieval_the_vae_and_the_reverse_network_by_t() {
    let f = fixture();
    let json_path = f.root.join("diagnosis.json");
    let out = ok(&[
        "diagnose".as_ref(),
        "--model".as_ref(),
        f.model.as_os_str(),
        "--data".as_ref(),
        f.test.as_os_str(),
        "--times".as_ref(),
        "0.5,1".as_ref(),
        "--json".as_ref(),
        json_path.as_os_str(),
    ]);
    for needle in [
        "read model, 2 episodes",
        "retrieved (N = 0)",
        "VAE Dec(Enc(M0))",
        "t = 0.50 prediction",
        "KL weight 0.01",
    ] {
        assert!(out.contains(needle), "{needle} missing: {out}");
    }
    let report = json(&std::fs::read_to_string(&json_path).unwrap());
    assert_eq!(report["episodes"], 2);
    assert_eq!(report["denoiser"].as_array().unwrap().len(), 2);
    assert_eq!(report["denoiser"][1]["t"], 1.0);
    assert!(report["vae"]["reconstruction"]["distance"].as_f64().unwrap() > 0.0);
    exits(
        &[
            "diagnose".as_ref(),
            "--model".as_ref(),
            f.model.as_os_str(),
            "--data".as_ref(),
            f.test.as_os_str(),
            "--times".as_ref(),
            "0".as_ref(),
        ],
        1,
        "not in (0, 1]",
    );
}
