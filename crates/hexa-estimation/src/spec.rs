//! The sensors as the filter knows them: rates, noise, biases, latency. The simulated
//! sensors draw their errors from the same figures, so a filter told the truth about its
//! sensors can be checked for consistency.
//!
//! Noise of a sampled sensor is given as a density `n` (unit/√Hz); at a rate `f` each
//! sample's standard deviation is `n √f`. A bias random walk of intensity `q`
//! (unit/√s) moves by `q √Δt` in `Δt`.

use hexa_model::ConfigError;
use nalgebra::Vector3;

/// Gyroscope and accelerometer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSpec {
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Gyro white-noise density, rad/s/√Hz.
    pub gyro_noise_density: f64,
    /// Gyro bias random walk, rad/s/√s.
    pub gyro_bias_walk: f64,
    /// Gyro bias at the start, rad/s (the filter starts from zero: its prior σ is
    /// `gyro_bias_sigma`).
    pub gyro_bias: Vector3<f64>,
    /// Prior standard deviation of the gyro bias, rad/s.
    pub gyro_bias_sigma: f64,
    /// Accelerometer white-noise density, m/s²/√Hz.
    pub accel_noise_density: f64,
    /// Accelerometer bias random walk, m/s²/√s.
    pub accel_bias_walk: f64,
    /// Accelerometer bias at the start, m/s².
    pub accel_bias: Vector3<f64>,
    /// Prior standard deviation of the accelerometer bias, m/s².
    pub accel_bias_sigma: f64,
}

/// A three-axis fix: position (m, E), velocity (m/s, E) or attitude (rad, φ θ ψ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixSpec {
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Standard deviation per axis.
    pub sigma: Vector3<f64>,
    /// Time from taking to arrival, s.
    pub latency_s: f64,
}

/// A scalar: heading (rad) or barometric altitude (m, with a drifting bias).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScalarSpec {
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Standard deviation.
    pub sigma: f64,
    /// Time from taking to arrival, s.
    pub latency_s: f64,
    /// Bias random walk, unit/√s (0: no bias).
    pub bias_walk: f64,
}

/// A vehicle's sensors. Without an IMU there is nothing to run a filter at its rate:
/// [`SensorSpec::validate`] refuses that.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorSpec {
    /// Gyroscope and accelerometer.
    pub imu: Option<ImuSpec>,
    /// Position (GNSS, motion capture).
    pub position: Option<FixSpec>,
    /// Velocity (GNSS Doppler).
    pub velocity: Option<FixSpec>,
    /// Attitude (motion capture).
    pub attitude: Option<FixSpec>,
    /// Heading (magnetometer, dual-antenna GNSS).
    pub heading: Option<ScalarSpec>,
    /// Barometric altitude.
    pub baro: Option<ScalarSpec>,
}

/// A MEMS IMU of the BMI088 class at `rate_hz` (docs/estimation.md: figures and sources): gyro
/// 0.014 °/s/√Hz, accelerometer 175 µg/√Hz, biases of a few mrad/s and tens of mg,
/// slow bias walks.
#[must_use]
pub fn mems_imu(rate_hz: f64) -> ImuSpec {
    ImuSpec {
        rate_hz,
        gyro_noise_density: 2.4e-4,
        gyro_bias_walk: 1e-4,
        gyro_bias: Vector3::new(3e-3, -2e-3, 1.5e-3),
        gyro_bias_sigma: 5e-3,
        accel_noise_density: 1.7e-3,
        accel_bias_walk: 1e-3,
        accel_bias: Vector3::new(0.08, -0.05, 0.1),
        accel_bias_sigma: 0.15,
    }
}

impl SensorSpec {
    /// Motion capture: pose at 100 Hz with 1 mm and 0.1° noise and 4 ms latency, and the
    /// IMU at `imu_rate_hz` (the plant rate).
    #[must_use]
    pub fn mocap(imu_rate_hz: f64) -> Self {
        Self {
            imu: Some(mems_imu(imu_rate_hz)),
            position: Some(FixSpec {
                rate_hz: 100.0,
                sigma: Vector3::repeat(1e-3),
                latency_s: 0.004,
            }),
            attitude: Some(FixSpec {
                rate_hz: 100.0,
                sigma: Vector3::repeat(0.1_f64.to_radians()),
                latency_s: 0.004,
            }),
            ..Self::default()
        }
    }

    /// RTK GNSS and IMU: position (1 cm horizontal, 2 cm vertical) and Doppler velocity
    /// (5 cm/s) at 10 Hz with 50 ms latency, dual-antenna heading (0.4°) at 10 Hz with
    /// the same latency, a barometer at 50 Hz (10 cm, bias walking 1 cm/√s, 20 ms), and
    /// the IMU at `imu_rate_hz`.
    #[must_use]
    pub fn gnss_imu(imu_rate_hz: f64) -> Self {
        Self {
            imu: Some(mems_imu(imu_rate_hz)),
            position: Some(FixSpec {
                rate_hz: 10.0,
                sigma: Vector3::new(0.01, 0.01, 0.02),
                latency_s: 0.05,
            }),
            velocity: Some(FixSpec {
                rate_hz: 10.0,
                sigma: Vector3::repeat(0.05),
                latency_s: 0.05,
            }),
            heading: Some(ScalarSpec {
                rate_hz: 10.0,
                sigma: 0.4_f64.to_radians(),
                latency_s: 0.05,
                bias_walk: 0.0,
            }),
            baro: Some(ScalarSpec {
                rate_hz: 50.0,
                sigma: 0.1,
                latency_s: 0.02,
                bias_walk: 0.01,
            }),
            ..Self::default()
        }
    }

    /// A preset by name: `"mocap"` or `"gnss_imu"`.
    #[must_use]
    pub fn preset(name: &str, imu_rate_hz: f64) -> Option<Self> {
        match name {
            "mocap" => Some(Self::mocap(imu_rate_hz)),
            "gnss_imu" => Some(Self::gnss_imu(imu_rate_hz)),
            _ => None,
        }
    }

    /// The rates of the sensors other than the IMU, Hz, with their names.
    #[must_use]
    pub fn fix_rates(&self) -> Vec<(&'static str, f64)> {
        [
            ("position", self.position.map(|s| s.rate_hz)),
            ("velocity", self.velocity.map(|s| s.rate_hz)),
            ("attitude", self.attitude.map(|s| s.rate_hz)),
            ("heading", self.heading.map(|s| s.rate_hz)),
            ("baro", self.baro.map(|s| s.rate_hz)),
        ]
        .into_iter()
        .filter_map(|(n, r)| r.map(|r| (n, r)))
        .collect()
    }

    /// The largest latency of any sensor, s.
    #[must_use]
    pub fn max_latency(&self) -> f64 {
        [
            self.position.map(|s| s.latency_s),
            self.velocity.map(|s| s.latency_s),
            self.attitude.map(|s| s.latency_s),
            self.heading.map(|s| s.latency_s),
            self.baro.map(|s| s.latency_s),
        ]
        .into_iter()
        .flatten()
        .fold(0.0, f64::max)
    }

    /// Checks the figures against a plant step `dt` (s): an IMU whose rate divides the
    /// plant rate, every other rate dividing the IMU's, latencies whole IMU periods,
    /// noise positive and finite. Fields are named `sensors.<sensor>.<key>`.
    ///
    /// # Errors
    /// [`ConfigError`] for the first figure that is wrong.
    pub fn validate(&self, dt: f64) -> Result<(), ConfigError> {
        let Some(imu) = &self.imu else {
            return Err(ConfigError::new(
                "sensors.imu",
                "missing: the estimator runs at the IMU's rate, so sensors need an IMU",
            ));
        };
        let plant_rate = 1.0 / dt;
        check_rate(
            "sensors.imu.rate",
            imu.rate_hz,
            plant_rate,
            "the plant rate",
        )?;
        for (key, v) in [
            ("gyro_noise_density", imu.gyro_noise_density),
            ("accel_noise_density", imu.accel_noise_density),
            ("gyro_bias_sigma", imu.gyro_bias_sigma),
            ("accel_bias_sigma", imu.accel_bias_sigma),
        ] {
            figure(&format!("sensors.imu.{key}"), v)?;
        }
        for (key, v) in [
            ("gyro_bias_walk", imu.gyro_bias_walk),
            ("accel_bias_walk", imu.accel_bias_walk),
        ] {
            non_negative(&format!("sensors.imu.{key}"), v)?;
            small(&format!("sensors.imu.{key}"), v)?;
        }
        for (key, b) in [("gyro_bias", imu.gyro_bias), ("accel_bias", imu.accel_bias)] {
            if let Some(v) = b.iter().find(|v| !v.is_finite()) {
                return Err(ConfigError::new(
                    format!("sensors.imu.{key}"),
                    format!("{v}: must be finite"),
                ));
            }
            for v in b.iter() {
                small(&format!("sensors.imu.{key}"), *v)?;
            }
        }
        let imu_period = 1.0 / imu.rate_hz;
        let fixes = [
            ("position", self.position),
            ("velocity", self.velocity),
            ("attitude", self.attitude),
        ];
        for (name, f) in fixes {
            let Some(f) = f else { continue };
            check_rate(
                &format!("sensors.{name}.rate"),
                f.rate_hz,
                imu.rate_hz,
                "the IMU rate",
            )?;
            for v in f.sigma.iter() {
                figure(&format!("sensors.{name}.sigma"), *v)?;
            }
            check_latency(&format!("sensors.{name}.latency"), f.latency_s, imu_period)?;
        }
        for (name, s) in [("heading", self.heading), ("baro", self.baro)] {
            let Some(s) = s else { continue };
            check_rate(
                &format!("sensors.{name}.rate"),
                s.rate_hz,
                imu.rate_hz,
                "the IMU rate",
            )?;
            figure(&format!("sensors.{name}.sigma"), s.sigma)?;
            non_negative(&format!("sensors.{name}.bias_walk"), s.bias_walk)?;
            small(&format!("sensors.{name}.bias_walk"), s.bias_walk)?;
            check_latency(&format!("sensors.{name}.latency"), s.latency_s, imu_period)?;
        }
        Ok(())
    }
}

/// The largest noise, bias or σ figure accepted (in its own unit): its square enters the
/// covariance, and beyond this the filter's products overflow at the first step.
pub const MAX_FIGURE: f64 = 1e6;

/// A noise or σ figure: positive, at most [`MAX_FIGURE`].
pub(crate) fn figure(field: &str, v: f64) -> Result<(), ConfigError> {
    positive(field, v)?;
    at_most_max(field, v)
}

/// A walk or bias figure: zero or more in size, at most [`MAX_FIGURE`].
fn small(field: &str, v: f64) -> Result<(), ConfigError> {
    non_negative(field, v.abs())?;
    at_most_max(field, v)
}

fn at_most_max(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.abs() <= MAX_FIGURE {
        Ok(())
    } else {
        Err(ConfigError::new(
            field,
            format!("{v:e}: at most {MAX_FIGURE:e} in size (its square enters the covariance)"),
        ))
    }
}

fn positive(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(
            field,
            format!("{v}: must be positive and finite"),
        ))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(
            field,
            format!("{v}: must be zero or positive, and finite"),
        ))
    }
}

/// Whether `n` is a whole number to 1e-9.
pub(crate) fn whole(n: f64) -> bool {
    (n - n.round()).abs() < 1e-9 && n.round() >= 1.0
}

fn check_rate(field: &str, rate: f64, base: f64, what: &str) -> Result<(), ConfigError> {
    positive(field, rate)?;
    if !whole(base / rate) {
        return Err(ConfigError::new(
            field,
            format!("{rate} Hz: must divide {what} ({base} Hz)"),
        ));
    }
    Ok(())
}

fn check_latency(field: &str, latency: f64, period: f64) -> Result<(), ConfigError> {
    non_negative(field, latency)?;
    if latency > 1.0 {
        return Err(ConfigError::new(field, format!("{latency} s: at most 1 s")));
    }
    if latency > 0.0 && !whole(latency / period) {
        return Err(ConfigError::new(
            field,
            format!("{latency} s: must be a whole number of IMU periods ({period} s)"),
        ));
    }
    Ok(())
}
