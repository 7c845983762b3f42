//! Loading a model directory, optionally with another dataset as the retrieval database.

use std::path::Path;

use anyhow::{Context, bail};
use read_dataset::Dataset;
use read_planner::{DiffusionPlanner, Model, ModelDir, ModelInput, RetrievalDatabase, TrainingSet};
use serde::Deserialize;

/// The file where model directories written by earlier versions of `read-cli train` kept
/// the input normalisation (now in the manifest, `config.json`).
const LEGACY_TRAINING_DATA_FILE: &str = "training_data.json";

/// The part of a legacy `training_data.json` that is the input normalisation (the file
/// also holds the task, split, directory and episode count, which nothing reads).
#[derive(Deserialize)]
struct LegacyTrainingData {
    depth_range: read_dataset::DepthRange,
    camera: read_motion::Camera,
}

/// The model's input normalisation: from its manifest, or from the `training_data.json` of
/// a model directory written before the manifest recorded it; `None` when neither has it.
fn model_input(dir: &Path) -> anyhow::Result<Option<ModelInput>> {
    if let Some(input) = ModelDir::input(dir)? {
        return Ok(Some(input));
    }
    let path = dir.join(LEGACY_TRAINING_DATA_FILE);
    if !path.exists() {
        return Ok(None);
    }
    let text = std::fs::read(&path).with_context(|| format!("cannot read {}", path.display()))?;
    let legacy: LegacyTrainingData = serde_json::from_slice(&text)
        .with_context(|| format!("{} is not a valid training-data file", path.display()))?;
    Ok(Some(ModelInput { depth_range: legacy.depth_range, camera: legacy.camera }))
}

/// A loaded model and what it needs around it.
pub struct LoadedModel {
    /// The planner, with the database already swapped if asked.
    pub planner: DiffusionPlanner,
    /// The input normalisation the model was trained with, when it is recorded.
    pub input: Option<ModelInput>,
}

/// Loads the model at `dir`, optionally with another dataset's demonstrations as the
/// retrieval database (encoded with the model's image encoder) and another N.
pub fn load_model(
    dir: &Path,
    retrieve_from: Option<&Path>,
    steps: Option<usize>,
) -> anyhow::Result<LoadedModel> {
    if !dir.is_dir() {
        bail!("model directory {} does not exist", dir.display());
    }
    let (model, database) =
        ModelDir::load(dir).with_context(|| format!("cannot load the model {}", dir.display()))?;
    let input = model_input(dir)?;
    let database = match retrieve_from {
        None => database,
        Some(data) => database_from(&model, data)?,
    };
    let mut planner = DiffusionPlanner::new(model, database)?;
    if let Some(n) = steps {
        planner.set_inference_steps(n).with_context(|| format!("--steps {n}"))?;
    }
    Ok(LoadedModel { planner, input })
}

/// A retrieval database of `data`'s demonstrations, encoded with `model`'s image encoder.
fn database_from(model: &Model, data: &Path) -> anyhow::Result<RetrievalDatabase> {
    let dataset = Dataset::open(data)
        .with_context(|| format!("--retrieve-from: cannot open dataset {}", data.display()))?;
    let set = TrainingSet::from_dataset(&dataset)
        .with_context(|| format!("--retrieve-from {}", data.display()))?;
    check_size(model, set.image_size(), &format!("--retrieve-from {}", data.display()))?;
    if set.horizon() != model.networks.horizon() {
        bail!(
            "--retrieve-from {}: its motions have {} poses, the model plans {}",
            data.display(),
            set.horizon(),
            model.networks.horizon()
        );
    }
    let database = RetrievalDatabase::build(&model.weights, &set, &model.config.retrieval)
        .with_context(|| format!("cannot build a database from {}", data.display()))?;
    eprintln!(
        "retrieving from {} demonstrations of {} ({})",
        database.len(),
        dataset.manifest().task,
        data.display()
    );
    Ok(database)
}

/// Fails unless images of `size` (`[H, W]`) are what the model takes.
pub fn check_size(model: &Model, size: [usize; 2], what: &str) -> anyhow::Result<()> {
    let expected = model.networks.image_size();
    if size != expected {
        bail!(
            "{what}: the image is {}x{} (width x height) but the model takes {}x{}",
            size[1],
            size[0],
            expected[1],
            expected[0]
        );
    }
    Ok(())
}


#[cfg(test)]
mod tests {
    use super::*;

    const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../fixtures/default-model");

    #[test]
    fn the_input_normalisation_comes_from_the_manifest_or_a_legacy_file() {
        let from_manifest = model_input(Path::new(FIXTURE)).unwrap().unwrap();
        assert_eq!(from_manifest.depth_range, read_dataset::DepthRange { near: 0.3, far: 3.0 });

        // A model directory from before the manifest recorded it: config.json without
        // `input`, and the old read-cli's training_data.json beside it.
        let dir = tempfile::tempdir().unwrap();
        let config = std::fs::read_to_string(Path::new(FIXTURE).join("config.json")).unwrap();
        let mut value: serde_json::Value = serde_json::from_str(&config).unwrap();
        let input = value.as_object_mut().unwrap().remove("input").unwrap();
        std::fs::write(dir.path().join("config.json"), value.to_string()).unwrap();
        assert!(model_input(dir.path()).unwrap().is_none());
        let legacy = serde_json::json!({
            "task": "reach_target",
            "split": "train",
            "dir": "data/RT/train",
            "episodes": 100,
            "depth_range": input["depth_range"],
            "camera": input["camera"],
        });
        std::fs::write(dir.path().join(LEGACY_TRAINING_DATA_FILE), legacy.to_string()).unwrap();
        assert_eq!(model_input(dir.path()).unwrap().unwrap(), from_manifest);
        std::fs::write(dir.path().join(LEGACY_TRAINING_DATA_FILE), "{}").unwrap();
        let e = format!("{:#}", model_input(dir.path()).unwrap_err());
        assert!(e.contains("not a valid training-data file"), "{e}");
    }
}
