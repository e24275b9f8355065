//! `Ekf`: the extended Kalman filter a problem's sensors and `[estimator]` describe, fed
//! readings and commands from Python.

use hexa_estimation::{Ekf, Estimator, Observation};
use hexa_model::{Thrusts, NU, NX};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyReadonlyArrayDyn};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::args::{finite_time, out1, vector};
use crate::plant::{reading_from_py, stamped};
use crate::problem::PyProblem;
use crate::value_error;

/// The EKF as `track` flies it: on the controller's model and the file's sensors,
/// started at t = 0 from the file's initial estimate.
#[pyclass(module = "hexa_mpc._core", name = "Ekf")]
pub(crate) struct PyEkf {
    ekf: std::sync::Mutex<Ekf>,
}

#[pymethods]
impl PyEkf {
    #[new]
    fn new(problem: &PyProblem) -> PyResult<Self> {
        let ekf = problem.six("Ekf")?.build_ekf().map_err(value_error)?;
        Ok(Self {
            ekf: std::sync::Mutex::new(ekf),
        })
    }

    /// A reading (sensor, taken, arrives, values), as `Sensors.sample` gives them.
    fn reading(
        &mut self,
        sensor: &str,
        taken: f64,
        arrives: f64,
        values: PyReadonlyArrayDyn<'_, f64>,
    ) -> PyResult<()> {
        let r = reading_from_py(sensor, taken, arrives, &values)?;
        self.read(r.taken, r.arrives, r.what)
    }

    /// An IMU sample taken at `taken` that reaches the filter at `arrives` (s): body rates
    /// `gyro` (3, rad/s) and specific force `accel` (3, m/s²).
    fn imu(
        &mut self,
        taken: f64,
        arrives: f64,
        gyro: PyReadonlyArrayDyn<'_, f64>,
        accel: PyReadonlyArrayDyn<'_, f64>,
    ) -> PyResult<()> {
        let what = Observation::Imu {
            gyro: vector::<3>("gyro", &gyro)?,
            accel: vector::<3>("accel", &accel)?,
            samples: 1,
        };
        self.read(taken, arrives, what)
    }

    /// A fix: `sensor` one of `position`, `velocity`, `attitude` (3 values), `heading`,
    /// `baro` (1).
    fn fix(
        &mut self,
        sensor: &str,
        taken: f64,
        arrives: f64,
        values: PyReadonlyArrayDyn<'_, f64>,
    ) -> PyResult<()> {
        if matches!(sensor, "imu" | "state") {
            return Err(value_error(format!(
                "sensor: {sensor:?}: not a fix (imu() takes the IMU)"
            )));
        }
        self.reading(sensor, taken, arrives, values)
    }

    /// The command `thrusts` (6, N) sent at `t` (s).
    fn command(&mut self, t: f64, thrusts: PyReadonlyArrayDyn<'_, f64>) -> PyResult<()> {
        let u: Thrusts = vector::<NU>("thrusts", &thrusts)?;
        self.get().command(finite_time(t)?, &u);
        Ok(())
    }

    /// Rotor `rotor` (1 to 6) failed at `t` (s).
    fn rotor_failed(&mut self, t: f64, rotor: i64) -> PyResult<()> {
        let i = crate::mpc::rotor_index(rotor, hexa_model::NU)?;
        self.get().rotor_failed(finite_time(t)?, i);
        Ok(())
    }

    /// The disturbance the filter estimates now: (wind (the told wind, E), force (B, N),
    /// moment (B, N m)). What the loop tells the controller when the filter joins it,
    /// before the first step.
    #[allow(clippy::type_complexity)]
    fn disturbance<'py>(
        &mut self,
        py: Python<'py>,
    ) -> Option<(
        crate::args::Arr1<'py>,
        crate::args::Arr1<'py>,
        crate::args::Arr1<'py>,
    )> {
        self.get().disturbance().map(|d| {
            (
                out1(py, &d.wind_e),
                out1(py, &d.force_b),
                out1(py, &d.moment_b),
            )
        })
    }

    /// The estimate at `t` (s), as a dict: `state` (12), `wind` (the told wind, E),
    /// `force` (B, N), `moment` (B, N m), and the fused estimate behind it: `fused_t`,
    /// `covariance` (12 × 12), `disturbance_sigma` (6). Before any reading it is the
    /// prior, predicted; `None` once the filter's state has left the model's domain.
    fn estimate<'py>(&mut self, py: Python<'py>, t: f64) -> PyResult<Option<Bound<'py, PyDict>>> {
        let t = finite_time(t)?;
        let Some(e) = self.get().estimate(t) else {
            return Ok(None);
        };
        let d = PyDict::new(py);
        d.set_item("state", out1(py, &e.state))?;
        if let Some(dist) = e.disturbance {
            d.set_item("wind", out1(py, &dist.wind_e))?;
            d.set_item("force", out1(py, &dist.force_b))?;
            d.set_item("moment", out1(py, &dist.moment_b))?;
        }
        if let Some(f) = e.fused {
            d.set_item("fused_t", f.t)?;
            let cov = Array2::from_shape_fn((NX, NX), |(i, j)| f.cov[(i, j)]);
            d.set_item("covariance", cov.into_pyarray(py))?;
            d.set_item("disturbance_sigma", f.disturbance_sigma.to_vec())?;
        }
        Ok(Some(d))
    }
}

impl PyEkf {
    fn get(&mut self) -> &mut Ekf {
        self.ekf
            .get_mut()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// `what`, taken at `taken` and arriving at `arrives` (s), both checked.
    fn read(&mut self, taken: f64, arrives: f64, what: Observation) -> PyResult<()> {
        let r = stamped(taken, arrives, what)?;
        self.get().reading(&r).map_err(value_error)
    }
}
