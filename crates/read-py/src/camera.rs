//! `read_rs.Camera` (read-motion's pinhole camera) and the 6D rotation helpers.

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};
use numpy::PyArrayDyn;
use pyo3::prelude::*;

use read_motion::{Camera, Intrinsics, Motion, POSE_DIM, WorldMotion};

use crate::arrays::{float64, new_array, typed};
use crate::error::{IntoPyResult, invalid};
use crate::json;

/// A pinhole camera: intrinsics (focal lengths and principal point in pixels, image size)
/// and its pose, `world_from_camera` (4 x 4, x right, y down, z forward: OpenCV's axes).
///
/// Image coordinates `(u, v)` are normalised to [-1, 1] over the image (left/top -1);
/// `z` is the camera-frame depth in metres. Poses of a motion in the camera frame are
/// `u, v, z, r6 (6D rotation, camera frame), grip`; in the world, `x, y, z, r6, grip`.
#[pyclass(name = "Camera", module = "read_rs", frozen, from_py_object)]
#[derive(Clone)]
pub struct PyCamera {
    /// The library's camera.
    pub inner: Camera,
}

impl PyCamera {
    /// The Python object of a library camera.
    pub fn wrap(inner: Camera) -> Self {
        PyCamera { inner }
    }
}

/// `[.., 3]` float64 rows of an argument.
fn rows3(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<[f64; 3]>, Vec<usize>)> {
    let (values, shape) =
        float64(obj, name, "[3] or [N, 3]", |s| !s.is_empty() && s[s.len() - 1] == 3)?;
    Ok((values.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(), shape))
}

/// `[S, 10]` float32 motion rows of an argument.
fn motion_rows(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<(Vec<f32>, usize)> {
    let array = typed::<f32>(obj, name, "float32 [S, 10]", |s| {
        s.len() == 2 && s[1] == POSE_DIM && s[0] > 0
    })?;
    let s = array.shape()[0];
    Ok((crate::arrays::contiguous(&array), s))
}

use numpy::PyUntypedArrayMethods;

#[pymethods]
impl PyCamera {
    /// A camera from its intrinsics and a rigid 4 x 4 `world_from_camera`.
    #[new]
    #[pyo3(signature = (fx, fy, cx, cy, width, height, world_from_camera))]
    #[allow(clippy::too_many_arguments)] // Python's constructor: the camera's seven numbers
    fn new(
        py: Python<'_>,
        fx: f64,
        fy: f64,
        cx: f64,
        cy: f64,
        width: u32,
        height: u32,
        world_from_camera: &Bound<'_, PyAny>,
    ) -> PyResult<Self> {
        let (m, _) =
            float64(world_from_camera, "world_from_camera", "a 4 x 4 matrix of", |s| s == [4, 4])?;
        let m = Matrix4::from_row_slice(&m);
        let r = m.fixed_view::<3, 3>(0, 0).into_owned();
        let orthonormal = (r.transpose() * r - Matrix3::identity()).abs().max() < 1e-6
            && (r.determinant() - 1.0).abs() < 1e-6;
        let bottom = [m[(3, 0)], m[(3, 1)], m[(3, 2)], m[(3, 3)]];
        if !orthonormal || bottom != [0.0, 0.0, 0.0, 1.0] {
            return Err(invalid(
                py,
                "world_from_camera must be a rigid transform: an orthonormal rotation with \
                 determinant 1 and a last row of (0, 0, 0, 1)",
            ));
        }
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        let translation = Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
        let intrinsics = Intrinsics { fx, fy, cx, cy, width, height };
        let camera =
            Camera::new(intrinsics, Isometry3::from_parts(translation, rotation)).py(py)?;
        Ok(PyCamera { inner: camera })
    }

    /// A camera at `eye` looking at `target` with `up` pointing up in the image, a vertical
    /// field of view in degrees and an image of `width` x `height` pixels.
    #[staticmethod]
    #[pyo3(signature = (eye, target, up = (0.0, 0.0, 1.0), vertical_fov_deg = 50.0, width = 64, height = 64))]
    fn look_at(
        py: Python<'_>,
        eye: [f64; 3],
        target: [f64; 3],
        up: (f64, f64, f64),
        vertical_fov_deg: f64,
        width: u32,
        height: u32,
    ) -> PyResult<Self> {
        let camera = Camera::look_at(
            Point3::from(eye),
            Point3::from(target),
            Vector3::new(up.0, up.1, up.2),
            vertical_fov_deg,
            width,
            height,
        )
        .py(py)?;
        Ok(PyCamera { inner: camera })
    }

    /// The camera from the dict `to_dict` (and a dataset manifest's `camera`) makes.
    #[staticmethod]
    fn from_dict(py: Python<'_>, camera: &Bound<'_, PyAny>) -> PyResult<Self> {
        let camera: Camera = json::from_py(py, camera, "camera")?;
        Ok(PyCamera { inner: camera })
    }

    /// The camera as a dict, as a dataset manifest stores it.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json::to_py(py, &self.inner)
    }

    /// Focal length along x (pixels).
    #[getter]
    fn fx(&self) -> f64 {
        self.inner.intrinsics.fx
    }
    /// Focal length along y (pixels).
    #[getter]
    fn fy(&self) -> f64 {
        self.inner.intrinsics.fy
    }
    /// Principal point x (pixels).
    #[getter]
    fn cx(&self) -> f64 {
        self.inner.intrinsics.cx
    }
    /// Principal point y (pixels).
    #[getter]
    fn cy(&self) -> f64 {
        self.inner.intrinsics.cy
    }
    /// Image width (pixels).
    #[getter]
    fn width(&self) -> u32 {
        self.inner.intrinsics.width
    }
    /// Image height (pixels).
    #[getter]
    fn height(&self) -> u32 {
        self.inner.intrinsics.height
    }

    /// The camera's pose in the world, a 4 x 4 float64 matrix.
    #[getter]
    fn world_from_camera<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let m = self.inner.world_from_camera.to_homogeneous();
        let rows: Vec<f64> = (0..4).flat_map(|r| (0..4).map(move |c| m[(r, c)])).collect();
        new_array(py, rows, &[4, 4])
    }

    /// World points `[3]` or `[N, 3]` to `(u, v, z)` rows of the same shape; a point at or
    /// behind the camera plane is an error naming it.
    fn project<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (rows, shape) = rows3(points, "points")?;
        let mut out = Vec::with_capacity(rows.len() * 3);
        for (i, p) in rows.iter().enumerate() {
            let (u, v, z) =
                self.inner.project(&Point3::from(*p)).py_with(py, || format!("point {i}"))?;
            out.extend([u, v, z]);
        }
        new_array(py, out, &shape)
    }

    /// `(u, v, z)` rows `[3]` or `[N, 3]` back to world points of the same shape.
    fn unproject<'py>(
        &self,
        py: Python<'py>,
        uvz: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let (rows, shape) = rows3(uvz, "uvz")?;
        let out: Vec<f64> = rows
            .iter()
            .flat_map(|[u, v, z]| {
                let p = self.inner.unproject(*u, *v, *z);
                [p.x, p.y, p.z]
            })
            .collect();
        new_array(py, out, &shape)
    }

    /// A world-frame motion `float32 [S, 10]` (x, y, z, r6, grip) in this camera's frame
    /// (u, v, z, r6, grip), as a dataset stores both.
    fn to_camera_motion<'py>(
        &self,
        py: Python<'py>,
        motion_world: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let (flat, s) = motion_rows(motion_world, "motion_world")?;
        let world = WorldMotion::from_flat(&flat, s).py(py)?;
        let camera = world.to_camera(&self.inner).py(py)?;
        new_array(py, camera.to_flat(), &[s, POSE_DIM])
    }

    /// A camera-frame motion `float32 [S, 10]` in the world; every pose must have a valid
    /// rotation.
    fn to_world_motion<'py>(
        &self,
        py: Python<'py>,
        motion: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let (flat, s) = motion_rows(motion, "motion")?;
        let motion = Motion::from_flat_unchecked(&flat, s).py(py)?;
        let world = motion.to_world(&self.inner).py(py)?;
        new_array(py, world.to_flat(), &[s, POSE_DIM])
    }

    fn __repr__(&self) -> String {
        let k = &self.inner.intrinsics;
        let t = self.inner.world_from_camera.translation.vector;
        format!(
            "Camera(fx={:.3}, fy={:.3}, cx={:.3}, cy={:.3}, width={}, height={}, eye=({:.3}, {:.3}, {:.3}))",
            k.fx, k.fy, k.cx, k.cy, k.width, k.height, t.x, t.y, t.z
        )
    }

    /// The same camera up to rounding (read-eval's `same_camera`, the test a dataset's
    /// camera must pass to be evaluated in read-sim): a camera read back from a manifest
    /// equals the one it was written with.
    fn __eq__(&self, other: &Bound<'_, PyAny>) -> bool {
        other.cast::<PyCamera>().is_ok_and(|o| read_eval::same_camera(&o.get().inner, &self.inner))
    }
}

/// The 6D rotation (the first two rows of the matrix, read-motion's convention) of each
/// rotation matrix in `matrix` (`[3, 3]` or `[..., 3, 3]`): `[6]` or `[..., 6]`.
#[pyfunction]
pub fn rot6d_from_matrix<'py>(
    py: Python<'py>,
    matrix: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (values, shape) =
        float64(matrix, "matrix", "[..., 3, 3]", |s| s.len() >= 2 && s[s.len() - 2..] == [3, 3])?;
    let mut out = Vec::with_capacity(values.len() / 9 * 6);
    for m in values.chunks_exact(9) {
        let rotation = Rotation3::from_matrix_unchecked(Matrix3::from_row_slice(m));
        out.extend(read_motion::rotation::rot6d_from_matrix(&rotation));
    }
    let mut out_shape = shape[..shape.len() - 2].to_vec();
    out_shape.push(6);
    new_array(py, out, &out_shape)
}

/// The rotation matrix of each 6D rotation in `r6` (`[6]` or `[..., 6]`), by Gram-Schmidt
/// on the two rows: `[3, 3]` or `[..., 3, 3]`. A degenerate one is an error naming it.
#[pyfunction]
pub fn matrix_from_rot6d<'py>(
    py: Python<'py>,
    r6: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
    let (values, shape) = float64(r6, "r6", "[..., 6]", |s| !s.is_empty() && s[s.len() - 1] == 6)?;
    let mut out = Vec::with_capacity(values.len() / 6 * 9);
    for (i, r) in values.chunks_exact(6).enumerate() {
        let r: [f64; 6] = r.try_into().expect("chunks of 6");
        let m =
            read_motion::rotation::matrix_from_rot6d(&r).py_with(py, || format!("r6 row {i}"))?;
        let m = m.matrix();
        out.extend((0..3).flat_map(|row| (0..3).map(move |c| m[(row, c)])));
    }
    let mut out_shape = shape[..shape.len() - 1].to_vec();
    out_shape.extend([3, 3]);
    new_array(py, out, &out_shape)
}

/// Registers the camera and rotation helpers.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyCamera>()?;
    m.add_function(wrap_pyfunction!(rot6d_from_matrix, m)?)?;
    m.add_function(wrap_pyfunction!(matrix_from_rot6d, m)?)?;
    Ok(())
}
