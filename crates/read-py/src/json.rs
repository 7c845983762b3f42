//! Library values with serde forms (manifests, cameras, outcomes) as plain Python objects
//! and back, through JSON: the same field names as the files on disk.

use pyo3::prelude::*;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::invalid;

/// `value` as dicts, lists, numbers and strings.
pub fn to_py<'py>(py: Python<'py>, value: &impl Serialize) -> PyResult<Bound<'py, PyAny>> {
    let text =
        serde_json::to_string(value).map_err(|e| invalid(py, format!("cannot serialise: {e}")))?;
    py.import("json")?.call_method1("loads", (text,))
}

/// A Python object (dicts, lists, numbers, strings) as a `T`; `name` is the argument, for
/// the error.
pub fn from_py<T: DeserializeOwned>(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
    name: &str,
) -> PyResult<T> {
    let text: String = py
        .import("json")?
        .call_method1("dumps", (obj,))
        .map_err(|e| invalid(py, format!("{name} is not JSON data: {e}")))?
        .extract()?;
    serde_json::from_str(&text).map_err(|e| invalid(py, format!("{name}: {e}")))
}
