//! Airframes: the presets (the paper's hexacopter, its X form, a coaxial Y6), a cant angle
//! for any of them, and the rotor table a problem file may give instead
//! (`[[vehicle.rotors]]`), each turned into the [`Rotor`]s the wrench map is built from.

use nalgebra::Vector3;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::rotors::Rotor;

/// A preset rotor arrangement, scaled by the arm length `l`. Angles are measured from
/// +x_B towards +y_B; "cw" is clockwise seen from above the disc.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, JsonSchema, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Airframe {
    /// The paper's hexacopter (docs/model.md's rotor table): six rotors at radius `l` every
    /// 60° from +x_B, numbered 2, 6, 3, 1, 5, 4 by angle, turning alternately.
    #[default]
    Hexa,
    /// The same six rotors turned 30° about z_B (arms at ±30°, ±90°, ±150°), numbering and
    /// spins as `hexa`.
    HexaX,
    /// Four rotors at radius `l` on arms at 45°, 135°, 225° and 315° (rotors 1 to 4),
    /// turning cw, ccw, cw, ccw: the diagonal pairs turn together.
    QuadX,
    /// Four rotors at radius `l` on arms at 0°, 90°, 180° and 270° (rotors 1 to 4), turning
    /// cw, ccw, cw, ccw.
    QuadPlus,
    /// Eight rotors at radius `l` on arms at 22.5° + 45° k (rotors 1 to 8), turning
    /// alternately from cw.
    OctoX,
    /// Three arms at 60°, 180° and 300° from +x_B, each with a coaxial pair `l / 8` above
    /// and below its end: rotors 1, 3, 5 the upper ones (clockwise), 2, 4, 6 the lower ones
    /// (counter-clockwise, delivering `coax_efficiency` of their thrust).
    CoaxY6,
    /// Four arms at 45°, 135°, 225° and 315°, each with a coaxial pair `l / 8` above and
    /// below its end: rotors 1, 3, 5, 7 the upper ones (cw, ccw, cw, ccw), 2, 4, 6, 8 the
    /// lower ones, each turning against the rotor above it and delivering
    /// `coax_efficiency` of its thrust.
    CoaxX8,
}

impl Airframe {
    /// Every preset, in the order the docs list them.
    pub const ALL: [Self; 7] = [
        Self::Hexa,
        Self::HexaX,
        Self::QuadX,
        Self::QuadPlus,
        Self::OctoX,
        Self::CoaxY6,
        Self::CoaxX8,
    ];

    /// Whether the airframe has lower coaxial rotors (for which `coax_efficiency` counts).
    #[must_use]
    pub fn coaxial(self) -> bool {
        matches!(self, Self::CoaxY6 | Self::CoaxX8)
    }

    /// The preset's name as a problem file spells it.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Hexa => "hexa",
            Self::HexaX => "hexa_x",
            Self::QuadX => "quad_x",
            Self::QuadPlus => "quad_plus",
            Self::OctoX => "octo_x",
            Self::CoaxY6 => "coax_y6",
            Self::CoaxX8 => "coax_x8",
        }
    }

    /// Its number of rotors.
    #[must_use]
    pub fn count(self) -> usize {
        match self {
            Self::QuadX | Self::QuadPlus => 4,
            Self::Hexa | Self::HexaX | Self::CoaxY6 => 6,
            Self::OctoX | Self::CoaxX8 => 8,
        }
    }

    /// The preset's rotors, [`Airframe::count`] of them. `kappa = k_Q / k_T`; `cant` tilts
    /// each rotor about its arm so that the thrust's part across z_B turns the vehicle the
    /// way the rotor's reaction torque does (more yaw authority, and with alternating
    /// spins a lateral force from differential thrust); `lower` is the lower coaxial
    /// rotors' efficiency.
    #[must_use]
    pub fn rotors(self, l: f64, kappa: f64, k_thrust: f64, cant: f64, lower: f64) -> Vec<Rotor> {
        let arm = |deg: f64, z: f64| {
            let (s, c) = deg.to_radians().sin_cos();
            Vector3::new(l * c, l * s, z)
        };
        // Alternating spins from cw: +1, −1, +1, …
        let alternate = |n: usize| {
            (0..n)
                .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
                .collect()
        };
        // (position, spin: +1 clockwise from above, efficiency)
        let (positions, spin, efficiency): (Vec<Vector3<f64>>, Vec<f64>, Vec<f64>) = match self {
            Self::Hexa | Self::HexaX => {
                let h = 3f64.sqrt() / 2.0 * l;
                let mut p = vec![
                    Vector3::new(-l, 0.0, 0.0),
                    Vector3::new(l, 0.0, 0.0),
                    Vector3::new(-l / 2.0, h, 0.0),
                    Vector3::new(l / 2.0, -h, 0.0),
                    Vector3::new(-l / 2.0, -h, 0.0),
                    Vector3::new(l / 2.0, h, 0.0),
                ];
                if self == Self::HexaX {
                    let turn = nalgebra::Rotation3::from_axis_angle(
                        &Vector3::z_axis(),
                        std::f64::consts::FRAC_PI_6,
                    );
                    p = p.into_iter().map(|r| turn * r).collect();
                }
                (p, vec![1.0, -1.0, -1.0, 1.0, -1.0, 1.0], vec![1.0; 6])
            }
            Self::QuadX | Self::QuadPlus | Self::OctoX => {
                let (n, first) = match self {
                    Self::QuadX => (4, 45.0),
                    Self::QuadPlus => (4, 0.0),
                    _ => (8, 22.5),
                };
                let step = 360.0 / n as f64;
                let p = (0..n).map(|i| arm(first + step * i as f64, 0.0)).collect();
                (p, alternate(n), vec![1.0; n])
            }
            Self::CoaxY6 | Self::CoaxX8 => {
                let (arms, first, step, upper): (usize, f64, f64, fn(usize) -> f64) = match self {
                    Self::CoaxY6 => (3, 60.0, 120.0, |_| 1.0),
                    _ => (4, 45.0, 90.0, |k| if k % 2 == 0 { 1.0 } else { -1.0 }),
                };
                let h = l / 8.0;
                let (mut p, mut s, mut e) = (vec![], vec![], vec![]);
                for k in 0..arms {
                    let deg = first + step * k as f64;
                    p.extend([arm(deg, h), arm(deg, -h)]);
                    s.extend([upper(k), -upper(k)]);
                    e.extend([1.0, lower]);
                }
                (p, s, e)
            }
        };
        positions
            .iter()
            .zip(spin.iter().zip(&efficiency))
            .map(|(&r, (&spin, &efficiency))| Rotor {
                position: r,
                axis: canted(r, spin, cant),
                torque_per_thrust: spin * kappa,
                efficiency,
                k_thrust,
            })
            .collect()
    }
}

/// `e_z` tilted by `cant` about the arm towards `spin ·` the tangent `e_z × r̂`: the
/// thrust's lateral part then gives a moment `spin · |r| sin(cant)` per unit thrust about
/// z_B. Exactly `e_z` at no cant, so the untilted presets' wrench maps are exact.
fn canted(r: Vector3<f64>, spin: f64, cant: f64) -> Vector3<f64> {
    if cant == 0.0 {
        return Vector3::z();
    }
    let tangent = Vector3::new(-r.y, r.x, 0.0).normalize();
    let (s, c) = cant.sin_cos();
    Vector3::new(0.0, 0.0, c) + tangent * (spin * s)
}

/// Which way a rotor turns, seen from above its disc (from the side its thrust points to).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, JsonSchema, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Spin {
    /// Clockwise: the reaction torque on the body is `+k_Q ω²` along the thrust axis.
    Cw,
    /// Counter-clockwise: `−k_Q ω²` along the thrust axis.
    Ccw,
}

impl Spin {
    fn sign(self) -> f64 {
        match self {
            Self::Cw => 1.0,
            Self::Ccw => -1.0,
        }
    }
}

fn z_axis() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}

fn one() -> f64 {
    1.0
}

/// One row of a problem file's rotor table, `[[vehicle.rotors]]`, in B and SI units (as
/// PX4's `CA_ROTORn_*` parameters and RotorPy's rotor geometry describe a vehicle).
#[derive(Debug, Clone, PartialEq, Deserialize, JsonSchema, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RotorSpec {
    /// Hub position in B [x, y, z], m (z_B up, along the thrust of a level rotor).
    pub position: [f64; 3],
    /// Thrust direction in B; normalised (default +z_B).
    #[serde(default = "z_axis")]
    pub axis: [f64; 3],
    /// `"cw"` or `"ccw"`, seen from above the disc.
    pub spin: Spin,
    /// Thrust per squared rotor speed, N s² (default: the vehicle's `rho ct A R²`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k_thrust: Option<f64>,
    /// Reaction torque per squared rotor speed, N m s² (default: the vehicle's
    /// `rho cq A R³`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k_torque: Option<f64>,
    /// The share of its thrust the rotor delivers, in (0, 1] (default 1; about 0.8 for
    /// the lower rotor of a coaxial pair).
    #[serde(default = "one")]
    pub efficiency: f64,
}

/// What is wrong with one row of a rotor table.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RowError {
    pub key: &'static str,
    pub reason: String,
}

impl RotorSpec {
    /// The rotor this row describes, with the vehicle's shared coefficients where it gives
    /// none.
    pub(crate) fn rotor(&self, k_thrust: f64, k_torque: f64) -> Result<Rotor, RowError> {
        let bad = |key, reason: String| RowError { key, reason };
        let finite = |key, v: [f64; 3]| {
            v.iter()
                .all(|x| x.is_finite())
                .then_some(Vector3::from(v))
                .ok_or_else(|| bad(key, format!("{v:?}: every entry must be finite")))
        };
        let position = finite("position", self.position)?;
        let axis = finite("axis", self.axis)?;
        let n = axis.norm();
        if n < 1e-9 {
            return Err(bad("axis", format!("{:?}: must not be zero", self.axis)));
        }
        let positive = |key, v: Option<f64>, default: f64| match v {
            Some(x) if !(x.is_finite() && x > 0.0) => {
                Err(bad(key, format!("{x}: must be positive and finite")))
            }
            Some(x) => Ok(x),
            None => Ok(default),
        };
        let kt = positive("k_thrust", self.k_thrust, k_thrust)?;
        let kq = positive("k_torque", self.k_torque, k_torque)?;
        let e = self.efficiency;
        if !(e > 0.0 && e <= 1.0) {
            return Err(bad("efficiency", format!("{e}: must be in (0, 1]")));
        }
        Ok(Rotor {
            position,
            axis: axis / n,
            torque_per_thrust: self.spin.sign() * (kq / kt),
            efficiency: e,
            k_thrust: kt,
        })
    }
}
