//! Arguments from Python (float64 arrays of a fixed shape, read in place and checked
//! finite; counts; times) and arrays back to it.

use nalgebra::{DMatrix, SMatrix, SVector, Vector3};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArrayDyn};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::value_error;

pub(crate) type Arr1<'py> = Bound<'py, PyArray1<f64>>;
pub(crate) type Arr2<'py> = Bound<'py, PyArray2<f64>>;

/// The entries of a float64 array of exactly `shape`, row-major, every one finite.
pub(crate) fn entries(
    name: &str,
    a: &PyReadonlyArrayDyn<'_, f64>,
    shape: &[usize],
) -> PyResult<Vec<f64>> {
    let view = a.as_array();
    if view.shape() != shape {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape {shape:?}, got {:?}",
            view.shape()
        )));
    }
    let v: Vec<f64> = view.iter().copied().collect();
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{name}: entry {i} is {}: must be finite",
            v[i]
        )));
    }
    Ok(v)
}

pub(crate) fn vector<const N: usize>(
    name: &str,
    a: &PyReadonlyArrayDyn<'_, f64>,
) -> PyResult<SVector<f64, N>> {
    Ok(SVector::from_column_slice(&entries(name, a, &[N])?))
}

pub(crate) fn optional3(
    name: &str,
    a: Option<&PyReadonlyArrayDyn<'_, f64>>,
) -> PyResult<Vector3<f64>> {
    a.map_or(Ok(Vector3::zeros()), |a| vector::<3>(name, a))
}

pub(crate) fn square(
    name: &str,
    a: &PyReadonlyArrayDyn<'_, f64>,
    rows: usize,
    cols: usize,
) -> PyResult<DMatrix<f64>> {
    Ok(DMatrix::from_row_slice(
        rows,
        cols,
        &entries(name, a, &[rows, cols])?,
    ))
}

pub(crate) fn out1<'py, const N: usize>(py: Python<'py>, v: &SVector<f64, N>) -> Arr1<'py> {
    v.as_slice().to_vec().into_pyarray(py)
}

pub(crate) fn out2<'py, const R: usize, const C: usize>(
    py: Python<'py>,
    m: &SMatrix<f64, R, C>,
) -> Arr2<'py> {
    Array2::from_shape_fn((R, C), |(i, j)| m[(i, j)]).into_pyarray(py)
}

pub(crate) fn out_dyn<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Arr2<'py> {
    Array2::from_shape_fn(m.shape(), |(i, j)| m[(i, j)]).into_pyarray(py)
}

pub(crate) type Arg<'a, 'py> = &'a PyReadonlyArrayDyn<'py, f64>;

/// A count from Python, refused (as a `ValueError` naming it) unless it is not negative:
/// a Rust `usize` argument would make a negative one an `OverflowError`.
pub(crate) fn count(name: &str, v: i64) -> PyResult<usize> {
    usize::try_from(v).map_err(|_| value_error(format!("{name}: {v}: must not be negative")))
}

/// A step's time `t` (s), refused unless finite.
pub(crate) fn finite_time(t: f64) -> PyResult<f64> {
    if t.is_finite() {
        Ok(t)
    } else {
        Err(value_error(format!("t: {t} s: must be finite")))
    }
}

/// The disturbance of three optional 3-vectors: `wind` (E, m/s), `force` (B, N),
/// `moment` (B, N m), each absent zero.
pub(crate) fn disturbance(
    wind: Option<&PyReadonlyArrayDyn<'_, f64>>,
    force: Option<&PyReadonlyArrayDyn<'_, f64>>,
    moment: Option<&PyReadonlyArrayDyn<'_, f64>>,
) -> PyResult<hexa_model::Disturbance> {
    Ok(hexa_model::Disturbance {
        wind_e: optional3("wind", wind)?,
        force_b: optional3("force", force)?,
        moment_b: optional3("moment", moment)?,
    })
}

/// The QP backend named `name`, if this build carries it.
pub(crate) fn solver(name: &str) -> PyResult<hexa_control::SolverKind> {
    hexa_control::SolverKind::available()
        .iter()
        .copied()
        .find(|k| k.name() == name)
        .ok_or_else(|| {
            value_error(format!(
                "solver: {name:?}: not a backend this build carries"
            ))
        })
}
