//! `read_rs.sim`: read-sim's scenes, renderer, experts and execution rules, so that any
//! planner (ours or another) can be evaluated on the benchmark from Python.

use numpy::{PyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use read_motion::{Motion, POSE_DIM, WorldMotion};
use read_sim::{ExecuteConfig, ExpertConfig, Outcome, RenderConfig, Scene, Task};

use crate::arrays::{contiguous, new_array, typed};
use crate::camera::PyCamera;
use crate::error::{IntoPyResult, invalid, other};
use crate::json;

/// `(rgb, depth, camera)` of a rendered scene.
type Rendered<'py> = (Bound<'py, PyArrayDyn<u8>>, Bound<'py, PyArrayDyn<f32>>, PyCamera);

/// The result of executing a motion in a scene.
#[pyclass(name = "Outcome", module = "read_rs.sim", frozen)]
pub struct PyOutcome {
    /// Whether the task's condition was met.
    #[pyo3(get)]
    pub success: bool,
    /// One line: "success(at pose 57)", "collision(12, hand, wall)", "out-of-control(11)",
    /// "condition-not-met".
    #[pyo3(get)]
    pub reason: String,
    /// Poses skipped as invalid (IK miss, too fast, malformed).
    #[pyo3(get)]
    pub invalid_poses: usize,
    /// Poses executed.
    #[pyo3(get)]
    pub executed_poses: usize,
    /// The tool centre point at the end (world, metres).
    #[pyo3(get)]
    pub final_tcp: (f64, f64, f64),
    inner: Outcome,
}

impl PyOutcome {
    fn wrap(outcome: Outcome) -> Self {
        let t = outcome.final_tcp;
        PyOutcome {
            success: outcome.is_success(),
            reason: outcome.reason(),
            invalid_poses: outcome.invalid_poses,
            executed_poses: outcome.executed_poses,
            final_tcp: (t[0], t[1], t[2]),
            inner: outcome,
        }
    }
}

#[pymethods]
impl PyOutcome {
    /// The whole outcome as a dict (the verdict with its details, every invalid pose).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json::to_py(py, &self.inner)
    }

    fn __bool__(&self) -> bool {
        self.success
    }

    fn __repr__(&self) -> String {
        format!(
            "Outcome(success={}, reason={:?})",
            if self.success { "True" } else { "False" },
            self.reason
        )
    }
}

/// A scene of one of the benchmark's tasks, sampled from a seed: the objects, the fixed
/// front camera at `resolution` x `resolution` pixels and the robot's start posture.
/// `task` is a code ("RT") or a name ("reach_target"), any case.
#[pyclass(name = "Scene", module = "read_rs.sim", frozen)]
pub struct PyScene {
    inner: Scene,
}

#[pymethods]
impl PyScene {
    #[new]
    #[pyo3(signature = (task, seed, resolution = 64))]
    fn new(py: Python<'_>, task: &str, seed: u64, resolution: u32) -> PyResult<Self> {
        let task: Task = task.parse().py(py)?;
        Ok(PyScene { inner: Scene::sample(task, seed, resolution).py(py)? })
    }

    /// The RGB-D image of the scene: `(rgb uint8 [H, W, 3], depth float32 [H, W] metres,
    /// camera)`. Pixels that hit nothing are `read_rs.sim.FAR_DEPTH` deep.
    fn render<'py>(&self, py: Python<'py>) -> PyResult<Rendered<'py>> {
        let image = py.detach(|| read_sim::render_scene(&self.inner, &RenderConfig::standard()));
        let (h, w) = (image.height as usize, image.width as usize);
        Ok((
            new_array(py, image.rgb, &[h, w, 3])?,
            new_array(py, image.depth, &[h, w])?,
            PyCamera::wrap(image.camera),
        ))
    }

    /// The scripted expert's demonstration, as the benchmark's datasets hold it: a dict of
    /// `motion_world` and `motion` (camera frame), float32 [101, 10], its `outcome`, the
    /// `attempt` that succeeded and the `variant` ("left"/"right" for RW, ...). An
    /// `read_rs.Error` when the expert fails on every attempt (rare; datasets skip the seed).
    fn demonstrate<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyDict>> {
        let demo = py.detach(|| read_sim::demonstrate(&self.inner, &ExpertConfig::standard()));
        let demo = match demo {
            Ok(d) => d,
            Err(e @ read_sim::SimError::ExpertFailed { .. }) => {
                return Err(other(py, crate::error::message(&e)));
            }
            Err(e) => return Err(crate::error::to_py(py, &e)),
        };
        let s = demo.motion.len();
        let camera = demo.motion.to_camera(&self.inner.camera).py(py)?;
        let out = pyo3::types::PyDict::new(py);
        out.set_item("motion_world", new_array(py, demo.motion.to_flat(), &[s, POSE_DIM])?)?;
        out.set_item("motion", new_array(py, camera.to_flat(), &[s, POSE_DIM])?)?;
        out.set_item("outcome", PyOutcome::wrap(demo.outcome))?;
        out.set_item("attempt", demo.attempt)?;
        out.set_item("variant", demo.variant)?;
        Ok(out)
    }

    /// Executes `motion` (float32 [S, 10]) in the scene with the benchmark's rules and
    /// returns the outcome and its reason. `frame` is "camera" (u, v, z, r6, grip: what a
    /// planner outputs; a malformed pose counts as invalid) or "world" (x, y, z, r6, grip;
    /// every pose must be well formed).
    #[pyo3(signature = (motion, frame = "camera"))]
    fn execute(
        &self,
        py: Python<'_>,
        motion: &Bound<'_, PyAny>,
        frame: &str,
    ) -> PyResult<PyOutcome> {
        let array = typed::<f32>(motion, "motion", "float32 [S, 10]", |s| {
            s.len() == 2 && s[1] == POSE_DIM && s[0] > 0
        })?;
        let s = array.shape()[0];
        let flat = contiguous(&array);
        let cfg = ExecuteConfig::standard();
        let outcome = match frame {
            "camera" => {
                let motion = Motion::from_flat_unchecked(&flat, s).py(py)?;
                py.detach(|| read_sim::execute(&self.inner, &motion, &cfg))
            }
            "world" => {
                let world = WorldMotion::from_flat(&flat, s).py_with(py, || "motion".into())?;
                py.detach(|| read_sim::execute_world(&self.inner, world.poses(), &cfg))
            }
            _ => {
                return Err(invalid(
                    py,
                    format!("frame must be \"camera\" or \"world\", not {frame:?}"),
                ));
            }
        };
        Ok(PyOutcome::wrap(outcome.py(py)?))
    }

    /// The task's code ("RT").
    #[getter]
    fn task(&self) -> &'static str {
        self.inner.task.code()
    }

    /// The task's name ("reach_target"), as dataset manifests record it.
    #[getter]
    fn task_name(&self) -> &'static str {
        self.inner.task.name()
    }

    /// The seed the scene was sampled from.
    #[getter]
    fn seed(&self) -> u64 {
        self.inner.seed
    }

    /// The fixed front camera.
    #[getter]
    fn camera(&self) -> PyCamera {
        PyCamera::wrap(self.inner.camera)
    }

    /// A one-line description of the objects (what dataset manifests record).
    fn describe(&self) -> String {
        self.inner.describe()
    }

    fn __repr__(&self) -> String {
        format!(
            "Scene({:?}, seed={}, resolution={})",
            self.inner.task.code(),
            self.inner.seed,
            self.inner.camera.intrinsics.width
        )
    }
}

/// `(code, name)` of every task of the benchmark.
#[pyfunction]
fn tasks() -> Vec<(&'static str, &'static str)> {
    Task::ALL.iter().map(|t| (t.code(), t.name())).collect()
}

/// The `read_rs.sim` submodule.
pub fn register(parent: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = parent.py();
    let m = PyModule::new(py, "sim")?;
    m.add_class::<PyScene>()?;
    m.add_class::<PyOutcome>()?;
    m.add_function(wrap_pyfunction!(tasks, &m)?)?;
    let render = RenderConfig::standard();
    m.add("FAR_DEPTH", render.far_depth)?;
    m.add("NEAR_DEPTH", read_sim::render::NETWORK_NEAR_DEPTH)?;
    m.add("HORIZON", ExpertConfig::standard().horizon)?;
    parent.add_submodule(&m)?;
    Ok(())
}
