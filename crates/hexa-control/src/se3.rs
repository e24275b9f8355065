//! The geometric tracking controller on SE(3) of Lee, Leok and McClamroch (2010), the
//! baseline research groups fly (RotorPy's `SE3Control` is one), written for this
//! model's z-up frames:
//!
//! ```text
//! F  = F_ref − K_x e_x − K_v e_v                    e_x = ξ − ξ_ref, e_v = ξ̇ − ξ̇_ref (E)
//! f  = F · R e3                                      collective thrust
//! b3 = F / |F|,  b2 = b3 × b1_ref / |…|,  b1 = b2 × b3,  R_c = [b1 b2 b3]
//! e_R = ½ (R_cᵀ R − Rᵀ R_c)^∨,  e_Ω = Ω − Rᵀ R_c Ω_c
//! M  = −K_R e_R − K_Ω e_Ω + Ω × J Ω − J (Ω̂ Rᵀ R_c Ω_c − Rᵀ R_c Ω̇_c) + k_r Ω − M_d
//! ```
//!
//! `F_ref` is the thrust vector of the flatness reference (`ΣT_ref R_ref e3`): mass times
//! acceleration and gravity, the drag at the reference velocity with the known wind, and
//! an estimated body force when an estimator gives one. `Ω_c` and `Ω̇_c` are the
//! reference's body rates and their derivatives, as implementations of the law usually
//! take them; `b1_ref` is the reference heading. The last two terms cancel the model's
//! rotational drag and an estimated body moment. The law works on rotation matrices: no
//! Euler angle enters it but in reading the state. The wrench `[f, M]` becomes thrusts by
//! [`PrioritisedAllocation`]: yaw given up first when the rotors cannot give it all.
//!
//! Gains from bandwidths: `K_x = m ω_x²`, `K_v = 2 ζ m ω_x`, `K_R = ω_R² J`,
//! `K_Ω = 2 ζ ω_R J` (per axis).

use nalgebra::{Matrix3, Vector3, Vector4};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use hexa_model::{
    dynamics::rotation,
    layout::{euler, rates_b, velocity_b, P, X},
    Disturbance, Model, State, NU,
};

use crate::allocation::PrioritisedAllocation;
use crate::controller::{ControlError, ControlOutput, Controller, Reference};
use hexa_model::ConfigError;

/// The SE(3) controller's bandwidths.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Se3Gains {
    /// Bandwidth of the position loop, rad/s (`K_x = m ω_x²`, `K_v = 2 ζ m ω_x`).
    pub position_bandwidth: f64,
    /// Bandwidth of the attitude loop, rad/s (`K_R = ω_R² J`, `K_Ω = 2 ζ ω_R J`).
    pub attitude_bandwidth: f64,
    /// Damping ratio ζ of both loops.
    pub damping: f64,
}

/// The attitude bandwidth the default rule starts from, rad/s: a sixth of the Nyquist
/// rate of a 50 Hz loop.
pub const SE3_ATTITUDE_BANDWIDTH: f64 = 26.0;
/// The position loop is this many times slower than the attitude loop by default: the
/// time-scale separation the law's stability argument rests on.
pub const SE3_LOOP_SEPARATION: f64 = 5.0;
/// The default damping ratio of both loops.
pub const SE3_DAMPING: f64 = 0.8;

impl Default for Se3Gains {
    /// The rule of [`Se3Gains::for_loop`] for a 50 Hz loop on rotors without lag: 26 and
    /// 5.2 rad/s, damped at 0.8.
    fn default() -> Self {
        Self::for_loop(0.02, 0.0)
    }
}

/// The bandwidths a file gives; a key left out follows the default rule, at the
/// controller's rate and its vehicle's rotor lag (`Se3Gains::for_loop`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize, Serialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Se3Settings {
    /// Bandwidth of the position loop, rad/s. Default: the attitude bandwidth / 5.
    pub position_bandwidth: Option<f64>,
    /// Bandwidth of the attitude loop, rad/s. Default: 26 rad/s, lowered to a sixth of
    /// the control loop's Nyquist rate (π × rate / 6) and to the rotors' bandwidth
    /// (1 / `motor_tau` of the controller's vehicle) where those are lower.
    pub attitude_bandwidth: Option<f64>,
    /// Damping ratio of both loops. Default 0.8.
    pub damping: Option<f64>,
}

impl Se3Settings {
    /// The gains for a loop of period `period` (s) on rotors of time constant `motor_tau`
    /// (s, 0 for none): those given, the default rule for the rest.
    #[must_use]
    pub fn gains(&self, period: f64, motor_tau: f64) -> Se3Gains {
        let rule = Se3Gains::for_loop(period, motor_tau);
        let attitude_bandwidth = self.attitude_bandwidth.unwrap_or(rule.attitude_bandwidth);
        Se3Gains {
            position_bandwidth: self
                .position_bandwidth
                .unwrap_or(attitude_bandwidth / SE3_LOOP_SEPARATION),
            attitude_bandwidth,
            damping: self.damping.unwrap_or(rule.damping),
        }
    }
}

impl Se3Gains {
    /// The default rule: the attitude loop at [`SE3_ATTITUDE_BANDWIDTH`], lowered to a
    /// sixth of the loop's Nyquist rate `π / (6 period)` and to the rotors' bandwidth
    /// `1 / motor_tau` where those are lower (a loop sampled too slowly, or rotors too slow
    /// to follow it, rings: at 25 Hz behind a 30 ms lag 26 rad/s diverges), the position
    /// loop [`SE3_LOOP_SEPARATION`] times slower, both damped at [`SE3_DAMPING`].
    #[must_use]
    pub fn for_loop(period: f64, motor_tau: f64) -> Self {
        let nyquist = std::f64::consts::PI / period;
        let mut attitude_bandwidth = SE3_ATTITUDE_BANDWIDTH.min(nyquist / 6.0);
        if motor_tau > 0.0 {
            attitude_bandwidth = attitude_bandwidth.min(1.0 / motor_tau);
        }
        Self {
            position_bandwidth: attitude_bandwidth / SE3_LOOP_SEPARATION,
            attitude_bandwidth,
            damping: SE3_DAMPING,
        }
    }

    /// Each a positive finite number, the attitude loop faster than the position loop.
    ///
    /// # Errors
    /// [`ConfigError`] naming the gain (`se3.position_bandwidth`, …).
    pub fn validate(&self) -> Result<(), ConfigError> {
        for (key, v) in [
            ("se3.position_bandwidth", self.position_bandwidth),
            ("se3.attitude_bandwidth", self.attitude_bandwidth),
            ("se3.damping", self.damping),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError::new(
                    key,
                    format!("{v}: must be a positive finite number"),
                ));
            }
        }
        if self.attitude_bandwidth <= self.position_bandwidth {
            return Err(ConfigError::new(
                "se3.attitude_bandwidth",
                format!(
                    "{}: must exceed the position bandwidth {} (the inner loop must be the faster)",
                    self.attitude_bandwidth, self.position_bandwidth
                ),
            ));
        }
        Ok(())
    }
}

/// `v^`: the skew matrix with `v^ w = v × w`.
fn hat(v: &Vector3<f64>) -> Matrix3<f64> {
    v.cross_matrix()
}

/// `M^∨` of a skew matrix.
fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(m[(2, 1)], m[(0, 2)], m[(1, 0)])
}

/// The wrench `[f, M]` of the law for the state `x` and the reference point `r` (state,
/// thrusts, state derivative), with the gains as matrices and `moment_d` the estimated
/// body moment.
pub(crate) struct Law {
    pub k_x: f64,
    pub k_v: f64,
    pub k_r: Matrix3<f64>,
    pub k_w: Matrix3<f64>,
}

impl Law {
    pub(crate) fn of<const ROTORS: usize>(model: &Model<ROTORS>, g: &Se3Gains) -> Self {
        let p = &model.vehicle.params;
        let j = Matrix3::from_diagonal(&model.vehicle.inertia);
        let (wx, wr, z) = (g.position_bandwidth, g.attitude_bandwidth, g.damping);
        Self {
            k_x: p.m * wx * wx,
            k_v: 2.0 * z * p.m * wx,
            k_r: j * (wr * wr),
            k_w: j * (2.0 * z * wr),
        }
    }

    pub(crate) fn wrench<const ROTORS: usize>(
        &self,
        model: &Model<ROTORS>,
        x: &State,
        r: &crate::flatness::RefPoint<ROTORS>,
        moment_d: &Vector3<f64>,
    ) -> Vector4<f64> {
        let p = &model.vehicle.params;
        let j = Matrix3::from_diagonal(&model.vehicle.inertia);
        let rot = rotation(&euler(x));
        let rot_ref = rotation(&euler(&r.x));
        let e3 = Vector3::z();
        let force_ref = model.vehicle.rotors.force_in_e(&rot_ref, &r.thrusts);
        let e_x = x.fixed_rows::<3>(X) - r.x.fixed_rows::<3>(X);
        let e_v = rot * velocity_b(x) - r.xdot.fixed_rows::<3>(X);
        let force = force_ref - e_x * self.k_x - e_v * self.k_v;
        let f = force.dot(&(rot * e3));
        let b3 = force.normalize();
        let psi = r.x[hexa_model::layout::PSI];
        let b1_ref = Vector3::new(psi.cos(), psi.sin(), 0.0);
        let b2 = b3.cross(&b1_ref).normalize();
        let b1 = b2.cross(&b3);
        let rot_c = Matrix3::from_columns(&[b1, b2, b3]);
        let w = rates_b(x);
        let w_c = r.x.fixed_rows::<3>(P).into_owned();
        let dw_c = r.xdot.fixed_rows::<3>(P).into_owned();
        let e_r = vee(&(rot_c.transpose() * rot - rot.transpose() * rot_c)) * 0.5;
        let rel = rot.transpose() * rot_c;
        let e_w = w - rel * w_c;
        let m = -self.k_r * e_r - self.k_w * e_w + w.cross(&(j * w))
            - j * (hat(&w) * rel * w_c - rel * dw_c)
            + w * p.kr
            - moment_d;
        Vector4::new(f, m[0], m[1], m[2])
    }
}

/// The SE(3) tracking controller on a reference, its wrench allocated with priorities.
pub struct Se3Controller<R: Reference<ROTORS>, const ROTORS: usize = NU> {
    model: Model<ROTORS>,
    reference: R,
    law: Law,
    allocation: PrioritisedAllocation<ROTORS>,
    moment_d: Vector3<f64>,
}

impl<R: Reference<ROTORS>, const ROTORS: usize> Se3Controller<R, ROTORS> {
    /// The controller for `model` on `reference` with `gains`.
    ///
    /// # Errors
    /// [`ConfigError`] for gains [`Se3Gains::validate`] refuses.
    pub fn new(model: Model<ROTORS>, reference: R, gains: Se3Gains) -> Result<Self, ConfigError> {
        gains.validate()?;
        Ok(Self {
            law: Law::of(&model, &gains),
            allocation: PrioritisedAllocation::new(&model),
            model,
            reference,
            moment_d: Vector3::zeros(),
        })
    }
}

impl<R: Reference<ROTORS>, const ROTORS: usize> Se3Controller<R, ROTORS> {
    /// The law's wrench `[f, Mx, My, Mz]` for the state `x` at time `t`, before the
    /// allocation.
    #[must_use]
    pub fn wrench(&self, t: f64, x: &State) -> Vector4<f64> {
        self.law
            .wrench(&self.model, x, &self.reference.at(t), &self.moment_d)
    }
}

impl<R: Reference<ROTORS>, const ROTORS: usize> Controller<ROTORS> for Se3Controller<R, ROTORS> {
    fn step(&mut self, t: f64, x: &State) -> Result<ControlOutput<ROTORS>, ControlError> {
        // The model's domain, as every controller checks it (a state at gimbal lock).
        self.model.f(
            x,
            &hexa_model::Thrusts::<ROTORS>::zeros(),
            &Disturbance::none(),
        )?;
        let r = self.reference.at(t);
        let wrench = self.law.wrench(&self.model, x, &r, &self.moment_d);
        if let Some(index) = wrench.iter().position(|v| !v.is_finite()) {
            // A thrust vector of zero length has no direction (free fall asked for).
            return Err(ControlError::Model(hexa_model::ModelError::NonFinite {
                what: "se3 wrench",
                index,
                value: wrench[index],
            }));
        }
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
        self.moment_d = d.moment_b;
    }

    fn name(&self) -> &'static str {
        "se3"
    }
}
