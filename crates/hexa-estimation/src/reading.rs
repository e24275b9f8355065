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
    /// Its values in a flat array, the first `kind().dim()` of 12 (the IMU's: gyroscope,
    /// then accelerometer); the rest zero. The order interfaces hand readings over in.
    #[must_use]
    pub fn values(&self) -> [f64; 12] {
        let mut out = [0.0; 12];
        let mut put = |v: &[f64]| out[..v.len()].copy_from_slice(v);
        match self {
            Self::Imu { gyro, accel, .. } => {
                put(&[gyro[0], gyro[1], gyro[2], accel[0], accel[1], accel[2]]);
            }
            Self::Position(v) | Self::Velocity(v) | Self::Attitude(v) => put(v.as_slice()),
            Self::Heading(v) | Self::Altitude(v) => put(&[*v]),
            Self::State(x) => put(x.as_slice()),
        }
        out
    }

    /// The observation of `kind` with the values of [`Self::values`] (an IMU reading of
    /// one sample); `None` unless there are `kind.dim()` of them.
    #[must_use]
    pub fn from_values(kind: SensorKind, v: &[f64]) -> Option<Self> {
        if v.len() != kind.dim() {
            return None;
        }
        let v3 = || Vector3::new(v[0], v[1], v[2]);
        Some(match kind {
            SensorKind::Imu => Self::Imu {
                gyro: v3(),
                accel: Vector3::new(v[3], v[4], v[5]),
                samples: 1,
            },
            SensorKind::Position => Self::Position(v3()),
            SensorKind::Velocity => Self::Velocity(v3()),
            SensorKind::Attitude => Self::Attitude(v3()),
            SensorKind::Heading => Self::Heading(v[0]),
            SensorKind::Baro => Self::Altitude(v[0]),
            SensorKind::State => Self::State(State::from_column_slice(v)),
        })
    }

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

#[cfg(test)]
mod tests {
    use super::*;

    /// Every kind's observation to its flat values and back, the values in the documented
    /// order; a wrong count refused.
    #[test]
    fn an_observation_goes_to_its_values_and_back() {
        let x = State::from_fn(|i, _| i as f64 + 0.5);
        let all = [
            Observation::Imu {
                gyro: Vector3::new(1.0, 2.0, 3.0),
                accel: Vector3::new(4.0, 5.0, 6.0),
                samples: 1,
            },
            Observation::Position(Vector3::new(-1.0, 0.5, 7.0)),
            Observation::Velocity(Vector3::new(0.1, 0.2, 0.3)),
            Observation::Attitude(Vector3::new(0.01, -0.02, 1.5)),
            Observation::Heading(0.7),
            Observation::Altitude(4.9),
            Observation::State(x),
        ];
        for o in all {
            let kind = o.kind();
            let v = o.values();
            assert!(v[kind.dim()..].iter().all(|&x| x == 0.0), "{kind:?}");
            assert_eq!(Observation::from_values(kind, &v[..kind.dim()]), Some(o));
            assert_eq!(Observation::from_values(kind, &v[..kind.dim() - 1]), None);
        }
        let imu = all[0].values();
        assert_eq!(imu[..6], [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    }
}
