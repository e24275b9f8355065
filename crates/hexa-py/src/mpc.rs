//! `Mpc`: the controller a problem describes, stepped from Python.

use hexa_control::{ControlOutput, Controller};
use hexa_model::{State, NX};
use hexa_sim::{with_controller, AnyController};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyReadonlyArrayDyn};
use pyo3::prelude::*;

use crate::args::{finite_time, out1, vector, Arr1, Arr2};
use crate::model::PyModel;
use crate::problem::PyProblem;
use crate::settings::{PyMpcConfig, PyReference};
use crate::value_error;

/// The controller a problem describes (its MPC, wrapped for the file's delay and rotor
/// lag as `track` flies it), stepped from Python. Usable from any thread (one at a time:
/// a second thread stepping it at once gets a `RuntimeError` from the borrow check).
#[pyclass(module = "hexa_mpc._core", name = "Mpc")]
pub(crate) struct PyMpc {
    /// The controller (a mutex only to be `Sync` as Python asks: the methods take it
    /// mutably, so it is never locked).
    ctl: std::sync::Mutex<AnyController>,
    /// The time of the last `prepare` not yet followed by its `feedback`.
    prepared: Option<f64>,
}

#[pymethods]
impl PyMpc {
    /// The MPC `problem` describes, built as `track` builds it (its controller vehicle,
    /// reference and settings, the mean wind told, the delay compensation and the lag
    /// prefilter the file asks for); with `own_kind`, the controller of the file's own
    /// `kind` (LQR, SE(3), cascade, …) built the same way.
    #[new]
    #[pyo3(signature = (problem, own_kind = false))]
    fn new(problem: &PyProblem, own_kind: bool) -> PyResult<Self> {
        let mut p = problem.problem.clone();
        if !own_kind {
            p = p
                .with_controller_kind(hexa_control::ControllerKind::Mpc)
                .map_err(value_error)?;
        }
        Ok(Self::of(p.build_controller().map_err(value_error)?))
    }

    /// The MPC of `model` with `config`, tracking `reference` (told its mean wind), built
    /// from the library's types: no problem file.
    #[staticmethod]
    fn from_settings(
        model: &PyModel,
        reference: &PyReference,
        config: &PyMpcConfig,
    ) -> PyResult<Self> {
        let r = reference.reference.clone();
        let wind = reference.wind;
        let mut mpc = hexa_control::Mpc::new(model.six("Mpc")?.clone(), r, config.config.clone())
            .map_err(value_error)?;
        mpc.set_wind(wind);
        Ok(Self::of(AnyController::Six(Box::new(mpc))))
    }

    /// The discrete LQR of `model` at `period` (s) with weights `q` (12) and `r` (6)
    /// (absent: the documented defaults) about hover at the reference's initial yaw,
    /// tracking `reference`.
    #[staticmethod]
    #[pyo3(signature = (model, reference, period, q = None, r = None))]
    fn lqr(
        model: &PyModel,
        reference: &PyReference,
        period: f64,
        q: Option<PyReadonlyArrayDyn<'_, f64>>,
        r: Option<PyReadonlyArrayDyn<'_, f64>>,
    ) -> PyResult<Self> {
        let w = crate::settings::weights(q, r)?;
        let wind = reference.wind;
        let reference = reference.reference.clone();
        let mut lqr = hexa_control::LqrController::new(model.six("Lqr")?, reference, &w, period)
            .map_err(value_error)?;
        lqr.set_wind(wind);
        Ok(Self::of(AnyController::Six(Box::new(lqr))))
    }

    /// One control step at time `t` (s) from state `x`: (thrusts (one per rotor), the
    /// plan's states (N+1 × 12), the plan's thrusts (N × rotors), the step's statistics
    /// as JSON). The same as `prepare(t)` then `feedback(x)`.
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
        with_controller!(self.ctl(), c => answer(py, c.as_mut(), t, &x))
    }

    /// The real-time step's first half at `t` (s), before the state is measured: the
    /// stages linearised along the shifted plan from the predicted state, and the
    /// backend's preparation (Riccati: the whole backward recursion).
    fn prepare(&mut self, t: f64) -> PyResult<()> {
        let t = finite_time(t)?;
        self.prepared = None;
        with_controller!(self.ctl(), c => c.prepare(t)).map_err(value_error)?;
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
        with_controller!(self.ctl(), c => answer(py, c.as_mut(), t, &x))
    }

    /// Rotor `rotor` (1 to the rotor count, as problem files number them) gives no thrust
    /// from now on: the MPC plans with its bounds at zero from its next step, as `track`
    /// tells it at a `rotor_failure` event (before that step).
    fn rotor_failed(&mut self, rotor: i64) -> PyResult<()> {
        let i = rotor_index(rotor, self.ctl().rotor_count())?;
        with_controller!(self.ctl(), c => c.rotor_failed(i));
        self.prepared = None;
        Ok(())
    }

    /// The number of rotors the controller commands: the length of its thrusts.
    #[getter]
    fn rotor_count(&mut self) -> usize {
        self.ctl().rotor_count()
    }

    /// The disturbance the MPC plans with from its next step, in place of the one it was
    /// told (a problem's mean wind): `wind` (E, m/s), `force` (B, N), `moment` (B, N m),
    /// each absent zero, as an estimator's disturbance is told in `track`.
    #[pyo3(signature = (wind=None, force=None, moment=None))]
    fn set_disturbance(
        &mut self,
        wind: Option<PyReadonlyArrayDyn<'_, f64>>,
        force: Option<PyReadonlyArrayDyn<'_, f64>>,
        moment: Option<PyReadonlyArrayDyn<'_, f64>>,
    ) -> PyResult<()> {
        let d = crate::args::disturbance(wind.as_ref(), force.as_ref(), moment.as_ref())?;
        self.prepared = None;
        with_controller!(self.ctl(), c => c.set_disturbance(&d));
        Ok(())
    }

    #[getter]
    fn horizon(&mut self) -> usize {
        // Built as an MPC (`new`): it has a horizon.
        with_controller!(self.ctl(), c => c.horizon()).unwrap_or_default()
    }

    #[getter]
    fn backend(&mut self) -> Option<&'static str> {
        with_controller!(self.ctl(), c => c.backend())
    }

    /// The controller's name (`mpc`, `lqr`, …).
    #[getter]
    fn name(&mut self) -> &'static str {
        with_controller!(self.ctl(), c => c.name())
    }
}

/// The 0-based index of rotor `rotor`, numbered 1 to `rotors` as problem files number
/// them.
pub(crate) fn rotor_index(rotor: i64, rotors: usize) -> PyResult<usize> {
    usize::try_from(rotor)
        .ok()
        .filter(|r| (1..=rotors).contains(r))
        .map(|r| r - 1)
        .ok_or_else(|| value_error(format!("rotor: {rotor}: must be within 1..{rotors}")))
}

/// One step of `ctl` at `t` from `x`: the command, the plan, and the statistics, as
/// `step` and `feedback` return them.
fn answer<'py, const ROTORS: usize>(
    py: Python<'py>,
    ctl: &mut dyn Controller<ROTORS>,
    t: f64,
    x: &State,
) -> PyResult<(Arr1<'py>, Arr2<'py>, Arr2<'py>, String)> {
    let out: ControlOutput<ROTORS> = ctl.step(t, x).map_err(value_error)?;
    let (px, pu) = ctl.plan().unwrap_or((&[], &[]));
    let plan_x = Array2::from_shape_fn((px.len(), NX), |(k, i)| px[k][i]);
    let plan_u = Array2::from_shape_fn((pu.len(), ROTORS), |(k, i)| pu[k][i]);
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
        "qp_path": s.phases.backend.and_then(|b| b.path()).map(|p| p.name()),
        "deadline_exit": s.deadline_exit,
        "kkt_residual": s.kkt_residual,
        "relinearised": s.relinearised,
        "active_changes": s.active_changes,
    });
    Ok((
        out1(py, &out.thrusts),
        plan_x.into_pyarray(py),
        plan_u.into_pyarray(py),
        stats.to_string(),
    ))
}

impl PyMpc {
    fn of(ctl: AnyController) -> Self {
        Self {
            ctl: std::sync::Mutex::new(ctl),
            prepared: None,
        }
    }

    fn ctl(&mut self) -> &mut AnyController {
        self.ctl
            .get_mut()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}
