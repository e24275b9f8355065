//! The filter's tuning, its rate for a set of sensors, and when late readings fuse.

use hexa_model::ConfigError;

use crate::spec::{whole, SensorSpec};

/// When a late reading is fused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FusionTime {
    /// At the time it was taken (the delayed horizon; the default).
    #[default]
    WhenTaken,
    /// When it arrives, as if just taken (for comparison).
    OnArrival,
}

/// The filter's tuning: process noise and prior. The sensors' figures come from the
/// [`SensorSpec`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfSettings {
    /// White acceleration on the velocity rows, m/s²/√Hz: forces the model lacks.
    pub velocity_noise: f64,
    /// White angular acceleration on the rate rows, rad/s²/√Hz.
    pub rate_noise: f64,
    /// Random walk of the body force, N/√s.
    pub force_walk: f64,
    /// Random walk of the body moment, N m/√s.
    pub moment_walk: f64,
    /// Prior σ of position (m), velocity (m/s), attitude (rad), rates (rad/s).
    pub initial_sigma: [f64; 4],
    /// Prior σ of the body force (N) and moment (N m).
    pub initial_disturbance_sigma: [f64; 2],
    /// The χ² gate on each reading's innovation, as the normal tail it matches: a
    /// reading is refused when its NIS exceeds the χ² quantile (of its dimension) whose
    /// tail is that of `gate_sigma` σ (Wilson–Hilferty).
    pub gate_sigma: f64,
    /// When late readings are fused.
    pub fusion: FusionTime,
    /// The filter's rate, Hz (its prediction step): the IMU's samples of each period are
    /// averaged into one reading, as PX4's EKF2 does. `None`: 100 Hz where the IMU rate
    /// is a multiple of it, else the IMU rate. Every other sensor's rate must divide it.
    pub rate_hz: Option<f64>,
}

impl Default for EkfSettings {
    /// Sized for the gusts and model errors of the files in `problems/`: on them the
    /// filter is conservative, NEES 7–9 of 12, and the tracking is insensitive to halving
    /// or doubling these (docs/estimation.md).
    fn default() -> Self {
        Self {
            velocity_noise: 0.02,
            rate_noise: 0.02,
            force_walk: 0.5,
            moment_walk: 0.02,
            initial_sigma: [0.02, 0.05, 0.02, 0.02],
            initial_disturbance_sigma: [0.5, 0.02],
            gate_sigma: 5.0,
            fusion: FusionTime::WhenTaken,
            rate_hz: None,
        }
    }
}

impl EkfSettings {
    /// Checks every figure is positive and finite, the noise and σ figures at most
    /// [`crate::spec::MAX_FIGURE`] (fields `estimator.<key>`).
    ///
    /// # Errors
    /// [`ConfigError`] for the first that is not.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let figures = [
            ("velocity_noise", self.velocity_noise),
            ("rate_noise", self.rate_noise),
            ("force_walk", self.force_walk),
            ("moment_walk", self.moment_walk),
        ]
        .into_iter()
        .chain(self.initial_sigma.map(|v| ("initial_sigma", v)))
        .chain(
            self.initial_disturbance_sigma
                .map(|v| ("initial_disturbance_sigma", v)),
        );
        for (k, v) in figures {
            crate::spec::figure(&format!("estimator.{k}"), v)?;
        }
        for (k, v) in [
            ("gate_sigma", self.gate_sigma),
            ("rate", self.rate_hz.unwrap_or(1.0)),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError::new(
                    format!("estimator.{k}"),
                    format!("{v}: must be positive and finite"),
                ));
            }
        }
        Ok(())
    }
}

/// The filter's rate for these sensors and settings, Hz (see [`EkfSettings::rate_hz`]).
///
/// # Errors
/// [`ConfigError`] (`sensors.imu`, `estimator.rate`) without an IMU, or for a rate that
/// does not divide the IMU's or that another sensor's rate does not divide.
pub fn filter_rate(spec: &SensorSpec, settings: &EkfSettings) -> Result<f64, ConfigError> {
    let Some(imu) = spec.imu else {
        return Err(ConfigError::new(
            "sensors.imu",
            "missing: the filter runs at the IMU's rate",
        ));
    };
    let rate = settings.rate_hz.unwrap_or(if whole(imu.rate_hz / 100.0) {
        100.0
    } else {
        imu.rate_hz
    });
    if !whole(imu.rate_hz / rate) {
        return Err(ConfigError::new(
            "estimator.rate",
            format!("{rate} Hz: must divide the IMU rate ({} Hz)", imu.rate_hz),
        ));
    }
    for (name, r) in spec.fix_rates() {
        if !whole(rate / r) {
            return Err(ConfigError::new(
                "estimator.rate",
                format!("{rate} Hz: the {name} rate ({r} Hz) must divide it"),
            ));
        }
    }
    Ok(rate)
}

/// Readings of one sensor the gate refuses in a row before it takes them anyway.
pub const GATE_PATIENCE: usize = 10;
