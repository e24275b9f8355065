//! LQR about the flatness reference: `T = T_ref − K (x − x_ref)`, clipped to the rotor
//! limits, with K from the discrete (ZOH at the control period) or continuous Riccati
//! equation of the hover linearisation at the reference's initial yaw.

use hexa_model::{Discretiser, Disturbance, Model, State, Thrusts, NU, NX};
use nalgebra::{DMatrix, SMatrix, Vector3};

use crate::config::{positive, ConfigError};
use crate::controller::{
    state_error, ControlError, ControlOutput, Controller, Reference, ThrustLimits,
};
use crate::riccati;
use crate::weights::Weights;

/// The gain and cost-to-go matrix of an LQR design.
#[derive(Debug, Clone, PartialEq)]
pub struct LqrDesign<const ROTORS: usize = NU> {
    /// The gain, `T = T_ref − K δx`.
    pub K: SMatrix<f64, ROTORS, NX>,
    /// The cost-to-go matrix, `J = δxᵀ P δx` (½ of it for the discrete design's QP).
    pub P: SMatrix<f64, NX, NX>,
}

/// LQR about hover at `position` with yaw `psi`: discrete-time for the ZOH at `dt` when
/// given, continuous-time otherwise. Sign convention `T = T_hover − K (x − x_hover)`.
///
/// # Errors
/// [`ControlError`] when the Riccati solve fails, the yaw is not finite or `dt` is not
/// a positive finite number of seconds.
///
/// ```
/// use hexa_control::{hover_lqr, Weights};
/// use hexa_model::Model;
/// let d = hover_lqr(&Model::default(), &Weights::interface_defaults(), 0.0, Some(0.02))?;
/// // The hover thrust is held: a small altitude error gives a small, equal correction.
/// let dz = d.K.column(2);
/// assert!(dz.iter().all(|k| (k - dz[0]).abs() < 1e-9 && *k > 0.0));
/// # Ok::<(), hexa_control::ControlError>(())
/// ```
pub fn hover_lqr<const ROTORS: usize>(
    model: &Model<ROTORS>,
    weights: &Weights<ROTORS>,
    psi: f64,
    dt: Option<f64>,
) -> Result<LqrDesign<ROTORS>, ControlError> {
    if !psi.is_finite() {
        return Err(ConfigError::new("yaw", format!("{psi} rad: must be finite")).into());
    }
    let (x, t) = model.hover(Vector3::zeros(), psi);
    let j = model.jacobians(&x, &t, &Disturbance::none())?;
    let (q, r) = (weights.q_matrix(), weights.r_matrix());
    match dt {
        Some(h) => {
            positive("dt", h, " s")?;
            let d = Discretiser::Exact.discretise(&j, h);
            let p = riccati::dare(&d.Ad, &d.Bd, &q, &r)?;
            let k = riccati::dlqr_gain(&d.Ad, &d.Bd, &r, &p)?;
            Ok(LqrDesign { K: k, P: p })
        }
        None => {
            let dm = |m: &dyn Fn(usize, usize) -> f64, rows, cols| DMatrix::from_fn(rows, cols, m);
            let a = dm(&|i, k| j.A[(i, k)], NX, NX);
            let b = dm(&|i, k| j.B[(i, k)], NX, ROTORS);
            let qd = dm(&|i, k| q[(i, k)], NX, NX);
            let rd = dm(&|i, k| r[(i, k)], ROTORS, ROTORS);
            let p = riccati::care(&a, &b, &qd, &rd)?;
            let k = riccati::lqr_gain(&b, &rd, &p)?;
            Ok(LqrDesign {
                K: SMatrix::from_fn(|i, c| k[(i, c)]),
                P: SMatrix::from_fn(|i, c| p[(i, c)]),
            })
        }
    }
}

/// The LQR tracking controller.
pub struct LqrController<const ROTORS: usize = NU> {
    design: LqrDesign<ROTORS>,
    reference: Box<dyn Reference<ROTORS>>,
    limits: ThrustLimits<ROTORS>,
}

impl<const ROTORS: usize> LqrController<ROTORS> {
    /// The discrete LQR of `model` at `period` about hover at the reference's initial
    /// yaw, tracking `reference` within `model`'s rotor limits.
    ///
    /// # Errors
    /// As [`hover_lqr`].
    pub fn new(
        model: &Model<ROTORS>,
        reference: impl Reference<ROTORS> + 'static,
        weights: &Weights<ROTORS>,
        period: f64,
    ) -> Result<Self, ControlError> {
        let psi = reference.at(0.0).x[hexa_model::layout::PSI];
        let design = hover_lqr(model, weights, psi, Some(period))?;
        let p = &model.vehicle.params;
        let limits = ThrustLimits::new(p.t_min, p.t_max);
        Ok(Self {
            design,
            reference: Box::new(reference),
            limits,
        })
    }

    /// The design flown.
    #[must_use]
    pub fn design(&self) -> &LqrDesign<ROTORS> {
        &self.design
    }

    /// The LQR law about a reference point, before the limits (shared with the MPC's
    /// fallback, which clips it as it clips every command).
    pub(crate) fn law(
        k: &SMatrix<f64, ROTORS, NX>,
        x: &State,
        x_ref: &State,
        t_ref: &Thrusts<ROTORS>,
    ) -> Thrusts<ROTORS> {
        t_ref - k * state_error(x, x_ref)
    }
}

impl<const ROTORS: usize> Controller<ROTORS> for LqrController<ROTORS> {
    fn step(&mut self, t: f64, x: &State) -> Result<ControlOutput<ROTORS>, ControlError> {
        let r = self.reference.at(t);
        let thrusts = Self::law(&self.design.K, x, &r.x, &r.thrusts);
        Ok(self.limits.output(t, thrusts, r))
    }

    fn rotor_failed(&mut self, index: usize) {
        self.limits.fail(index);
        self.reference.set_healthy(self.limits.healthy());
    }

    fn set_wind(&mut self, wind_e: Vector3<f64>) {
        self.reference.set_wind(wind_e);
    }

    fn set_disturbance(&mut self, d: &Disturbance) {
        self.reference.set_disturbance(d);
    }

    fn name(&self) -> &'static str {
        "lqr"
    }
}
