//! A disturbance observer on the measured state: what offset-free control needs when the
//! state itself is measured exactly (the ideal measurement) and only the disturbance is
//! unknown.
//!
//! Between two readings of the state, `h` apart, the model predicts the next state from
//! the last one through the thrust that acted meanwhile (its [`Timeline`]: delay and lag
//! included) and the disturbance estimated so far (RK4). The
//! body force enters only the velocity rows and the moment only the rate rows, each
//! through one diagonal entry (`h/m`, `h/J`, to first order in h), so the six components
//! decouple: each is a first-order observer on its own residual,
//! `d̂ ← d̂ + (h/τ) (x − x̂)/g`, which follows a step of the disturbance with the time
//! constant τ and, with the estimate in the model's prediction and in the reference,
//! leaves no steady offset (the residual is zero only where the model with d̂ explains
//! the motion). Simpler than running the EKF on exact measurements, and what it needs:
//! no covariance, one RK4 step per reading.

use hexa_model::{
    layout::{P, U},
    Actuator, ConfigError, Disturbance, Model, State, Thrusts, Timeline, NU,
};
use nalgebra::Vector3;

use crate::reading::{Observation, Reading};
use crate::{Estimate, Estimator, ReadingError};

/// The observer (module docs). Allocation-free.
#[derive(Debug, Clone)]
pub struct DisturbanceObserver<const ROTORS: usize = NU> {
    model: Model<ROTORS>,
    time_constant: f64,
    /// The mean wind the controller was told: part of the model, not estimated.
    wind_e: Vector3<f64>,
    force: Vector3<f64>,
    moment: Vector3<f64>,
    last: Option<(f64, State)>,
    actuation: Timeline<ROTORS>,
}

impl<const ROTORS: usize> DisturbanceObserver<ROTORS> {
    /// An observer for `model` with the told wind `wind_e` and time constant
    /// `time_constant` (s), starting from no force or moment and the thrusts `command`.
    ///
    /// # Errors
    /// [`ConfigError`] (`estimator.time_constant`) for a time constant that is not
    /// positive and finite.
    pub fn new(
        model: Model<ROTORS>,
        wind_e: Vector3<f64>,
        time_constant: f64,
        command: Thrusts<ROTORS>,
    ) -> Result<Self, ConfigError> {
        if !(time_constant.is_finite() && time_constant > 0.0) {
            return Err(ConfigError::new(
                "estimator.time_constant",
                format!("{time_constant}: must be positive and finite"),
            ));
        }
        Ok(Self {
            time_constant,
            wind_e,
            force: Vector3::zeros(),
            moment: Vector3::zeros(),
            last: None,
            actuation: Timeline::new(Self::default_actuator(&model), command, 0.0),
            model,
        })
    }

    /// Commands acting as sent, without lag, within the model's limits.
    fn default_actuator(model: &Model<ROTORS>) -> Actuator {
        let p = &model.vehicle.params;
        Actuator::immediate(p.t_min, p.t_max, 1.0)
    }

    /// The same observer for commands that act as `actuator` says (delay, rotor lag,
    /// limits): it predicts through the thrust that acted between two readings.
    ///
    /// # Errors
    /// [`ConfigError`] for an actuator out of range.
    pub fn with_actuator(mut self, actuator: Actuator) -> Result<Self, ConfigError> {
        actuator.validate()?;
        let now = self.last.map_or(f64::NEG_INFINITY, |l| l.0);
        let initial = self.actuation.thrust_at(now);
        self.actuation = Timeline::new(actuator, initial, 0.0);
        Ok(self)
    }

    fn current(&self) -> Disturbance {
        Disturbance {
            wind_e: self.wind_e,
            force_b: self.force,
            moment_b: self.moment,
        }
    }
}

impl<const ROTORS: usize> Estimator<ROTORS> for DisturbanceObserver<ROTORS> {
    fn reading(&mut self, r: &Reading) -> Result<(), ReadingError> {
        let Observation::State(x) = r.what else {
            return Err(ReadingError::UnknownSensor(r.what.kind()));
        };
        if let Some((t0, x0)) = self.last {
            let h = r.taken - t0;
            if h > 0.0 {
                let d = self.current();
                // A state outside the model's domain teaches nothing: skipped.
                let pred = self
                    .actuation
                    .integrate(&self.model, &x0, &d, t0, r.taken, h);
                if let Ok(pred) = pred {
                    let gain = (h / self.time_constant).min(1.0);
                    let m = self.model.vehicle.params.m;
                    let inv_j = self.model.inverse_inertia();
                    for k in 0..3 {
                        self.force[k] += gain * (x[U + k] - pred[U + k]) * m / h;
                        self.moment[k] += gain * (x[P + k] - pred[P + k]) / (inv_j[k] * h);
                    }
                }
            }
        }
        self.last = Some((r.taken, x));
        self.actuation.forget_before(r.taken);
        Ok(())
    }

    fn command(&mut self, t: f64, thrusts: &Thrusts<ROTORS>) {
        self.actuation.send(t, thrusts);
    }

    fn rotor_failed(&mut self, t: f64, index: usize) {
        self.actuation.fail(t, index);
    }

    fn estimate(&mut self, _t: f64) -> Option<Estimate> {
        self.last.map(|(_, state)| Estimate {
            state,
            disturbance: Some(self.current()),
            fused: None,
        })
    }

    fn disturbance(&self) -> Option<Disturbance> {
        Some(self.current())
    }

    fn model(&self) -> Option<&Model<ROTORS>> {
        Some(&self.model)
    }
}
