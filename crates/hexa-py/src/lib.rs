//! `hexa_mpc._core`: the native half of the Python package (`python/`). A thin binding of
//! the Rust library: every value goes through the same constructors and checks as a
//! problem file or a Rust program, and every error the library reports becomes a
//! `ValueError` with the same one-line message the CLI prints. The pure-Python half
//! (`python/hexa_mpc/__init__.py`) adds keyword arguments, dicts and pandas.
//!
//! Arrays come in as float64 NumPy arrays of a fixed shape (read in place, not copied
//! element by element into Python objects) and go out as new arrays. Long calls
//! (`track`, `sweep_rows`) release the GIL.

//!
//! # Layout
//!
//! - `args`: arguments from Python and arrays back;
//! - `model`: `Model`, `lqr`, `dare`;
//! - `problem`: `Problem`, `track`, the sweep's rows;
//! - `fly`: a Python controller flown in the Rust loop;
//! - `mpc`: `Mpc` (any controller a problem describes);
//! - `observer`: `Observer`;
//! - `plant`: `Plant`, `Sensors`;
//! - `ekf`: `Ekf`;
//! - `settings`: `Reference`, `MpcConfig`.

mod args;
mod ekf;
mod fly;
mod model;
mod mpc;
mod observer;
mod plant;
mod problem;
mod settings;

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

/// A library error as Python's `ValueError`, with the message the CLI prints.
fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// Panics on purpose: a test that a Rust panic reaches Python as an exception.
#[pyfunction]
fn _panic_for_test() {
    panic!("hexa_mpc test panic");
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<model::PyModel>()?;
    m.add_class::<problem::PyProblem>()?;
    m.add_class::<mpc::PyMpc>()?;
    m.add_class::<observer::PyObserver>()?;
    m.add_class::<plant::PyPlant>()?;
    m.add_class::<plant::PySensors>()?;
    m.add_class::<ekf::PyEkf>()?;
    m.add_class::<settings::PyReference>()?;
    m.add_class::<settings::PyMpcConfig>()?;
    m.add_function(wrap_pyfunction!(model::lqr, m)?)?;
    m.add_function(wrap_pyfunction!(model::dare, m)?)?;
    m.add_function(wrap_pyfunction!(problem::track, m)?)?;
    m.add_function(wrap_pyfunction!(fly::fly, m)?)?;
    m.add_function(wrap_pyfunction!(problem::sweep_rows, m)?)?;
    m.add_function(wrap_pyfunction!(problem::aggregate_rows, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_for_test, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add(
        "STATE_NAMES",
        pyo3::types::PyTuple::new(m.py(), hexa_model::STATE_NAMES)?,
    )?;
    m.add(
        "THRUST_NAMES",
        pyo3::types::PyTuple::new(m.py(), hexa_model::THRUST_NAMES)?,
    )?;
    Ok(())
}
