//! The `[sensors]` and `[estimator]` tables of a problem file: a preset or sensor tables
//! (a table's keys override the preset's), and the EKF's tuning. Read into the library's
//! [`SensorSpec`] and [`EkfSettings`], which check themselves.

use hexa_estimation::{EkfSettings, FixSpec, FusionTime, ImuSpec, ScalarSpec, SensorSpec};
use nalgebra::Vector3;
use schemars::JsonSchema;
use serde::Deserialize;

use crate::source::{expand_at, ProblemError, Scalars, Source};

#[derive(Debug, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields)]
pub(crate) struct SensorsFile {
    /// A sensor suite to start from: `mocap` (pose at 100 Hz, 1 mm, 0.1°, 4 ms) or
    /// `gnss_imu` (RTK GNSS, heading, barometer); a table's keys override the preset's.
    #[schemars(extend("enum" = ["mocap", "gnss_imu"]))]
    preset: Option<String>,
    /// Seed of the sensors' errors; ≥ 0. Default: `[disturbance] seed`.
    seed: Option<i64>,
    /// The IMU (gyroscope and accelerometer), at a rate dividing the plant rate.
    imu: Option<ImuFile>,
    /// Position fixes (E frame).
    position: Option<FixFile>,
    /// Velocity fixes (E frame).
    velocity: Option<FixFile>,
    /// Attitude fixes (φ, θ, ψ).
    attitude: Option<FixFile>,
    /// Heading fixes (ψ alone).
    heading: Option<ScalarFile>,
    /// Barometric altitude.
    baro: Option<ScalarFile>,
}

/// A key left out takes the preset's value; without a preset, that of a MEMS IMU of the
/// BMI088 class at the plant rate.
#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct ImuFile {
    /// Sample rate, Hz; must divide the plant rate. Default: the preset's, else the
    /// plant rate.
    rate: Option<f64>,
    /// Gyroscope white noise, rad/s/√Hz; ≥ 0.
    gyro_noise_density: Option<f64>,
    /// Gyroscope bias random walk, rad/s/√s; ≥ 0.
    gyro_bias_walk: Option<f64>,
    /// Gyroscope bias at the start [x, y, z], rad/s.
    gyro_bias: Option<[f64; 3]>,
    /// The filter's prior σ of the gyroscope bias, rad/s; > 0.
    gyro_bias_sigma: Option<f64>,
    /// Accelerometer white noise, m/s²/√Hz; ≥ 0.
    accel_noise_density: Option<f64>,
    /// Accelerometer bias random walk, m/s²/√s; ≥ 0.
    accel_bias_walk: Option<f64>,
    /// Accelerometer bias at the start [x, y, z], m/s².
    accel_bias: Option<[f64; 3]>,
    /// The filter's prior σ of the accelerometer bias, m/s²; > 0.
    accel_bias_sigma: Option<f64>,
}

/// A key left out takes the preset's value; without a preset every key but `enabled`
/// must be given.
#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct FixFile {
    /// Whether the sensor reads (a preset's sensor can be switched off).
    enabled: Option<bool>,
    /// Rate, Hz; must divide the IMU rate.
    rate: Option<f64>,
    /// Noise σ: one number or three (m, m/s or rad); > 0.
    sigma: Option<Scalars>,
    /// Time from taking a reading to its arrival, s; ≥ 0, whole IMU periods.
    latency: Option<f64>,
}

/// A key left out takes the preset's value; without a preset every key but `enabled`
/// must be given.
#[derive(Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct ScalarFile {
    /// Whether the sensor reads.
    enabled: Option<bool>,
    /// Rate, Hz; must divide the IMU rate.
    rate: Option<f64>,
    /// Noise σ (rad for the heading, m for the barometer); > 0.
    sigma: Option<f64>,
    /// Time from taking a reading to its arrival, s; ≥ 0, whole IMU periods.
    latency: Option<f64>,
    /// Bias random walk (per √s); ≥ 0.
    bias_walk: Option<f64>,
}

#[derive(Debug, Deserialize, JsonSchema, Default)]
#[serde(deny_unknown_fields)]
#[schemars(transform = estimator_defaults)]
pub(crate) struct EstimatorFile {
    /// What the controller flies on: `ekf` (the extended Kalman filter, default with
    /// `[sensors]`), `truth` (the true state; the sensors simulated but unused) or
    /// `observer` (the true state and a disturbance observer; no `[sensors]`).
    #[schemars(extend("enum" = ["ekf", "truth", "observer"]))]
    kind: Option<String>,
    /// EKF: white acceleration on the velocity rows, m/s²/√Hz; > 0.
    velocity_noise: Option<f64>,
    /// EKF: white angular acceleration on the rate rows, rad/s²/√Hz; > 0.
    rate_noise: Option<f64>,
    /// EKF: random walk of the estimated body force, N/√s; > 0.
    force_walk: Option<f64>,
    /// EKF: random walk of the estimated body moment, N m/√s; > 0.
    moment_walk: Option<f64>,
    /// EKF: prior σ of position (m), velocity (m/s), attitude (rad), rates (rad/s).
    initial_sigma: Option<[f64; 4]>,
    /// EKF: prior σ of the body force (N) and moment (N m).
    initial_disturbance_sigma: Option<[f64; 2]>,
    /// EKF: innovation gate, as the normal tail it matches, σ; > 0.
    gate_sigma: Option<f64>,
    /// EKF: when late readings are fused: `when_taken` (at the time they were taken,
    /// replaying the readings since) or `on_arrival`.
    #[schemars(extend("enum" = ["when_taken", "on_arrival"]))]
    fusion: Option<String>,
    /// EKF rate, Hz (its prediction step; the IMU samples of a period are averaged).
    /// Default: 100 where the IMU rate is a multiple of it, else the IMU rate.
    rate: Option<f64>,
    /// Observer: time constant of the disturbance estimate, s; > 0.
    time_constant: Option<f64>,
}

/// The schema's defaults of `[estimator]`: those of [`EkfSettings`] and the observer's,
/// read from them so that the reference cannot drift from the code.
fn estimator_defaults(schema: &mut schemars::Schema) {
    let d = EkfSettings::default();
    let defaults = serde_json::json!({
        "velocity_noise": d.velocity_noise,
        "rate_noise": d.rate_noise,
        "force_walk": d.force_walk,
        "moment_walk": d.moment_walk,
        "initial_sigma": d.initial_sigma,
        "initial_disturbance_sigma": d.initial_disturbance_sigma,
        "gate_sigma": d.gate_sigma,
        "fusion": match d.fusion {
            FusionTime::WhenTaken => "when_taken",
            FusionTime::OnArrival => "on_arrival",
        },
        "time_constant": OBSERVER_TIME_CONSTANT,
    });
    let Some(props) = schema.get_mut("properties").and_then(|p| p.as_object_mut()) else {
        return;
    };
    for (key, value) in defaults.as_object().into_iter().flatten() {
        if let Some(p) = props.get_mut(key).and_then(|p| p.as_object_mut()) {
            p.insert("default".into(), value.clone());
        }
    }
}

/// What flies on the sensors.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EstimatorKind {
    /// The extended Kalman filter (the default with sensors).
    Ekf,
    /// The true state, the sensors simulated but unused: the idealisation, for comparison.
    Truth,
    /// The true state and a disturbance observer on it (offset-free control with the
    /// ideal measurement; no `[sensors]`).
    Observer,
}

/// A problem's sensors and estimator, checked.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimationSettings {
    /// The sensors.
    pub spec: SensorSpec,
    /// Seed of their errors (and of the filter's initial error).
    pub seed: u64,
    /// Which estimator.
    pub kind: EstimatorKind,
    /// The EKF's tuning.
    pub ekf: EkfSettings,
    /// The observer's time constant, s.
    pub time_constant: f64,
}

/// The observer's default time constant, s: a step of the disturbance is learnt in about
/// a second, slower than the MPC's closed loop so that the two do not fight.
pub const OBSERVER_TIME_CONSTANT: f64 = 0.3;

fn need<T>(src: &Source, path: &[&str], v: Option<T>) -> Result<T, ProblemError> {
    v.ok_or_else(|| src.err(path, "missing: there is no preset to take it from"))
}

fn fix(
    src: &Source,
    name: &str,
    base: Option<FixSpec>,
    file: Option<&FixFile>,
) -> Result<Option<FixSpec>, ProblemError> {
    let Some(f) = file else { return Ok(base) };
    if f.enabled == Some(false) {
        return Ok(None);
    }
    let key = |k: &'static str| ["sensors", name, k];
    let sigma = match &f.sigma {
        Some(s) => Vector3::from(expand_at::<3>(src, &key("sigma"), s)?),
        None => need(src, &key("sigma"), base.map(|b| b.sigma))?,
    };
    Ok(Some(FixSpec {
        rate_hz: need(src, &key("rate"), f.rate.or(base.map(|b| b.rate_hz)))?,
        sigma,
        latency_s: f.latency.or(base.map(|b| b.latency_s)).unwrap_or(0.0),
    }))
}

fn scalar(
    src: &Source,
    name: &str,
    base: Option<ScalarSpec>,
    file: Option<&ScalarFile>,
) -> Result<Option<ScalarSpec>, ProblemError> {
    let Some(f) = file else { return Ok(base) };
    if f.enabled == Some(false) {
        return Ok(None);
    }
    let key = |k: &'static str| ["sensors", name, k];
    Ok(Some(ScalarSpec {
        rate_hz: need(src, &key("rate"), f.rate.or(base.map(|b| b.rate_hz)))?,
        sigma: need(src, &key("sigma"), f.sigma.or(base.map(|b| b.sigma)))?,
        latency_s: f.latency.or(base.map(|b| b.latency_s)).unwrap_or(0.0),
        bias_walk: f.bias_walk.or(base.map(|b| b.bias_walk)).unwrap_or(0.0),
    }))
}

fn imu(base: Option<ImuSpec>, file: Option<&ImuFile>, plant_rate: f64) -> Option<ImuSpec> {
    let Some(f) = file else { return base };
    // An IMU table without a preset starts from the MEMS figures at the plant rate.
    let b = base.unwrap_or_else(|| hexa_estimation::spec::mems_imu(plant_rate));
    Some(ImuSpec {
        rate_hz: f.rate.unwrap_or(b.rate_hz),
        gyro_noise_density: f.gyro_noise_density.unwrap_or(b.gyro_noise_density),
        gyro_bias_walk: f.gyro_bias_walk.unwrap_or(b.gyro_bias_walk),
        gyro_bias: f.gyro_bias.map_or(b.gyro_bias, Vector3::from),
        gyro_bias_sigma: f.gyro_bias_sigma.unwrap_or(b.gyro_bias_sigma),
        accel_noise_density: f.accel_noise_density.unwrap_or(b.accel_noise_density),
        accel_bias_walk: f.accel_bias_walk.unwrap_or(b.accel_bias_walk),
        accel_bias: f.accel_bias.map_or(b.accel_bias, Vector3::from),
        accel_bias_sigma: f.accel_bias_sigma.unwrap_or(b.accel_bias_sigma),
    })
}

/// The checked settings, or `None` without a `[sensors]` table (the ideal measurement).
pub(crate) fn settings(
    src: &Source,
    sensors: Option<&SensorsFile>,
    estimator: Option<&EstimatorFile>,
    dt: f64,
    default_seed: u64,
) -> Result<Option<EstimationSettings>, ProblemError> {
    let kind_of = |e: &EstimatorFile| -> Result<EstimatorKind, ProblemError> {
        match e.kind.as_deref() {
            None | Some("ekf") => Ok(EstimatorKind::Ekf),
            Some("truth") => Ok(EstimatorKind::Truth),
            Some("observer") => Ok(EstimatorKind::Observer),
            Some(k) => Err(src.err(
                &["estimator", "kind"],
                format!("{k:?}: unknown estimator (\"ekf\", \"truth\" or \"observer\")"),
            )),
        }
    };
    let time_constant = estimator
        .and_then(|e| e.time_constant)
        .unwrap_or(OBSERVER_TIME_CONSTANT);
    if !(time_constant.is_finite() && time_constant > 0.0) {
        return Err(src.err(
            &["estimator", "time_constant"],
            format!("{time_constant}: must be positive and finite"),
        ));
    }
    let Some(s) = sensors else {
        return match estimator {
            None => Ok(None),
            Some(e) if kind_of(e)? == EstimatorKind::Observer => Ok(Some(EstimationSettings {
                spec: SensorSpec::default(),
                seed: default_seed,
                kind: EstimatorKind::Observer,
                ekf: EkfSettings::default(),
                time_constant,
            })),
            Some(_) => Err(src.err(
                &["estimator"],
                "an estimator needs [sensors] to estimate from (or kind = \"observer\", on the true state)",
            )),
        };
    };
    let plant_rate = 1.0 / dt;
    let base = match s.preset.as_deref() {
        None => SensorSpec::default(),
        Some(name) => SensorSpec::preset(name, plant_rate).ok_or_else(|| {
            src.err(
                &["sensors", "preset"],
                format!("{name:?}: unknown preset (\"mocap\" or \"gnss_imu\")"),
            )
        })?,
    };
    let spec = SensorSpec {
        imu: imu(base.imu, s.imu.as_ref(), plant_rate),
        position: fix(src, "position", base.position, s.position.as_ref())?,
        velocity: fix(src, "velocity", base.velocity, s.velocity.as_ref())?,
        attitude: fix(src, "attitude", base.attitude, s.attitude.as_ref())?,
        heading: scalar(src, "heading", base.heading, s.heading.as_ref())?,
        baro: scalar(src, "baro", base.baro, s.baro.as_ref())?,
    };
    spec.validate(dt).map_err(|e| src.config("", &e))?;
    let seed = match s.seed {
        Some(v) if v < 0 => {
            return Err(src.err(&["sensors", "seed"], format!("{v}: must not be negative")))
        }
        Some(v) => v as u64,
        None => default_seed,
    };
    let none = EstimatorFile::default();
    let e = estimator.unwrap_or(&none);
    let kind = kind_of(e)?;
    if kind == EstimatorKind::Observer {
        return Err(src.err(
            &["estimator", "kind"],
            "\"observer\" flies on the true state: it takes no [sensors] (the EKF estimates the disturbance from them)",
        ));
    }
    let d = EkfSettings::default();
    let fusion = match e.fusion.as_deref() {
        None | Some("when_taken") => FusionTime::WhenTaken,
        Some("on_arrival") => FusionTime::OnArrival,
        Some(f) => {
            return Err(src.err(
                &["estimator", "fusion"],
                format!("{f:?}: \"when_taken\" or \"on_arrival\""),
            ))
        }
    };
    let ekf = EkfSettings {
        velocity_noise: e.velocity_noise.unwrap_or(d.velocity_noise),
        rate_noise: e.rate_noise.unwrap_or(d.rate_noise),
        force_walk: e.force_walk.unwrap_or(d.force_walk),
        moment_walk: e.moment_walk.unwrap_or(d.moment_walk),
        initial_sigma: e.initial_sigma.unwrap_or(d.initial_sigma),
        initial_disturbance_sigma: e
            .initial_disturbance_sigma
            .unwrap_or(d.initial_disturbance_sigma),
        gate_sigma: e.gate_sigma.unwrap_or(d.gate_sigma),
        fusion,
        rate_hz: e.rate,
    };
    ekf.validate().map_err(|e| src.config("", &e))?;
    hexa_estimation::ekf::filter_rate(&spec, &ekf).map_err(|e| src.config("", &e))?;
    Ok(Some(EstimationSettings {
        spec,
        seed,
        kind,
        ekf,
        time_constant,
    }))
}

impl EstimationSettings {
    /// Where the filter starts: the true initial state off by a draw from the filter's
    /// prior (seeded), so that its first covariance tells the truth about its error.
    #[must_use]
    pub fn initial_estimate(&self, truth: &hexa_model::State) -> hexa_model::State {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed ^ 0x1e57_0000_0000);
        let sigma = self.ekf.initial_sigma;
        let mut x = *truth;
        for (i, v) in x.iter_mut().enumerate() {
            let n: f64 = StandardNormal.sample(&mut rng);
            *v += sigma[i / 3] * n;
        }
        x
    }
}
