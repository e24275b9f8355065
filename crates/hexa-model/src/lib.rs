//! The multirotor model of `docs/model.md`: a rigid body driven by its rotor thrusts (six
//! for the paper's hexacopter, the default; 4, 6, 8 or 12 as the types' parameter `ROTORS`),
//! with linear (and optionally quadratic) aerodynamic drag on the air-relative velocity,
//! body-frame disturbance forces and moments, and analytic Jacobians.
//!
//! Frames: the inertial frame E is right-handed with **z up**; the body frame B has z_B
//! along the rotor thrust. Attitude is Z-Y-X Euler angles, `R = Rz(ψ) Ry(θ) Rx(φ)` maps
//! body vectors into E.
//!
//! State (12): `x = [x y z | u v w | φ θ ψ | p q r]` — position in E (m), velocity in B
//! (m/s), Euler angles (rad), body rates (rad/s). Input (N): rotor thrusts `T1..TN` (N).
//!
//! ```text
//! ξ̇ = R V                     σ̇ = S(φ, θ) Ω
//! m V̇ = F_drag(V − Rᵀ w_E) − m g Rᵀ e3 − Ω × (m V) + (ΣTi) e3 + F_d
//! J Ω̇ = M(T) − k_r Ω − Ω × (J Ω) + M_d
//! ```
#![allow(non_snake_case)]

pub mod actuation;
pub mod airframe;
pub mod discretize;
pub mod dynamics;
pub mod error;
pub mod integrate;
pub mod layout;
pub mod motor;
pub mod params;
pub mod rotors;

pub use actuation::{Actuator, Timeline};
pub use airframe::{Airframe, RotorSpec, Spin};
pub use discretize::{DiscreteLinearisation, Discretiser};
pub use dynamics::{AnyModel, Disturbance, Jacobians, Model};
pub use error::{ConfigError, ModelError};
pub use integrate::{FlowState, Integrator};
pub use params::{AnyVehicle, Vehicle, VehicleParams};
pub use rotors::{paper_mixer, Rotor, RotorLayout};
// The state-index constants (X, …, PSI, P, Q, R) stay in `layout`: at the crate root
// their one-letter names would shadow the Riccati matrices of every user's code.
pub use layout::{
    euler, position, rates_b, state_from_parts, velocity_b, wrap_angle, MatA, MatB, State, Thrusts,
    NU, NX, ROTOR_COUNTS, ROTOR_THRUST_NAMES, STATE_NAMES, THRUST_NAMES,
};
