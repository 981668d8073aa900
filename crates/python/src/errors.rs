//! Rust errors as Python exceptions, with the same one-line messages the CLI prints: a missing
//! file or directory is `FileNotFoundError`, input of the wrong shape, dtype or value is
//! `ValueError`, anything else (a damaged checkpoint, an engine refusing a setting) is
//! `fastlewm.FastlewmError`, a `RuntimeError`.

use std::fmt::Display;
use std::path::Path;

use pyo3::PyErr;
use pyo3::exceptions::{PyFileNotFoundError, PyRuntimeError, PyValueError};

pyo3::create_exception!(
    _fastlewm,
    FastlewmError,
    PyRuntimeError,
    "An error fastlewm's Rust core reported (a damaged file, a setting an engine refuses)."
);

/// `ValueError(msg)`: the caller's input is of the wrong shape, dtype or value.
pub fn value_error(msg: impl Display) -> PyErr {
    PyValueError::new_err(msg.to_string())
}

/// `FastlewmError(msg)`.
pub fn core_error(msg: impl Display) -> PyErr {
    FastlewmError::new_err(msg.to_string())
}

/// `FileNotFoundError` naming `path` unless it is a directory.
pub fn require_dir(path: &Path, what: &str) -> Result<(), PyErr> {
    if path.is_dir() {
        Ok(())
    } else {
        Err(PyFileNotFoundError::new_err(format!(
            "{}: {what} directory not found",
            path.display()
        )))
    }
}

/// A model's error: shapes and lengths the caller got wrong are `ValueError`.
pub fn infer_error(e: fastlewm_infer::InferError) -> PyErr {
    match e {
        fastlewm_infer::InferError::Shape(_) => value_error(e),
        other => core_error(other),
    }
}

/// An environment's error: every one is about the caller's state, goal or action.
pub fn env_error(e: fastlewm_env::EnvError) -> PyErr {
    value_error(e)
}
