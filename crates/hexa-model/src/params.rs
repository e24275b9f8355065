//! Vehicle parameters: the paper's Table 1 as defaults, overridable from a `[vehicle]`
//! TOML table, validated into a [`Vehicle`] that carries the derived constants.

use nalgebra::{Matrix3, Vector3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::airframe::{Airframe, RotorSpec};
use crate::error::ModelError;
use crate::layout::{Thrusts, NU, ROTOR_COUNTS};
use crate::rotors::{condition, wrench_pseudo_inverse, Rotor, RotorLayout};

/// The user-facing parameter set, as in a `[vehicle]` table. SI units throughout.
/// Unknown keys are rejected.
#[derive(Debug, Clone, PartialEq, Deserialize, JsonSchema, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    /// Mass, kg (Table 1: 4).
    pub m: f64,
    /// Gravity, m/s² (9.806).
    pub g: f64,
    /// Arm length, centre of gravity to rotor hub, m (0.36): the presets' scale (a rotor
    /// table gives its hubs' positions instead).
    pub l: f64,
    /// Air density, kg/m³ (1.293).
    pub rho: f64,
    /// Rotor radius, m (0.15).
    #[serde(rename = "R")]
    pub r: f64,
    /// Rotor disc area, m² (0.071).
    #[serde(rename = "A")]
    pub a: f64,
    /// Inertia about x_B, kg m² (3.8e-3).
    pub jx: f64,
    /// Inertia about y_B, kg m² (3.8e-3).
    pub jy: f64,
    /// Inertia about z_B, kg m² (7.1e-3).
    pub jz: f64,
    /// Translational drag coefficient, N s/m (4.8e-2).
    pub kt: f64,
    /// Rotational drag coefficient, N m s/rad (6.4e-4).
    pub kr: f64,
    /// Torque coefficient (1.037e-3).
    pub cq: f64,
    /// Thrust coefficient (0.01458).
    pub ct: f64,
    /// Upper thrust limit per rotor, N (project default 13.0).
    pub t_max: f64,
    /// Lower thrust limit per rotor, N (0).
    pub t_min: f64,
    /// Optional quadratic drag `C_D A_ref` per body axis, m² (extension, default off: 0).
    pub drag_area: [f64; 3],
    /// Optional first-order rotor lag time constant, s (extension, default off: 0).
    /// A plant term only: the 12-state model does not carry rotor states.
    pub motor_tau: f64,
    /// The rotor arrangement, a preset scaled by `l` (default `hexa`, the paper's
    /// hexacopter; flights take the six-rotor ones). Not with `rotors`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub airframe: Option<Airframe>,
    /// Each rotor of a preset tilted about its arm by this angle, rad, |cant| < 1.2: the
    /// thrust's part across z_B then adds to the rotor's reaction torque about z_B (more
    /// yaw authority) and, with alternating spins, differential thrust gives a lateral
    /// force (default 0). Not with `rotors`.
    pub cant: f64,
    /// The share of its thrust each lower rotor of a coaxial preset delivers, in (0, 1]
    /// (default 1; about 0.8 on real coaxial pairs). Only with `airframe = "coax_y6"` or
    /// `"coax_x8"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coax_efficiency: Option<f64>,
    /// A rotor table instead of a preset, `[[vehicle.rotors]]`, one row per rotor in
    /// their numbering (4, 6, 8 or 12 rows; flights take six).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rotors: Option<Vec<RotorSpec>>,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            m: 4.0,
            g: 9.806,
            l: 0.36,
            rho: 1.293,
            r: 0.15,
            a: 0.071,
            jx: 3.8e-3,
            jy: 3.8e-3,
            jz: 7.1e-3,
            kt: 4.8e-2,
            kr: 6.4e-4,
            cq: 1.037e-3,
            ct: 0.01458,
            t_max: 13.0,
            t_min: 0.0,
            drag_area: [0.0; 3],
            motor_tau: 0.0,
            airframe: None,
            cant: 0.0,
            coax_efficiency: None,
            rotors: None,
        }
    }
}

impl VehicleParams {
    /// How many rotors the parameters describe: the rotor table's rows, else the preset's
    /// count (six for the paper's hexacopter).
    #[must_use]
    pub fn rotor_count(&self) -> usize {
        match &self.rotors {
            Some(table) => table.len(),
            None => self.airframe.unwrap_or_default().count(),
        }
    }
}

/// A validated vehicle with `R` rotors: parameters plus the constants derived from them.
#[derive(Debug, Clone, PartialEq)]
pub struct Vehicle<const ROTORS: usize = NU> {
    /// The parameters as given (checked).
    pub params: VehicleParams,
    /// `k_T = ρ C_T A R²`, N s² (thrust per squared rotor speed).
    pub k_thrust: f64,
    /// `k_Q = ρ C_Q A R³`, N m s² (reaction torque per squared rotor speed).
    pub k_torque: f64,
    /// Diagonal inertia, kg m².
    pub inertia: Vector3<f64>,
    /// The rotors (position, axis, reaction torque, efficiency) and the wrench map derived
    /// from them.
    pub rotors: RotorLayout<ROTORS>,
    /// The thrusts that hold the vehicle level and still with no disturbance.
    hover: Thrusts<ROTORS>,
}

impl Default for Vehicle {
    fn default() -> Self {
        Self::new(VehicleParams::default()).expect("Table 1 is valid")
    }
}

/// Largest condition number of the wrench map a vehicle may have.
pub const MAX_WRENCH_CONDITION: f64 = 1e10;

impl<const ROTORS: usize> Vehicle<ROTORS> {
    /// Validates the parameters and derives `k_T`, `k_Q` and the rotor layout.
    ///
    /// # Errors
    /// [`ModelError::BadParameter`] naming the first key out of range,
    /// [`ModelError::BadRotors`] for a rotor table or preset that does not describe `R`
    /// rotors (or a row that is wrong).
    pub fn new(params: VehicleParams) -> Result<Self, ModelError> {
        let p = &params;
        let positive = [
            ("m", p.m),
            ("g", p.g),
            ("l", p.l),
            ("rho", p.rho),
            ("R", p.r),
            ("A", p.a),
            ("jx", p.jx),
            ("jy", p.jy),
            ("jz", p.jz),
            ("cq", p.cq),
            ("ct", p.ct),
            ("t_max", p.t_max),
        ];
        for (key, value) in positive {
            if !value.is_finite() {
                return Err(ModelError::BadParameter {
                    key,
                    value,
                    reason: "must be finite",
                });
            }
            if value <= 0.0 {
                return Err(ModelError::BadParameter {
                    key,
                    value,
                    reason: "must be positive",
                });
            }
        }
        let non_negative = [
            ("kt", p.kt),
            ("kr", p.kr),
            ("t_min", p.t_min),
            ("motor_tau", p.motor_tau),
            ("drag_area", p.drag_area[0]),
            ("drag_area", p.drag_area[1]),
            ("drag_area", p.drag_area[2]),
        ];
        for (key, value) in non_negative {
            if !value.is_finite() {
                return Err(ModelError::BadParameter {
                    key,
                    value,
                    reason: "must be finite",
                });
            }
            if value < 0.0 {
                return Err(ModelError::BadParameter {
                    key,
                    value,
                    reason: "must not be negative",
                });
            }
        }
        if p.t_min >= p.t_max {
            return Err(ModelError::BadParameter {
                key: "t_min",
                value: p.t_min,
                reason: "must be below t_max",
            });
        }
        // Each principal moment of a rigid body is at most the sum of the other two.
        let (jx, jy, jz) = (p.jx, p.jy, p.jz);
        if jx > jy + jz || jy > jx + jz || jz > jx + jy {
            return Err(ModelError::BadParameter {
                key: "jz",
                value: jz,
                reason: "inertias violate the triangle inequality of a rigid body",
            });
        }
        let k_thrust = p.rho * p.ct * p.a * p.r * p.r;
        let k_torque = p.rho * p.cq * p.a * p.r.powi(3);
        // Each input finite and positive is not enough: products of extreme values
        // overflow or underflow, and a NaN wrench map would stall every solver after it.
        // The error names the input furthest from 1 in magnitude, the likeliest culprit.
        let culprit = |keys: &[(&'static str, f64)]| {
            let (key, value) = keys
                .iter()
                .copied()
                .max_by(|a, b| a.1.ln().abs().total_cmp(&b.1.ln().abs()))
                .unwrap_or(("rho", p.rho));
            (key, value)
        };
        let derived = [
            (
                "gives k_T = rho ct A R^2 outside the floating-point range",
                k_thrust,
                culprit(&[("rho", p.rho), ("ct", p.ct), ("A", p.a), ("R", p.r)]),
            ),
            (
                "gives k_Q = rho cq A R^3 outside the floating-point range",
                k_torque,
                culprit(&[("rho", p.rho), ("cq", p.cq), ("A", p.a), ("R", p.r)]),
            ),
            (
                "gives a torque-to-thrust ratio k_Q / k_T outside the floating-point range",
                k_torque / k_thrust,
                culprit(&[("cq", p.cq), ("ct", p.ct), ("R", p.r)]),
            ),
            (
                "gives a hover thrust m g / rotor count outside the floating-point range",
                p.m * p.g / ROTORS as f64,
                culprit(&[("m", p.m), ("g", p.g)]),
            ),
        ];
        for (reason, v, (key, value)) in derived {
            // Subnormal counts as outside: digits are lost there.
            if !(v.is_finite() && v >= f64::MIN_POSITIVE) {
                return Err(ModelError::BadParameter { key, value, reason });
            }
        }
        let rotors = RotorLayout::new(rotor_rows::<ROTORS>(p, k_thrust, k_torque)?);
        if rotors.wrench_map().iter().any(|v| !v.is_finite()) {
            return Err(ModelError::BadParameter {
                key: "l",
                value: p.l,
                reason: "the wrench map it gives is not finite",
            });
        }
        // Conditioning: thrust, roll and pitch moments (∝ l) and yaw moment (∝ k_Q/k_T) in
        // one map; when their scales are too far apart no controller can use the weak axes
        // (the Table 1 vehicle: about 80). Bounded SVD: a 4 × 6 matrix of finite numbers.
        let cond = condition(rotors.allocation());
        if !(cond <= MAX_WRENCH_CONDITION) {
            let ratio = k_torque / k_thrust;
            let (key, value) = if p.l.ln().abs() >= ratio.ln().abs() {
                ("l", p.l)
            } else {
                ("cq", p.cq)
            };
            return Err(ModelError::BadParameter {
                key,
                value,
                reason: "gives a wrench map too ill-conditioned to control (thrust, roll, pitch and yaw authority more than 1e10 apart)",
            });
        }
        let hover = hover_thrusts(&rotors, p.m * p.g).ok_or_else(|| ModelError::BadRotors {
            rotor: None,
            key: "rotors",
            reason: "no thrusts hold the vehicle level and still: the rotors' forces and moments cannot balance the weight alone".into(),
        })?;
        Ok(Self {
            k_thrust,
            k_torque,
            inertia: Vector3::new(jx, jy, jz),
            rotors,
            hover,
            params,
        })
    }

    /// Diagonal inertia matrix J, kg m².
    #[must_use]
    pub fn inertia_matrix(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&self.inertia)
    }

    /// The rotors' thrusts at hover, N: equal thrusts `m g / Σ ηᵢ a_z,i` where those
    /// balance every moment and lateral force (`m g / 6` for the paper's hexacopter, and
    /// for every preset), else the least-squares thrusts that do.
    #[must_use]
    pub fn hover_thrusts(&self) -> Thrusts<ROTORS> {
        self.hover
    }

    /// Rotor speed for a thrust, rad/s, with the shared `k_T` (`ω = √(T / k_T)`; negative
    /// thrust clamps to 0). A rotor table may give each rotor its own: [`Rotor::speed`].
    #[must_use]
    pub fn speed_from_thrust(&self, thrust: f64) -> f64 {
        (thrust.max(0.0) / self.k_thrust).sqrt()
    }

    /// Thrust for a rotor speed, N, with the shared `k_T` (`T = k_T ω²`); each rotor's own:
    /// [`Rotor::thrust`].
    #[must_use]
    pub fn thrust_from_speed(&self, omega: f64) -> f64 {
        self.k_thrust * omega * omega
    }
}

/// The rotors `p` describes: its table, else its preset (the paper's hexacopter by
/// default).
fn rotor_rows<const ROTORS: usize>(
    p: &VehicleParams,
    k_thrust: f64,
    k_torque: f64,
) -> Result<[Rotor; ROTORS], ModelError> {
    let bad = |key, value, reason| Err(ModelError::BadParameter { key, value, reason });
    if !(p.cant.is_finite() && p.cant.abs() < 1.2) {
        return bad(
            "cant",
            p.cant,
            "must be finite and below 1.2 rad in magnitude",
        );
    }
    let Some(table) = &p.rotors else {
        let airframe = p.airframe.unwrap_or_default();
        let lower = match p.coax_efficiency {
            Some(e) if !airframe.coaxial() => {
                return bad(
                    "coax_efficiency",
                    e,
                    "only a coaxial airframe (coax_y6, coax_x8) has lower rotors",
                );
            }
            Some(e) if !(e > 0.0 && e <= 1.0) => {
                return bad("coax_efficiency", e, "must be in (0, 1]");
            }
            Some(e) => e,
            None => 1.0,
        };
        if airframe.count() != ROTORS {
            return Err(ModelError::BadRotors {
                rotor: None,
                key: "airframe",
                reason: format!(
                    "\"{}\" has {} rotors: this vehicle is built for {ROTORS}",
                    airframe.name(),
                    airframe.count()
                ),
            });
        }
        let rows = airframe.rotors(p.l, k_torque / k_thrust, k_thrust, p.cant, lower);
        return Ok(rows
            .try_into()
            .expect("the preset's count is checked above"));
    };
    if let Some(a) = p.airframe {
        return Err(ModelError::BadRotors {
            rotor: None,
            key: "airframe",
            reason: format!(
                "\"{}\" and a rotor table both given: one describes the rotors",
                a.name()
            ),
        });
    }
    for (key, given) in [
        ("cant", p.cant != 0.0),
        ("coax_efficiency", p.coax_efficiency.is_some()),
    ] {
        if given {
            return Err(ModelError::BadRotors {
                rotor: None,
                key,
                reason:
                    "shapes a preset: with a rotor table, give each rotor's axis and efficiency"
                        .into(),
            });
        }
    }
    if !ROTOR_COUNTS.contains(&table.len()) {
        return Err(ModelError::BadRotors {
            rotor: None,
            key: "rotors",
            reason: format!(
                "{} rows: a rotor table has 4, 6, 8 or 12 rows, one per rotor",
                table.len()
            ),
        });
    }
    if table.len() != ROTORS {
        return Err(ModelError::BadRotors {
            rotor: None,
            key: "rotors",
            reason: format!("{} rows: this vehicle is built for {ROTORS}", table.len()),
        });
    }
    let rows: Vec<Rotor> = table
        .iter()
        .enumerate()
        .map(|(i, spec)| {
            spec.rotor(k_thrust, k_torque)
                .map_err(|e| ModelError::BadRotors {
                    rotor: Some(i),
                    key: e.key,
                    reason: e.reason,
                })
        })
        .collect::<Result<_, _>>()?;
    Ok(rows
        .try_into()
        .expect("the table's length is checked above"))
}

/// Equal thrusts where they balance (every preset: bit for bit `m g / 6` for the paper's
/// hexacopter), else the least-squares thrusts of the wrench `[0, 0, m g, 0, 0, 0]`; `None`
/// where even those leave a residual wrench (the rotors cannot hold the vehicle still).
fn hover_thrusts<const ROTORS: usize>(
    rotors: &RotorLayout<ROTORS>,
    weight: f64,
) -> Option<Thrusts<ROTORS>> {
    let w = rotors.wrench_map();
    let lift: f64 = w.row(2).iter().sum();
    let want = nalgebra::Vector6::new(0.0, 0.0, weight, 0.0, 0.0, 0.0);
    let balances = |t: &Thrusts<ROTORS>| (w * t - want).amax() <= 1e-9 * weight;
    if lift > 0.0 {
        let equal = Thrusts::<ROTORS>::repeat(weight / lift);
        if balances(&equal) {
            return Some(equal);
        }
    }
    let t = wrench_pseudo_inverse(w) * want;
    balances(&t).then_some(t)
}

/// A vehicle of any rotor count the types are built for, chosen by the parameters: for a
/// program that reads a vehicle from a file and then calls code generic over the count
/// ([`with_vehicle!`](crate::with_vehicle) runs one body for whichever it is).
#[derive(Debug, Clone, PartialEq)]
pub enum AnyVehicle {
    /// A quadrotor (or any four-rotor table).
    Four(Vehicle<4>),
    /// A hexacopter, the paper's by default.
    Six(Vehicle<6>),
    /// An octocopter or X8.
    Eight(Vehicle<8>),
    /// Twelve rotors (a table).
    Twelve(Vehicle<12>),
}

impl AnyVehicle {
    /// The vehicle `params` describe, with as many rotors as its table or preset has.
    ///
    /// # Errors
    /// As [`Vehicle::new`]; a table of a count no type is built for is refused naming
    /// `rotors`.
    pub fn new(params: VehicleParams) -> Result<Self, ModelError> {
        Ok(match params.rotor_count() {
            4 => Self::Four(Vehicle::new(params)?),
            8 => Self::Eight(Vehicle::new(params)?),
            12 => Self::Twelve(Vehicle::new(params)?),
            // Six, and every count refused (the six-rotor check names it).
            _ => Self::Six(Vehicle::new(params)?),
        })
    }

    /// Its number of rotors.
    #[must_use]
    pub fn count(&self) -> usize {
        crate::with_vehicle!(self, v => v.rotors.count())
    }

    /// Its parameters.
    #[must_use]
    pub fn params(&self) -> &VehicleParams {
        crate::with_vehicle!(self, v => &v.params)
    }
}

/// Runs `body` with `v` bound to the vehicle inside an [`AnyVehicle`], whatever its rotor
/// count: the body is compiled once per count, so it may call code generic over it.
///
/// ```
/// use hexa_model::{with_vehicle, AnyVehicle, Model, VehicleParams};
/// let p: VehicleParams = toml::from_str("airframe = \"quad_x\"").unwrap();
/// let any = AnyVehicle::new(p)?;
/// let lift = with_vehicle!(&any, v => Model::new(v.clone()).vehicle.hover_thrusts().sum());
/// assert!((lift - 4.0 * 9.806).abs() < 1e-12);
/// # Ok::<(), hexa_model::ModelError>(())
/// ```
#[macro_export]
macro_rules! with_vehicle {
    ($any:expr, $v:ident => $body:expr) => {
        match $any {
            $crate::AnyVehicle::Four($v) => $body,
            $crate::AnyVehicle::Six($v) => $body,
            $crate::AnyVehicle::Eight($v) => $body,
            $crate::AnyVehicle::Twelve($v) => $body,
        }
    };
}
