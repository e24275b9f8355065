//! The sensors of the simulated vehicle: each reading drawn from the plant's true state
//! and forces with the errors its [`SensorSpec`] gives (white noise, bias random walks,
//! constant biases), taken at its own rate and arriving after its latency. Seeded and
//! deterministic; an outage drops a sensor's readings but not its random draws, so a
//! run with an outage sees the same noise as one without.

use hexa_estimation::{Observation, Reading, SensorKind, SensorSpec};
use hexa_model::{euler, position, rates_b, wrap_angle, NU};
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::plant::Plant;

/// The sensors: readings of the plant at `t`, handed over as they are taken.
pub trait Sensors<const ROTORS: usize = NU> {
    /// The readings taken at `t`, the time the plant has just reached (0 at the start,
    /// then after every plant step), each handed to `out`.
    fn sample(&mut self, t: f64, plant: &Plant<ROTORS>, out: &mut dyn FnMut(Reading));

    /// A sensor stops (`false`) or resumes (`true`). Default: ignored.
    fn set_available(&mut self, _kind: SensorKind, _available: bool) {}
}

impl<const ROTORS: usize, S: Sensors<ROTORS> + ?Sized> Sensors<ROTORS> for Box<S> {
    fn sample(&mut self, t: f64, plant: &Plant<ROTORS>, out: &mut dyn FnMut(Reading)) {
        (**self).sample(t, plant, out);
    }
    fn set_available(&mut self, kind: SensorKind, available: bool) {
        (**self).set_available(kind, available);
    }
}

/// Ideal sensors: the true state, exactly, at once, after every plant step.
#[derive(Debug, Clone, Copy, Default)]
pub struct TrueState;

impl<const ROTORS: usize> Sensors<ROTORS> for TrueState {
    fn sample(&mut self, t: f64, plant: &Plant<ROTORS>, out: &mut dyn FnMut(Reading)) {
        out(Reading {
            taken: t,
            arrives: t,
            what: Observation::State(plant.x),
        });
    }
}

/// Whether `t` is a sample time of a sensor at `rate` Hz.
fn due(t: f64, rate: f64) -> bool {
    let k = t * rate;
    (k - k.round()).abs() < 1e-6
}

/// Sensors with the errors of a [`SensorSpec`].
#[derive(Debug, Clone)]
pub struct SimulatedSensors {
    spec: SensorSpec,
    rng: ChaCha8Rng,
    gyro_bias: Vector3<f64>,
    accel_bias: Vector3<f64>,
    baro_bias: f64,
    off: [bool; SensorKind::ALL.len()],
}

impl SimulatedSensors {
    /// A sensor stops (`false`) or resumes (`true`), whatever vehicle it is on.
    pub fn set_available(&mut self, kind: SensorKind, available: bool) {
        self.off[kind as usize] = !available;
    }

    /// Sensors as `spec` says, their draws seeded by `seed`.
    #[must_use]
    pub fn new(spec: SensorSpec, seed: u64) -> Self {
        Self {
            gyro_bias: spec.imu.map_or(Vector3::zeros(), |i| i.gyro_bias),
            accel_bias: spec.imu.map_or(Vector3::zeros(), |i| i.accel_bias),
            baro_bias: 0.0,
            spec,
            // Apart from the turbulence's stream whatever the seed.
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5e45_0a5e_0000_0000),
            off: [false; SensorKind::ALL.len()],
        }
    }

    /// The same with the barometer's bias starting at `bias` (m) rather than zero.
    #[must_use]
    pub fn with_baro_bias(mut self, bias: f64) -> Self {
        self.baro_bias = bias;
        self
    }

    /// The true IMU biases now: gyro (rad/s), accelerometer (m/s²), and the barometer's
    /// (m).
    #[must_use]
    pub fn biases(&self) -> (Vector3<f64>, Vector3<f64>, f64) {
        (self.gyro_bias, self.accel_bias, self.baro_bias)
    }

    fn normal(&mut self) -> f64 {
        StandardNormal.sample(&mut self.rng)
    }

    fn noise3(&mut self, sigma: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(
            sigma[0] * self.normal(),
            sigma[1] * self.normal(),
            sigma[2] * self.normal(),
        )
    }

    fn emit(&self, out: &mut dyn FnMut(Reading), t: f64, latency: f64, what: Observation) {
        if !self.off[what.kind() as usize] {
            out(Reading {
                taken: t,
                arrives: t + latency,
                what,
            });
        }
    }
}

impl<const ROTORS: usize> Sensors<ROTORS> for SimulatedSensors {
    fn sample(&mut self, t: f64, plant: &Plant<ROTORS>, out: &mut dyn FnMut(Reading)) {
        let x = &plant.x;
        if let Some(imu) = self.spec.imu {
            // An IMU sample covers the period before it: none at the start.
            if t > 0.0 && due(t, imu.rate_hz) {
                let h = 1.0 / imu.rate_hz;
                let walk_g = Vector3::repeat(imu.gyro_bias_walk * h.sqrt());
                let walk_a = Vector3::repeat(imu.accel_bias_walk * h.sqrt());
                let (dg, da) = (self.noise3(&walk_g), self.noise3(&walk_a));
                self.gyro_bias += dg;
                self.accel_bias += da;
                let sg = Vector3::repeat(imu.gyro_noise_density * imu.rate_hz.sqrt());
                let sa = Vector3::repeat(imu.accel_noise_density * imu.rate_hz.sqrt());
                let gyro = rates_b(x) + self.gyro_bias + self.noise3(&sg);
                // The plant's state is in the model's domain here (the loop checks it).
                let accel =
                    plant.specific_force().unwrap_or_default() + self.accel_bias + self.noise3(&sa);
                self.emit(
                    out,
                    t,
                    0.0,
                    Observation::Imu {
                        gyro,
                        accel,
                        samples: 1,
                    },
                );
            }
        }
        if let Some(s) = self.spec.position {
            if due(t, s.rate_hz) {
                let p = position(x) + self.noise3(&s.sigma);
                self.emit(out, t, s.latency_s, Observation::Position(p));
            }
        }
        if let Some(s) = self.spec.velocity {
            if due(t, s.rate_hz) {
                let v = plant.velocity_e() + self.noise3(&s.sigma);
                self.emit(out, t, s.latency_s, Observation::Velocity(v));
            }
        }
        if let Some(s) = self.spec.attitude {
            if due(t, s.rate_hz) {
                let mut a = euler(x) + self.noise3(&s.sigma);
                a[2] = wrap_angle(a[2]);
                self.emit(out, t, s.latency_s, Observation::Attitude(a));
            }
        }
        if let Some(s) = self.spec.heading {
            if due(t, s.rate_hz) {
                let psi = wrap_angle(x[hexa_model::layout::PSI] + s.sigma * self.normal());
                self.emit(out, t, s.latency_s, Observation::Heading(psi));
            }
        }
        if let Some(s) = self.spec.baro {
            if due(t, s.rate_hz) {
                let h = 1.0 / s.rate_hz;
                self.baro_bias += s.bias_walk * h.sqrt() * self.normal();
                let z = x[hexa_model::layout::Z] + self.baro_bias + s.sigma * self.normal();
                self.emit(out, t, s.latency_s, Observation::Altitude(z));
            }
        }
    }

    fn set_available(&mut self, kind: SensorKind, available: bool) {
        SimulatedSensors::set_available(self, kind, available);
    }
}
