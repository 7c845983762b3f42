//! The exceptions: `read_rs.Error`, with `read_rs.InvalidInputError` (also a `ValueError`)
//! and `read_rs.FileError` (also an `OSError`) under it, each carrying the Rust error's
//! message with its causes.

use std::error::Error as StdError;

use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyTuple, PyType};

/// The three exception classes, made once per interpreter.
struct Types {
    error: Py<PyType>,
    invalid: Py<PyType>,
    file: Py<PyType>,
}

static TYPES: PyOnceLock<Types> = PyOnceLock::new();

fn make_type(
    py: Python<'_>,
    name: &str,
    bases: Vec<Bound<'_, PyType>>,
    doc: &str,
) -> PyResult<Py<PyType>> {
    let namespace = PyDict::new(py);
    namespace.set_item("__module__", "read_rs")?;
    namespace.set_item("__doc__", doc)?;
    let bases = PyTuple::new(py, bases)?;
    let made = py.get_type::<PyType>().call1((name, bases, namespace))?;
    Ok(made.cast_into::<PyType>()?.unbind())
}

fn types(py: Python<'_>) -> PyResult<&'static Types> {
    TYPES.get_or_try_init(py, || {
        let exception = py.get_type::<pyo3::exceptions::PyException>();
        let error = make_type(
            py,
            "Error",
            vec![exception],
            "Every error read_rs raises: the Rust library's message, with its causes.",
        )?;
        let invalid = make_type(
            py,
            "InvalidInputError",
            vec![error.bind(py).clone(), py.get_type::<pyo3::exceptions::PyValueError>()],
            "Bad input: a wrong shape, dtype or value, an invalid dataset or model, an unknown \
             task. Also a ValueError.",
        )?;
        let file = make_type(
            py,
            "FileError",
            vec![error.bind(py).clone(), py.get_type::<pyo3::exceptions::PyOSError>()],
            "A file or directory that is missing, cannot be read or written, or is in the way. \
             Also an OSError.",
        )?;
        Ok(Types { error, invalid, file })
    })
}

/// Adds `Error`, `InvalidInputError` and `FileError` to the module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let t = types(m.py())?;
    m.add("Error", t.error.bind(m.py()))?;
    m.add("InvalidInputError", t.invalid.bind(m.py()))?;
    m.add("FileError", t.file.bind(m.py()))?;
    Ok(())
}

/// Whether an error (or one of its causes) is about a file rather than its contents.
fn is_file_problem(error: &(dyn StdError + 'static)) -> bool {
    let mut next = Some(error);
    while let Some(e) = next {
        if e.is::<std::io::Error>() {
            return true;
        }
        if let Some(e) = e.downcast_ref::<read_dataset::DatasetError>()
            && matches!(
                e,
                read_dataset::DatasetError::MissingManifest { .. }
                    | read_dataset::DatasetError::MissingDirectory { .. }
                    | read_dataset::DatasetError::MissingShard { .. }
                    | read_dataset::DatasetError::AlreadyExists { .. }
            )
        {
            return true;
        }
        if let Some(e) = e.downcast_ref::<read_planner::PlannerError>()
            && matches!(
                e,
                read_planner::PlannerError::MissingFile { .. }
                    | read_planner::PlannerError::WouldReplace { .. }
                    | read_planner::PlannerError::Output(_)
                    | read_planner::PlannerError::Busy { .. }
            )
        {
            return true;
        }
        if let Some(e) = e.downcast_ref::<read_fs::FsError>()
            && matches!(e, read_fs::FsError::Locked { .. } | read_fs::FsError::NotRegular { .. })
        {
            return true;
        }
        next = e.source();
    }
    false
}

/// The error's message followed by each cause's that it does not already contain
/// (`"cannot open x: I/O on x: No such file or directory"`).
pub fn message(error: &(dyn StdError + 'static)) -> String {
    let mut text = error.to_string();
    let mut next = error.source();
    while let Some(e) = next {
        let part = e.to_string();
        if !text.contains(&part) {
            text.push_str(": ");
            text.push_str(&part);
        }
        next = e.source();
    }
    text
}

/// A Rust error as the Python exception of its kind.
pub fn to_py(py: Python<'_>, error: &(dyn StdError + 'static)) -> PyErr {
    let text = message(error);
    match types(py) {
        Ok(t) if is_file_problem(error) => PyErr::from_type(t.file.bind(py).clone(), text),
        Ok(t) => PyErr::from_type(t.invalid.bind(py).clone(), text),
        Err(e) => e,
    }
}

/// `read_rs.InvalidInputError(text)`.
pub fn invalid(py: Python<'_>, text: impl Into<String>) -> PyErr {
    match types(py) {
        Ok(t) => PyErr::from_type(t.invalid.bind(py).clone(), text.into()),
        Err(e) => e,
    }
}

/// `read_rs.FileError(text)`.
pub fn file(py: Python<'_>, text: impl Into<String>) -> PyErr {
    match types(py) {
        Ok(t) => PyErr::from_type(t.file.bind(py).clone(), text.into()),
        Err(e) => e,
    }
}

/// `read_rs.Error(text)`: neither bad input nor a file (a training that diverged, say).
pub fn other(py: Python<'_>, text: impl Into<String>) -> PyErr {
    match types(py) {
        Ok(t) => PyErr::from_type(t.error.bind(py).clone(), text.into()),
        Err(e) => e,
    }
}

/// `result.py(py)?`: a library result as a Python one.
pub trait IntoPyResult<T> {
    /// The value, or the error as its Python exception.
    fn py(self, py: Python<'_>) -> PyResult<T>;
    /// The same, with `context` before the message (`"Dataset('d'): ..."`).
    fn py_with(self, py: Python<'_>, context: impl FnOnce() -> String) -> PyResult<T>;
}

impl<T, E: StdError + 'static> IntoPyResult<T> for Result<T, E> {
    fn py(self, py: Python<'_>) -> PyResult<T> {
        self.map_err(|e| to_py(py, &e))
    }

    fn py_with(self, py: Python<'_>, context: impl FnOnce() -> String) -> PyResult<T> {
        self.map_err(|e| {
            let text = format!("{}: {}", context(), message(&e));
            match types(py) {
                Ok(t) if is_file_problem(&e) => PyErr::from_type(t.file.bind(py).clone(), text),
                Ok(t) => PyErr::from_type(t.invalid.bind(py).clone(), text),
                Err(err) => err,
            }
        })
    }
}
