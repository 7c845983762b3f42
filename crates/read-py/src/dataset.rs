//! `read_rs.Dataset` (read-dataset's validating memory-mapped reader, its arrays handed
//! out as read-only numpy views of the shards) and `read_rs.DatasetWriter` (its streaming
//! writer, with the same checks).

use std::path::PathBuf;

use ndarray::{Array2, Array3};
use numpy::{PyArray, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::PyIndexError;
use pyo3::prelude::*;
use pyo3::types::PyDict;
use read_dataset::{
    Dataset, DatasetHeader, DatasetWriter, DepthRange, Episode, ExistingFiles, Split, WriterOptions,
};
use read_motion::{POSE_DIM, WorldMotion};

use crate::arrays::{contiguous, typed};
use crate::camera::PyCamera;
use crate::error::{IntoPyResult, invalid, message};
use crate::json;

/// A dataset directory (docs/dataset-format.md), opened and checked: the manifest, the
/// shards' sizes and headers. Read-only.
///
/// `len(dataset)` is the number of episodes; `dataset[i]` is a dict of episode `i`:
/// `rgb` (uint8 [H, W, 3]), `depth` (float32 [H, W], metres), `motion` (float32 [S, 10],
/// camera frame), `motion_world` (float32 [S, 10]), `index`, `seed` and `description`.
/// The arrays are read-only views of the memory-mapped shards (no copy); they keep the
/// dataset open while they live.
#[pyclass(name = "Dataset", module = "read_rs", frozen)]
pub struct PyDataset {
    inner: Dataset,
}

/// A read-only numpy view of `view`'s data, kept alive by `owner`.
///
/// # Safety
/// `view` must borrow from `owner`'s dataset, which never moves or unmaps its shards
/// while it lives.
unsafe fn view_of<'py, T: numpy::Element, D: ndarray::Dimension>(
    view: &ndarray::ArrayView<'_, T, D>,
    owner: &Bound<'py, PyDataset>,
) -> Bound<'py, PyArray<T, D>> {
    // SAFETY: the caller's promise; the array holds a reference to `owner`.
    let array = unsafe { PyArray::borrow_from_array(view, owner.clone().into_any()) };
    let read_only = array.readwrite().make_nonwriteable();
    Bound::clone(&read_only)
}

#[pymethods]
impl PyDataset {
    /// Opens the dataset at `dir`.
    #[new]
    fn new(py: Python<'_>, dir: PathBuf) -> PyResult<Self> {
        let opened = py.detach(|| Dataset::open(&dir));
        let inner = opened.py_with(py, || format!("cannot open dataset {}", dir.display()))?;
        Ok(PyDataset { inner })
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __getitem__<'py>(slf: &Bound<'py, Self>, index: isize) -> PyResult<Bound<'py, PyDict>> {
        let py = slf.py();
        let dataset = &slf.get().inner;
        let len = dataset.len();
        let i = if index < 0 { index + len as isize } else { index };
        if i < 0 || i as usize >= len {
            return Err(PyIndexError::new_err(format!(
                "episode {index} does not exist: the dataset has {len} episodes"
            )));
        }
        let view = dataset.episode(i as usize).py(py)?;
        let out = PyDict::new(py);
        out.set_item("index", view.index)?;
        out.set_item("seed", view.record.seed)?;
        out.set_item("description", &view.record.description)?;
        // SAFETY: every view borrows from `slf`'s dataset.
        unsafe {
            out.set_item("rgb", view_of(&view.rgb, slf))?;
            out.set_item("depth", view_of(&view.depth, slf))?;
            out.set_item("motion", view_of(&view.motion, slf))?;
            out.set_item("motion_world", view_of(&view.motion_world, slf))?;
        }
        Ok(out)
    }

    /// Episode `index`'s network input, float32 [H, W, 4]: RGB in [0, 1], then depth
    /// mapped by the dataset's depth range to [0, 1] (what a planner sees).
    fn network_image<'py>(
        &self,
        py: Python<'py>,
        index: usize,
    ) -> PyResult<Bound<'py, numpy::PyArray3<f32>>> {
        let view = self.inner.episode(index).py(py)?;
        Ok(PyArray::from_owned_array(py, view.network_input()))
    }

    /// The manifest, as a dict (the fields of manifest.json).
    #[getter]
    fn manifest<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json::to_py(py, self.inner.manifest())
    }

    /// The dataset directory.
    #[getter]
    fn dir(&self) -> PathBuf {
        self.inner.dir().to_path_buf()
    }

    /// The task name.
    #[getter]
    fn task(&self) -> String {
        self.inner.manifest().task.clone()
    }

    /// `"train"`, `"validation"` or `"test"`.
    #[getter]
    fn split(&self) -> String {
        self.inner.manifest().split.to_string()
    }

    /// The camera every image was taken with.
    #[getter]
    fn camera(&self) -> PyCamera {
        PyCamera::wrap(*self.inner.camera())
    }

    /// `(near, far)`: the depths (metres) mapped to 0 and 1 in the network input.
    #[getter]
    fn depth_range(&self) -> (f32, f32) {
        let r = self.inner.depth_range();
        (r.near, r.far)
    }

    /// `(height, width)` of the images.
    #[getter]
    fn image_size(&self) -> (usize, usize) {
        let s = self.inner.image_size();
        (s.height, s.width)
    }

    /// S, the poses of each motion.
    #[getter]
    fn horizon(&self) -> usize {
        self.inner.horizon()
    }

    /// Every problem a full check finds (checksums, values, the two frames' agreement),
    /// as messages; empty when the dataset is valid.
    fn validate(&self, py: Python<'_>) -> Vec<String> {
        let problems = py.detach(|| self.inner.validate());
        problems.iter().map(|e| message(e)).collect()
    }

    fn __repr__(&self) -> String {
        let m = self.inner.manifest();
        format!(
            "Dataset({:?}, task={:?}, split={:?}, episodes={})",
            self.inner.dir().display().to_string(),
            m.task,
            m.split.to_string(),
            m.count
        )
    }
}

/// Every problem in the dataset at `dir`, as messages, including those that keep it from
/// opening at all (`read-cli dataset validate`); empty when it is valid.
#[pyfunction]
pub fn validate_dataset(py: Python<'_>, dir: PathBuf) -> Vec<String> {
    let report = py.detach(|| read_dataset::validate_dir(&dir));
    report.problems.iter().map(|e| message(e)).collect()
}

/// Streams episodes into a new dataset directory with read-dataset's writer: every
/// episode is checked (shapes, finite non-negative depth, valid poses in front of the
/// camera) as it is pushed, shards are written under temporary names and renamed, and
/// the manifest is written last by `finish()`, so an unfinished dataset never looks
/// complete. Used as a context manager, it finishes on success and abandons the dataset
/// on an exception.
#[pyclass(name = "DatasetWriter", module = "read_rs")]
pub struct PyDatasetWriter {
    inner: Option<DatasetWriter>,
    dir: PathBuf,
}

impl PyDatasetWriter {
    fn writer(&mut self, py: Python<'_>) -> PyResult<&mut DatasetWriter> {
        let dir = self.dir.display().to_string();
        self.inner
            .as_mut()
            .ok_or_else(|| invalid(py, format!("the writer of {dir} is already finished")))
    }
}

#[pymethods]
impl PyDatasetWriter {
    /// Creates `dir` for a dataset of `task` (any name) and `split` ("train", "validation"
    /// or "test") taken with `camera`, with depth in `depth_range = (near, far)` metres
    /// and motions of `horizon` poses. `dir` must be absent or empty, unless `replace`,
    /// which swaps a previous dataset there for the new one at `finish()`.
    #[new]
    #[pyo3(signature = (dir, *, task, split, camera, depth_range, horizon = read_motion::DEFAULT_HORIZON, shard_episodes = 128, replace = false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        dir: PathBuf,
        task: String,
        split: &str,
        camera: PyCamera,
        depth_range: (f32, f32),
        horizon: usize,
        shard_episodes: usize,
        replace: bool,
    ) -> PyResult<Self> {
        let split: Split = serde_json::from_value(serde_json::Value::String(split.into()))
            .map_err(|_| {
                invalid(
                    py,
                    format!("split {split:?} is not one of \"train\", \"validation\", \"test\""),
                )
            })?;
        let header = DatasetHeader {
            task,
            split,
            camera: camera.inner,
            depth_range: DepthRange { near: depth_range.0, far: depth_range.1 },
            horizon,
        };
        let existing = if replace { ExistingFiles::Replace } else { ExistingFiles::Refuse };
        let options = WriterOptions { shard_episodes, existing };
        let writer = DatasetWriter::create(&dir, header, options)
            .py_with(py, || format!("cannot create dataset {}", dir.display()))?;
        Ok(PyDatasetWriter { inner: Some(writer), dir })
    }

    /// Adds one episode: `rgb` uint8 [H, W, 3], `depth` float32 [H, W] (camera-frame z in
    /// metres, 0 for no reading) and `motion_world` float32 [S, 10] (x, y, z, 6D rotation,
    /// grip per pose); the camera-frame motion is computed through the camera. Returns
    /// the episode's index.
    #[pyo3(signature = (rgb, depth, motion_world, *, seed, description = String::new()))]
    fn push(
        &mut self,
        py: Python<'_>,
        rgb: &Bound<'_, PyAny>,
        depth: &Bound<'_, PyAny>,
        motion_world: &Bound<'_, PyAny>,
        seed: u64,
        description: String,
    ) -> PyResult<usize> {
        let rgb = typed::<u8>(rgb, "rgb", "uint8 [H, W, 3]", |s| s.len() == 3 && s[2] == 3)?;
        let depth = typed::<f32>(depth, "depth", "float32 [H, W]", |s| s.len() == 2)?;
        let motion = typed::<f32>(motion_world, "motion_world", "float32 [S, 10]", |s| {
            s.len() == 2 && s[1] == POSE_DIM && s[0] > 0
        })?;
        let (h, w) = (rgb.shape()[0], rgb.shape()[1]);
        let rgb = Array3::from_shape_vec((h, w, 3), contiguous(&rgb)).expect("an [H, W, 3] array");
        let (dh, dw) = (depth.shape()[0], depth.shape()[1]);
        let depth = Array2::from_shape_vec((dh, dw), contiguous(&depth)).expect("an [H, W] array");
        let s = motion.shape()[0];
        let world = WorldMotion::from_flat(&contiguous(&motion), s)
            .py_with(py, || "motion_world".to_string())?;
        let writer = self.writer(py)?;
        let camera = writer.header().camera;
        let episode =
            Episode::from_world_motion(&camera, rgb, depth, &world, seed, description).py(py)?;
        let pushed = py.detach(|| writer.push(&episode));
        pushed.py(py)
    }

    /// Writes the last shard and the manifest; returns the manifest as a dict. The writer
    /// cannot be used after.
    fn finish<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let writer = self.writer(py)?;
        let _ = writer;
        let writer = self.inner.take().expect("checked above");
        let dir = self.dir.clone();
        let manifest = py
            .detach(|| writer.finish())
            .py_with(py, || format!("cannot finish dataset {}", dir.display()))?;
        json::to_py(py, &manifest)
    }

    /// Episodes pushed so far.
    fn __len__(&self) -> usize {
        self.inner.as_ref().map_or(0, DatasetWriter::len)
    }

    fn __enter__(slf: Py<Self>) -> Py<Self> {
        slf
    }

    /// Finishes when the block ended normally; otherwise drops the writer, which leaves no
    /// manifest (an incomplete dataset every reader refuses), and lets the exception go on.
    fn __exit__(
        &mut self,
        py: Python<'_>,
        kind: Option<&Bound<'_, PyAny>>,
        _value: Option<&Bound<'_, PyAny>>,
        _traceback: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<bool> {
        if kind.is_some() {
            self.inner = None;
        } else if self.inner.is_some() {
            self.finish(py)?;
        }
        Ok(false)
    }
}

/// Registers `Dataset`, `DatasetWriter` and `validate_dataset`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyDataset>()?;
    m.add_class::<PyDatasetWriter>()?;
    m.add_function(wrap_pyfunction!(validate_dataset, m)?)?;
    Ok(())
}
