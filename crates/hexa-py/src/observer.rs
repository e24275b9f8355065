//! `Observer`: the disturbance observer a problem describes, fed the measured state and
//! the commands from Python, as `track` feeds it with `[estimator] kind = "observer"`.

use hexa_estimation::{DisturbanceObserver, Estimator, Observation, Reading};
use hexa_model::{State, Thrusts, NU, NX};
use pyo3::prelude::*;

use crate::args::{finite_time, out1, vector, Arr1};
use crate::problem::PyProblem;
use crate::value_error;

/// The disturbance observer (body force and moment from the measured state's motion
/// against the model's), for offset-free control of a vehicle stepped outside hexa-mpc.
#[pyclass(module = "hexa_mpc._core", name = "Observer")]
pub(crate) struct PyObserver {
    observer: std::sync::Mutex<DisturbanceObserver>,
}

#[pymethods]
impl PyObserver {
    /// The observer of `problem` (its `[estimator]` time constant if it asks for the
    /// observer, else the default), on the controller's model, told the mean wind.
    #[new]
    fn new(problem: &PyProblem) -> PyResult<Self> {
        let o = problem
            .six("Observer")?
            .build_observer()
            .map_err(value_error)?;
        Ok(Self {
            observer: std::sync::Mutex::new(o),
        })
    }

    /// The state `x` (12) measured at `t` (s).
    fn measure(&mut self, t: f64, x: numpy::PyReadonlyArrayDyn<'_, f64>) -> PyResult<()> {
        let t = finite_time(t)?;
        let x: State = vector::<NX>("x", &x)?;
        let r = Reading {
            taken: t,
            arrives: t,
            what: Observation::State(x),
        };
        self.get().reading(&r).map_err(value_error)
    }

    /// The command `thrusts` (6, N) sent at `t` (s).
    fn command(&mut self, t: f64, thrusts: numpy::PyReadonlyArrayDyn<'_, f64>) -> PyResult<()> {
        let t = finite_time(t)?;
        let u: Thrusts = vector::<NU>("thrusts", &thrusts)?;
        self.get().command(t, &u);
        Ok(())
    }

    /// Rotor `rotor` (1 to 6) failed at `t` (s).
    fn rotor_failed(&mut self, t: f64, rotor: i64) -> PyResult<()> {
        let i = crate::mpc::rotor_index(rotor, hexa_model::NU)?;
        self.get().rotor_failed(finite_time(t)?, i);
        Ok(())
    }

    /// The estimate at `t` (s): (force (3, B, N), moment (3, B, N m)); `None` before the
    /// first measurement.
    fn estimate<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
    ) -> PyResult<Option<(Arr1<'py>, Arr1<'py>)>> {
        let t = finite_time(t)?;
        Ok(self
            .get()
            .estimate(t)
            .and_then(|e| e.disturbance)
            .map(|d| (out1(py, &d.force_b), out1(py, &d.moment_b))))
    }
}

impl PyObserver {
    fn get(&mut self) -> &mut DisturbanceObserver {
        self.observer
            .get_mut()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}
