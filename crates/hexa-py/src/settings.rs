//! `Reference`, `Weights` and `MpcConfig`: a controller described from Python in the
//! library's own checked types (no problem text), and the reference sampled.

use hexa_control::{
    Deadline, FlatnessReference, MpcConfig, Reference, Trajectory, Waypoints, Weights,
};
use hexa_model::{State, Thrusts, NU, NX};
use nalgebra::Vector3;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::args::{entries, finite_time, out1, vector};
use crate::model::PyModel;
use crate::problem::PyProblem;
use crate::value_error;

/// A reference to track: a trajectory through the flatness map of a model, with the mean
/// wind it is flown in.
#[pyclass(module = "hexa_mpc._core", name = "Reference", frozen)]
#[derive(Clone)]
pub(crate) struct PyReference {
    pub(crate) reference: FlatnessReference,
    /// The mean wind it is flown in (what a controller built on it is told), E, m/s.
    pub(crate) wind: Vector3<f64>,
}

/// `n × 3` rows of a float64 array, named `name` in errors.
fn rows3(name: &str, a: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Vec<Vector3<f64>>> {
    let n = a.as_array().shape().first().copied().unwrap_or(0);
    let v = entries(name, a, &[n, 3])?;
    Ok(v.chunks(3).map(Vector3::from_column_slice).collect())
}

#[pymethods]
impl PyReference {
    /// A `[trajectory]` table (as JSON: the keys a problem file's `[trajectory]` takes),
    /// through `model`, in the mean wind `wind` (E, m/s; none: still air).
    #[staticmethod]
    #[pyo3(signature = (model, trajectory_json, wind = None))]
    fn from_json(
        model: &PyModel,
        trajectory_json: &str,
        wind: Option<PyReadonlyArrayDyn<'_, f64>>,
    ) -> PyResult<Self> {
        let v: serde_json::Value = serde_json::from_str(trajectory_json).map_err(value_error)?;
        let text = toml::to_string(&serde_json::json!({ "trajectory": v }))
            .map_err(|e| value_error(format!("<reference>: {e}")))?;
        let t = hexa_sim::parse_trajectory("<reference>", &text).map_err(value_error)?;
        Self::of(model, t, wind)
    }

    /// Positions (`n × 3`, E, m) reached at `times` (s, increasing) with heading `yaw` or
    /// one heading per point, and where given the velocity (`n × 3`, m/s) and
    /// acceleration (`n × 3`, m/s²) at each point, followed as given (a planner's output).
    #[staticmethod]
    #[pyo3(signature = (model, times, positions, yaw = 0.0, headings = None, velocities = None, accelerations = None, wind = None))]
    #[allow(clippy::too_many_arguments)]
    fn waypoints(
        model: &PyModel,
        times: PyReadonlyArrayDyn<'_, f64>,
        positions: PyReadonlyArrayDyn<'_, f64>,
        yaw: f64,
        headings: Option<PyReadonlyArrayDyn<'_, f64>>,
        velocities: Option<PyReadonlyArrayDyn<'_, f64>>,
        accelerations: Option<PyReadonlyArrayDyn<'_, f64>>,
        wind: Option<PyReadonlyArrayDyn<'_, f64>>,
    ) -> PyResult<Self> {
        let points = rows3("positions", &positions)?;
        let n = points.len();
        let times = entries("times", &times, &[n])?;
        let headings = match headings {
            Some(h) => entries("headings", &h, &[n])?,
            None => {
                if !yaw.is_finite() {
                    return Err(value_error(format!("yaw: {yaw}: must be finite")));
                }
                vec![yaw; n]
            }
        };
        let rows = |name: &str, a: Option<PyReadonlyArrayDyn<'_, f64>>| {
            a.map(|a| {
                let r = rows3(name, &a)?;
                if r.len() != n {
                    return Err(value_error(format!(
                        "{name}: {} rows for {n} points",
                        r.len()
                    )));
                }
                Ok(r)
            })
            .transpose()
        };
        let w = Waypoints::with_derivatives(
            points,
            times,
            headings,
            rows("velocities", velocities)?,
            rows("accelerations", accelerations)?,
        )
        .map_err(value_error)?;
        Self::of(model, Trajectory::Waypoints(w), wind)
    }

    /// The reference `problem`'s controller tracks (its trajectory, controller vehicle
    /// and mean wind).
    #[staticmethod]
    fn of_problem(problem: &PyProblem) -> PyResult<Self> {
        let p = problem.six("Reference.of")?;
        Ok(Self {
            reference: p.reference(),
            wind: p.scenario().disturbance().wind_e,
        })
    }

    /// The reference at `t` (s), as a dict: `state` (12), `thrusts` (6, N), `xdot` (12,
    /// the state's rate along it), `position` (5 × 3: position, velocity, acceleration,
    /// jerk, snap, E) and `yaw` (3: heading, its rate and acceleration).
    fn at<'py>(&self, py: Python<'py>, t: f64) -> PyResult<Bound<'py, PyDict>> {
        let t = finite_time(t)?;
        let r = self.reference.at(t);
        let flat = self.reference.trajectory().sample(t);
        let d = PyDict::new(py);
        d.set_item("state", out1(py, &r.x))?;
        d.set_item("thrusts", out1(py, &r.thrusts))?;
        d.set_item("xdot", out1(py, &r.xdot))?;
        let pos = Array2::from_shape_fn((5, 3), |(k, i)| flat.pos[k][i]);
        d.set_item("position", pos.into_pyarray(py))?;
        d.set_item("yaw", flat.yaw.to_vec())?;
        Ok(d)
    }
}

impl PyReference {
    fn of(
        model: &PyModel,
        trajectory: Trajectory,
        wind: Option<PyReadonlyArrayDyn<'_, f64>>,
    ) -> PyResult<Self> {
        let wind = wind
            .map(|w| vector::<3>("wind", &w))
            .transpose()?
            .unwrap_or_else(Vector3::zeros);
        trajectory.validate().map_err(value_error)?;
        Ok(Self {
            reference: FlatnessReference::new(trajectory, model.six("Reference")?.clone(), wind),
            wind,
        })
    }
}

/// The MPC's settings, checked as `MpcConfig` checks them.
#[pyclass(module = "hexa_mpc._core", name = "MpcConfig", frozen)]
#[derive(Clone)]
pub(crate) struct PyMpcConfig {
    pub(crate) config: MpcConfig,
}

/// The stage weights `q` (12) and `r` (6); absent: the documented defaults.
pub(crate) fn weights(
    q: Option<PyReadonlyArrayDyn<'_, f64>>,
    r: Option<PyReadonlyArrayDyn<'_, f64>>,
) -> PyResult<Weights> {
    let d = Weights::interface_defaults();
    let q: State = q.map_or(Ok(*d.q()), |q| vector::<NX>("q", &q))?;
    let r: Thrusts = r.map_or(Ok(*d.r()), |r| vector::<NU>("r", &r))?;
    Weights::new(q, r).map_err(value_error)
}

#[pymethods]
impl PyMpcConfig {
    /// `horizon` stages of `period` s, weights `q` (12) and `r` (6) (absent: the
    /// documented defaults), the QP backend `solver`, and the optional bounds and deadline
    /// (tilt in rad, slew in N/s, deadline and iteration time in s).
    #[new]
    #[pyo3(signature = (horizon = 20, period = 0.02, q = None, r = None, solver = "clarabel", max_tilt = None, max_slew = None, deadline = None, iteration_time = None, verify = false))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        horizon: i64,
        period: f64,
        q: Option<PyReadonlyArrayDyn<'_, f64>>,
        r: Option<PyReadonlyArrayDyn<'_, f64>>,
        solver: &str,
        max_tilt: Option<f64>,
        max_slew: Option<f64>,
        deadline: Option<f64>,
        iteration_time: Option<f64>,
        verify: bool,
    ) -> PyResult<Self> {
        let horizon = crate::args::count("horizon", horizon)?;
        let solver = crate::args::solver(solver)?;
        if iteration_time.is_some() && deadline.is_none() {
            return Err(value_error("iteration_time: needs a deadline"));
        }
        let deadline = deadline
            .map(|d| Deadline::new(d, iteration_time))
            .transpose()
            .map_err(value_error)?;
        let config = MpcConfig::new(horizon, period, weights(q, r)?)
            .map(|c| c.with_solver(solver).with_verify(verify))
            .and_then(|c| c.with_max_tilt(max_tilt))
            .and_then(|c| c.with_max_slew(max_slew))
            .and_then(|c| c.with_deadline(deadline))
            .map_err(value_error)?;
        // A deadline shorter than one iteration is refused here, not at the first step.
        config.iteration_budget().map_err(value_error)?;
        Ok(Self { config })
    }

    #[getter]
    fn horizon(&self) -> usize {
        self.config.horizon()
    }

    #[getter]
    fn period(&self) -> f64 {
        self.config.period()
    }

    #[getter]
    fn solver(&self) -> &'static str {
        self.config.solver().name()
    }

    /// The iteration budget its deadline gives, if it has one.
    #[getter]
    fn iteration_budget(&self) -> PyResult<Option<u32>> {
        self.config.iteration_budget().map_err(value_error)
    }
}
