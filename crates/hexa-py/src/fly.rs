//! `fly`: a controller written in Python flown inside the Rust closed loop, with the
//! problem's plant, sensors, estimator, delay and events.

use hexa_control::{
    ConfigError, ControlError, ControlOutput, Controller, FlatnessReference, Reference,
    ThrustLimits,
};
use hexa_model::{Disturbance, State, Thrusts, NU};
use nalgebra::Vector3;
use numpy::PyReadonlyArrayDyn;
use pyo3::prelude::*;

use crate::args::{out1, vector};
use crate::problem::{track_answer, PyProblem, TrackAnswer};
use crate::value_error;

/// A Python object with `step(t, x) -> thrusts`, and optionally `prepare(t)`,
/// `rotor_failed(rotor)` (1 to 6) and `set_disturbance(wind, force, moment)`, as a
/// [`Controller`]. Its first exception stops the loop (the run ends there, as a
/// controller error does) and is raised again when the run returns.
struct PyController {
    obj: Py<PyAny>,
    /// `numpy.asarray`, looked up once rather than on every step.
    asarray: Py<PyAny>,
    reference: FlatnessReference,
    limits: ThrustLimits,
    raised: Option<PyErr>,
}

impl PyController {
    fn stop(&mut self, method: &str, e: PyErr) -> ControlError {
        let msg = e.to_string();
        self.raised.get_or_insert(e);
        ConfigError::new(format!("controller.{method}"), msg).into()
    }

    /// Calls `method` if the object has it.
    fn call_optional(
        &mut self,
        method: &str,
        args: impl for<'py> FnOnce(Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyTuple>>,
    ) {
        if self.raised.is_some() {
            return;
        }
        let result = Python::with_gil(|py| -> PyResult<()> {
            let obj = self.obj.bind(py);
            if obj.hasattr(method)? {
                obj.call_method1(method, args(py)?)?;
            }
            Ok(())
        });
        if let Err(e) = result {
            self.raised.get_or_insert(e);
        }
    }
}

impl Controller for PyController {
    fn prepare(&mut self, t: f64) -> Result<(), ControlError> {
        self.call_optional("prepare", |py| pyo3::types::PyTuple::new(py, [t]));
        match self.raised.take() {
            Some(e) => Err(self.stop("prepare", e)),
            None => Ok(()),
        }
    }

    fn step(&mut self, t: f64, x: &State) -> Result<ControlOutput, ControlError> {
        let answer = Python::with_gil(|py| -> PyResult<Thrusts> {
            let r = self.obj.bind(py).call_method1("step", (t, out1(py, x)))?;
            let a = self.asarray.bind(py).call1((r, "float64"))?;
            let a: PyReadonlyArrayDyn<'_, f64> = a.extract()?;
            vector::<NU>("step(t, x)'s thrusts", &a)
        });
        let thrusts = answer.map_err(|e| self.stop("step", e))?;
        if let Some(i) = thrusts.iter().position(|v| !v.is_finite()) {
            return Err(ConfigError::new(
                "controller.step",
                format!("thrust {} is {}: must be finite", i + 1, thrusts[i]),
            )
            .into());
        }
        Ok(self.limits.output(t, thrusts, self.reference.at(t)))
    }

    fn rotor_failed(&mut self, index: usize) {
        self.limits.fail(index);
        self.reference.set_healthy(self.limits.healthy());
        let rotor = index + 1;
        self.call_optional("rotor_failed", |py| pyo3::types::PyTuple::new(py, [rotor]));
    }

    fn set_wind(&mut self, wind_e: Vector3<f64>) {
        self.set_disturbance(&Disturbance {
            wind_e,
            ..Disturbance::none()
        });
    }

    fn set_disturbance(&mut self, d: &Disturbance) {
        self.reference.set_disturbance(d);
        let d = *d;
        self.call_optional("set_disturbance", move |py| {
            pyo3::types::PyTuple::new(
                py,
                [
                    out1(py, &d.wind_e).into_any(),
                    out1(py, &d.force_b).into_any(),
                    out1(py, &d.moment_b).into_any(),
                ],
            )
        });
    }

    fn name(&self) -> &'static str {
        "python"
    }
}

/// Flies `controller` (a Python object with `step(t, x) -> thrusts`) through `problem`'s
/// closed loop in Rust, with the file's plant, sensors, estimator, delay and events: what
/// `track` returns. The GIL is released between the controller's calls.
#[pyfunction]
pub(crate) fn fly<'py>(
    py: Python<'py>,
    problem: &PyProblem,
    controller: Py<PyAny>,
) -> PyResult<TrackAnswer<'py>> {
    let p = problem.six("fly")?;
    if !controller.bind(py).hasattr("step")? {
        return Err(value_error("controller: has no step(t, x) method"));
    }
    let v = p.controller_vehicle();
    let mut ctl = PyController {
        obj: controller,
        asarray: py.import("numpy")?.getattr("asarray")?.unbind(),
        reference: p.reference(),
        limits: ThrustLimits::new(v.params.t_min, v.params.t_max),
        raised: None,
    };
    let out = py
        .allow_threads(|| p.run_with(&mut ctl, &mut |_, _| {}))
        .map_err(|e| value_error(format!("{}: {e}", p.name())))?;
    if let Some(e) = ctl.raised.take() {
        return Err(e);
    }
    track_answer(py, &out)
}
