//! State and disturbance estimation: what the controller's side knows of the vehicle.
//!
//! - [`spec`]: the sensors as the filter knows them (rates, noise, biases, latency), with
//!   two datasheet-typical presets;
//! - [`reading`]: what a sensor hands over, stamped with when it was taken and when it
//!   arrives;
//! - [`ekf`]: an extended Kalman filter on MODEL.md's twelve states driven by the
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

use hexa_model::{Disturbance, MatA, State, Thrusts};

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
pub trait Estimator {
    /// A reading has arrived (at `r.arrives`, not before).
    fn reading(&mut self, r: &Reading);
    /// The controller sent `thrusts` at `t`: they act from `t` on.
    fn command(&mut self, t: f64, thrusts: &Thrusts);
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
}

impl<E: Estimator + ?Sized> Estimator for Box<E> {
    fn reading(&mut self, r: &Reading) {
        (**self).reading(r);
    }
    fn command(&mut self, t: f64, thrusts: &Thrusts) {
        (**self).command(t, thrusts);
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
}

/// No estimator: the last full-state reading is the estimate (the ideal measurement).
#[derive(Debug, Clone, Copy, Default)]
pub struct PassThrough {
    last: Option<State>,
}

impl Estimator for PassThrough {
    fn reading(&mut self, r: &Reading) {
        if let Observation::State(x) = r.what {
            self.last = Some(x);
        }
    }
    fn command(&mut self, _t: f64, _thrusts: &Thrusts) {}
    fn estimate(&mut self, _t: f64) -> Option<Estimate> {
        self.last.map(|state| Estimate {
            state,
            disturbance: None,
            fused: None,
        })
    }
}
