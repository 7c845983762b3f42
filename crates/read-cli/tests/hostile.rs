//! `read-cli` as a hostile user drives it: outputs that are not models, inputs inside the
//! output, concurrent runs, corrupt bytes, absurd numbers, special files and failing
//! streams. Each case is a defect found by hand once; each must fail with exit 1 and a
//! message naming the problem, without a panic and without touching what it must not.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use read_dataset::DepthRange;

mod common;
use common::*;

/// Runs `read-cli`, expecting exit 1 and `needle` in stderr, and returns stderr.
fn fails<S: AsRef<std::ffi::OsStr>>(args: &[S], needle: &str) -> String {
    exits(args, 1, needle)
}

/// A dataset of `count` episodes of `task` seen by read-sim's 64 x 64 front camera (the
/// default model's), in shards of 2.
fn write_dataset(dir: &Path, task: &str, count: u64) {
    write_dataset_from(dir, task, count, read_sim::front_camera(64).unwrap());
}

/// [`write_dataset`] with another camera.
fn write_dataset_from(dir: &Path, task: &str, count: u64, camera: read_motion::Camera) {
    common::write_dataset(dir, task, count, camera, DepthRange { near: 0.3, far: 3.0 });
}

/// A copy of the default model in `dir/name`.
fn copy_model(dir: &Path, name: &str) -> PathBuf {
    let to = dir.join(name);
    std::fs::create_dir(&to).unwrap();
    for entry in std::fs::read_dir(fixtures().join("default-model")).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), to.join(entry.file_name())).unwrap();
    }
    to
}

/// `train` flags that would train a tiny model on `data` into `out` in a few steps.
fn train_args(data: &Path, out: &Path) -> Vec<std::ffi::OsString> {
    let mut args: Vec<std::ffi::OsString> =
        ["train", "--method", "read-o", "--preset", "tiny"].iter().map(Into::into).collect();
    args.extend(["--data".into(), data.as_os_str().to_owned()]);
    args.extend(["--out".into(), out.as_os_str().to_owned()]);
    args.extend(["--steps", "1", "--batch-size", "2", "--quiet"].iter().map(Into::into));
    args
}

/// `infer` on the default observation with the model at `model`.
fn infer_args(model: &Path) -> Vec<std::ffi::OsString> {
    let obs = fixtures().join("default-observation");
    vec![
        "infer".into(),
        "--model".into(),
        model.as_os_str().to_owned(),
        "--image".into(),
        obs.join("rgb.png").into_os_string(),
        "--depth".into(),
        obs.join("depth.png").into_os_string(),
    ]
}

fn flip_byte(path: &Path, from_end: usize) {
    let mut bytes = std::fs::read(path).unwrap();
    let i = bytes.len() - from_end;
    bytes[i] ^= 0x10;
    std::fs::write(path, bytes).unwrap();
}

// ---- Data loss -------------------------------------------------------------------------

#[test]
fn train_does_not_replace_a_directory_that_is_not_a_model() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("u");
    std::fs::create_dir(&out).unwrap();
    std::fs::write(out.join("precious.txt"), b"precious").unwrap();
    fails(&train_args(&dir.path().join("data"), &out), "refusing to replace");
    assert_eq!(std::fs::read(out.join("precious.txt")).unwrap(), b"precious");

    // A model directory with a stranger inside is not replaced either.
    let model = copy_model(dir.path(), "m");
    std::fs::write(model.join("notes.txt"), b"mine").unwrap();
    fails(
        &train_args(&dir.path().join("data"), &model),
        "`notes.txt`, which is not part of a model",
    );
    assert!(model.join("notes.txt").is_file());

    // A plain file is not a model directory.
    let file = dir.path().join("f");
    std::fs::write(&file, b"x").unwrap();
    fails(&train_args(&dir.path().join("data"), &file), "not a directory");
    assert_eq!(std::fs::read(&file).unwrap(), b"x");
}

#[test]
fn train_never_writes_over_its_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_dataset(&data, "reach_target", 2);
    fails(&train_args(&data, &data), "would replace --data");
    fails(&train_args(&data, dir.path()), "would replace --data");
    assert!(data.join("manifest.json").is_file(), "the dataset is intact");
    // Through another spelling of the same path.
    fails(&train_args(&data, &dir.path().join("x/../data")), "would replace --data");
    // The checkpoint inside --out would be deleted by the save.
    let out = dir.path().join("m");
    let mut args = train_args(&data, &out);
    args.extend(["--checkpoint".into(), out.join("ckpt.safetensors").into_os_string()]);
    fails(&args, "would replace the checkpoint");
    // Nor the validation split or the model whose VAE is reused.
    for flag in ["--validation", "--vae-from"] {
        let mut args = train_args(&data, &out);
        args.extend([flag.into(), out.join("inside").into_os_string()]);
        fails(&args, &format!("would replace {flag}"));
    }
}

#[test]
fn train_refuses_dot_and_non_utf8_outputs_before_training() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    for out in [".", "..", "/"] {
        fails(&train_args(&data, Path::new(out)), "give the model directory a name");
    }
    #[cfg(unix)]
    {
        use std::os::unix::ffi::OsStrExt;
        let bad = dir.path().join(std::ffi::OsStr::from_bytes(b"m\xff"));
        fails(&train_args(&data, &bad), "not valid UTF-8");
    }
}

#[test]
fn a_second_training_on_the_same_output_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_dataset(&data, "reach_target", 2);
    let out = dir.path().join("m");
    // Another process's lock: this test process holds it, as a running training would.
    let lock = read_fs::Lock::acquire(&dir.path().join(".m.lock"), "test").unwrap();
    let message = fails(&train_args(&data, &out), "another training writes the same --out");
    assert!(message.contains(&format!("locked by process {}", std::process::id())), "{message}");
    assert!(!out.exists());
    drop(lock);
}

#[test]
fn a_new_run_does_not_overwrite_an_interrupted_runs_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_dataset(&data, "reach_target", 2);
    let out = dir.path().join("m");
    let checkpoint = dir.path().join(".m.checkpoint.safetensors");
    std::fs::write(&checkpoint, b"an interrupted run").unwrap();
    let message = fails(&train_args(&data, &out), "holds the checkpoint of an interrupted run");
    assert!(message.contains("--resume") && message.contains("--discard-checkpoint"), "{message}");
    assert_eq!(std::fs::read(&checkpoint).unwrap(), b"an interrupted run");
}

// ---- Silent wrong results --------------------------------------------------------------

#[test]
fn a_flipped_byte_in_the_weights_is_an_error_not_another_plan() {
    let dir = tempfile::tempdir().unwrap();
    let model = copy_model(dir.path(), "m");
    let out = read_cli(&infer_args(&model));
    assert!(out.status.success(), "{}", text(&out.stderr));
    flip_byte(&model.join("reverse.safetensors"), 100);
    fails(&infer_args(&model), "reverse.safetensors: CRC-32 is");
}

#[test]
fn a_shard_whose_bytes_changed_is_not_used() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_dataset(&data, "reach_target", 2);
    flip_byte(&data.join("shard-00000.safetensors"), 10);
    let png = dir.path().join("v.png");
    let args =
        ["viz".as_ref(), "--data".as_ref(), data.as_os_str(), "--out".as_ref(), png.as_os_str()];
    fails(&args, "the shard's bytes changed");
    let mut infer = infer_args(&fixtures().join("default-model"));
    infer.truncate(3);
    infer.extend(["--dataset".into(), data.clone().into_os_string()]);
    fails(&infer, "the shard's bytes changed");
}

#[test]
fn a_config_naming_another_method_than_its_weights_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let model = copy_model(dir.path(), "m");
    let config = model.join("config.json");
    let text = std::fs::read_to_string(&config).unwrap();
    std::fs::write(&config, text.replace("\"method\": \"read\"", "\"method\": \"read-o\""))
        .unwrap();
    fails(&infer_args(&model), "vae.safetensors, the weights of another method");
}

#[test]
fn data_of_another_task_and_depth_in_metres_are_warned_about() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("pb");
    write_dataset(&data, "push_button", 1);
    let mut args = infer_args(&fixtures().join("default-model"));
    args.truncate(3);
    args.extend(["--dataset".into(), data.into_os_string()]);
    let out = read_cli(&args);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stderr = text(&out.stderr);
    assert!(
        stderr.contains("task `push_button`, but the model was trained on `reach_target`"),
        "{stderr}"
    );

    // A depth PNG holding metres (0-3) instead of millimetres.
    let depth = dir.path().join("depth-m.png");
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(64, 64, |x, _| {
        image::Luma([1 + (x % 2) as u16])
    })
    .save(&depth)
    .unwrap();
    let mut args = infer_args(&fixtures().join("default-model"));
    args[6] = depth.into_os_string();
    let out = read_cli(&args);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stderr).contains("look like metres"), "{}", text(&out.stderr));

    // The model's task seen from a camera 10 cm to the side.
    let front = read_sim::front_camera(64).unwrap();
    let mut pose = front.world_from_camera;
    pose.translation.vector.y += 0.1;
    let moved = dir.path().join("moved");
    write_dataset_from(
        &moved,
        "reach_target",
        1,
        read_motion::Camera::new(front.intrinsics, pose).unwrap(),
    );
    let mut args = infer_args(&fixtures().join("default-model"));
    args.truncate(3);
    args.extend(["--dataset".into(), moved.into_os_string()]);
    let out = read_cli(&args);
    let stderr = text(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("was taken with another camera"), "{stderr}");
    assert!(!stderr.contains("task `"), "the task is the model's: {stderr}");
}

#[test]
fn duplicate_keys_and_links_out_of_the_dataset_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_dataset(&data, "reach_target", 2);
    let manifest = data.join("manifest.json");
    let original = std::fs::read_to_string(&manifest).unwrap();
    let doubled = original.replacen(
        "\"task\": \"reach_target\",",
        "\"task\": \"x\",\n  \"task\": \"reach_target\",",
        1,
    );
    assert_ne!(doubled, original);
    std::fs::write(&manifest, doubled).unwrap();
    fails(
        &["dataset".as_ref(), "inspect".as_ref(), data.as_os_str()],
        "key \"task\" appears twice",
    );
    std::fs::write(&manifest, &original).unwrap();

    #[cfg(unix)]
    {
        let outside = dir.path().join("outside.safetensors");
        std::fs::rename(data.join("shard-00000.safetensors"), &outside).unwrap();
        std::os::unix::fs::symlink(&outside, data.join("shard-00000.safetensors")).unwrap();
        fails(
            &["dataset".as_ref(), "inspect".as_ref(), data.as_os_str()],
            "outside the dataset directory",
        );
    }
}

// ---- Crashes, hangs and unbounded sizes -------------------------------------------------

#[cfg(target_os = "linux")]
#[test]
fn a_full_stdout_is_an_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_dataset(&data, "reach_target", 1);
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_read-cli"))
        .args(["dataset".as_ref(), "validate".as_ref(), data.as_os_str()])
        .stdout(Stdio::from(full))
        .output()
        .unwrap();
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("cannot write to stdout"), "{stderr}");
}

#[test]
fn shard_counts_near_the_integer_limit_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_dataset(&data, "reach_target", 3);
    let manifest = data.join("manifest.json");
    let mut value: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&manifest).unwrap()).unwrap();
    value["shards"][1]["episodes"] = serde_json::json!(u64::MAX - 1);
    std::fs::write(&manifest, serde_json::to_vec(&value).unwrap()).unwrap();
    fails(&["dataset".as_ref(), "inspect".as_ref(), data.as_os_str()], "the total overflows");
}

#[test]
fn absurd_sizes_are_refused_with_their_limit() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let mut args = train_args(&data, &dir.path().join("m"));
    let at = args.iter().position(|a| a == "--batch-size").unwrap();
    args[at + 1] = "100000".into();
    exits(&args, 2, "outside 1..=1024");

    let mut args = infer_args(&fixtures().join("default-model"));
    args.extend(["--steps".into(), "1000000000".into()]);
    exits(&args, 2, "outside 0..=10000");
    // N stored at training, and N in a model's config.json.
    let mut args = train_args(&data, &dir.path().join("m"));
    args.extend(["-n".into(), "100000000".into()]);
    exits(&args, 2, "outside 0..=10000");

    let model = copy_model(dir.path(), "m");
    let config = model.join("config.json");
    let mut value: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&config).unwrap()).unwrap();
    value["networks"]["reverse"]["transformer"]["ff_dim"] = serde_json::json!(1_000_000_000u64);
    std::fs::write(&config, serde_json::to_vec(&value).unwrap()).unwrap();
    fails(&infer_args(&model), "above the limit");

    let mut value: serde_json::Value = serde_json::from_slice(
        &std::fs::read(fixtures().join("default-model/config.json")).unwrap(),
    )
    .unwrap();
    value["networks"]["vae"]["layers"] = serde_json::json!(1_000_000u64);
    std::fs::write(&config, serde_json::to_vec(&value).unwrap()).unwrap();
    fails(&infer_args(&model), "above the limit");

    let mut value: serde_json::Value = serde_json::from_slice(
        &std::fs::read(fixtures().join("default-model/config.json")).unwrap(),
    )
    .unwrap();
    value["planner"]["inference_steps"] = serde_json::json!(100_000_000u64);
    std::fs::write(&config, serde_json::to_vec(&value).unwrap()).unwrap();
    fails(&infer_args(&model), "above the limit of 10000 network calls per plan");
}

#[test]
fn special_and_oversized_files_are_not_read() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_dataset(&data, "reach_target", 2);
    let inspect = |d: &Path| vec!["dataset".into(), "inspect".into(), d.as_os_str().to_owned()];
    let manifest = data.join("manifest.json");
    let original = std::fs::read(&manifest).unwrap();

    // A manifest above the size limit (sparse: no disk is used).
    let big = std::fs::File::create(&manifest).unwrap();
    big.set_len(read_dataset::MAX_MANIFEST_BYTES + 1).unwrap();
    drop(big);
    fails::<std::ffi::OsString>(&inspect(&data), "more than the limit of");

    #[cfg(unix)]
    {
        std::fs::remove_file(&manifest).unwrap();
        std::os::unix::fs::symlink("/dev/zero", &manifest).unwrap();
        fails::<std::ffi::OsString>(&inspect(&data), "a device, not a regular file");
        std::fs::remove_file(&manifest).unwrap();
        std::fs::write(&manifest, &original).unwrap();
    }
    #[cfg(target_os = "linux")]
    {
        let shard = data.join("shard-00000.safetensors");
        std::fs::remove_file(&shard).unwrap();
        let made = Command::new("mkfifo").arg(&shard).status().unwrap();
        assert!(made.success());
        // Before the fix this hung forever on open.
        fails::<std::ffi::OsString>(&inspect(&data), "a FIFO, not a regular file");
    }
}

#[cfg(target_os = "linux")]
#[test]
fn outputs_replace_only_regular_files() {
    let dir = tempfile::tempdir().unwrap();
    // A FIFO stands for a device node such as /dev/full, which a rename would replace.
    let fifo = dir.path().join("overlay.png");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    let mut args = infer_args(&fixtures().join("default-model"));
    args.extend(["--overlay".into(), fifo.clone().into_os_string()]);
    fails(&args, "not replaced");
    use std::os::unix::fs::FileTypeExt;
    assert!(
        std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo(),
        "the FIFO is still there"
    );
}

#[test]
fn temporaries_of_dead_processes_are_removed_at_the_next_start() {
    let dir = tempfile::tempdir().unwrap();
    // A process id above Linux's maximum (4194304) never runs.
    let stale = dir.path().join(".read-cli-default-model.tmp-4194305-0");
    std::fs::create_dir(&stale).unwrap();
    std::fs::write(stale.join("vae.safetensors"), vec![0u8; 1000]).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_read-cli"))
        .arg("infer")
        .env("TMPDIR", dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out.stderr));
    if cfg!(target_os = "linux") {
        assert!(!stale.exists(), "the dead run's unpacked model is removed");
    }
    let left: Vec<_> =
        std::fs::read_dir(dir.path()).unwrap().flatten().map(|e| e.file_name()).collect();
    assert!(left.is_empty() || !cfg!(target_os = "linux"), "{left:?}");

    // A checkpoint temporary of a dead training beside --out.
    let data = dir.path().join("data");
    let stale = dir.path().join(".m.checkpoint.safetensors.tmp-4194305-3");
    std::fs::write(&stale, vec![0u8; 1000]).unwrap();
    // Fails later (no dataset), but only after the clean-up.
    fails(&train_args(&data, &dir.path().join("m")), "cannot open dataset");
    if cfg!(target_os = "linux") {
        assert!(!stale.exists());
    }
}

// ---- Messages --------------------------------------------------------------------------

#[test]
fn messages_name_the_real_problem_once() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("model.json");
    std::fs::write(&file, b"{}").unwrap();
    let mut args = infer_args(&file);
    fails(&args, "is a file: give the model directory");
    args[2] = dir.path().join("absent").into_os_string();
    fails(&args, "does not exist");

    let missing = dir.path().join("nothing-here");
    let stderr =
        fails(&["dataset".as_ref(), "inspect".as_ref(), missing.as_os_str()], "no such directory");
    assert!(!stderr.contains("interrupted build"), "{stderr}");

    let mut args = infer_args(&fixtures().join("default-model"));
    args.extend(["--steps".into(), "-1".into()]);
    exits(&args, 2, "not a whole number");

    let data = dir.path().join("data");
    let mut args = train_args(&data, &dir.path().join("m"));
    let at = args.iter().position(|a| a == "--steps").unwrap();
    args[at + 1] = "0".into();
    fails(&args, "nothing would be trained");

    // An OS error's cause appears once, not once per layer of context (and the positional
    // spelling of the dataset, before --data, still works).
    write_dataset(&data, "reach_target", 1);
    let png = dir.path().join("no-such-dir").join("v.png");
    let stderr = fails(
        &["viz".as_ref(), data.as_os_str(), "--out".as_ref(), png.as_os_str()],
        "(os error 2)",
    );
    assert_eq!(stderr.matches("(os error 2)").count(), 1, "{stderr}");
}

#[test]
fn a_mirrored_camera_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    write_dataset(&data, "reach_target", 1);
    let manifest = data.join("manifest.json");
    let mut value: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&manifest).unwrap()).unwrap();
    // Negate the first column of the rotation: orthonormal, determinant -1.
    for row in 0..3 {
        let x = value["camera"]["world_from_camera"][row][0].as_f64().unwrap();
        value["camera"]["world_from_camera"][row][0] = serde_json::json!(-x);
    }
    std::fs::write(&manifest, serde_json::to_vec(&value).unwrap()).unwrap();
    fails(&["dataset".as_ref(), "inspect".as_ref(), data.as_os_str()], "determinant -1.000");
}

#[test]
fn train_help_states_what_out_replaces_and_the_limits() {
    let out = read_cli(&["train", "--help"]);
    let help = text(&out.stdout);
    for needle in [
        "previous model there is replaced",
        "1 to 1024",
        "0 to 10000",
        "1 to 1000",
        "--discard-checkpoint",
    ] {
        assert!(help.contains(needle), "`{needle}` missing from: {help}");
    }
}
