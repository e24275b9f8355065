//! `ẋ = f(x, T, d)` of docs/model.md and its analytic Jacobians.
//!
//! Everything here is fixed-size and allocation-free: one evaluation of `f` and one of
//! `(A, B)` sit in the MPC's per-step hot path N times.
//!
//! The Jacobians are written out by hand from the block form
//! ```text
//! ξ̇ = R V
//! V̇ = F_drag(V_a)/m − g Rᵀ e3 − Ω × V + (ΣT/m) e3 + F_d/m,   V_a = V − Rᵀ w_E
//! σ̇ = S(φ, θ) Ω
//! Ω̇ = J⁻¹ (E_M T − k_r Ω − Ω × J Ω + M_d)
//! ```
//! with `∂R/∂φ = Rz Ry Rx'`, `∂R/∂θ = Rz Ry' Rx`, `∂R/∂ψ = Rz' Ry Rx`, and
//! `∂F_drag/∂V_a = −k_t I − ½ ρ diag(C_D A) (|V_a| I + V_a V_aᵀ / |V_a|)`.

use nalgebra::{Matrix3, SMatrix, Vector3};

use crate::error::ModelError;
use crate::layout::*;
use crate::params::Vehicle;

/// Below this |cos θ| the Euler-rate map is treated as singular.
pub const GIMBAL_GUARD: f64 = 1e-6;

/// External inputs that are not commands. Frames as named.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Disturbance {
    /// Wind velocity in E, m/s (acts through drag on the air-relative velocity).
    pub wind_e: Vector3<f64>,
    /// Force on the body, in B, N.
    pub force_b: Vector3<f64>,
    /// Moment on the body, in B, N m.
    pub moment_b: Vector3<f64>,
}

impl Disturbance {
    /// No wind, no force, no moment.
    #[must_use]
    pub fn none() -> Self {
        Self::default()
    }
}

/// `f`, `A = ∂f/∂x`, `B = ∂f/∂T` and `∂f/∂w_E` at one point.
#[derive(Debug, Clone, PartialEq)]
pub struct Jacobians<const ROTORS: usize = NU> {
    /// `f(x, T, d)`, the state derivative.
    pub f: State,
    /// `∂f/∂x`.
    pub A: MatA,
    /// `∂f/∂T`.
    pub B: MatB<ROTORS>,
    /// `∂f/∂w_E`, 12×3.
    pub Aw: SMatrix<f64, NX, 3>,
}

/// The equations of motion of one vehicle with `R` rotors (the paper's hexacopter by
/// default).
///
/// ```
/// use hexa_model::{Disturbance, Model, Thrusts};
/// use nalgebra::Vector3;
/// let m = Model::default();
/// // Hover: equal thrusts m g / 6 hold the state still.
/// let (x, t) = m.hover(Vector3::new(0.0, 0.0, 5.0), 0.3);
/// assert!((t[0] - 4.0 * 9.81 / 6.0).abs() < 1e-2);
/// let f0 = m.f(&x, &t, &Disturbance::none())?;
/// assert!(f0.amax() < 1e-12);
/// // One more newton on every rotor accelerates the vehicle upwards at 6 N / m.
/// let dx = m.f(&x, &(t + Thrusts::repeat(1.0)), &Disturbance::none())?;
/// assert!((dx[5] - 6.0 / m.vehicle.params.m).abs() < 1e-12);
/// // The Jacobians agree with a finite difference of f.
/// let j = m.jacobians(&x, &t, &Disturbance::none())?;
/// let h = 1e-6;
/// let dplus = m.f(&x, &(t + Thrusts::from_fn(|i, _| if i == 2 { h } else { 0.0 })), &Disturbance::none())?;
/// assert!(((dplus[9] - f0[9]) / h - j.B[(9, 2)]).abs() < 1e-5);
/// # Ok::<(), hexa_model::ModelError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct Model<const ROTORS: usize = NU> {
    /// The vehicle: parameters, rotor geometry and what follows from them.
    pub vehicle: Vehicle<ROTORS>,
    /// `B` does not depend on the state (thrusts enter affinely): computed once.
    b: MatB<ROTORS>,
    inv_j: Vector3<f64>,
    /// `½ ρ C_D A_ref` per body axis, kg/m.
    quad_drag: Vector3<f64>,
}

/// Sines and cosines of the Euler angles, computed once per evaluation.
struct Trig {
    sf: f64,
    cf: f64,
    st: f64,
    ct: f64,
    ss: f64,
    cs: f64,
}

impl Trig {
    fn from_euler(e: &Vector3<f64>) -> Self {
        let (sf, cf) = e[0].sin_cos();
        let (st, ct) = e[1].sin_cos();
        let (ss, cs) = e[2].sin_cos();
        Self {
            sf,
            cf,
            st,
            ct,
            ss,
            cs,
        }
    }

    /// The state's attitude, refused at gimbal lock.
    fn new(x: &State) -> Result<Self, ModelError> {
        let t = Self::from_euler(&euler(x));
        if t.ct.abs() < GIMBAL_GUARD {
            return Err(ModelError::GimbalLock {
                theta: x[THETA],
                cos_theta: t.ct,
            });
        }
        Ok(t)
    }

    fn rx(&self) -> Matrix3<f64> {
        Matrix3::new(1.0, 0.0, 0.0, 0.0, self.cf, -self.sf, 0.0, self.sf, self.cf)
    }
    fn ry(&self) -> Matrix3<f64> {
        Matrix3::new(self.ct, 0.0, self.st, 0.0, 1.0, 0.0, -self.st, 0.0, self.ct)
    }
    fn rz(&self) -> Matrix3<f64> {
        Matrix3::new(self.cs, -self.ss, 0.0, self.ss, self.cs, 0.0, 0.0, 0.0, 1.0)
    }
    fn drx(&self) -> Matrix3<f64> {
        Matrix3::new(
            0.0, 0.0, 0.0, 0.0, -self.sf, -self.cf, 0.0, self.cf, -self.sf,
        )
    }
    fn dry(&self) -> Matrix3<f64> {
        Matrix3::new(
            -self.st, 0.0, self.ct, 0.0, 0.0, 0.0, -self.ct, 0.0, -self.st,
        )
    }
    fn drz(&self) -> Matrix3<f64> {
        Matrix3::new(
            -self.ss, -self.cs, 0.0, self.cs, -self.ss, 0.0, 0.0, 0.0, 0.0,
        )
    }

    /// Euler-rate map S(φ, θ): σ̇ = S Ω.
    fn s(&self) -> Matrix3<f64> {
        let tt = self.st / self.ct;
        Matrix3::new(
            1.0,
            self.sf * tt,
            self.cf * tt,
            0.0,
            self.cf,
            -self.sf,
            0.0,
            self.sf / self.ct,
            self.cf / self.ct,
        )
    }
}

/// Body-to-inertial rotation `R = Rz(ψ) Ry(θ) Rx(φ)`.
#[must_use]
pub fn rotation(euler: &Vector3<f64>) -> Matrix3<f64> {
    let t = Trig::from_euler(euler);
    t.rz() * t.ry() * t.rx()
}

fn check_finite<const N: usize>(
    what: &'static str,
    v: &SMatrix<f64, N, 1>,
) -> Result<(), ModelError> {
    match v.iter().position(|e| !e.is_finite()) {
        Some(index) => Err(ModelError::NonFinite {
            what,
            index,
            value: v[index],
        }),
        None => Ok(()),
    }
}

fn check_inputs<const ROTORS: usize>(
    x: &State,
    t: &Thrusts<ROTORS>,
    d: &Disturbance,
) -> Result<(), ModelError> {
    check_finite("state", x)?;
    check_finite("thrust", t)?;
    check_finite("wind", &d.wind_e)?;
    check_finite("force", &d.force_b)?;
    check_finite("moment", &d.moment_b)
}

impl<const ROTORS: usize> Model<ROTORS> {
    #[must_use]
    /// The model of `vehicle`.
    pub fn new(vehicle: Vehicle<ROTORS>) -> Self {
        let p = &vehicle.params;
        let inv_j = vehicle.inertia.map(|j| 1.0 / j);
        let w = vehicle.rotors.wrench_map();
        let mut b = MatB::<ROTORS>::zeros();
        for i in 0..ROTORS {
            for k in 0..3 {
                b[(U + k, i)] = w[(k, i)] / p.m;
                b[(P + k, i)] = w[(3 + k, i)] * inv_j[k];
            }
        }
        let quad_drag = Vector3::from(p.drag_area) * (0.5 * p.rho);
        Self {
            b,
            inv_j,
            quad_drag,
            vehicle,
        }
    }

    /// The drag force in B for an air-relative velocity in B, N.
    fn drag(&self, va: &Vector3<f64>) -> Vector3<f64> {
        let kt = self.vehicle.params.kt;
        -kt * va - self.quad_drag.component_mul(va) * va.norm()
    }

    /// `∂F_drag/∂V_a`: continuous at V_a = 0, where the quadratic part vanishes.
    fn drag_jacobian(&self, va: &Vector3<f64>) -> Matrix3<f64> {
        let kt = self.vehicle.params.kt;
        let n = va.norm();
        let mut j = Matrix3::from_diagonal_element(-kt);
        if n > 0.0 {
            let outer = va * va.transpose() / n + Matrix3::from_diagonal_element(n);
            j -= Matrix3::from_diagonal(&self.quad_drag) * outer;
        }
        j
    }

    /// `ẋ = f(x, T, d)`.
    ///
    /// # Errors
    /// [`ModelError::GimbalLock`] where |cos θ| < 1e-6, [`ModelError::NonFinite`] for a NaN
    /// or infinite input.
    pub fn f(&self, x: &State, t: &Thrusts<ROTORS>, d: &Disturbance) -> Result<State, ModelError> {
        check_inputs(x, t, d)?;
        let tr = Trig::new(x)?;
        Ok(self.f_unchecked(&tr, x, t, d))
    }

    fn f_unchecked(&self, tr: &Trig, x: &State, t: &Thrusts<ROTORS>, d: &Disturbance) -> State {
        let p = &self.vehicle.params;
        let r = tr.rz() * tr.ry() * tr.rx();
        let vb = velocity_b(x);
        let om = rates_b(x);
        let va = vb - r.tr_mul(&d.wind_e);
        let gravity_b = Vector3::new(p.g * tr.st, -p.g * tr.sf * tr.ct, -p.g * tr.cf * tr.ct);
        let mut vdot = (self.drag(&va) + d.force_b) / p.m + gravity_b - om.cross(&vb);
        let j = self.vehicle.inertia;
        let jom = j.component_mul(&om);
        let mut omdot =
            (d.moment_b - self.vehicle.params.kr * om - om.cross(&jom)).component_mul(&self.inv_j);
        // Thrust: B is constant, so its product covers both the rotors' force over m and
        // J⁻¹ M(T). The force across z_B only where rotors are tilted: adding its zeros
        // could turn a −0 into +0, and the paper's hexacopter flies the same bits as ever.
        let bt = self.b * t;
        vdot[2] += bt[W];
        if self.vehicle.rotors.lateral() {
            vdot[0] += bt[U];
            vdot[1] += bt[V];
        }
        omdot += bt.fixed_rows::<3>(P);

        let mut xdot = State::zeros();
        xdot.fixed_rows_mut::<3>(X).copy_from(&(r * vb));
        xdot.fixed_rows_mut::<3>(U).copy_from(&vdot);
        xdot.fixed_rows_mut::<3>(PHI).copy_from(&(tr.s() * om));
        xdot.fixed_rows_mut::<3>(P).copy_from(&omdot);
        xdot
    }

    /// `B = ∂f/∂T`: constant, since the thrusts enter affinely.
    #[must_use]
    pub fn b(&self) -> &MatB<ROTORS> {
        &self.b
    }

    /// `∂f/∂(F_d, M_d)`, 12 × 6: the body force enters the velocity rows as `I / m`, the
    /// body moment the rate rows as `J⁻¹`. Constant, like [`Model::b`]: the estimator's
    /// disturbance columns.
    #[must_use]
    pub fn disturbance_matrix(&self) -> SMatrix<f64, NX, 6> {
        let mut e = SMatrix::<f64, NX, 6>::zeros();
        let m = self.vehicle.params.m;
        for k in 0..3 {
            e[(U + k, k)] = 1.0 / m;
            e[(P + k, 3 + k)] = self.inv_j[k];
        }
        e
    }

    /// What an accelerometer fixed to the body reads: the specific force in B, m/s², the
    /// non-gravitational force over the mass, `(ΣT e3 + F_drag(V − Rᵀ w_E) + F_d) / m`.
    /// It reads zero in free fall and `+g` along z_B at hover.
    ///
    /// # Errors
    /// As [`Model::f`].
    pub fn specific_force(
        &self,
        x: &State,
        t: &Thrusts<ROTORS>,
        d: &Disturbance,
    ) -> Result<Vector3<f64>, ModelError> {
        check_inputs(x, t, d)?;
        let tr = Trig::new(x)?;
        let r = tr.rz() * tr.ry() * tr.rx();
        let va = velocity_b(x) - r.tr_mul(&d.wind_e);
        let mut a = (self.drag(&va) + d.force_b) / self.vehicle.params.m;
        let bt = self.b * t;
        a[2] += bt[W];
        if self.vehicle.rotors.lateral() {
            a[0] += bt[U];
            a[1] += bt[V];
        }
        Ok(a)
    }

    /// `∂/∂V` of [`Model::specific_force`] with no wind, 1/s: the drag Jacobian over the
    /// mass (the only state the specific force depends on then).
    #[must_use]
    pub fn specific_force_velocity_jacobian(&self, x: &State) -> Matrix3<f64> {
        self.drag_jacobian(&velocity_b(x)) / self.vehicle.params.m
    }

    /// `f`, `A`, `B` and `∂f/∂w_E` at `(x, T, d)`, all analytic.
    ///
    /// # Errors
    /// As [`Model::f`].
    pub fn jacobians(
        &self,
        x: &State,
        t: &Thrusts<ROTORS>,
        d: &Disturbance,
    ) -> Result<Jacobians<ROTORS>, ModelError> {
        check_inputs(x, t, d)?;
        let tr = Trig::new(x)?;
        let f = self.f_unchecked(&tr, x, t, d);
        let p = &self.vehicle.params;
        let (rx, ry, rz) = (tr.rx(), tr.ry(), tr.rz());
        let r = rz * ry * rx;
        // ∂R/∂σ_j for σ = (φ, θ, ψ).
        let dr = [rz * ry * tr.drx(), rz * tr.dry() * rx, tr.drz() * ry * rx];
        let vb = velocity_b(x);
        let om = rates_b(x);
        let va = vb - r.tr_mul(&d.wind_e);
        let jd = self.drag_jacobian(&va) / p.m;
        let e3 = Vector3::z();

        let mut a = MatA::zeros();
        // Position rows: ξ̇ = R V.
        a.fixed_view_mut::<3, 3>(X, U).copy_from(&r);
        for (j, drj) in dr.iter().enumerate() {
            a.fixed_view_mut::<3, 1>(X, PHI + j).copy_from(&(drj * vb));
        }
        // Velocity rows.
        let mut dv_dv = jd;
        dv_dv -= om.cross_matrix();
        a.fixed_view_mut::<3, 3>(U, U).copy_from(&dv_dv);
        for (j, drj) in dr.iter().enumerate() {
            let dva = -drj.tr_mul(&d.wind_e);
            let col = jd * dva - p.g * drj.tr_mul(&e3);
            a.fixed_view_mut::<3, 1>(U, PHI + j).copy_from(&col);
        }
        a.fixed_view_mut::<3, 3>(U, P).copy_from(&vb.cross_matrix());
        // Euler rows: σ̇ = S Ω.
        let tt = tr.st / tr.ct;
        let (q, rr) = (om[1], om[2]);
        a[(PHI, PHI)] = tr.cf * tt * q - tr.sf * tt * rr;
        a[(THETA, PHI)] = -tr.sf * q - tr.cf * rr;
        a[(PSI, PHI)] = (tr.cf * q - tr.sf * rr) / tr.ct;
        let c2 = tr.ct * tr.ct;
        a[(PHI, THETA)] = (tr.sf * q + tr.cf * rr) / c2;
        a[(PSI, THETA)] = (tr.sf * q + tr.cf * rr) * tr.st / c2;
        a.fixed_view_mut::<3, 3>(PHI, P).copy_from(&tr.s());
        // Rate rows: Ω̇ = J⁻¹(M − k_r Ω − Ω × JΩ + M_d).
        let j = self.vehicle.inertia;
        let kr = p.kr;
        let (pp, qq) = (om[0], om[1]);
        let ij = self.inv_j;
        a[(P, P)] = -kr * ij[0];
        a[(P, Q)] = -rr * (j[2] - j[1]) * ij[0];
        a[(P, R)] = -qq * (j[2] - j[1]) * ij[0];
        a[(Q, P)] = -rr * (j[0] - j[2]) * ij[1];
        a[(Q, Q)] = -kr * ij[1];
        a[(Q, R)] = -pp * (j[0] - j[2]) * ij[1];
        a[(R, P)] = -qq * (j[1] - j[0]) * ij[2];
        a[(R, Q)] = -pp * (j[1] - j[0]) * ij[2];
        a[(R, R)] = -kr * ij[2];

        let mut aw = SMatrix::<f64, NX, 3>::zeros();
        aw.fixed_view_mut::<3, 3>(U, 0)
            .copy_from(&(-jd * r.transpose()));

        Ok(Jacobians {
            f,
            A: a,
            B: self.b,
            Aw: aw,
        })
    }

    /// The state of hover at `position` with yaw `psi`, and the thrusts that hold it with
    /// no disturbance ([`Vehicle::hover_thrusts`]: `m g / 6` each for the paper's
    /// hexacopter).
    #[must_use]
    pub fn hover(&self, position: Vector3<f64>, psi: f64) -> (State, Thrusts<ROTORS>) {
        let mut x = State::zeros();
        x.fixed_rows_mut::<3>(X).copy_from(&position);
        x[PSI] = psi;
        (x, self.vehicle.hover_thrusts())
    }

    /// `J⁻¹` diagonal, 1/(kg m²).
    #[must_use]
    pub fn inverse_inertia(&self) -> &Vector3<f64> {
        &self.inv_j
    }
}

impl Default for Model {
    fn default() -> Self {
        Self::new(Vehicle::default())
    }
}

/// The model of a vehicle of any rotor count the types are built for: what a program
/// holds that reads its vehicle from a file ([`with_model!`](crate::with_model) runs one
/// body for whichever it is).
#[derive(Debug, Clone, PartialEq)]
pub enum AnyModel {
    /// A quadrotor (or any four-rotor table).
    Four(Model<4>),
    /// A hexacopter, the paper's by default.
    Six(Model<6>),
    /// An octocopter or X8.
    Eight(Model<8>),
    /// Twelve rotors (a table).
    Twelve(Model<12>),
}

impl AnyModel {
    /// The model of `vehicle`.
    #[must_use]
    pub fn new(vehicle: crate::AnyVehicle) -> Self {
        use crate::AnyVehicle as V;
        match vehicle {
            V::Four(v) => Self::Four(Model::new(v)),
            V::Six(v) => Self::Six(Model::new(v)),
            V::Eight(v) => Self::Eight(Model::new(v)),
            V::Twelve(v) => Self::Twelve(Model::new(v)),
        }
    }

    /// Its number of rotors.
    #[must_use]
    pub fn rotor_count(&self) -> usize {
        crate::with_model!(self, m => m.vehicle.rotors.count())
    }
}

/// Runs `body` with `m` bound to the model inside an [`AnyModel`], whatever its rotor
/// count (the body is compiled once per count).
#[macro_export]
macro_rules! with_model {
    ($any:expr, $m:ident => $body:expr) => {
        match $any {
            $crate::AnyModel::Four($m) => $body,
            $crate::AnyModel::Six($m) => $body,
            $crate::AnyModel::Eight($m) => $body,
            $crate::AnyModel::Twelve($m) => $body,
        }
    };
}
