//! An extended Kalman filter on the model of docs/model.md, driven by the commanded thrusts.
//!
//! **State** (25): the twelve vehicle states; a body force `F_d` (B, N) and moment `M_d`
//! (B, N m); the gyro bias, the accelerometer bias, the barometer's bias. The disturbance
//! is a body force and moment rather than a wind because they are exactly the model's
//! disturbance inputs (constant Jacobian columns `I/m` and `J⁻¹`, [`Model::disturbance_matrix`])
//! and they absorb every slowly varying model error at once: wind drag at the current
//! airspeed, a wrong mass or inertia, a payload. A wind would be seen only through the
//! drag (`k_t / m ≈ 0.025 /s` here), and a wrong mass would map onto a vertical wind of
//! tens of m/s. The controllers take the estimate through [`Disturbance`] (`force_b`,
//! `moment_b`), which the MPC's prediction and the flatness reference both use.
//!
//! **Prediction**, once per IMU period `h`: the mean by RK4 of `f(x, T_cmd, d̂)`; the
//! covariance by the project's ZOH of the analytic Jacobians, `Φ = e^{A h}`, with the
//! disturbance columns `Γ E` (`Γ = ∫₀ʰ e^{As} ds`), in blocks (the biases and
//! disturbances are random walks: identity blocks), plus the process noise `Q h`:
//! white accelerations on the velocity and rate rows (what the model does not know) and
//! the random walks' intensities.
//!
//! **Measurements**: the IMU (gyro `Ω + b_g`, accelerometer [`Model::specific_force`]
//! `+ b_a`), position, velocity in E (`R V`), attitude, heading, barometric altitude
//! (`z + b_baro`). Each reading is gated as a whole by a χ² test on its innovation, then
//! fused one component at a time (the sensors' axes are independent) with the Joseph
//! form `P⁺ = (I − k hᵀ) P (I − k hᵀ)ᵀ + r k kᵀ`, evaluated as two rank-one products, so
//! the covariance stays symmetric positive definite whatever the gain's rounding.
//!
//! **Late measurements** (PX4 EKF2's scheme): the filter runs on a *delayed horizon*,
//! the largest sensor latency behind the control step, where every reading has arrived
//! and is fused at the time it was taken, in time order. The state handed to the
//! controller is the fused state carried forward to the control step by the model
//! through the commands sent since (no covariance is propagated for it; the logged σ and
//! the NEES are those of the fused estimate, against the truth at its time).
//! [`FusionTime::OnArrival`] fuses readings when they arrive instead, as if they had
//! just been taken: the simple mistake docs/estimation.md measures against.

use hexa_model::{
    layout::{P as RP, PHI, PSI, U, X, Z},
    wrap_angle, Actuator, ConfigError, Discretiser, Disturbance, Model, ModelError, State, Thrusts,
    Timeline, NU, NX,
};
use nalgebra::{SMatrix, SVector, Vector3};

use crate::reading::{Observation, Reading, SensorKind};
use crate::spec::SensorSpec;
use crate::{Estimate, Estimator, Fused, ReadingError};

mod linalg;
mod settings;
mod stats;
mod update;

use linalg::{mm, mm_bt, rank_one_down, symmetrise};
pub use settings::{filter_rate, EkfSettings, FusionTime, GATE_PATIENCE};
pub use stats::{chi2_quantile, SensorStats};

/// The filter's state dimension.
pub const NS: usize = 25;
/// Body force, B, N.
pub const FORCE: usize = 12;
/// Body moment, B, N m.
pub const MOMENT: usize = 15;
/// Gyro bias, rad/s.
pub const GYRO_BIAS: usize = 18;
/// Accelerometer bias, m/s².
pub const ACCEL_BIAS: usize = 21;
/// Barometer bias, m.
pub const BARO_BIAS: usize = 24;
/// The augmented part: disturbance and biases.
const NA: usize = NS - NX;

type VecS = SVector<f64, NS>;
type MatS = SMatrix<f64, NS, NS>;

/// The filter (module docs). Allocation-free after [`Ekf::new`].
#[derive(Debug, Clone)]
pub struct Ekf<const ROTORS: usize = NU> {
    model: Model<ROTORS>,
    spec: SensorSpec,
    settings: EkfSettings,
    /// The IMU period: the prediction step, s.
    h: f64,
    /// The delayed horizon in IMU periods.
    horizon: usize,
    x: VecS,
    p: MatS,
    /// The fused estimate's time, s.
    t: f64,
    e_dist: SMatrix<f64, NX, 6>,
    q: VecS,
    /// The predicted mean of the IMU samples of the last period minus its end value:
    /// rates and specific force (for the averaged IMU reading).
    imu_mean_offset: [Vector3<f64>; 2],
    /// `∂Ω̇/∂Ω` over the last period.
    rate_dynamics: nalgebra::Matrix3<f64>,
    /// The IMU samples of the current period, summed: gyro, accelerometer, count, and
    /// the period's index (samples of an earlier, unfinished period are dropped).
    imu_sum: (Vector3<f64>, Vector3<f64>, u32, i64),
    /// IMU samples in one filter period.
    imu_per_period: u32,
    /// Readings waiting for the delayed horizon, sized for the latencies and rates.
    pending: Vec<Reading>,
    /// The thrust that acts, from the commands sent: the prediction's input.
    actuation: Timeline<ROTORS>,
    stats: [SensorStats; 7],
    failed: Option<ModelError>,
}

impl<const ROTORS: usize> Ekf<ROTORS> {
    /// A filter for `model` with `spec`'s sensors, started at `t0` from `x0` (vehicle
    /// states; disturbance and biases zero) with the prior of `settings` and the
    /// thrusts `command` held until the first command is sent.
    ///
    /// # Errors
    /// [`ConfigError`] when the sensors or the settings do not check.
    ///
    /// # Panics
    /// Never: sensors without an IMU are refused as an error first.
    pub fn new(
        model: Model<ROTORS>,
        spec: SensorSpec,
        settings: EkfSettings,
        t0: f64,
        x0: &State,
        command: Thrusts<ROTORS>,
    ) -> Result<Self, ConfigError> {
        settings.validate()?;
        let rate = filter_rate(&spec, &settings)?;
        let imu = spec
            .imu
            .expect("filter_rate refuses sensors without an IMU");
        spec.validate(1.0 / imu.rate_hz)?;
        let h = 1.0 / rate;
        let horizon = match settings.fusion {
            FusionTime::WhenTaken => (spec.max_latency() / h - 1e-9).ceil().max(0.0) as usize,
            FusionTime::OnArrival => 0,
        };
        let mut x = VecS::zeros();
        x.fixed_rows_mut::<NX>(0).copy_from(x0);
        let [sp, sv, sa, sr] = settings.initial_sigma;
        let [sf, sm] = settings.initial_disturbance_sigma;
        let baro_bias_sigma = spec.baro.map_or(1e-3, |b| b.sigma.max(1e-3) * 10.0);
        let mut p0 = VecS::zeros();
        let mut q = VecS::zeros();
        for k in 0..3 {
            p0[X + k] = sp * sp;
            p0[U + k] = sv * sv;
            p0[PHI + k] = sa * sa;
            p0[RP + k] = sr * sr;
            p0[FORCE + k] = sf * sf;
            p0[MOMENT + k] = sm * sm;
            p0[GYRO_BIAS + k] = imu.gyro_bias_sigma.powi(2);
            p0[ACCEL_BIAS + k] = imu.accel_bias_sigma.powi(2);
            q[U + k] = settings.velocity_noise.powi(2);
            q[RP + k] = settings.rate_noise.powi(2);
            q[FORCE + k] = settings.force_walk.powi(2);
            q[MOMENT + k] = settings.moment_walk.powi(2);
            q[GYRO_BIAS + k] = imu.gyro_bias_walk.powi(2);
            q[ACCEL_BIAS + k] = imu.accel_bias_walk.powi(2);
        }
        p0[BARO_BIAS] = baro_bias_sigma * baro_bias_sigma;
        q[BARO_BIAS] = spec.baro.map_or(0.0, |b| b.bias_walk.powi(2));
        let e_dist = model.disturbance_matrix();
        let p_lim = &model.vehicle.params;
        // Without a word on the actuation: commands act as sent, without lag.
        let actuator = Actuator::immediate(p_lim.t_min, p_lim.t_max, rate);
        let looked_back = Self::looked_back(horizon, h);
        // Every reading waiting within the horizon: the filter's IMU means and each fix.
        let window = spec.max_latency() + (horizon + 2) as f64 * h;
        let readings_per_s = rate + spec.fix_rates().iter().map(|r| r.1).sum::<f64>();
        let pending = (readings_per_s * window).ceil() as usize + 8;
        Ok(Self {
            model,
            spec,
            settings,
            h,
            horizon,
            x,
            p: MatS::from_diagonal(&p0),
            t: t0,
            e_dist,
            q,
            imu_sum: (Vector3::zeros(), Vector3::zeros(), 0, i64::MIN),
            imu_per_period: (imu.rate_hz * h).round().max(1.0) as u32,
            imu_mean_offset: [Vector3::zeros(); 2],
            rate_dynamics: nalgebra::Matrix3::zeros(),
            pending: Vec::with_capacity(pending),
            actuation: Timeline::new(actuator, command, looked_back),
            stats: SensorKind::ALL.map(|kind| SensorStats {
                kind,
                fused: 0,
                rejected: 0,
                late: 0,
                forced: 0,
                refused_in_a_row: 0,
                nis_sum: 0.0,
            }),
            failed: None,
        })
    }

    /// The same filter for commands that act as `actuator` says (delay, rotor lag,
    /// limits, at its rate): its predictions integrate the thrust that acted over each
    /// interval, whatever the control rate and the delay.
    ///
    /// # Errors
    /// [`ConfigError`] for an actuator out of range.
    pub fn with_actuator(mut self, actuator: Actuator) -> Result<Self, ConfigError> {
        actuator.validate()?;
        let initial = self.actuation.thrust_at(self.t);
        self.actuation = Timeline::new(actuator, initial, Self::looked_back(self.horizon, self.h));
        Ok(self)
    }

    /// How far back from the control step the filter reads the actuation: the delayed
    /// horizon and the period before it, s.
    fn looked_back(horizon: usize, h: f64) -> f64 {
        (horizon + 2) as f64 * h
    }

    /// The full 25-state estimate at [`Ekf::time`].
    #[must_use]
    pub fn state(&self) -> &SVector<f64, NS> {
        &self.x
    }

    /// Its covariance.
    #[must_use]
    pub fn covariance(&self) -> &SMatrix<f64, NS, NS> {
        &self.p
    }

    /// The fused estimate's time, s.
    #[must_use]
    pub fn time(&self) -> f64 {
        self.t
    }

    /// The delayed horizon, s: how far the fused estimate lags the control step.
    #[must_use]
    pub fn horizon(&self) -> f64 {
        self.horizon as f64 * self.h
    }

    /// The prediction step (the IMU period), s.
    #[must_use]
    pub fn step_length(&self) -> f64 {
        self.h
    }

    /// The model error that stopped the filter, if one did.
    #[must_use]
    pub fn failure(&self) -> Option<&ModelError> {
        self.failed.as_ref()
    }

    fn disturbance_of(x: &VecS) -> Disturbance {
        Disturbance {
            wind_e: Vector3::zeros(),
            force_b: x.fixed_rows::<3>(FORCE).into_owned(),
            moment_b: x.fixed_rows::<3>(MOMENT).into_owned(),
        }
    }

    fn vehicle(x: &VecS) -> State {
        x.fixed_rows::<NX>(0).into_owned()
    }

    /// One prediction step of the fused estimate, `t → t + h`, through the thrust that
    /// acted over it (piecewise across every change inside); the covariance by the
    /// Jacobians at the thrust of the period's middle.
    #[inline(always)]
    fn predict(&mut self) -> Result<(), ModelError> {
        let d = Self::disturbance_of(&self.x);
        let x0 = Self::vehicle(&self.x);
        let (t0, t1) = (self.t, self.t + self.h);
        let u = &self.actuation.thrust_at(t0 + 0.5 * self.h);
        let j = self.model.jacobians(&x0, u, &d)?;
        let (lin, gamma) = Discretiser::default().discretise_with_gamma(&j, self.h);
        let model = &self.model;
        // The IMU's reading is the mean of n samples at the ends of the n sub-periods,
        // each feeling the thrust that acted just before it.
        let d_sf = Disturbance {
            moment_b: Vector3::zeros(),
            ..d
        };
        let n = self.imu_per_period;
        let x1 = if self.actuation.actuator().tau > 0.0
            || self.actuation.next_change(t0, t1).is_some()
        {
            // The thrust changes inside the period: the rates' and the specific force's
            // course has kinks and jumps, so the samples are predicted one by one.
            let hs = self.h / f64::from(n);
            let (mut x, mut gyro, mut accel) = (x0, Vector3::zeros(), Vector3::zeros());
            for j in 0..n {
                let (a, b) = (t0 + f64::from(j) * hs, t0 + f64::from(j + 1) * hs);
                x = self.actuation.integrate(model, &x, &d, a, b, hs)?;
                gyro += hexa_model::rates_b(&x);
                accel += model.specific_force(&x, &self.actuation.thrust_before(b), &d_sf)?;
            }
            let end = &self.actuation.thrust_before(t1);
            let inv_n = f64::from(n).recip();
            self.imu_mean_offset = [
                gyro * inv_n - hexa_model::rates_b(&x),
                accel * inv_n - model.specific_force(&x, end, &d_sf)?,
            ];
            x
        } else {
            // At constant thrust the rates and the specific force change almost linearly
            // over one period, so the mean is the end's value plus (n − 1)/(2n) of the
            // predicted change back to the start (0 for one sample).
            let x1 = self.actuation.integrate(model, &x0, &d, t0, t1, self.h)?;
            let u = &self.actuation.thrust_before(t1);
            let sf0 = model.specific_force(&x0, u, &d_sf)?;
            let sf1 = model.specific_force(&x1, u, &d_sf)?;
            let nf = f64::from(n);
            let back = (nf - 1.0) / (2.0 * nf);
            self.imu_mean_offset = [
                (hexa_model::rates_b(&x0) - hexa_model::rates_b(&x1)) * back,
                (sf0 - sf1) * back,
            ];
            x1
        };
        self.x.fixed_rows_mut::<NX>(0).copy_from(&x1);
        // The rates' change depends on the state through Ω̇ = A_ΩΩ Ω + J⁻¹ M_d: the
        // averaged gyro's row carries it (a moment error shows in the mean of the rates).
        self.rate_dynamics = j.A.fixed_view::<3, 3>(RP, RP).into_owned();
        // Blocks: x (12) ← Φ x + G d, d the first six of the augmented part a (13).
        let phi = lin.Ad;
        // G = Γ E: E has one entry per column (1/m on the velocity rows, 1/J on the rates').
        let mut g = SMatrix::<f64, NX, 6>::zeros();
        for c in 0..6 {
            let (row, scale) = if c < 3 {
                (U + c, self.e_dist[(U + c, c)])
            } else {
                (RP + c - 3, self.e_dist[(RP + c - 3, c)])
            };
            g.set_column(c, &(gamma.column(row) * scale));
        }
        let pxx = self.p.fixed_view::<NX, NX>(0, 0).into_owned();
        let pxa = self.p.fixed_view::<NX, NA>(0, NX).into_owned();
        let pda = self.p.fixed_view::<6, NA>(NX, NX).into_owned();
        let mut t_xa = mm(&phi, &pxa);
        t_xa += mm(&g, &pda);
        let mut m = mm(&phi, &pxx);
        m += mm_bt(&g, &pxa.fixed_columns::<6>(0).into_owned());
        let mut pxx_new = mm_bt(&m, &phi);
        pxx_new += mm_bt(&t_xa.fixed_columns::<6>(0).into_owned(), &g);
        self.p.fixed_view_mut::<NX, NX>(0, 0).copy_from(&pxx_new);
        self.p.fixed_view_mut::<NX, NA>(0, NX).copy_from(&t_xa);
        self.p
            .fixed_view_mut::<NA, NX>(NX, 0)
            .copy_from(&t_xa.transpose());
        for i in 0..NS {
            self.p[(i, i)] += self.q[i] * self.h;
        }
        self.t += self.h;
        Ok(())
    }

    /// The time a reading counts at: when taken, or (on arrival) when it arrives.
    fn due(&self, r: &Reading) -> f64 {
        match self.settings.fusion {
            FusionTime::WhenTaken => r.taken,
            FusionTime::OnArrival => r.arrives,
        }
    }

    /// Fuses every pending reading due at the current time `t` (IMU first); drops the
    /// ones already behind.
    #[inline(always)]
    fn fuse_due(&mut self) {
        let half = 0.5 * self.h;
        for pass in 0..2 {
            let mut i = 0;
            while i < self.pending.len() {
                let r = self.pending[i];
                let at = self.due(&r);
                let is_imu = matches!(r.what, Observation::Imu { .. });
                if at < self.t - half {
                    self.stats[r.what.kind() as usize].late += 1;
                    self.pending.swap_remove(i);
                } else if at <= self.t + half && (is_imu == (pass == 0)) {
                    self.pending.swap_remove(i);
                    self.fuse(&r.what);
                } else {
                    i += 1;
                }
            }
        }
    }

    /// Advances the fused estimate by whole periods up to `t_h`, fusing what is due on the
    /// way. Compiled a
    /// second time with AVX2 and chosen at run time, as the Riccati factorisation and
    /// the ZOH are: the same operations in the same order, in fewer instructions.
    fn advance(&mut self, t_h: f64) -> Result<(), ModelError> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2, checked just above.
            return unsafe { self.advance_avx2(t_h) };
        }
        self.advance_portable(t_h)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn advance_avx2(&mut self, t_h: f64) -> Result<(), ModelError> {
        self.advance_portable(t_h)
    }

    #[inline(always)]
    fn advance_portable(&mut self, t_h: f64) -> Result<(), ModelError> {
        self.fuse_due();
        // Whole periods only up to `t_h`: every reading taken by then has arrived.
        while self.t + self.h <= t_h + 1e-9 {
            self.predict()?;
            self.fuse_due();
        }
        // What acted before the period that ended at the fused time is needed no more.
        self.actuation.forget_before(self.t - self.h);
        Ok(())
    }

    /// The fused vehicle state carried forward to exactly `t` through the thrust that
    /// acts meanwhile (steps of at most one period, broken at every change).
    fn carried_forward(&self, t: f64) -> Result<State, ModelError> {
        let d = Self::disturbance_of(&self.x);
        let x = Self::vehicle(&self.x);
        self.actuation
            .integrate(&self.model, &x, &d, self.t, t, self.h)
    }

    fn fused(&self) -> Fused {
        let sd = |i: usize| self.p[(i, i)].max(0.0).sqrt();
        Fused {
            t: self.t,
            period: self.h,
            state: Self::vehicle(&self.x),
            cov: self.p.fixed_view::<NX, NX>(0, 0).into_owned(),
            disturbance: std::array::from_fn(|k| self.x[FORCE + k]),
            disturbance_sigma: std::array::from_fn(|k| sd(FORCE + k)),
        }
    }
}

impl<const ROTORS: usize> Ekf<ROTORS> {
    /// Keeps `r` until the delayed horizon reaches it. The queue is sized in
    /// [`Ekf::new`] for every reading the sensors' rates and latencies put in it, so it
    /// never allocates at those rates; readings beyond them make it grow, none is dropped.
    fn queue(&mut self, r: &Reading) {
        self.pending.push(*r);
    }

    /// Whether the filter's sensors include the one that gives `kind`.
    fn has_sensor(&self, kind: SensorKind) -> bool {
        let s = &self.spec;
        match kind {
            SensorKind::Imu => s.imu.is_some(),
            SensorKind::Position => s.position.is_some(),
            SensorKind::Velocity => s.velocity.is_some(),
            SensorKind::Attitude => s.attitude.is_some(),
            SensorKind::Heading => s.heading.is_some(),
            SensorKind::Baro => s.baro.is_some(),
            SensorKind::State => false,
        }
    }
}

impl<const ROTORS: usize> Estimator<ROTORS> for Ekf<ROTORS> {
    fn reading(&mut self, r: &Reading) -> Result<(), ReadingError> {
        let kind = r.what.kind();
        if !self.has_sensor(kind) {
            return Err(ReadingError::UnknownSensor(kind));
        }
        if !(r.taken.is_finite() && r.arrives.is_finite()) {
            return Err(ReadingError::NonFiniteTime(kind));
        }
        if let Observation::Imu {
            gyro,
            accel,
            samples,
        } = r.what
        {
            // Summed until the filter's period ends, then queued as their mean (at the
            // period's end: the filter compares it with the specific force there).
            let n = samples.max(1);
            // The period this sample ends or lies in: (period − 1) h < taken ≤ period h.
            let k = r.taken / self.h;
            let period = (k - 1e-6).ceil() as i64;
            if period != self.imu_sum.3 {
                // A period left unfinished (an outage) is not averaged with this one.
                self.imu_sum = (Vector3::zeros(), Vector3::zeros(), 0, period);
            }
            self.imu_sum.0 += gyro * f64::from(n);
            self.imu_sum.1 += accel * f64::from(n);
            self.imu_sum.2 += n;
            if (k - k.round()).abs() < 1e-6 {
                let (g, a, n, _) = self.imu_sum;
                self.imu_sum = (Vector3::zeros(), Vector3::zeros(), 0, period + 1);
                // Only a whole period's mean is the one the prediction models.
                if n == self.imu_per_period {
                    let mean = f64::from(n).recip();
                    self.queue(&Reading {
                        what: Observation::Imu {
                            gyro: g * mean,
                            accel: a * mean,
                            samples: n,
                        },
                        ..*r
                    });
                }
            }
            return Ok(());
        }
        self.queue(r);
        Ok(())
    }

    fn command(&mut self, t: f64, thrusts: &Thrusts<ROTORS>) {
        self.actuation.send(t, thrusts);
    }

    fn rotor_failed(&mut self, t: f64, index: usize) {
        self.actuation.fail(t, index);
    }

    fn estimate(&mut self, t: f64) -> Option<Estimate> {
        if self.failed.is_some() {
            return None;
        }
        let t_h = t - self.horizon as f64 * self.h;
        let result = self.advance(t_h).and_then(|()| self.carried_forward(t));
        match result {
            Ok(state) => Some(Estimate {
                state,
                disturbance: Some(Self::disturbance_of(&self.x)),
                fused: Some(self.fused()),
            }),
            Err(e) => {
                self.failed = Some(e);
                None
            }
        }
    }

    fn disturbance(&self) -> Option<Disturbance> {
        Some(Self::disturbance_of(&self.x))
    }

    fn model(&self) -> Option<&Model<ROTORS>> {
        Some(&self.model)
    }

    fn sensor_stats(&self) -> Vec<SensorStats> {
        self.stats
            .iter()
            .filter(|s| s.fused + s.rejected + s.late > 0)
            .copied()
            .collect()
    }
}
