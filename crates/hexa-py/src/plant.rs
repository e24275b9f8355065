//! `Plant` and `Sensors`: the simulated vehicle a problem describes and its simulated
//! sensors, stepped from Python, for loops assembled piece by piece.

use hexa_estimation::{Observation, Reading, SensorKind};
use hexa_model::{Thrusts, NU, NX};
use hexa_sim::plant::Plant;
use hexa_sim::sensors::{Sensors, SimulatedSensors};
use hexa_sim::{Event, EventKind};
use numpy::PyReadonlyArrayDyn;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::args::{finite_time, out1, vector, Arr1};
use crate::problem::PyProblem;
use crate::value_error;

/// The plant of a problem: the nonlinear model with its wind, turbulence (seeded as the
/// file says), body force and moment, rotor limits and lag, and the file's events.
#[pyclass(module = "hexa_mpc._core", name = "Plant")]
pub(crate) struct PyPlant {
    pub(crate) plant: Plant,
    events: Vec<Event>,
    next_event: usize,
    steps: usize,
    dt: f64,
}

fn thrusts(a: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<Thrusts> {
    vector::<NU>("thrusts", a)
}

#[pymethods]
impl PyPlant {
    /// The plant `problem` starts from, at t = 0.
    #[new]
    fn new(problem: &PyProblem) -> PyResult<Self> {
        let sc = problem.six("Plant")?.scenario();
        Ok(Self {
            plant: Plant::for_scenario(sc),
            events: sc.events().to_vec(),
            next_event: 0,
            steps: sc.steps_per_control(),
            dt: sc.dt(),
        })
    }

    /// The true state (12).
    #[getter]
    fn state<'py>(&self, py: Python<'py>) -> Arr1<'py> {
        out1(py, &self.plant.x)
    }

    /// The thrusts the rotors give now (6, N: the command through limits, failures, lag).
    #[getter]
    fn thrusts<'py>(&self, py: Python<'py>) -> Arr1<'py> {
        out1(py, &self.plant.thrusts)
    }

    /// The wind the vehicle last felt (mean and turbulence, E, m/s).
    #[getter]
    fn wind<'py>(&self, py: Python<'py>) -> Arr1<'py> {
        out1(py, &self.plant.wind_e)
    }

    /// What an accelerometer reads now: the specific force (B, m/s²).
    fn specific_force<'py>(&self, py: Python<'py>) -> PyResult<Arr1<'py>> {
        let a = self.plant.specific_force().map_err(value_error)?;
        Ok(out1(py, &a))
    }

    /// The file's events due by `t` (s) applied to the plant, and returned as dicts (the
    /// keys of `[[events]]`: `{"at": 8.0, "rotor_failure": 3}`, …) for the caller to tell
    /// its controller, estimator and sensors, as `track` does before its step at `t`.
    fn apply_events<'py>(&mut self, py: Python<'py>, t: f64) -> PyResult<Vec<Bound<'py, PyDict>>> {
        let t = finite_time(t)?;
        let mut out = Vec::new();
        while self.next_event < self.events.len() && self.events[self.next_event].at <= t + 1e-9 {
            let e = self.events[self.next_event];
            self.next_event += 1;
            let d = PyDict::new(py);
            d.set_item("at", e.at)?;
            match e.kind {
                EventKind::RotorFailure(i) => {
                    self.plant.healthy[i] = false;
                    d.set_item("rotor_failure", i + 1)?;
                }
                EventKind::Wind(w) => {
                    self.plant.mean_wind_e = w;
                    d.set_item("wind", out1(py, &w))?;
                }
                EventKind::Force(f) => {
                    self.plant.force_b = f;
                    d.set_item("force", out1(py, &f))?;
                }
                EventKind::Moment(m) => {
                    self.plant.moment_b = m;
                    d.set_item("moment", out1(py, &m))?;
                }
                EventKind::SensorOutage(s) => d.set_item("sensor_outage", s.name())?,
                EventKind::SensorResume(s) => d.set_item("sensor_resume", s.name())?,
            }
            out.push(d);
        }
        Ok(out)
    }

    /// One plant step (the file's `dt`) with `thrusts` (6, N) commanded.
    fn step(&mut self, thrusts: PyReadonlyArrayDyn<'_, f64>) -> PyResult<()> {
        let u = self::thrusts(&thrusts)?;
        self.plant.step(&u, self.dt).map_err(value_error)
    }

    /// One control period (the file's plant steps) with `thrusts` held.
    fn advance(&mut self, thrusts: PyReadonlyArrayDyn<'_, f64>) -> PyResult<()> {
        let u = self::thrusts(&thrusts)?;
        for _ in 0..self.steps {
            self.plant.step(&u, self.dt).map_err(value_error)?;
        }
        Ok(())
    }

    /// Rotor `rotor` (1 to 6) gives no thrust from now on.
    fn rotor_failed(&mut self, rotor: i64) -> PyResult<()> {
        let i = crate::mpc::rotor_index(rotor, hexa_model::NU)?;
        self.plant.healthy[i] = false;
        Ok(())
    }

    /// The mean wind (E, m/s), body force (B, N) and moment (B, N m) from now on, each
    /// absent zero.
    #[pyo3(signature = (wind=None, force=None, moment=None))]
    fn set_disturbance(
        &mut self,
        wind: Option<PyReadonlyArrayDyn<'_, f64>>,
        force: Option<PyReadonlyArrayDyn<'_, f64>>,
        moment: Option<PyReadonlyArrayDyn<'_, f64>>,
    ) -> PyResult<()> {
        let d = crate::args::disturbance(wind.as_ref(), force.as_ref(), moment.as_ref())?;
        self.plant.mean_wind_e = d.wind_e;
        self.plant.force_b = d.force_b;
        self.plant.moment_b = d.moment_b;
        Ok(())
    }
}

/// A reading as Python holds it: (sensor, taken, arrives, values): `imu` gyro then
/// accelerometer (6), `position`, `velocity`, `attitude` (3), `heading`, `baro` (1),
/// `state` (12).
pub(crate) type PyReading<'py> = (String, f64, f64, Arr1<'py>);

pub(crate) fn reading_to_py<'py>(py: Python<'py>, r: &Reading) -> PyReading<'py> {
    let values = r.what.values()[..r.what.kind().dim()].to_vec();
    (
        r.what.kind().name().to_string(),
        r.taken,
        r.arrives,
        numpy::PyArray1::from_vec(py, values),
    )
}

/// The reading a Python tuple describes, checked.
pub(crate) fn reading_from_py(
    sensor: &str,
    taken: f64,
    arrives: f64,
    values: &PyReadonlyArrayDyn<'_, f64>,
) -> PyResult<Reading> {
    let kind = SensorKind::from_name(sensor).ok_or_else(|| {
        let names: Vec<_> = SensorKind::ALL.iter().map(|k| k.name()).collect();
        value_error(format!(
            "sensor: {sensor:?}: not one of {}",
            names.join(", ")
        ))
    })?;
    let three = || vector::<3>("values", values);
    let one = || vector::<1>("values", values).map(|v| v[0]);
    let what = match kind {
        SensorKind::Imu => {
            let v = vector::<6>("values", values)?;
            Observation::Imu {
                gyro: v.fixed_rows::<3>(0).into_owned(),
                accel: v.fixed_rows::<3>(3).into_owned(),
                samples: 1,
            }
        }
        SensorKind::Position => Observation::Position(three()?),
        SensorKind::Velocity => Observation::Velocity(three()?),
        SensorKind::Attitude => Observation::Attitude(three()?),
        SensorKind::Heading => Observation::Heading(one()?),
        SensorKind::Baro => Observation::Altitude(one()?),
        SensorKind::State => Observation::State(vector::<NX>("values", values)?),
    };
    stamped(taken, arrives, what)
}

/// `what` stamped with when it was taken and when it arrives (s): finite, arriving no
/// earlier than taken.
pub(crate) fn stamped(taken: f64, arrives: f64, what: Observation) -> PyResult<Reading> {
    let (taken, arrives) = (finite_time(taken)?, finite_time(arrives)?);
    if arrives < taken {
        return Err(value_error(format!(
            "arrives: {arrives}: before it was taken ({taken})"
        )));
    }
    Ok(Reading {
        taken,
        arrives,
        what,
    })
}

/// The simulated sensors of a problem's `[sensors]` (noise, biases, rates, latencies,
/// seeded as the file says).
#[pyclass(module = "hexa_mpc._core", name = "Sensors")]
pub(crate) struct PySensors {
    sensors: std::sync::Mutex<SimulatedSensors>,
}

#[pymethods]
impl PySensors {
    #[new]
    fn new(problem: &PyProblem) -> PyResult<Self> {
        let e = problem
            .six("Sensors")?
            .estimation()
            .filter(|e| e.kind != hexa_sim::EstimatorKind::Observer)
            .ok_or_else(|| value_error("sensors: the problem has no [sensors]"))?;
        Ok(Self {
            sensors: std::sync::Mutex::new(SimulatedSensors::new(e.spec, e.seed)),
        })
    }

    /// The readings the sensors take of `plant` at `t` (s): a list of (sensor, taken,
    /// arrives, values); a reading reaches an estimator at `arrives`.
    fn sample<'py>(
        &mut self,
        py: Python<'py>,
        t: f64,
        plant: &PyPlant,
    ) -> PyResult<Vec<PyReading<'py>>> {
        let t = finite_time(t)?;
        let mut out = Vec::new();
        self.get()
            .sample(t, &plant.plant, &mut |r| out.push(reading_to_py(py, &r)));
        Ok(out)
    }

    /// Switches a sensor (`imu`, `position`, …) off or on, as an outage event does.
    fn set_available(&mut self, sensor: &str, available: bool) -> PyResult<()> {
        let kind = SensorKind::from_name(sensor)
            .ok_or_else(|| value_error(format!("sensor: {sensor:?}: not a sensor")))?;
        self.get().set_available(kind, available);
        Ok(())
    }
}

impl PySensors {
    fn get(&mut self) -> &mut SimulatedSensors {
        self.sensors
            .get_mut()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}
