//! Feed-forward by differential flatness of docs/model.md's model.
//!
//! In E the translational dynamics read `m ξ̈ = ΣT · R e3 − k_t (ξ̇ − w_E) − m g e3`
//! (the body-frame form with `Ω × V` is the same equation seen from B). So from the flat
//! outputs (position, its derivatives, yaw):
//! ```text
//! t = m (ξ̈ + g e3) + k_t (ξ̇ − w_E)       thrust vector, ΣT = |t|, z_B = t/|t|
//! ṫ = m ξ⃛ + k_t ξ̈,  ẗ = m ξ⁗ + k_t ξ⃛    (mean wind held constant)
//! x_B ∝ y_C × z_B,  y_C = (−sin ψ, cos ψ, 0),  y_B = z_B × x_B   (Z-Y-X Euler angles)
//! Ω = vee(Rᵀ Ṙ),  Ω̇ = vee(Ṙᵀ Ṙ + Rᵀ R̈)
//! M = J Ω̇ + Ω × J Ω + k_r Ω,   [ΣT, M] = E T
//! ```
//! and `T` is the minimum-norm solution of the wrench equation over the healthy rotors:
//! of the six thrusts only four wrench directions are controlled, and the two redundant
//! directions (the null space of E) are set to zero, i.e. no internal thrust fight.
//! Where rotors are tilted (a cant, a rotor table), differential thrust also gives a force
//! across z_B, and the thrusts solve the whole 6 × 6 wrench map. With every rotor working
//! the attitude then follows the acceleration alone, `t_att = m (ξ̈ + g e3)`, and the rotors'
//! lateral force takes the drag and the body force (the vehicle holds level against a
//! known wind instead of leaning into it); with a rotor failed the map loses rank, and the
//! attitude is a flat vehicle's, the thrusts giving as little lateral force as they can.
//!
//! With the optional quadratic drag the thrust vector includes it (two fixed-point
//! passes for the attitude it depends on), but rates and moments neglect its derivatives.

use nalgebra::{Matrix3, SMatrix, Vector3, Vector4};

use hexa_model::{
    layout::{P, PHI, U, X},
    rotors::Allocation,
    Disturbance, Model, State, Thrusts, NU,
};

use crate::trajectory::FlatOutput;

/// One point of the model trajectory that realises a flat output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefPoint<const ROTORS: usize = NU> {
    /// The model state.
    pub x: State,
    /// The rotor thrusts, N.
    pub thrusts: Thrusts<ROTORS>,
    /// `ẋ` along the reference, for checks: `f(x, T) = ẋ`.
    pub xdot: State,
}

/// Unit vector of `a` and its first two time derivatives, from those of `a`.
fn normalise(a: Vector3<f64>, da: Vector3<f64>, dda: Vector3<f64>) -> [Vector3<f64>; 3] {
    let n = a.norm();
    let u = a / n;
    let dn = u.dot(&da);
    let du = (da - u * dn) / n;
    let ddn = du.dot(&da) + u.dot(&dda);
    let ddu = (dda - du * (2.0 * dn) - u * ddn) / n;
    [u, du, ddu]
}

fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        m[(2, 1)] - m[(1, 2)],
        m[(0, 2)] - m[(2, 0)],
        m[(1, 0)] - m[(0, 1)],
    ) * 0.5
}

/// The flatness map for one vehicle, a known mean wind and a set of healthy rotors.
#[derive(Debug, Clone)]
pub struct Flatness<const ROTORS: usize = NU> {
    model: Model<ROTORS>,
    wind_e: Vector3<f64>,
    /// Body force (B, N) and moment (B, N m) the feed-forward compensates.
    force_b: Vector3<f64>,
    moment_b: Vector3<f64>,
    /// Minimum-norm right inverse of the wrench map over the healthy rotors (6 × 4).
    alloc_pinv: SMatrix<f64, ROTORS, 4>,
    /// Where rotors are tilted, that of the whole 6 × 6 map; `None` for rotors along z_B.
    lateral_pinv: Option<SMatrix<f64, ROTORS, 6>>,
    /// Tilted rotors, all working: the lateral force takes the drag and body force.
    holds_level: bool,
}

impl<const ROTORS: usize> Flatness<ROTORS> {
    #[must_use]
    /// The flatness map of `model` with the mean wind `wind_e` (E, m/s), every rotor working.
    pub fn new(model: Model<ROTORS>, wind_e: Vector3<f64>) -> Self {
        let mut f = Self {
            model,
            wind_e,
            force_b: Vector3::zeros(),
            moment_b: Vector3::zeros(),
            alloc_pinv: SMatrix::zeros(),
            lateral_pinv: None,
            holds_level: false,
        };
        f.set_healthy([true; ROTORS]);
        f
    }

    /// Re-derives the allocation for the rotors that still work (a failed rotor's column
    /// of E is removed, so it gets zero thrust).
    pub fn set_healthy(&mut self, healthy: [bool; ROTORS]) {
        let rotors = &self.model.vehicle.rotors;
        let mut e: Allocation<ROTORS> = *rotors.allocation();
        let mut w = *rotors.wrench_map();
        for (i, ok) in healthy.iter().enumerate() {
            if !ok {
                e.column_mut(i).fill(0.0);
                w.column_mut(i).fill(0.0);
            }
        }
        self.alloc_pinv = hexa_model::rotors::pseudo_inverse(&e);
        self.lateral_pinv = rotors
            .lateral()
            .then(|| hexa_model::rotors::wrench_pseudo_inverse(&w));
        self.holds_level = rotors.lateral() && healthy.iter().all(|ok| *ok);
    }

    /// The mean wind the feed-forward compensates, E, m/s.
    pub fn set_wind(&mut self, wind_e: Vector3<f64>) {
        self.wind_e = wind_e;
    }

    /// The whole disturbance the feed-forward compensates: the wind, and a body force
    /// and moment (an estimator's, held constant along the reference).
    pub fn set_disturbance(&mut self, d: &Disturbance) {
        self.wind_e = d.wind_e;
        self.force_b = d.force_b;
        self.moment_b = d.moment_b;
    }

    #[must_use]
    /// The model the map inverts.
    pub fn model(&self) -> &Model<ROTORS> {
        &self.model
    }

    /// Thrusts for a wrench `[F_z, Mx, My, Mz]` (minimum norm over healthy rotors; with
    /// tilted rotors, no force across z_B, or as little as the healthy ones can give).
    #[must_use]
    pub fn allocate(&self, wrench: &Vector4<f64>) -> Thrusts<ROTORS> {
        match &self.lateral_pinv {
            Some(pinv) => {
                let w = wrench;
                pinv * nalgebra::Vector6::new(0.0, 0.0, w[0], w[1], w[2], w[3])
            }
            None => self.alloc_pinv * wrench,
        }
    }

    /// The model state, thrusts and state derivative that realise `out`.
    #[must_use]
    pub fn reference(&self, out: &FlatOutput) -> RefPoint<ROTORS> {
        let p = &self.model.vehicle.params;
        let (m, g, kt) = (p.m, p.g, p.kt);
        let [_, v, a, j, s] = out.pos;
        let [psi, dpsi, ddpsi] = out.yaw;
        let e3 = Vector3::z();
        let va = v - self.wind_e;
        let mut t = m * (a + g * e3) + kt * va;
        let dt = m * j + kt * a;
        let ddt = m * s + kt * j;
        let quad = self.model.vehicle.params.drag_area.iter().any(|&c| c > 0.0);
        // What depends on the attitude (quadratic drag in B, the body force), in E.
        let c = Vector3::from(self.model.vehicle.params.drag_area) * (0.5 * p.rho);
        let extra = |frame: &[[Vector3<f64>; 3]; 3]| {
            let r = Matrix3::from_columns(&[frame[0][0], frame[0][1], frame[0][2]]);
            let va_b = r.tr_mul(&va);
            r * (c.component_mul(&va_b) * va_b.norm() - self.force_b)
        };
        let (frame, rotor_force_b) = if self.holds_level {
            // The attitude from the acceleration alone; the rotors' force in B is all of
            // it, the drag and body force included.
            let frame = self.frame(m * (a + g * e3), m * j, m * s, psi, dpsi, ddpsi);
            let r = Matrix3::from_columns(&[frame[0][0], frame[0][1], frame[0][2]]);
            (frame, Some(r.tr_mul(&(t + extra(&frame)))))
        } else {
            let mut frame = self.frame(t, dt, ddt, psi, dpsi, ddpsi);
            if quad || self.force_b != Vector3::zeros() {
                // Each pass shrinks the error by |F_b + drag| / ΣT (a few per cent): two for
                // the drag alone as before, six with a body force (7e-10 m/s² left, measured).
                let passes = if self.force_b == Vector3::zeros() {
                    2
                } else {
                    6
                };
                for _ in 0..passes {
                    frame = self.frame(t + extra(&frame), dt, ddt, psi, dpsi, ddpsi);
                }
                t += extra(&frame);
            }
            (frame, None)
        };
        let [r, dr, ddr] = frame.map(|cols| Matrix3::from_columns(&cols));
        let omega = vee(&(r.transpose() * dr));
        let domega = vee(&(dr.transpose() * dr + r.transpose() * ddr));
        let theta = (-r[(2, 0)]).clamp(-1.0, 1.0).asin();
        let phi = r[(2, 1)].atan2(r[(2, 2)]);
        let vb = r.tr_mul(&v);
        let dvb = dr.tr_mul(&v) + r.tr_mul(&a);
        let jv = self.model.vehicle.inertia;
        let moment =
            jv.component_mul(&domega) + omega.cross(&jv.component_mul(&omega)) + p.kr * omega
                - self.moment_b;
        let thrusts = match (rotor_force_b, &self.lateral_pinv) {
            (Some(f), Some(pinv)) => {
                pinv * nalgebra::Vector6::new(f.x, f.y, f.z, moment[0], moment[1], moment[2])
            }
            _ => self.allocate(&Vector4::new(t.norm(), moment[0], moment[1], moment[2])),
        };

        let mut x = State::zeros();
        x.fixed_rows_mut::<3>(X).copy_from(&out.pos[0]);
        x.fixed_rows_mut::<3>(U).copy_from(&vb);
        x.fixed_rows_mut::<3>(PHI)
            .copy_from(&Vector3::new(phi, theta, psi));
        x.fixed_rows_mut::<3>(P).copy_from(&omega);
        let (sf, cf) = phi.sin_cos();
        let ct = theta.cos();
        let tt = theta.tan();
        let s_map = Matrix3::new(1.0, sf * tt, cf * tt, 0.0, cf, -sf, 0.0, sf / ct, cf / ct);
        let mut xdot = State::zeros();
        xdot.fixed_rows_mut::<3>(X).copy_from(&v);
        xdot.fixed_rows_mut::<3>(U).copy_from(&dvb);
        xdot.fixed_rows_mut::<3>(PHI).copy_from(&(s_map * omega));
        xdot.fixed_rows_mut::<3>(P).copy_from(&domega);
        RefPoint { x, thrusts, xdot }
    }

    /// Body axes as columns of R, with their first two derivatives: `[[x, y, z]; 3]`.
    fn frame(
        &self,
        t: Vector3<f64>,
        dt: Vector3<f64>,
        ddt: Vector3<f64>,
        psi: f64,
        dpsi: f64,
        ddpsi: f64,
    ) -> [[Vector3<f64>; 3]; 3] {
        let [z, dz, ddz] = normalise(t, dt, ddt);
        let (sp, cp) = psi.sin_cos();
        let yc = Vector3::new(-sp, cp, 0.0);
        let dyc = -dpsi * Vector3::new(cp, sp, 0.0);
        let ddyc = -ddpsi * Vector3::new(cp, sp, 0.0) + dpsi * dpsi * Vector3::new(sp, -cp, 0.0);
        let b = yc.cross(&z);
        let db = dyc.cross(&z) + yc.cross(&dz);
        let ddb = ddyc.cross(&z) + 2.0 * dyc.cross(&dz) + yc.cross(&ddz);
        let [x, dx, ddx] = normalise(b, db, ddb);
        let y = z.cross(&x);
        let dy = dz.cross(&x) + z.cross(&dx);
        let ddy = ddz.cross(&x) + 2.0 * dz.cross(&dx) + z.cross(&ddx);
        [[x, y, z], [dx, dy, dz], [ddx, ddy, ddz]]
    }
}
