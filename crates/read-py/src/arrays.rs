//! numpy at the surface: typed views of the caller's arrays with errors that name the
//! argument, its dtype and shape, and arrays handed back.

use numpy::{Element, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::error::invalid;

/// What an argument is, for an error: `"a float64 array of shape (2, 3)"` or `"a list"`.
fn describe(obj: &Bound<'_, PyAny>) -> String {
    let dtype = obj.getattr("dtype").ok().map(|d| d.to_string());
    let shape = obj.getattr("shape").ok().map(|s| s.to_string());
    match (dtype, shape) {
        (Some(dtype), Some(shape)) => format!("a {dtype} array of shape {shape}"),
        _ => format!(
            "a {}, not a numpy array",
            obj.get_type().name().map_or_else(|_| "?".into(), |n| n.to_string())
        ),
    }
}

/// `obj` as a read-only view of a `T` array whose shape `expect` accepts, without
/// copying; `what` says what is expected (`"uint8 [H, W, 3]"`). Anything else (another
/// dtype, another shape, a list) is an `InvalidInputError` naming `name`.
pub fn typed<'py, T: Element>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    what: &str,
    expect: impl Fn(&[usize]) -> bool,
) -> PyResult<PyReadonlyArrayDyn<'py, T>> {
    let py = obj.py();
    let refuse = || invalid(py, format!("{name} must be a {what} array, not {}", describe(obj)));
    let array = obj.cast::<PyArrayDyn<T>>().map_err(|_| refuse())?;
    if !expect(array.shape()) {
        return Err(refuse());
    }
    Ok(array.readonly())
}

/// `obj` converted by `numpy.asarray(obj, dtype=float64)`: for small geometric arguments
/// (points, matrices) where lists and other float dtypes are welcome.
pub fn float64<'py>(
    obj: &Bound<'py, PyAny>,
    name: &str,
    what: &str,
    expect: impl Fn(&[usize]) -> bool,
) -> PyResult<(Vec<f64>, Vec<usize>)> {
    let py = obj.py();
    let numpy = py.import("numpy")?;
    let converted = numpy
        .call_method1("asarray", (obj, numpy.getattr("float64")?))
        .map_err(|e| invalid(py, format!("{name} must be {what} numbers: {e}")))?;
    let array = typed::<f64>(&converted, name, what, expect)?;
    let shape = array.shape().to_vec();
    let values = array.as_array().iter().copied().collect();
    Ok((values, shape))
}

/// The contiguous values of a view (copied only when the caller's array is strided).
pub fn contiguous<T: Element + Copy>(array: &PyReadonlyArrayDyn<'_, T>) -> Vec<T> {
    match array.as_slice() {
        Ok(slice) => slice.to_vec(),
        Err(_) => array.as_array().iter().copied().collect(),
    }
}

/// A new numpy array of `shape` holding `values` (row-major).
pub fn new_array<'py, T: Element>(
    py: Python<'py>,
    values: Vec<T>,
    shape: &[usize],
) -> PyResult<Bound<'py, PyArrayDyn<T>>> {
    let array = ndarray::ArrayD::from_shape_vec(ndarray::IxDyn(shape), values)
        .map_err(|e| invalid(py, format!("internal shape error: {e}")))?;
    Ok(numpy::PyArray::from_owned_array(py, array))
}
