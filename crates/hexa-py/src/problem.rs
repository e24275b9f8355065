//! `Problem` (a problem file, checked and changed by typed methods), `track` and the
//! sweep's rows.

use hexa_control::Weights;
use hexa_model::{NU, NX};
use hexa_sim::sweep::{self, RunRecord, Sweep, MAX_RUNS, RUN_COLUMNS};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyReadonlyArrayDyn};
use pyo3::prelude::*;

use crate::args::{count, out1, vector, Arr1, Arr2};
use crate::value_error;

/// A problem (a problem file and its `[sweep]` table), checked as `hexa-mpc` checks it.
#[pyclass(module = "hexa_mpc._core", name = "Problem", frozen)]
#[derive(Clone)]
pub(crate) struct PyProblem {
    pub(crate) sweep: Sweep,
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
        let kind = crate::args::solver(solver)?;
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

    /// The reference at `t` (s): (state (12), thrusts (6)), as the controller tracks it.
    fn reference<'py>(&self, py: Python<'py>, t: f64) -> PyResult<(Arr1<'py>, Arr1<'py>)> {
        use hexa_control::Reference;
        let t = crate::args::finite_time(t)?;
        let r = self.sweep.problem.reference().at(t);
        Ok((out1(py, &r.x), out1(py, &r.thrusts)))
    }

    /// The plant's start: (state (12), the thrusts acting (6, N)).
    #[getter]
    fn initial<'py>(&self, py: Python<'py>) -> (Arr1<'py>, Arr1<'py>) {
        let sc = self.sweep.problem.scenario();
        (out1(py, sc.initial()), out1(py, &sc.initial_thrusts()))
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
pub(crate) type Flags = Vec<(String, Vec<String>)>;

/// What `track` and `fly` return: (summary as the JSON of `summary.json`, the log's
/// numeric column names, those columns as a steps × columns array, and the word columns
/// that end `log.csv`).
pub(crate) type TrackAnswer<'py> = (String, Vec<String>, Arr2<'py>, Flags);

/// Flies `problem`'s closed loop (the GIL released): see [`TrackAnswer`].
#[pyfunction]
pub(crate) fn track<'py>(py: Python<'py>, problem: &PyProblem) -> PyResult<TrackAnswer<'py>> {
    let p = &problem.sweep.problem;
    let out = py
        .allow_threads(|| p.run(&mut |_, _| {}))
        .map_err(|e| value_error(format!("{}: {e}", p.name())))?;
    track_answer(py, &out)
}

/// A flight's outputs as Python gets them.
pub(crate) fn track_answer<'py>(
    py: Python<'py>,
    out: &hexa_sim::RunOutput,
) -> PyResult<TrackAnswer<'py>> {
    let summary = serde_json::to_string_pretty(&out.summary).map_err(value_error)?;
    let mut header: Vec<String> = hexa_sim::log_header(hexa_model::NU)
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
pub(crate) fn sweep_rows(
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
pub(crate) fn aggregate_rows(
    problem: &str,
    control_period: f64,
    lines: Vec<String>,
) -> PyResult<String> {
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
