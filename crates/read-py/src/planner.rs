//! `read_rs.Planner` (read-planner's `DiffusionPlanner` over a model directory) and
//! `read_rs.Plan`.

use std::path::PathBuf;
use std::sync::Mutex;

use numpy::{PyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use read_dataset::{Dataset, DepthRange, write_network_image};
use read_motion::{Camera, Motion, POSE_DIM};
use read_planner::{
    DiffusionPlanner, IMAGE_CHANNELS, ModelDir, ModelInput, Observation, Plan, Planner,
    RetrievalDatabase, TrainingSet,
};

use crate::arrays::{new_array, typed};
use crate::camera::PyCamera;
use crate::error::{IntoPyResult, invalid, other};

/// How long the parts of a plan took, in milliseconds (for a batch, the batch's time
/// shared equally among its plans).
#[pyclass(name = "PlanTiming", module = "read_rs", frozen, get_all)]
pub struct PyPlanTiming {
    /// Image encoding.
    pub encode_ms: f64,
    /// Retrieval (shortlist and re-rank).
    pub retrieval_ms: f64,
    /// The N refinement steps.
    pub refinement_ms: f64,
    /// The whole plan.
    pub total_ms: f64,
}

#[pymethods]
impl PyPlanTiming {
    fn __repr__(&self) -> String {
        format!(
            "PlanTiming(encode_ms={:.3}, retrieval_ms={:.3}, refinement_ms={:.3}, total_ms={:.3})",
            self.encode_ms, self.retrieval_ms, self.refinement_ms, self.total_ms
        )
    }
}

/// A planned motion: the refined motion and the retrieved one it started from, each in
/// the camera frame (u, v, z, r6, grip) and the world (x, y, z, r6, grip), float32 [S, 10].
/// A refined pose with no world counterpart (a degenerate rotation, or behind the camera)
/// is a row of NaN in `motion_world`.
#[pyclass(name = "Plan", module = "read_rs", frozen, get_all)]
pub struct PyPlan {
    /// The refined motion, camera frame.
    pub motion_camera: Py<PyArrayDyn<f32>>,
    /// The refined motion, world frame.
    pub motion_world: Py<PyArrayDyn<f32>>,
    /// The retrieved motion, camera frame.
    pub retrieved_camera: Py<PyArrayDyn<f32>>,
    /// The retrieved motion, world frame.
    pub retrieved_world: Py<PyArrayDyn<f32>>,
    /// The retrieved demonstration's index in the database.
    pub retrieved_index: usize,
    /// The score it won with (the trajectory-aligned feature distance; lower is closer).
    pub retrieved_score: f32,
    /// How long the plan took.
    pub timing: Py<PyPlanTiming>,
}

#[pymethods]
impl PyPlan {
    fn __repr__(&self, py: Python<'_>) -> String {
        let s = self.motion_camera.bind(py).shape()[0];
        format!(
            "Plan({s} poses, retrieved_index={}, retrieved_score={:.5}, total_ms={:.2})",
            self.retrieved_index,
            self.retrieved_score,
            self.timing.get().total_ms
        )
    }
}

/// `motion`'s rows in the camera frame and the world (NaN rows where a pose has no world
/// counterpart).
fn both_frames(motion: &Motion, camera: &Camera) -> (Vec<f32>, Vec<f32>) {
    let camera_rows = motion.to_flat();
    let world_rows = motion
        .poses()
        .iter()
        .flat_map(|p| match camera.world_from_pose(p) {
            Ok(w) => w.to_array().map(|x| x as f32),
            Err(_) => [f32::NAN; POSE_DIM],
        })
        .collect();
    (camera_rows, world_rows)
}

fn to_py_plan(py: Python<'_>, plan: &Plan, camera: &Camera) -> PyResult<PyPlan> {
    let s = plan.motion.len();
    let (mc, mw) = both_frames(&plan.motion, camera);
    let (rc, rw) = both_frames(&plan.retrieved.motion, camera);
    let ms = |d: std::time::Duration| d.as_secs_f64() * 1e3;
    let t = plan.timing;
    let timing = PyPlanTiming {
        encode_ms: ms(t.encode),
        retrieval_ms: ms(t.retrieval),
        refinement_ms: ms(t.refinement),
        total_ms: ms(t.total()),
    };
    Ok(PyPlan {
        motion_camera: new_array(py, mc, &[s, POSE_DIM])?.unbind(),
        motion_world: new_array(py, mw, &[s, POSE_DIM])?.unbind(),
        retrieved_camera: new_array(py, rc, &[plan.retrieved.motion.len(), POSE_DIM])?.unbind(),
        retrieved_world: new_array(py, rw, &[plan.retrieved.motion.len(), POSE_DIM])?.unbind(),
        retrieved_index: plan.retrieved.index,
        retrieved_score: plan.retrieved.score,
        timing: Py::new(py, timing)?,
    })
}

/// A trained planner (READ, READ-O or READ-L) with its retrieval database.
///
/// Observations are an RGB image (uint8 [H, W, 3]) and a depth map (float32 [H, W],
/// camera-frame z in metres, 0 for no reading) of the size the model takes; the depth is
/// mapped to the network input with the range the model was trained with. Planning
/// releases the GIL; one planner plans one call at a time (others wait).
#[pyclass(name = "Planner", module = "read_rs", frozen)]
pub struct PyPlanner {
    inner: Mutex<DiffusionPlanner>,
    input: Option<ModelInput>,
    source: String,
}

impl PyPlanner {
    fn lock(&self, py: Python<'_>) -> PyResult<std::sync::MutexGuard<'_, DiffusionPlanner>> {
        self.inner.lock().map_err(|_| other(py, "the planner was poisoned by a panic"))
    }

    /// The depth range observations are normalised with.
    fn range(&self, py: Python<'_>, depth_range: Option<(f32, f32)>) -> PyResult<DepthRange> {
        let range = match (depth_range, &self.input) {
            (Some((near, far)), _) => DepthRange { near, far },
            (None, Some(input)) => input.depth_range,
            (None, None) => {
                return Err(invalid(
                    py,
                    "the model does not record the depth range it was trained with: pass \
                     depth_range=(near, far)",
                ));
            }
        };
        range.validate().map_err(|e| invalid(py, format!("depth_range: {e}")))?;
        Ok(range)
    }

    /// One observation from `rgb [H, W, 3]` and `depth [H, W]` (`what` names them).
    fn observation(
        &self,
        rgb: &Bound<'_, PyAny>,
        depth: &Bound<'_, PyAny>,
        range: DepthRange,
        size: [usize; 2],
        what: &str,
    ) -> PyResult<Observation> {
        let py = rgb.py();
        let rgb_name = format!("rgb{what}");
        let depth_name = format!("depth{what}");
        let rgb = typed::<u8>(rgb, &rgb_name, "uint8 [H, W, 3]", |s| s.len() == 3 && s[2] == 3)?;
        let depth = typed::<f32>(depth, &depth_name, "float32 [H, W]", |s| s.len() == 2)?;
        let (h, w) = (rgb.shape()[0], rgb.shape()[1]);
        if [h, w] != size {
            return Err(invalid(
                py,
                format!(
                    "{rgb_name} is {h} x {w} (height x width) but the model takes {} x {}",
                    size[0], size[1]
                ),
            ));
        }
        if depth.shape() != [h, w] {
            return Err(invalid(
                py,
                format!("{depth_name} has shape {:?} but {rgb_name} is {h} x {w}", depth.shape()),
            ));
        }
        let rgb = crate::arrays::contiguous(&rgb);
        let depth = crate::arrays::contiguous(&depth);
        if let Some(i) = depth.iter().position(|d| !d.is_finite()) {
            return Err(invalid(
                py,
                format!("{depth_name} is not finite at row {}, column {}", i / w, i % w),
            ));
        }
        let mut image = vec![0.0; h * w * IMAGE_CHANNELS];
        write_network_image(&rgb, &depth, range, &mut image);
        Observation::new(image, [h, w]).py(py)
    }

    /// Plans `observations`, with N = `steps` and the noise seed `seed` for this call when
    /// given; with `samples`, that many draws of the one observation instead.
    fn plan_observations(
        &self,
        py: Python<'_>,
        observations: &[Observation],
        steps: Option<usize>,
        seed: Option<u64>,
        samples: Option<usize>,
    ) -> PyResult<Vec<PyPlan>> {
        let mut guard = self.lock(py)?;
        let planner: &mut DiffusionPlanner = &mut guard;
        let (plans, camera) = py.detach(|| {
            let camera = *planner.database().camera();
            let (previous_steps, previous_seed) =
                (planner.model().config.inference_steps, planner.model().config.seed);
            let mut plan = || {
                if let Some(n) = steps {
                    planner.set_inference_steps(n)?;
                }
                if let Some(seed) = seed {
                    planner.set_noise_seed(seed);
                }
                match samples {
                    Some(k) => planner.plan_samples(&observations[0], k),
                    None => planner.plan_batch(observations),
                }
            };
            let plans = plan();
            // This call's settings end with it.
            let restored = planner.set_inference_steps(previous_steps);
            planner.set_noise_seed(previous_seed);
            (plans.and_then(|plans| restored.map(|()| plans)), camera)
        });
        let plans = plans.py_with(py, || "planning failed".to_string())?;
        plans.iter().map(|p| to_py_plan(py, p, &camera)).collect()
    }

    fn from_dir(py: Python<'_>, dir: &std::path::Path, source: String) -> PyResult<Self> {
        if dir.is_file() {
            return Err(invalid(
                py,
                format!(
                    "{} is a file: give the model directory (holding config.json)",
                    dir.display()
                ),
            ));
        }
        if !dir.is_dir() {
            return Err(crate::error::file(
                py,
                format!("model directory {} does not exist", dir.display()),
            ));
        }
        let loaded = py.detach(|| {
            let planner = ModelDir::load_planner(dir)?;
            let input = ModelDir::input(dir)?;
            Ok::<_, read_planner::PlannerError>((planner, input))
        });
        let (planner, input) =
            loaded.py_with(py, || format!("cannot load the model {}", dir.display()))?;
        Ok(PyPlanner { inner: Mutex::new(planner), input, source })
    }
}

#[pymethods]
impl PyPlanner {
    /// Loads the model directory `model_dir` (written by `read-cli train` or `read_rs.train`).
    #[staticmethod]
    fn load(py: Python<'_>, model_dir: PathBuf) -> PyResult<Self> {
        let source = model_dir.display().to_string();
        Self::from_dir(py, &model_dir, source)
    }

    /// The default model compiled into the package (the one `read-cli infer` plans with
    /// when given nothing): READ, small preset, trained on read-sim's reach_target at
    /// 64 x 64.
    #[staticmethod]
    fn default(py: Python<'_>) -> PyResult<Self> {
        let unpacked = read_planner::embedded::Unpacked::new().py(py)?;
        // Everything is read into memory on load: the temporary directory goes on drop.
        Self::from_dir(py, &unpacked.model(), "(embedded default model)".into())
    }

    /// Plans one motion for `rgb` (uint8 [H, W, 3]) and `depth` (float32 [H, W], metres),
    /// with N = `steps` refinement calls instead of the model's for this call (0: the
    /// retrieved motion alone) and the inference noise of `seed` instead of the model's
    /// (another seed, another draw of the diffusion). `depth_range = (near, far)`
    /// overrides the model's.
    #[pyo3(signature = (rgb, depth, steps = None, depth_range = None, seed = None))]
    fn plan(
        &self,
        py: Python<'_>,
        rgb: &Bound<'_, PyAny>,
        depth: &Bound<'_, PyAny>,
        steps: Option<usize>,
        depth_range: Option<(f32, f32)>,
        seed: Option<u64>,
    ) -> PyResult<PyPlan> {
        let range = self.range(py, depth_range)?;
        let size = self.lock(py)?.model().networks.image_size();
        let observation = self.observation(rgb, depth, range, size, "")?;
        let mut plans =
            self.plan_observations(py, std::slice::from_ref(&observation), steps, seed, None)?;
        Ok(plans.remove(0))
    }

    /// `samples` plans of one observation, different draws of the diffusion's noise in one
    /// batch (the image encoded and retrieved once): draw k is `plan(rgb, depth,
    /// seed=S + k)` with S = `seed` or the model's, up to a batched call's rounding, as
    /// `read-cli infer --samples`.
    #[pyo3(signature = (rgb, depth, samples, steps = None, depth_range = None, seed = None))]
    #[allow(clippy::too_many_arguments)]
    fn plan_samples(
        &self,
        py: Python<'_>,
        rgb: &Bound<'_, PyAny>,
        depth: &Bound<'_, PyAny>,
        samples: usize,
        steps: Option<usize>,
        depth_range: Option<(f32, f32)>,
        seed: Option<u64>,
    ) -> PyResult<Vec<PyPlan>> {
        if samples == 0 {
            return Err(invalid(py, "samples must be at least 1"));
        }
        let range = self.range(py, depth_range)?;
        let size = self.lock(py)?.model().networks.image_size();
        let observation = self.observation(rgb, depth, range, size, "")?;
        self.plan_observations(py, std::slice::from_ref(&observation), steps, seed, Some(samples))
    }

    /// Plans one motion per observation in one batch of network calls: `rgb` and `depth`
    /// are stacked arrays (uint8 [B, H, W, 3], float32 [B, H, W]) or lists of single ones.
    #[pyo3(signature = (rgb, depth, steps = None, depth_range = None, seed = None))]
    fn plan_batch(
        &self,
        py: Python<'_>,
        rgb: &Bound<'_, PyAny>,
        depth: &Bound<'_, PyAny>,
        steps: Option<usize>,
        depth_range: Option<(f32, f32)>,
        seed: Option<u64>,
    ) -> PyResult<Vec<PyPlan>> {
        let range = self.range(py, depth_range)?;
        let size = self.lock(py)?.model().networks.image_size();
        let rgbs: Vec<Bound<'_, PyAny>> = rgb.try_iter()?.collect::<PyResult<_>>()?;
        let depths: Vec<Bound<'_, PyAny>> = depth.try_iter()?.collect::<PyResult<_>>()?;
        if rgbs.len() != depths.len() {
            return Err(invalid(
                py,
                format!("{} rgb images but {} depth maps", rgbs.len(), depths.len()),
            ));
        }
        let observations = rgbs
            .iter()
            .zip(&depths)
            .enumerate()
            .map(|(i, (r, d))| self.observation(r, d, range, size, &format!("[{i}]")))
            .collect::<PyResult<Vec<_>>>()?;
        self.plan_observations(py, &observations, steps, seed, None)
    }

    /// Retrieves from the demonstrations of the dataset at `dataset_dir` from now on,
    /// encoded with this model's image encoder: another task's demonstrations switch the
    /// task (the paper's section 4.3). The images must be the model's size and the
    /// motions its horizon.
    fn set_database(&self, py: Python<'_>, dataset_dir: PathBuf) -> PyResult<()> {
        let mut guard = self.lock(py)?;
        let planner: &mut DiffusionPlanner = &mut guard;
        let dir = dataset_dir.display().to_string();
        let built = py.detach(|| {
            let dataset = Dataset::open(&dataset_dir)?;
            let set = TrainingSet::from_dataset(&dataset)?;
            let model = planner.model();
            let expected = model.networks.image_size();
            if set.image_size() != expected {
                return Err(read_planner::PlannerError::InvalidInput {
                    name: "dataset",
                    reason: format!(
                        "its images are {} x {} (height x width), the model takes {} x {}",
                        set.image_size()[0],
                        set.image_size()[1],
                        expected[0],
                        expected[1]
                    ),
                });
            }
            let database = RetrievalDatabase::build(&model.weights, &set, &model.config.retrieval)?;
            planner.set_database(database)
        });
        built.py_with(py, || format!("set_database({dir})"))
    }

    /// The method: "read", "read-o" or "read-l".
    #[getter]
    fn method(&self, py: Python<'_>) -> PyResult<String> {
        Ok(self.lock(py)?.model().config.method.name().to_string())
    }

    /// N, the model's refinement calls per plan.
    #[getter]
    fn inference_steps(&self, py: Python<'_>) -> PyResult<usize> {
        Ok(self.lock(py)?.model().config.inference_steps)
    }

    /// `(height, width)` of the images the model takes.
    #[getter]
    fn image_size(&self, py: Python<'_>) -> PyResult<(usize, usize)> {
        let [h, w] = self.lock(py)?.model().networks.image_size();
        Ok((h, w))
    }

    /// S, the poses of each planned motion.
    #[getter]
    fn horizon(&self, py: Python<'_>) -> PyResult<usize> {
        Ok(self.lock(py)?.model().networks.horizon())
    }

    /// The camera of the database's demonstrations (motions are in its frame).
    #[getter]
    fn camera(&self, py: Python<'_>) -> PyResult<PyCamera> {
        Ok(PyCamera::wrap(*self.lock(py)?.database().camera()))
    }

    /// `(near, far)` the model normalises depth with, or None when it does not record it.
    #[getter]
    fn depth_range(&self) -> Option<(f32, f32)> {
        self.input.as_ref().map(|i| (i.depth_range.near, i.depth_range.far))
    }

    /// The task the model was trained on, when recorded.
    #[getter]
    fn task(&self) -> Option<String> {
        self.input.as_ref().map(|i| i.task.clone())
    }

    /// The number of demonstrations in the retrieval database.
    #[getter]
    fn database_len(&self, py: Python<'_>) -> PyResult<usize> {
        Ok(self.lock(py)?.database().len())
    }

    fn __repr__(&self, py: Python<'_>) -> PyResult<String> {
        let planner = self.lock(py)?;
        let c = &planner.model().config;
        Ok(format!(
            "Planner({}, method={:?}, preset={:?}, inference_steps={}, database={} demonstrations)",
            self.source,
            c.method.name(),
            c.preset.name(),
            c.inference_steps,
            planner.database().len()
        ))
    }
}

/// Registers `Planner`, `Plan` and `PlanTiming`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPlanner>()?;
    m.add_class::<PyPlan>()?;
    m.add_class::<PyPlanTiming>()?;
    Ok(())
}
