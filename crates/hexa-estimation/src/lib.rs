//! State and disturbance estimation: what the controller's side knows of the vehicle.
//!
//! - [`spec`]: the sensors as the filter knows them (rates, noise, biases, latency), with
//!   two datasheet-typical presets;
//! - [`reading`]: what a sensor hands over, stamped with when it was taken and when it
//!   arrives;
//! - [`ekf`]: an extended Kalman filter on docs/model.md's twelve states driven by the
//!   commanded thrusts, augmented with a body force and moment, the IMU's biases and the
//!   barometer's, fusing late measurements at the time they were taken;
//! - [`observer`]: a disturbance observer on the measured state, for offset-free control
//!   with the ideal measurement;
//! - [`Estimator`]: the seam the closed loop calls, with [`PassThrough`] for the ideal
//!   measurement of the full state.

pub mod ekf;
pub mod observer;
pub mod reading;
pub mod spec;

pub use ekf::{Ekf, EkfSettings, FusionTime, SensorStats, NS};
pub use observer::DisturbanceObserver;
pub use reading::{Observation, Reading, SensorKind};
pub use spec::{FixSpec, ImuSpec, ScalarSpec, SensorSpec};

use hexa_model::{Disturbance, MatA, Model, State, Thrusts, NU};
use thiserror::Error;

/// A reading an estimator cannot take.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum ReadingError {
    /// From a sensor the estimator was not set up with.
    #[error("a {} reading, but the estimator has no {} sensor in its specification", .0.name(), .0.name())]
    UnknownSensor(SensorKind),
    /// Stamped with a time that is not finite.
    #[error("a {} reading stamped with a non-finite time", .0.name())]
    NonFiniteTime(SensorKind),
}

/// What an estimator gives the controller at a control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The state to fly on, at the control step's time.
    pub state: State,
    /// The disturbance estimated with it (body force and moment); `None` for an
    /// estimator that estimates none, and the controller keeps what it was told.
    pub disturbance: Option<Disturbance>,
    /// The fused estimate behind it, for consistency checks: with delayed fusion it is
    /// older than `state` (see [`Ekf`]).
    pub fused: Option<Fused>,
}

/// The estimate at the filter's fusion time and its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fused {
    /// Its time, s.
    pub t: f64,
    /// The filter's period (prediction step), s.
    pub period: f64,
    /// The twelve vehicle states.
    pub state: State,
    /// Their covariance.
    pub cov: MatA,
    /// Body force (B, N) and moment (B, N m) estimates.
    pub disturbance: [f64; 6],
    /// Their standard deviations.
    pub disturbance_sigma: [f64; 6],
}

/// The estimator: readings in as they arrive, the commands as they are sent, an estimate
/// out at each control step. Allocation-free per call in the implementations here.
pub trait Estimator<const ROTORS: usize = NU> {
    /// A reading has arrived (at `r.arrives`, not before).
    ///
    /// # Errors
    /// [`ReadingError`] for a reading the estimator cannot take (a sensor it does not
    /// have): it is not used.
    fn reading(&mut self, r: &Reading) -> Result<(), ReadingError>;
    /// The controller sent `thrusts` at `t`. When they act, and what the rotors then
    /// give, is the estimator's actuation model's to say (its [`hexa_model::Timeline`]).
    fn command(&mut self, t: f64, thrusts: &Thrusts<ROTORS>);
    /// Rotor `index` has failed at `t`: it gives nothing from then on. Default: ignored
    /// (an estimator without an actuation model).
    fn rotor_failed(&mut self, _t: f64, _index: usize) {}
    /// The estimate for the control step at `t`; `None` when it has none yet.
    fn estimate(&mut self, t: f64) -> Option<Estimate>;
    /// What it did with each sensor's readings, for the summary.
    fn sensor_stats(&self) -> Vec<SensorStats> {
        Vec::new()
    }
    /// The disturbance it estimates now (before any reading: its prior), `None` for an
    /// estimator that estimates none. The loop sets it on the controller when it starts,
    /// so that not even the first step flies on what the controller was told instead.
    fn disturbance(&self) -> Option<Disturbance> {
        None
    }
    /// The model its disturbance estimate completes: the body force and moment it
    /// estimates are what this model, with the wind it was told, lacks to move as the
    /// vehicle does (wind, loads, and its own errors of mass, inertia or drag). `None`
    /// for an estimator that estimates none.
    fn model(&self) -> Option<&Model<ROTORS>> {
        None
    }
}

impl<const ROTORS: usize, E: Estimator<ROTORS> + ?Sized> Estimator<ROTORS> for Box<E> {
    fn reading(&mut self, r: &Reading) -> Result<(), ReadingError> {
        (**self).reading(r)
    }
    fn command(&mut self, t: f64, thrusts: &Thrusts<ROTORS>) {
        (**self).command(t, thrusts);
    }
    fn rotor_failed(&mut self, t: f64, index: usize) {
        (**self).rotor_failed(t, index);
    }
    fn estimate(&mut self, t: f64) -> Option<Estimate> {
        (**self).estimate(t)
    }
    fn sensor_stats(&self) -> Vec<SensorStats> {
        (**self).sensor_stats()
    }
    fn disturbance(&self) -> Option<Disturbance> {
        (**self).disturbance()
    }
    fn model(&self) -> Option<&Model<ROTORS>> {
        (**self).model()
    }
}

/// No estimator: the last full-state reading is the estimate (the ideal measurement).
#[derive(Debug, Clone, Copy, Default)]
pub struct PassThrough {
    last: Option<State>,
}

impl<const ROTORS: usize> Estimator<ROTORS> for PassThrough {
    fn reading(&mut self, r: &Reading) -> Result<(), ReadingError> {
        match r.what {
            Observation::State(x) => {
                self.last = Some(x);
                Ok(())
            }
            other => Err(ReadingError::UnknownSensor(other.kind())),
        }
    }
    fn command(&mut self, _t: f64, _thrusts: &Thrusts<ROTORS>) {}
    fn estimate(&mut self, _t: f64) -> Option<Estimate> {
        self.last.map(|state| Estimate {
            state,
            disturbance: None,
            fused: None,
        })
    }
}
