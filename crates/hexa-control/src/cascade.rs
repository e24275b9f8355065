//! A PX4-style cascade, the structure of PX4's multicopter position, attitude and rate
//! controllers (`mc_pos_control`, `AttitudeControl`, `RateControl`), all run once per
//! control step:
//!
//! 1. **position** P with velocity feed-forward: `v_sp = v_ref + K_p (ξ_ref − ξ)`, the
//!    horizontal and vertical speeds limited;
//! 2. **velocity** PID: `a_fb = K_v e_v + K_i ∫e_v − K_d v̇`, the integrator stopped on
//!    an axis whose output saturates (anti-windup) and bounded to 1 g;
//! 3. **thrust vector** `F = F_ref + m a_fb`, with the acceleration feed-forward taken as
//!    the flatness reference's thrust vector `F_ref` (mass times acceleration and
//!    gravity, the drag of the known wind, an estimated body force: what the MPC and the
//!    SE(3) controller are told too), its tilt limited, its size within the rotors'
//!    reach; the collective is its projection on the body's thrust axis;
//! 4. **attitude** P on the quaternion error with PX4's reduced yaw priority (the thrust
//!    direction reached first, the heading with weight `yaw_weight`), yaw-rate
//!    feed-forward, rates limited;
//! 5. **rates** PID in angular acceleration, the integrator bounded to 30 % of the
//!    vehicle's moment authority; `M = J α − M_d`;
//! 6. the wrench allocated by [`PrioritisedAllocation`] (PX4's priorities: yaw given up
//!    first).
//!
//! The gains follow a stated rule, not a tuning on the evaluation flights: the position
//! and velocity loops take PX4's defaults (in acceleration units they do not depend on
//! the vehicle: `MPC_XY_P` 0.95, `MPC_XY_VEL_P/I/D_ACC` 1.8, 0.4, 0.2; `MPC_Z_P` 1.0,
//! `MPC_Z_VEL_P/I/D_ACC` 4.0, 2.0, 0; tilt `MPC_TILTMAX_AIR` 45°), the attitude loop
//! PX4's P gains (`MC_ROLL_P`, `MC_PITCH_P` 6.5, `MC_YAW_P` 2.8, `MC_YAW_WEIGHT` 0.4) and
//! rate limits (220, 220, 200 °/s). PX4's rate gains are normalised to its own actuator
//! scaling and a kilohertz loop; here the rate loop keeps PX4's ratios (I/P 1.33 /s, D/P
//! 0.02 s) with P set to an eighth of the control rate in rad/s, the bandwidth a sampled
//! loop sustains.

use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3, Vector4};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use hexa_model::{
    dynamics::rotation,
    layout::{euler, rates_b, velocity_b, PSI, X},
    Disturbance, Model, State, NU,
};

use crate::allocation::PrioritisedAllocation;
use crate::controller::{ControlError, ControlOutput, Controller, Reference};
use hexa_model::ConfigError;

/// The cascade's gains, as a problem file's `[controller.cascade]` gives them. The
/// defaults are PX4's multicopter defaults, but for the rate loop's P: an eighth of the
/// control rate in rad/s (docs/controllers.md gives the rule).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct CascadeGains {
    /// Position P, horizontal and vertical, 1/s (`MPC_XY_P`, `MPC_Z_P`).
    pub position_p: [f64; 2],
    /// Velocity P, horizontal and vertical, 1/s (`MPC_XY_VEL_P_ACC`, `MPC_Z_VEL_P_ACC`).
    pub velocity_p: [f64; 2],
    /// Velocity I, horizontal and vertical, 1/s² (`MPC_XY_VEL_I_ACC`, `MPC_Z_VEL_I_ACC`).
    pub velocity_i: [f64; 2],
    /// Velocity D, horizontal and vertical, dimensionless (`MPC_XY_VEL_D_ACC`, `MPC_Z_VEL_D_ACC`).
    pub velocity_d: [f64; 2],
    /// Largest horizontal and vertical speed the position loop asks for, m/s.
    pub max_speed: [f64; 2],
    /// Largest tilt of the thrust vector, rad (`MPC_TILTMAX_AIR`).
    pub max_tilt: f64,
    /// Attitude P, roll, pitch, yaw, 1/s (`MC_ROLL_P`, `MC_PITCH_P`, `MC_YAW_P`).
    pub attitude_p: [f64; 3],
    /// Weight of the heading against the thrust direction, 0 to 1 (`MC_YAW_WEIGHT`).
    pub yaw_weight: f64,
    /// Largest body rates the attitude loop asks for, rad/s.
    pub max_rates: [f64; 3],
    /// Rate-loop P, 1/s; absent: an eighth of the control rate in rad/s.
    pub rate_p: Option<f64>,
}

impl Default for CascadeGains {
    fn default() -> Self {
        Self {
            position_p: [0.95, 1.0],
            velocity_p: [1.8, 4.0],
            velocity_i: [0.4, 2.0],
            velocity_d: [0.2, 0.0],
            max_speed: [12.0, 3.0],
            max_tilt: 45f64.to_radians(),
            attitude_p: [6.5, 6.5, 2.8],
            yaw_weight: 0.4,
            max_rates: [
                220f64.to_radians(),
                220f64.to_radians(),
                200f64.to_radians(),
            ],
            rate_p: None,
        }
    }
}

/// PX4's rate-loop ratios: I/P, 1/s, and D/P, s (`MC_ROLLRATE_I / MC_ROLLRATE_P`,
/// `MC_ROLLRATE_D / MC_ROLLRATE_P`).
const RATE_I_OVER_P: f64 = 0.2 / 0.15;
const RATE_D_OVER_P: f64 = 0.003 / 0.15;

impl CascadeGains {
    /// Every gain finite and non-negative, the P gains, speeds and rates positive, the
    /// tilt within (0, 1.5) rad, the yaw weight within [0, 1].
    ///
    /// # Errors
    /// [`ConfigError`] naming the gain (`cascade.position_p`, …).
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = |key: &str, v: &[f64]| -> Result<(), ConfigError> {
            match v.iter().find(|x| !(x.is_finite() && **x > 0.0)) {
                Some(x) => Err(ConfigError::new(
                    key,
                    format!("{x}: must be a positive finite number"),
                )),
                None => Ok(()),
            }
        };
        let non_negative = |key: &str, v: &[f64]| -> Result<(), ConfigError> {
            match v.iter().find(|x| !(x.is_finite() && **x >= 0.0)) {
                Some(x) => Err(ConfigError::new(
                    key,
                    format!("{x}: must be a non-negative finite number"),
                )),
                None => Ok(()),
            }
        };
        positive("cascade.position_p", &self.position_p)?;
        positive("cascade.velocity_p", &self.velocity_p)?;
        non_negative("cascade.velocity_i", &self.velocity_i)?;
        non_negative("cascade.velocity_d", &self.velocity_d)?;
        positive("cascade.max_speed", &self.max_speed)?;
        positive("cascade.attitude_p", &self.attitude_p)?;
        positive("cascade.max_rates", &self.max_rates)?;
        if let Some(p) = self.rate_p {
            positive("cascade.rate_p", &[p])?;
        }
        if !(self.max_tilt > 0.0 && self.max_tilt < 1.5) {
            return Err(ConfigError::new(
                "cascade.max_tilt",
                format!("{}: must be between 0 and 1.5 rad", self.max_tilt),
            ));
        }
        if !(0.0..=1.0).contains(&self.yaw_weight) {
            return Err(ConfigError::new(
                "cascade.yaw_weight",
                format!("{}: must be between 0 and 1", self.yaw_weight),
            ));
        }
        Ok(())
    }
}

/// The cascade on a reference.
pub struct CascadeController<R: Reference<ROTORS>, const ROTORS: usize = NU> {
    model: Model<ROTORS>,
    reference: R,
    gains: CascadeGains,
    period: f64,
    rate_p: f64,
    allocation: PrioritisedAllocation<ROTORS>,
    force_d: Vector3<f64>,
    moment_d: Vector3<f64>,
    /// The velocity loop's integral (E) and the last velocity (for its D term).
    velocity_integral: Vector3<f64>,
    last_velocity: Option<Vector3<f64>>,
    /// The rate loop's integral and the last rates.
    rate_integral: Vector3<f64>,
    last_rates: Option<Vector3<f64>>,
    /// 30 % of the moment authority per axis over the inertia, rad/s².
    rate_integral_limit: Vector3<f64>,
}

impl<R: Reference<ROTORS>, const ROTORS: usize> CascadeController<R, ROTORS> {
    /// The cascade for `model` on `reference`, stepped every `period` s.
    ///
    /// # Errors
    /// [`ConfigError`] for gains [`CascadeGains::validate`] refuses or a period that is
    /// not a positive finite number.
    pub fn new(
        model: Model<ROTORS>,
        reference: R,
        gains: CascadeGains,
        period: f64,
    ) -> Result<Self, ConfigError> {
        gains.validate()?;
        if !(period.is_finite() && period > 0.0) {
            return Err(ConfigError::new(
                "controller.rate",
                format!("{}: must be positive", 1.0 / period),
            ));
        }
        let p = &model.vehicle.params;
        let e = model.vehicle.rotors.allocation();
        // Half the thrust span on every rotor, at the moment arms of the wrench map.
        let half_span = 0.5 * (p.t_max - p.t_min);
        let authority = Vector3::from_fn(|i, _| e.row(i + 1).abs().sum() * half_span);
        let rate_integral_limit = (authority * 0.3).component_div(&model.vehicle.inertia);
        Ok(Self {
            rate_p: gains
                .rate_p
                .unwrap_or(2.0 * std::f64::consts::PI / period / 8.0),
            allocation: PrioritisedAllocation::new(&model),
            model,
            reference,
            gains,
            period,
            force_d: Vector3::zeros(),
            moment_d: Vector3::zeros(),
            velocity_integral: Vector3::zeros(),
            last_velocity: None,
            rate_integral: Vector3::zeros(),
            last_rates: None,
            rate_integral_limit,
        })
    }

    /// The rate setpoint of PX4's attitude controller for the attitude `q` and the
    /// setpoint `qd`, with the yaw-rate feed-forward `yaw_rate` (about E's z).
    fn attitude(
        &self,
        q: &UnitQuaternion<f64>,
        qd: &UnitQuaternion<f64>,
        yaw_rate: f64,
    ) -> Vector3<f64> {
        let g = &self.gains;
        let e_z = q * Vector3::z();
        let e_z_d = qd * Vector3::z();
        // The reduced setpoint: the thrust axis turned onto the desired one by the
        // shortest rotation, the heading left as it is.
        let turn = UnitQuaternion::rotation_between(&e_z, &e_z_d).unwrap_or_else(|| {
            // Opposite axes: turn about the body x axis.
            UnitQuaternion::from_axis_angle(&(q * Vector3::x_axis()), std::f64::consts::PI)
        });
        let qd_red = turn * q;
        // The heading mixed in with its weight.
        let mut mix = qd_red.inverse() * qd;
        if mix.w < 0.0 {
            mix = UnitQuaternion::new_unchecked(-mix.into_inner());
        }
        let (w, z) = (mix.w.clamp(-1.0, 1.0), mix.k.clamp(-1.0, 1.0));
        let yaw = Quaternion::new(
            (g.yaw_weight * w.acos()).cos(),
            0.0,
            0.0,
            (g.yaw_weight * z.asin()).sin(),
        );
        let qd = qd_red * UnitQuaternion::from_quaternion(yaw);
        let qe = q.inverse() * qd;
        let sign = if qe.w >= 0.0 { 1.0 } else { -1.0 };
        let eq = Vector3::new(qe.i, qe.j, qe.k) * (2.0 * sign);
        let mut rates = eq.component_mul(&Vector3::from(g.attitude_p));
        // The yaw rate of the setpoint, about E's z seen in the body.
        rates += (q.inverse() * Vector3::z()) * yaw_rate;
        for i in 0..3 {
            rates[i] = rates[i].clamp(-g.max_rates[i], g.max_rates[i]);
        }
        rates
    }
}

impl<R: Reference<ROTORS>, const ROTORS: usize> Controller<ROTORS>
    for CascadeController<R, ROTORS>
{
    fn step(&mut self, t: f64, x: &State) -> Result<ControlOutput<ROTORS>, ControlError> {
        self.model.f(
            x,
            &hexa_model::Thrusts::<ROTORS>::zeros(),
            &Disturbance::none(),
        )?;
        let g = self.gains;
        let p = &self.model.vehicle.params;
        let r = self.reference.at(t);
        let rot = rotation(&euler(x));
        let rot_ref = rotation(&euler(&r.x));
        let position = x.fixed_rows::<3>(X).into_owned();
        let velocity = rot * velocity_b(x);
        // The reference's velocity, and its thrust vector as the acceleration's
        // feed-forward: mass times acceleration and gravity, with the drag of the known
        // wind and an estimated body force (what the other controllers are told too).
        let v_ref = r.xdot.fixed_rows::<3>(X).into_owned();
        let force_ref = self.model.vehicle.rotors.force_in_e(&rot_ref, &r.thrusts);
        // 1. Position P, speeds limited.
        let e_p = r.x.fixed_rows::<3>(X) - position;
        let mut v_sp = v_ref
            + Vector3::new(
                g.position_p[0] * e_p.x,
                g.position_p[0] * e_p.y,
                g.position_p[1] * e_p.z,
            );
        let horizontal = v_sp.xy().norm();
        if horizontal > g.max_speed[0] {
            let s = g.max_speed[0] / horizontal;
            v_sp.x *= s;
            v_sp.y *= s;
        }
        v_sp.z = v_sp.z.clamp(-g.max_speed[1], g.max_speed[1]);
        // 2. Velocity PID (D on the measured acceleration, as PX4's).
        let e_v = v_sp - velocity;
        let dv = self
            .last_velocity
            .map_or(Vector3::zeros(), |last| (velocity - last) / self.period);
        self.last_velocity = Some(velocity);
        let kp = Vector3::new(g.velocity_p[0], g.velocity_p[0], g.velocity_p[1]);
        let ki = Vector3::new(g.velocity_i[0], g.velocity_i[0], g.velocity_i[1]);
        let kd = Vector3::new(g.velocity_d[0], g.velocity_d[0], g.velocity_d[1]);
        let a_fb = kp.component_mul(&e_v) + ki.component_mul(&self.velocity_integral)
            - kd.component_mul(&dv);
        // 3. Thrust vector, tilt and size limited.
        let mut force = force_ref + a_fb * p.m;
        let weight_floor = 0.12 * p.m * p.g;
        let mut saturated = [false; 3];
        if force.z < weight_floor {
            force.z = weight_floor;
            saturated[2] = true;
        }
        let tilt_reach = force.z * g.max_tilt.tan();
        let lateral = force.xy().norm();
        if lateral > tilt_reach {
            let s = tilt_reach / lateral;
            force.x *= s;
            force.y *= s;
            saturated[0] = true;
            saturated[1] = true;
        }
        let working = self
            .allocation
            .limits()
            .healthy()
            .iter()
            .filter(|h| **h)
            .count() as f64;
        let most = working * p.t_max;
        if force.norm() > most {
            force *= most / force.norm();
            saturated = [true; 3];
        }
        // Anti-windup: an axis whose output saturated does not integrate; 1 g at most.
        for i in 0..3 {
            if !saturated[i] {
                self.velocity_integral[i] += e_v[i] * self.period;
            }
            let limit = p.g / ki[i].max(1e-9);
            self.velocity_integral[i] = self.velocity_integral[i].clamp(-limit, limit);
        }
        let collective = force.dot(&(rot * Vector3::z())).max(0.0);
        // 4. Attitude: the thrust direction with the reference's heading.
        let z_d = force.normalize();
        let psi = r.x[PSI];
        let y_c = Vector3::new(-psi.sin(), psi.cos(), 0.0);
        let x_d = y_c.cross(&z_d).normalize();
        let y_d = z_d.cross(&x_d);
        let qd = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
            Matrix3::from_columns(&[x_d, y_d, z_d]),
        ));
        let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(rot));
        let rates_sp = self.attitude(&q, &qd, r.xdot[PSI]);
        // 5. Rates PID in angular acceleration.
        let rates = rates_b(x);
        let e_w = rates_sp - rates;
        let dw = self
            .last_rates
            .map_or(Vector3::zeros(), |last| (rates - last) / self.period);
        self.last_rates = Some(rates);
        // PX4's D/P assumes a kilohertz gyro; on a slower loop a derivative that large
        // puts a discrete pole outside the unit circle, so it is capped at a quarter period.
        let (kp, ki, kd) = (
            self.rate_p,
            self.rate_p * RATE_I_OVER_P,
            self.rate_p * RATE_D_OVER_P.min(0.25 * self.period),
        );
        self.rate_integral += e_w * (ki * self.period);
        for i in 0..3 {
            let l = self.rate_integral_limit[i];
            self.rate_integral[i] = self.rate_integral[i].clamp(-l, l);
        }
        let alpha = e_w * kp + self.rate_integral - dw * kd;
        let moment = self.model.vehicle.inertia.component_mul(&alpha) - self.moment_d;
        // 6. Allocation with priorities.
        let wrench = Vector4::new(collective, moment.x, moment.y, moment.z);
        let (thrusts, stats) = self.allocation.command(&wrench);
        Ok(ControlOutput {
            t,
            thrusts,
            reference: r,
            stats,
        })
    }

    fn rotor_failed(&mut self, index: usize) {
        self.allocation.fail(index);
        self.reference
            .set_healthy(self.allocation.limits().healthy());
    }

    fn set_wind(&mut self, wind_e: Vector3<f64>) {
        self.reference.set_wind(wind_e);
    }

    fn set_disturbance(&mut self, d: &Disturbance) {
        self.reference.set_disturbance(d);
        self.force_d = d.force_b;
        self.moment_d = d.moment_b;
    }

    fn name(&self) -> &'static str {
        "cascade"
    }
}
