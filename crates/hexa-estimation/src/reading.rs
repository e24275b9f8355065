//! What sensors hand over: an observation stamped with when it was taken and when it
//! arrives (their difference is the sensor's latency).

use hexa_model::State;
use nalgebra::Vector3;

/// A sensor's observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Observation {
    /// Gyroscope (body rates, B, rad/s) and accelerometer (specific force, B, m/s²).
    Imu {
        /// Body rates plus bias and noise, rad/s.
        gyro: Vector3<f64>,
        /// Specific force plus bias and noise, m/s².
        accel: Vector3<f64>,
        /// How many IMU samples this is the mean of (1 from the sensor; the filter
        /// averages the samples of each of its periods).
        samples: u32,
    },
    /// Position in E, m.
    Position(Vector3<f64>),
    /// Velocity in E, m/s.
    Velocity(Vector3<f64>),
    /// Euler angles (φ, θ, ψ), rad.
    Attitude(Vector3<f64>),
    /// Yaw ψ, rad.
    Heading(f64),
    /// Barometric altitude (z plus a drifting bias), m.
    Altitude(f64),
    /// The full state, exactly: the ideal measurement.
    State(State),
}

/// Which sensor, for statistics and outages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SensorKind {
    /// Gyroscope and accelerometer.
    Imu,
    /// Position (GNSS, motion capture).
    Position,
    /// Velocity (GNSS Doppler).
    Velocity,
    /// Attitude (motion capture).
    Attitude,
    /// Heading (magnetometer, dual-antenna GNSS).
    Heading,
    /// Barometer.
    Baro,
    /// The ideal full-state measurement.
    State,
}

impl SensorKind {
    /// Every kind, in the order statistics list them.
    pub const ALL: [SensorKind; 7] = [
        Self::Imu,
        Self::Position,
        Self::Velocity,
        Self::Attitude,
        Self::Heading,
        Self::Baro,
        Self::State,
    ];

    /// Name as in problem files and summaries.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Imu => "imu",
            Self::Position => "position",
            Self::Velocity => "velocity",
            Self::Attitude => "attitude",
            Self::Heading => "heading",
            Self::Baro => "baro",
            Self::State => "state",
        }
    }

    /// The kind of a name, if it is one.
    #[must_use]
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Components per reading.
    #[must_use]
    pub fn dim(self) -> usize {
        match self {
            Self::Imu => 6,
            Self::Position | Self::Velocity | Self::Attitude => 3,
            Self::Heading | Self::Baro => 1,
            Self::State => 12,
        }
    }
}

impl Observation {
    /// The sensor that gives it.
    #[must_use]
    pub fn kind(&self) -> SensorKind {
        match self {
            Self::Imu { .. } => SensorKind::Imu,
            Self::Position(_) => SensorKind::Position,
            Self::Velocity(_) => SensorKind::Velocity,
            Self::Attitude(_) => SensorKind::Attitude,
            Self::Heading(_) => SensorKind::Heading,
            Self::Altitude(_) => SensorKind::Baro,
            Self::State(_) => SensorKind::State,
        }
    }
}

/// An observation with its times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// When the sensor took it, s.
    pub taken: f64,
    /// When it reaches the estimator, s (`taken` + latency).
    pub arrives: f64,
    /// What it says.
    pub what: Observation,
}
