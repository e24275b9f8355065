//! `hexa_mpc._core`: the native half of the Python package (`python/`). A thin binding of
//! the Rust library: every value goes through the same constructors and checks as a
//! problem file or a Rust program, and every error the library reports becomes a
//! `ValueError` with the same one-line message the CLI prints. The pure-Python half
//! (`python/hexa_mpc/__init__.py`) adds keyword arguments, dicts and pandas.
//!
//! Arrays come in as float64 NumPy arrays of a fixed shape (read in place, not copied
//! element by element into Python objects) and go out as new arrays. Long calls
//! (`track`, `sweep_rows`) release the GIL.

use hexa_control::{ControlOutput, Controller, Weights};
use hexa_model::{Disturbance, Model, State, Thrusts, Vehicle, VehicleParams, NU, NX};
use hexa_sim::sweep::{self, RunRecord, Sweep, MAX_RUNS, RUN_COLUMNS};
use nalgebra::{DMatrix, SMatrix, SVector, Vector3};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArrayDyn};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

type Arr1<'py> = Bound<'py, PyArray1<f64>>;
type Arr2<'py> = Bound<'py, PyArray2<f64>>;

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

/// The entries of a float64 array of exactly `shape`, row-major, every one finite.
fn entries(name: &str, a: &PyReadonlyArrayDyn<'_, f64>, shape: &[usize]) -> PyResult<Vec<f64>> {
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

fn vector<const N: usize>(
    name: &str,
    a: &PyReadonlyArrayDyn<'_, f64>,
) -> PyResult<SVector<f64, N>> {
    Ok(SVector::from_column_slice(&entries(name, a, &[N])?))
}

fn optional3(name: &str, a: Option<&PyReadonlyArrayDyn<'_, f64>>) -> PyResult<Vector3<f64>> {
    a.map_or(Ok(Vector3::zeros()), |a| vector::<3>(name, a))
}

fn square(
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

fn out1<'py, const N: usize>(py: Python<'py>, v: &SVector<f64, N>) -> Arr1<'py> {
    v.as_slice().to_vec().into_pyarray(py)
}

fn out2<'py, const R: usize, const C: usize>(py: Python<'py>, m: &SMatrix<f64, R, C>) -> Arr2<'py> {
    Array2::from_shape_fn((R, C), |(i, j)| m[(i, j)]).into_pyarray(py)
}

fn out_dyn<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Arr2<'py> {
    Array2::from_shape_fn(m.shape(), |(i, j)| m[(i, j)]).into_pyarray(py)
}

/// The vehicle model: `f`, its analytic Jacobians, the ZOH, hover, the wrench map.
#[pyclass(module = "hexa_mpc._core", name = "Model", frozen)]
struct PyModel {
    model: Model,
}

#[pymethods]
impl PyModel {
    /// Parameters as JSON (the keys of a problem file's `[vehicle]`); none: the defaults.
    #[new]
    #[pyo3(signature = (params_json = None))]
    fn new(params_json: Option<&str>) -> PyResult<Self> {
        let params: VehicleParams = match params_json {
            Some(j) => serde_json::from_str(j).map_err(|e| value_error(format!("vehicle: {e}")))?,
            None => VehicleParams::default(),
        };
        let vehicle = Vehicle::new(params).map_err(|e| value_error(format!("vehicle: {e}")))?;
        Ok(Self {
            model: Model::new(vehicle),
        })
    }

    /// The parameters, as JSON.
    fn params_json(&self) -> String {
        serde_json::to_string(&self.model.vehicle.params).unwrap_or_default()
    }

    #[pyo3(signature = (x, thrusts, wind = None, force = None, moment = None))]
    fn f<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArrayDyn<'py, f64>,
        thrusts: PyReadonlyArrayDyn<'py, f64>,
        wind: Option<PyReadonlyArrayDyn<'py, f64>>,
        force: Option<PyReadonlyArrayDyn<'py, f64>>,
        moment: Option<PyReadonlyArrayDyn<'py, f64>>,
    ) -> PyResult<Arr1<'py>> {
        let (x, t, d) = point(&x, &thrusts, wind.as_ref(), force.as_ref(), moment.as_ref())?;
        let f = self.model.f(&x, &t, &d).map_err(value_error)?;
        Ok(out1(py, &f))
    }

    /// (A, B, Aw, E): ∂f/∂x, ∂f/∂T, ∂f/∂wind (12×3), ∂f/∂(body force, body moment) (12×6).
    #[pyo3(signature = (x, thrusts, wind = None, force = None, moment = None))]
    #[allow(clippy::type_complexity)]
    fn jacobians<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArrayDyn<'py, f64>,
        thrusts: PyReadonlyArrayDyn<'py, f64>,
        wind: Option<PyReadonlyArrayDyn<'py, f64>>,
        force: Option<PyReadonlyArrayDyn<'py, f64>>,
        moment: Option<PyReadonlyArrayDyn<'py, f64>>,
    ) -> PyResult<(Arr2<'py>, Arr2<'py>, Arr2<'py>, Arr2<'py>)> {
        let (x, t, d) = point(&x, &thrusts, wind.as_ref(), force.as_ref(), moment.as_ref())?;
        let j = self.model.jacobians(&x, &t, &d).map_err(value_error)?;
        let e = self.model.disturbance_matrix();
        Ok((
            out2(py, &j.A),
            out2(py, &j.B),
            out2(py, &j.Aw),
            out2(py, &e),
        ))
    }

    /// (Ad, Bd, drift): the zero-order hold over `dt` of the Jacobians at (x, thrusts).
    #[pyo3(signature = (x, thrusts, dt, wind = None))]
    fn discretise<'py>(
        &self,
        py: Python<'py>,
        x: PyReadonlyArrayDyn<'py, f64>,
        thrusts: PyReadonlyArrayDyn<'py, f64>,
        dt: f64,
        wind: Option<PyReadonlyArrayDyn<'py, f64>>,
    ) -> PyResult<(Arr2<'py>, Arr2<'py>, Arr1<'py>)> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(value_error(format!(
                "dt: {dt} s: must be a positive finite number"
            )));
        }
        let (x, t, d) = point(&x, &thrusts, wind.as_ref(), None, None)?;
        let j = self.model.jacobians(&x, &t, &d).map_err(value_error)?;
        let z = hexa_model::Discretiser::default().discretise(&j, dt);
        Ok((out2(py, &z.Ad), out2(py, &z.Bd), out1(py, &z.drift)))
    }

    /// (x, thrusts): hover at `position` with yaw `yaw`.
    #[pyo3(signature = (position = None, yaw = 0.0))]
    fn hover<'py>(
        &self,
        py: Python<'py>,
        position: Option<PyReadonlyArrayDyn<'py, f64>>,
        yaw: f64,
    ) -> PyResult<(Arr1<'py>, Arr1<'py>)> {
        if !yaw.is_finite() {
            return Err(value_error(format!("yaw: {yaw} rad: must be finite")));
        }
        let p = optional3("position", position.as_ref())?;
        let (x, t) = self.model.hover(p, yaw);
        Ok((out1(py, &x), out1(py, &t)))
    }

    /// The wrench map (4 × 6): (thrust, roll, pitch, yaw moment) = M · thrusts.
    fn wrench_map<'py>(&self, py: Python<'py>) -> Arr2<'py> {
        out2(py, self.model.vehicle.rotors.allocation())
    }

    /// (thrust, roll, pitch, yaw moment) of six rotor thrusts.
    fn wrench<'py>(
        &self,
        py: Python<'py>,
        thrusts: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Arr1<'py>> {
        let t = vector::<NU>("thrusts", &thrusts)?;
        Ok(out1(py, &self.model.vehicle.rotors.wrench(&t)))
    }
}

type Arg<'a, 'py> = &'a PyReadonlyArrayDyn<'py, f64>;

/// A state, thrusts and disturbance (wind in E, force and moment in B; absent: zero).
fn point(
    x: Arg<'_, '_>,
    thrusts: Arg<'_, '_>,
    wind: Option<Arg<'_, '_>>,
    force: Option<Arg<'_, '_>>,
    moment: Option<Arg<'_, '_>>,
) -> PyResult<(State, Thrusts, Disturbance)> {
    let d = Disturbance {
        wind_e: optional3("wind", wind)?,
        force_b: optional3("force", force)?,
        moment_b: optional3("moment", moment)?,
    };
    Ok((vector::<NX>("x", x)?, vector::<NU>("thrusts", thrusts)?, d))
}

/// (K, P): the LQR about hover with state weights `q` (12) and thrust weights `r` (6);
/// discrete for the ZOH at `dt` when given, continuous otherwise.
#[pyfunction]
#[pyo3(signature = (model, q, r, dt = None, yaw = 0.0))]
fn lqr<'py>(
    py: Python<'py>,
    model: &PyModel,
    q: PyReadonlyArrayDyn<'py, f64>,
    r: PyReadonlyArrayDyn<'py, f64>,
    dt: Option<f64>,
    yaw: f64,
) -> PyResult<(Arr2<'py>, Arr2<'py>)> {
    let w = Weights::new(vector::<NX>("q", &q)?, vector::<NU>("r", &r)?).map_err(value_error)?;
    let d = hexa_control::hover_lqr(&model.model, &w, yaw, dt).map_err(value_error)?;
    Ok((out2(py, &d.K), out2(py, &d.P)))
}

/// P: the stabilising solution of the discrete algebraic Riccati equation.
#[pyfunction]
fn dare<'py>(
    py: Python<'py>,
    a: PyReadonlyArrayDyn<'py, f64>,
    b: PyReadonlyArrayDyn<'py, f64>,
    q: PyReadonlyArrayDyn<'py, f64>,
    r: PyReadonlyArrayDyn<'py, f64>,
) -> PyResult<Arr2<'py>> {
    let shape = a.as_array().shape().to_vec();
    let n = shape.first().copied().unwrap_or(0);
    let m = b.as_array().shape().get(1).copied().unwrap_or(0);
    if n == 0 || m == 0 {
        return Err(value_error("A and B: need n x n and n x m with n, m >= 1"));
    }
    let a = square("A", &a, n, n)?;
    let b = square("B", &b, n, m)?;
    let q = square("Q", &q, n, n)?;
    let r = square("R", &r, m, m)?;
    let p = hexa_control::riccati::dare(&a, &b, &q, &r).map_err(value_error)?;
    Ok(out_dyn(py, &p))
}

/// A problem (a problem file and its `[sweep]` table), checked as `hexa-mpc` checks it.
#[pyclass(module = "hexa_mpc._core", name = "Problem", frozen)]
#[derive(Clone)]
struct PyProblem {
    sweep: Sweep,
}

#[pymethods]
impl PyProblem {
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        Ok(Self {
            sweep: sweep::load(&path).map_err(value_error)?,
        })
    }

    /// Problem text; `name` is the default name and what errors call the file.
    #[staticmethod]
    #[pyo3(signature = (text, name = "problem"))]
    fn from_toml(text: &str, name: &str) -> PyResult<Self> {
        Ok(Self {
            sweep: sweep::parse(&format!("<{name}>"), text, name).map_err(value_error)?,
        })
    }

    /// A problem given as JSON (what `Problem.from_dict` passes): the tables of a file.
    #[staticmethod]
    #[pyo3(signature = (json, name = "problem"))]
    fn from_json(json: &str, name: &str) -> PyResult<Self> {
        let v: serde_json::Value = serde_json::from_str(json).map_err(value_error)?;
        let text = toml::to_string(&v).map_err(|e| value_error(format!("<{name}>: {e}")))?;
        Self::from_toml(&text, name)
    }

    #[getter]
    fn name(&self) -> String {
        self.sweep.problem.name().to_string()
    }

    /// Simulated duration, s.
    #[getter]
    fn duration(&self) -> f64 {
        self.sweep.problem.scenario().duration()
    }

    /// The control period, s.
    #[getter]
    fn control_period(&self) -> f64 {
        1.0 / self.sweep.problem.scenario().control_rate()
    }

    /// The same problem with another QP backend ("clarabel", "osqp", "riccati").
    fn with_solver(&self, solver: &str) -> PyResult<Self> {
        let kind = hexa_control::SolverKind::available()
            .iter()
            .copied()
            .find(|k| k.name() == solver)
            .ok_or_else(|| {
                value_error(format!(
                    "solver: {solver:?}: not a backend this build carries"
                ))
            })?;
        self.map(|p| Ok(p.with_solver(kind)))
    }

    /// The same problem flown by another controller ("mpc", "lqr", "se3", "cascade",
    /// "open-loop").
    fn with_controller(&self, controller: &str) -> PyResult<Self> {
        use hexa_control::ControllerKind;
        let kind = ControllerKind::ALL
            .into_iter()
            .find(|k| k.name() == controller)
            .ok_or_else(|| {
                let names: Vec<_> = ControllerKind::ALL.iter().map(|k| k.name()).collect();
                value_error(format!(
                    "controller: {controller:?}: not one of {}",
                    names.join(", ")
                ))
            })?;
        self.map(|p| p.with_controller_kind(kind))
    }

    fn with_horizon(&self, horizon: i64) -> PyResult<Self> {
        let horizon = count("horizon", horizon)?;
        self.map(|p| p.with_horizon(horizon))
    }

    /// The same problem flown for `duration` s (at most its own).
    fn with_duration(&self, duration: f64) -> PyResult<Self> {
        self.map(|p| p.with_duration(duration))
    }

    /// The same problem with the MPC's (and LQR's) stage weights: `q` (12), `r` (6).
    fn with_weights(
        &self,
        q: PyReadonlyArrayDyn<'_, f64>,
        r: PyReadonlyArrayDyn<'_, f64>,
    ) -> PyResult<Self> {
        let w =
            Weights::new(vector::<NX>("q", &q)?, vector::<NU>("r", &r)?).map_err(value_error)?;
        self.map(|p| {
            let cfg = p.mpc_config().clone().with_weights(w);
            p.with_mpc_config(cfg)
        })
    }
}

impl PyProblem {
    fn map(
        &self,
        f: impl FnOnce(hexa_sim::Problem) -> Result<hexa_sim::Problem, hexa_control::ConfigError>,
    ) -> PyResult<Self> {
        let mut sweep = self.sweep.clone();
        sweep.problem = f(sweep.problem).map_err(value_error)?;
        Ok(Self { sweep })
    }
}

/// The log's word columns (`qp_status`, `flown`, `rotors`, `clipped`), by name: one
/// string per step each.
type Flags = Vec<(String, Vec<String>)>;

/// Flies `problem`'s closed loop (the GIL released): (summary as the JSON of
/// `summary.json`, the log's numeric column names, those columns as a steps × columns
/// array, and the word columns that end `log.csv`).
#[pyfunction]
fn track<'py>(
    py: Python<'py>,
    problem: &PyProblem,
) -> PyResult<(String, Vec<String>, Arr2<'py>, Flags)> {
    let p = &problem.sweep.problem;
    let out = py
        .allow_threads(|| p.run(&mut |_, _| {}))
        .map_err(|e| value_error(format!("{}: {e}", p.name())))?;
    let summary = serde_json::to_string_pretty(&out.summary).map_err(value_error)?;
    let mut header: Vec<String> = hexa_sim::log_header()
        .iter()
        .map(|s| s.to_string())
        .collect();
    if out.rows.first().is_some_and(|r| r.estimate.is_some()) {
        header.extend(hexa_sim::estimate_header().iter().map(|s| s.to_string()));
    }
    let cols = header.len();
    let mut log = Array2::<f64>::zeros((out.rows.len(), cols));
    for (i, r) in out.rows.iter().enumerate() {
        for (j, v) in r.values().into_iter().take(cols).enumerate() {
            log[(i, j)] = v;
        }
    }
    let flags = hexa_sim::run::FLAG_HEADER
        .iter()
        .enumerate()
        .map(|(j, name)| {
            let column = out.rows.iter().map(|r| r.flags()[j].clone()).collect();
            (name.to_string(), column)
        })
        .collect();
    Ok((summary, header, log.into_pyarray(py), flags))
}

/// Runs `shard` (i, n) of a `runs`-run sweep on `jobs` threads, the GIL released: the
/// rows of `runs.csv` (header first), exactly as `hexa-mpc sweep` writes them.
#[pyfunction]
#[pyo3(signature = (problem, runs, shard = (1, 1), jobs = None))]
fn sweep_rows(
    py: Python<'_>,
    problem: &PyProblem,
    runs: i64,
    shard: (i64, i64),
    jobs: Option<i64>,
) -> PyResult<Vec<String>> {
    let runs = count("runs", runs)?;
    let shard = (count("shard", shard.0)?, count("shard", shard.1)?);
    let jobs = jobs.map(|j| count("jobs", j)).transpose()?;
    if runs == 0 || runs > MAX_RUNS {
        return Err(value_error(format!(
            "runs: {runs}: must be between 1 and {MAX_RUNS}"
        )));
    }
    let (i, n) = shard;
    if n == 0 || i == 0 || i > n {
        return Err(value_error(format!("shard: ({i}, {n}): need 1 <= i <= n")));
    }
    let jobs = jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 || jobs > 1024 {
        return Err(value_error(format!(
            "jobs: {jobs}: must be between 1 and 1024"
        )));
    }
    let indices = sweep::shard_indices(runs, shard);
    let rows = py
        .allow_threads(|| problem.sweep.fly_all(&indices, jobs, &|| {}))
        .map_err(value_error)?;
    let mut out = vec![RUN_COLUMNS.join(",")];
    out.extend(rows.iter().map(RunRecord::csv_row));
    Ok(out)
}

/// The aggregate (`sweep.json`, as JSON) of `runs.csv` rows of one sweep (any shards,
/// header lines skipped): refuses a run given twice.
#[pyfunction]
fn aggregate_rows(problem: &str, control_period: f64, lines: Vec<String>) -> PyResult<String> {
    let header = RUN_COLUMNS.join(",");
    let mut rows = Vec::new();
    for (n, line) in lines.iter().enumerate().filter(|(_, l)| **l != header) {
        rows.push(
            RunRecord::parse_csv_row(line)
                .map_err(|e| value_error(format!("row {}: {e}", n + 1)))?,
        );
    }
    let rows = sweep::join_rows(rows).map_err(|k| value_error(format!("run {k} appears twice")))?;
    let agg = sweep::aggregate(problem, &rows, control_period);
    serde_json::to_string_pretty(&agg).map_err(value_error)
}

/// The controller a problem describes (its MPC, wrapped for the file's delay and rotor
/// lag as `track` flies it), stepped from Python. Usable from any thread (one at a time:
/// a second thread stepping it at once gets a `RuntimeError` from the borrow check).
#[pyclass(module = "hexa_mpc._core", name = "Mpc")]
struct PyMpc {
    /// The controller (a mutex only to be `Sync` as Python asks: the methods take it
    /// mutably, so it is never locked).
    ctl: std::sync::Mutex<Box<dyn Controller>>,
    /// The time of the last `prepare` not yet followed by its `feedback`.
    prepared: Option<f64>,
}

#[pymethods]
impl PyMpc {
    /// The MPC `problem` describes, built as `track` builds it (its controller vehicle,
    /// reference and settings, the mean wind told, the delay compensation and the lag
    /// prefilter the file asks for).
    #[new]
    fn new(problem: &PyProblem) -> PyResult<Self> {
        let p = problem
            .sweep
            .problem
            .clone()
            .with_controller_kind(hexa_control::ControllerKind::Mpc)
            .map_err(value_error)?;
        let ctl = p.build_controller().map_err(value_error)?;
        Ok(Self {
            ctl: std::sync::Mutex::new(ctl),
            prepared: None,
        })
    }

    /// One control step at time `t` (s) from state `x`: (thrusts (6), the plan's states
    /// (N+1 × 12), the plan's thrusts (N × 6), the step's statistics as JSON). The same
    /// as `prepare(t)` then `feedback(x)`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        x: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<(Arr1<'py>, Arr2<'py>, Arr2<'py>, String)> {
        let t = finite_time(t)?;
        let x: State = vector::<NX>("x", &x)?;
        self.prepared = None;
        let out = self.ctl().step(t, &x).map_err(value_error)?;
        Ok(self.answer(py, &out))
    }

    /// The real-time step's first half at `t` (s), before the state is measured: the
    /// stages linearised along the shifted plan from the predicted state, and the
    /// backend's preparation (Riccati: the whole backward recursion).
    fn prepare(&mut self, t: f64) -> PyResult<()> {
        let t = finite_time(t)?;
        self.prepared = None;
        self.ctl().prepare(t).map_err(value_error)?;
        self.prepared = Some(t);
        Ok(())
    }

    /// The second half, from the measured state `x` to the command: as `step` returns.
    #[allow(clippy::type_complexity)]
    fn feedback<'py>(
        &mut self,
        py: Python<'py>,
        x: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<(Arr1<'py>, Arr2<'py>, Arr2<'py>, String)> {
        let x: State = vector::<NX>("x", &x)?;
        let t = self
            .prepared
            .take()
            .ok_or_else(|| value_error(hexa_control::ControlError::NotPrepared))?;
        let out = self.ctl().step(t, &x).map_err(value_error)?;
        Ok(self.answer(py, &out))
    }

    #[getter]
    fn horizon(&mut self) -> usize {
        // Built as an MPC (`new`): it has a horizon.
        self.ctl().horizon().unwrap_or_default()
    }

    #[getter]
    fn backend(&mut self) -> Option<&'static str> {
        self.ctl().backend()
    }
}

impl PyMpc {
    fn ctl(&mut self) -> &mut Box<dyn Controller> {
        self.ctl
            .get_mut()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// What `step` and `feedback` return: the command, the plan, and the statistics.
    fn answer<'py>(
        &mut self,
        py: Python<'py>,
        out: &ControlOutput,
    ) -> (Arr1<'py>, Arr2<'py>, Arr2<'py>, String) {
        let (px, pu) = self.ctl().plan().unwrap_or((&[], &[]));
        let plan_x = Array2::from_shape_fn((px.len(), NX), |(k, i)| px[k][i]);
        let plan_u = Array2::from_shape_fn((pu.len(), NU), |(k, i)| pu[k][i]);
        let s = &out.stats;
        let stats = serde_json::json!({
            "qp_status": s.qp_status.map(|q| format!("{q:?}")),
            "iterations": s.iterations,
            "objective": s.objective,
            "solve_us": s.solve_us,
            "fallback": s.fallback.map(|f| format!("{f:?}")),
            "saturated": s.saturated,
            "max_slack": s.max_slack,
            "prepared_held": s.phases.backend.and_then(|b| b.prepared_held()),
            "relinearised": s.relinearised,
        });
        let thrusts: Thrusts = out.thrusts;
        (
            out1(py, &thrusts),
            plan_x.into_pyarray(py),
            plan_u.into_pyarray(py),
            stats.to_string(),
        )
    }
}

/// A count from Python, refused (as a `ValueError` naming it) unless it is not negative:
/// a Rust `usize` argument would make a negative one an `OverflowError`.
fn count(name: &str, v: i64) -> PyResult<usize> {
    usize::try_from(v).map_err(|_| value_error(format!("{name}: {v}: must not be negative")))
}

/// A step's time `t` (s), refused unless finite.
fn finite_time(t: f64) -> PyResult<f64> {
    if t.is_finite() {
        Ok(t)
    } else {
        Err(value_error(format!("t: {t} s: must be finite")))
    }
}

/// Panics on purpose: a test that a Rust panic reaches Python as an exception.
#[pyfunction]
fn _panic_for_test() {
    panic!("hexa_mpc test panic");
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyModel>()?;
    m.add_class::<PyProblem>()?;
    m.add_class::<PyMpc>()?;
    m.add_function(wrap_pyfunction!(lqr, m)?)?;
    m.add_function(wrap_pyfunction!(dare, m)?)?;
    m.add_function(wrap_pyfunction!(track, m)?)?;
    m.add_function(wrap_pyfunction!(sweep_rows, m)?)?;
    m.add_function(wrap_pyfunction!(aggregate_rows, m)?)?;
    m.add_function(wrap_pyfunction!(_panic_for_test, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
