//! The state layout, pinned in one place: index constants, names and the fixed-size types.
//! The CSV header, the JSON output and the tests all read the names from here. The
//! crate root re-exports the types and names; the index constants are used as
//! `hexa_model::layout::{Z, PSI}` so that their one-letter names stay out of the way.

use nalgebra::{SMatrix, SVector, Vector3};

/// Number of states.
pub const NX: usize = 12;
/// Number of inputs of the paper's hexacopter (six rotor thrusts): the default rotor
/// count of every type generic over it.
pub const NU: usize = 6;
/// The rotor counts the types are built for (the quadrotors, the hexacopters, the
/// octocopters and X8, and twelve rotors); a vehicle with another count is refused.
pub const ROTOR_COUNTS: [usize; 4] = [4, 6, 8, 12];

/// Position in E, m.
pub const X: usize = 0;
/// Position in E, m.
pub const Y: usize = 1;
/// Position in E (altitude, z up), m.
pub const Z: usize = 2;
/// Velocity in B, m/s.
pub const U: usize = 3;
/// Velocity in B, m/s.
pub const V: usize = 4;
/// Velocity in B, m/s.
pub const W: usize = 5;
/// Euler angles (Z-Y-X), rad.
pub const PHI: usize = 6;
/// Euler angle (pitch), rad.
pub const THETA: usize = 7;
/// Euler angle (yaw), rad.
pub const PSI: usize = 8;
/// Body rates, rad/s.
pub const P: usize = 9;
/// Body rate, rad/s.
pub const Q: usize = 10;
/// Body rate, rad/s.
pub const R: usize = 11;

/// The state names in docs/model.md's order, as they appear in `log.csv` and JSON.
pub const STATE_NAMES: [&str; NX] = [
    "x", "y", "z", "u", "v", "w", "phi", "theta", "psi", "p", "q", "r",
];
/// The input names.
pub const THRUST_NAMES: [&str; NU] = ["T1", "T2", "T3", "T4", "T5", "T6"];
/// The input names of a vehicle with up to twelve rotors: its first `R`.
pub const ROTOR_THRUST_NAMES: [&str; 12] = [
    "T1", "T2", "T3", "T4", "T5", "T6", "T7", "T8", "T9", "T10", "T11", "T12",
];

/// A 12-state vector.
pub type State = SVector<f64, NX>;
/// The rotor thrusts, N (six for the paper's hexacopter).
pub type Thrusts<const ROTORS: usize = NU> = SVector<f64, ROTORS>;
/// `∂f/∂x`.
pub type MatA = SMatrix<f64, NX, NX>;
/// `∂f/∂T`.
pub type MatB<const ROTORS: usize = NU> = SMatrix<f64, NX, ROTORS>;

/// Builds a state from its four physical blocks.
#[must_use]
pub fn state_from_parts(
    position_e: Vector3<f64>,
    velocity_b: Vector3<f64>,
    euler: Vector3<f64>,
    rates_b: Vector3<f64>,
) -> State {
    let mut x = State::zeros();
    x.fixed_rows_mut::<3>(X).copy_from(&position_e);
    x.fixed_rows_mut::<3>(U).copy_from(&velocity_b);
    x.fixed_rows_mut::<3>(PHI).copy_from(&euler);
    x.fixed_rows_mut::<3>(P).copy_from(&rates_b);
    x
}

/// Position in E, m.
#[must_use]
pub fn position(x: &State) -> Vector3<f64> {
    x.fixed_rows::<3>(X).into_owned()
}
/// Velocity in B, m/s.
#[must_use]
pub fn velocity_b(x: &State) -> Vector3<f64> {
    x.fixed_rows::<3>(U).into_owned()
}
/// Euler angles [φ θ ψ], rad.
#[must_use]
pub fn euler(x: &State) -> Vector3<f64> {
    x.fixed_rows::<3>(PHI).into_owned()
}
/// Body rates [p q r], rad/s.
#[must_use]
pub fn rates_b(x: &State) -> Vector3<f64> {
    x.fixed_rows::<3>(P).into_owned()
}

/// Wraps an angle to (−π, π].
#[must_use]
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI {
        w + 2.0 * PI
    } else {
        w
    }
}
