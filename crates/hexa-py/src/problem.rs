//! `Problem` (a problem file, checked and changed by typed methods), `track` and the
//! sweep's rows.

use hexa_control::ConfigError;
use hexa_control::Weights;
use hexa_model::NX;
use hexa_sim::sweep::{self, RunRecord, Sweep, SweepSettings, MAX_RUNS, RUN_COLUMNS};
use hexa_sim::{map_problem, with_problem, AnyProblem, Problem, ProblemError};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyReadonlyArrayDyn};
use pyo3::prelude::*;

use crate::args::{count, out1, vector, Arr1, Arr2};
use crate::value_error;

/// A problem (a problem file of any rotor count the crates are built for), checked as
/// `hexa-mpc` checks it, and what its `[sweep]` table varies (a hexacopter's only:
/// sweeps fly six rotors).
#[pyclass(module = "hexa_mpc._core", name = "Problem", frozen)]
#[derive(Clone)]
pub(crate) struct PyProblem {
    pub(crate) problem: AnyProblem,
    sweep: SweepSettings,
}

impl PyProblem {
    fn of(read: Result<(AnyProblem, SweepSettings), ProblemError>) -> PyResult<Self> {
        let (problem, sweep) = read.map_err(value_error)?;
        Ok(Self { problem, sweep })
    }

    /// The hexacopter's problem, for what flies six rotors only; `what` names the caller
    /// in the error another count gets.
    pub(crate) fn six(&self, what: &str) -> PyResult<&Problem> {
        match &self.problem {
            AnyProblem::Six(p) => Ok(p),
            other => Err(value_error(format!(
                "{what}: the vehicle has {} rotors: it flies six-rotor vehicles (track, Mpc, reference and initial take 4, 8 and 12)",
                other.rotor_count()
            ))),
        }
    }

    /// The same problem changed by `f`, its sweep kept.
    fn map(&self, f: impl FnOnce(AnyProblem) -> Result<AnyProblem, ConfigError>) -> PyResult<Self> {
        Ok(Self {
            problem: f(self.problem.clone()).map_err(value_error)?,
            sweep: self.sweep.clone(),
        })
    }
}

#[pymethods]
impl PyProblem {
    #[staticmethod]
    fn load(path: std::path::PathBuf) -> PyResult<Self> {
        Self::of(sweep::load_any(&path))
    }

    /// Problem text; `name` is the default name and what errors call the file.
    #[staticmethod]
    #[pyo3(signature = (text, name = "problem"))]
    fn from_toml(text: &str, name: &str) -> PyResult<Self> {
        Self::of(sweep::parse_any(&format!("<{name}>"), text, name))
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
        with_problem!(&self.problem, p => p.name().to_string())
    }

    /// The number of rotors of the plant's vehicle: the length of the thrust vectors.
    #[getter]
    fn rotor_count(&self) -> usize {
        self.problem.rotor_count()
    }

    /// Simulated duration, s.
    #[getter]
    fn duration(&self) -> f64 {
        with_problem!(&self.problem, p => p.scenario().duration())
    }

    /// The control period, s.
    #[getter]
    fn control_period(&self) -> f64 {
        with_problem!(&self.problem, p => 1.0 / p.scenario().control_rate())
    }

    /// The same problem with another QP backend ("clarabel", "osqp", "riccati").
    fn with_solver(&self, solver: &str) -> PyResult<Self> {
        let kind = crate::args::solver(solver)?;
        self.map(|any| map_problem!(any, p => Ok(p.with_solver(kind))))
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
        self.map(|any| any.with_controller_kind(kind))
    }

    /// The reference at `t` (s): (state (12), thrusts (one per rotor)), as the controller
    /// tracks it.
    fn reference<'py>(&self, py: Python<'py>, t: f64) -> PyResult<(Arr1<'py>, Arr1<'py>)> {
        use hexa_control::Reference;
        let t = crate::args::finite_time(t)?;
        with_problem!(&self.problem, p => {
            let r = p.reference().at(t);
            Ok((out1(py, &r.x), out1(py, &r.thrusts)))
        })
    }

    /// The plant's start: (state (12), the thrusts acting (one per rotor, N)).
    #[getter]
    fn initial<'py>(&self, py: Python<'py>) -> (Arr1<'py>, Arr1<'py>) {
        with_problem!(&self.problem, p => {
            let sc = p.scenario();
            (out1(py, sc.initial()), out1(py, &sc.initial_thrusts()))
        })
    }

    fn with_horizon(&self, horizon: i64) -> PyResult<Self> {
        let horizon = count("horizon", horizon)?;
        self.map(|any| map_problem!(any, p => p.with_horizon(horizon)))
    }

    /// The same problem flown for `duration` s (at most its own).
    fn with_duration(&self, duration: f64) -> PyResult<Self> {
        self.map(|any| map_problem!(any, p => p.with_duration(duration)))
    }

    /// The same problem with the MPC's (and LQR's) stage weights: `q` (12), `r` (one per
    /// rotor).
    fn with_weights(
        &self,
        q: PyReadonlyArrayDyn<'_, f64>,
        r: PyReadonlyArrayDyn<'_, f64>,
    ) -> PyResult<Self> {
        let problem = map_problem!(self.problem.clone(), p => with_weights(p, &q, &r))?;
        Ok(Self {
            problem,
            sweep: self.sweep.clone(),
        })
    }
}

/// `p` with the stage weights `q` (12) and `r` (one per rotor).
fn with_weights<const ROTORS: usize>(
    p: Problem<ROTORS>,
    q: &PyReadonlyArrayDyn<'_, f64>,
    r: &PyReadonlyArrayDyn<'_, f64>,
) -> PyResult<Problem<ROTORS>> {
    let w = Weights::new(vector::<NX>("q", q)?, vector::<ROTORS>("r", r)?).map_err(value_error)?;
    let cfg = p.mpc_config().clone().with_weights(w);
    p.with_mpc_config(cfg).map_err(value_error)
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
    with_problem!(&problem.problem, p => {
        let out = py
            .allow_threads(|| p.run(&mut |_, _| {}))
            .map_err(|e| value_error(format!("{}: {e}", p.name())))?;
        track_answer(py, &out)
    })
}

/// A flight's outputs as Python gets them.
pub(crate) fn track_answer<'py, const ROTORS: usize>(
    py: Python<'py>,
    out: &hexa_sim::RunOutput<ROTORS>,
) -> PyResult<TrackAnswer<'py>> {
    let summary = serde_json::to_string_pretty(&out.summary).map_err(value_error)?;
    let mut header: Vec<String> = hexa_sim::log_header(ROTORS)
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
    let sweep = Sweep {
        problem: problem.six("sweep")?.clone(),
        settings: problem.sweep.clone(),
    };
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
        .allow_threads(|| sweep.fly_all(&indices, jobs, &|| {}))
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
