//! Loading a model directory, optionally with another dataset as the retrieval database.

use std::path::Path;

use anyhow::{Context, bail};
use read_dataset::Dataset;
use read_planner::{DiffusionPlanner, Model, ModelDir, ModelInput, RetrievalDatabase, TrainingSet};

/// A loaded model and what it needs around it.
pub struct LoadedModel {
    /// The planner, with the database already swapped if asked.
    pub planner: DiffusionPlanner,
    /// The input normalisation the model was trained with, when it is recorded.
    pub input: Option<ModelInput>,
}

/// Loads the model at `dir`, optionally with another dataset's demonstrations as the
/// retrieval database (encoded with the model's image encoder), another N and another
/// seed of the inference noise.
pub fn load_model(
    dir: &Path,
    retrieve_from: Option<&Path>,
    steps: Option<usize>,
    noise_seed: Option<u64>,
) -> anyhow::Result<LoadedModel> {
    if dir.is_file() {
        bail!("--model {} is a file: give the model directory (holding config.json)", dir.display());
    }
    if !dir.is_dir() {
        bail!("model directory {} does not exist", dir.display());
    }
    let (model, database) =
        ModelDir::load(dir).with_context(|| format!("cannot load the model {}", dir.display()))?;
    let input = ModelDir::input(dir)?;
    let database = match retrieve_from {
        None => database,
        Some(data) => database_from(&model, data)?,
    };
    let mut planner = DiffusionPlanner::new(model, database)?;
    if let Some(n) = steps {
        planner.set_inference_steps(n).with_context(|| format!("--inference-steps {n}"))?;
    }
    if let Some(seed) = noise_seed {
        planner.set_noise_seed(seed);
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
    crate::output::note!(
        "retrieving from {} demonstrations of {} ({})",
        database.len(),
        dataset.manifest().task,
        data.display()
    )?;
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

/// Opens the dataset at `path` for `loaded`'s model ([`check_dataset_for`]).
pub fn open_dataset_for(loaded: &LoadedModel, path: &Path) -> anyhow::Result<Dataset> {
    let dataset = Dataset::open(path)
        .with_context(|| format!("cannot open dataset {}", path.display()))?;
    check_dataset_for(loaded, &dataset, path)?;
    Ok(dataset)
}

/// Warns where `dataset`'s task or camera is not the training data's of `loaded`'s model,
/// and refuses images of another size. Messages name `--data PATH`.
pub fn check_dataset_for(
    loaded: &LoadedModel,
    dataset: &Dataset,
    path: &Path,
) -> anyhow::Result<()> {
    let what = format!("--data {}", path.display());
    crate::warnings::other_data(
        loaded.input.as_ref(),
        &dataset.manifest().task,
        dataset.camera(),
        &what,
    )?;
    let size = dataset.image_size();
    check_size(loaded.planner.model(), [size.height, size.width], &what)
}
