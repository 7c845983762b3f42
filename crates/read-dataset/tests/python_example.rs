//! The Python example of docs/dataset-format.md writes a dataset that this crate reads
//! and validates. The test needs python3 with numpy and safetensors. Without them it
//! installs both from PyPI into a virtual environment, but only when
//! `READ_PYTHON_EXAMPLE_INSTALL=1` says that it may use the network (`.ci/run` sets it);
//! otherwise it prints that the example DID NOT RUN and passes, so that `cargo test` works
//! offline with only the Rust toolchain. With the variable set, a failed install fails.

use std::path::{Path, PathBuf};
use std::process::Command;

use read_dataset::{Dataset, Split};

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn has_packages(python: &Path) -> bool {
    Command::new(python)
        .args(["-c", "import numpy, safetensors.numpy"])
        .output()
        .is_ok_and(|out| out.status.success())
}

fn run(command: &mut Command) -> Result<(), String> {
    let out = command.output().map_err(|e| format!("{command:?}: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{command:?} failed ({}):\n{}\n{}",
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ))
    }
}

/// The variable that allows the test to install numpy and safetensors from PyPI.
const INSTALL_VARIABLE: &str = "READ_PYTHON_EXAMPLE_INSTALL";

/// A python3 that imports numpy and safetensors: `READ_PYTHON`, or `python3`, or a
/// virtual environment (kept in Cargo's test scratch directory between runs), installed
/// only when [`INSTALL_VARIABLE`] is `1`; `None` when there is none and installing is not
/// allowed.
fn python_with_packages() -> Option<PathBuf> {
    let system = PathBuf::from(std::env::var_os("READ_PYTHON").unwrap_or_else(|| "python3".into()));
    if has_packages(&system) {
        return Some(system);
    }
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("python-example-venv");
    let python = venv.join(if cfg!(windows) { "Scripts/python.exe" } else { "bin/python" });
    if has_packages(&python) {
        return Some(python);
    }
    if std::env::var(INSTALL_VARIABLE).as_deref() != Ok("1") {
        return None;
    }
    eprintln!(
        "python_example: {} lacks numpy/safetensors; installing them into {}",
        system.display(),
        venv.display()
    );
    let installed = run(Command::new(&system).arg("-m").arg("venv").arg(&venv)).and_then(|()| {
        run(Command::new(&python).args(["-m", "pip", "install", "--quiet", "numpy", "safetensors"]))
    });
    if let Err(error) = installed {
        panic!(
            "THE PYTHON EXAMPLE COULD NOT RUN: no python3 with numpy and safetensors, and \
             installing them failed. Install python3 (with venv and pip) or set READ_PYTHON. \
             {error}"
        );
    }
    assert!(has_packages(&python), "the new virtual environment still lacks the packages");
    Some(python)
}

#[test]
fn the_documented_example_is_the_file_the_test_runs() {
    let root = repo_root();
    let example =
        std::fs::read_to_string(root.join("docs/examples/write_dataset_numpy.py")).unwrap();
    let doc = std::fs::read_to_string(root.join("docs/dataset-format.md")).unwrap();
    let block = format!("```python\n{example}```");
    assert!(
        doc.contains(&block),
        "docs/dataset-format.md must include docs/examples/write_dataset_numpy.py verbatim"
    );
}

#[test]
fn the_python_example_writes_a_valid_dataset() {
    let Some(python) = python_with_packages() else {
        // Said on stdout and stderr so that it shows with and without --nocapture.
        let message = format!(
            "THE PYTHON EXAMPLE DID NOT RUN: no python3 with numpy and safetensors (set \
             READ_PYTHON), and installing them from PyPI needs {INSTALL_VARIABLE}=1"
        );
        println!("{message}");
        eprintln!("{message}");
        return;
    };
    let out = tempfile::tempdir().unwrap();
    let dir = out.path().join("my-dataset");
    let script = repo_root().join("docs/examples/write_dataset_numpy.py");
    run(Command::new(&python).arg(&script).arg(&dir)).unwrap();

    let dataset = Dataset::open(&dir).unwrap();
    let problems = dataset.validate();
    assert!(problems.is_empty(), "{problems:#?}");
    let manifest = dataset.manifest();
    assert_eq!((manifest.count, manifest.horizon, manifest.shards.len()), (6, 101, 2));
    assert_eq!((manifest.task.as_str(), manifest.split), ("my_reach", Split::Train));
    assert_eq!((manifest.image.height, manifest.image.width), (48, 64));
    // The example's reaches start at (0.3, 0, 0.4), gripper open, and end at z = 0.05
    // closed; `validate` has checked that numpy's projection matches read-motion's.
    for episode in dataset.episodes() {
        assert_eq!(episode.record.seed, 100 + episode.index as u64);
        let world = episode.world_motion().unwrap();
        let (first, last) = (world.poses()[0], world.poses()[100]);
        assert!((first.position - nalgebra::Point3::new(0.3, 0.0, 0.4)).norm() < 1e-6);
        assert!((last.position.z - 0.05).abs() < 1e-6);
        assert_eq!((first.grip, last.grip), (1.0, 0.0));
    }
}
