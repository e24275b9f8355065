//! Reference trajectories of the flat outputs (position in E and yaw), each with analytic
//! derivatives up to snap, so the flatness map can turn them into full model trajectories.

use nalgebra::{SMatrix, SVector, Vector3};
use schemars::JsonSchema;
use serde::Deserialize;
use std::f64::consts::FRAC_PI_2;

use hexa_model::ConfigError;

/// The shared checks, with the key under `trajectory`.
fn finite3(key: &str, v: &Vector3<f64>) -> Result<(), ConfigError> {
    crate::config::finite3(&format!("trajectory.{key}"), v)
}

fn finite(key: &str, v: f64) -> Result<(), ConfigError> {
    crate::config::finite(&format!("trajectory.{key}"), v)
}

fn positive(key: &str, v: f64) -> Result<(), ConfigError> {
    crate::config::positive(&format!("trajectory.{key}"), v, "").map(|_| ())
}

/// Position and its first four derivatives (E frame, m, m/s, …, m/s⁴) and yaw with two.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FlatOutput {
    /// `[p, ṗ, p̈, p⃛, p⁗]`.
    pub pos: [Vector3<f64>; 5],
    /// `[ψ, ψ̇, ψ̈]`, rad.
    pub yaw: [f64; 3],
}

/// A trajectory kind, as in a `[trajectory]` table (checked by `hexa-sim`'s loader).
#[derive(Debug, Clone, PartialEq)]
pub enum Trajectory {
    /// Hold a position.
    Hover {
        /// Where, E, m.
        position: Vector3<f64>,
        /// Heading, rad.
        yaw: f64,
    },
    /// Position jumps from `from` to `to` at time `at`: a set-point step.
    Step {
        /// Position before the step, E, m.
        from: Vector3<f64>,
        /// Position after the step, E, m.
        to: Vector3<f64>,
        /// Time of the step, s.
        at: f64,
        /// Heading, rad.
        yaw: f64,
    },
    /// A horizontal circle at constant speed, starting at `center + (radius, 0, 0)`.
    Circle {
        /// Centre, E, m.
        center: Vector3<f64>,
        /// Radius, m.
        radius: f64,
        /// Time of one lap, s.
        period: f64,
        /// Heading, rad.
        yaw: f64,
    },
    /// `x = cx + a sin(ωt)`, `y = cy + b sin(2ωt)`, `z = cz`.
    Figure8 {
        /// Centre, E, m.
        center: Vector3<f64>,
        /// Half-widths `a` (x) and `b` (y), m.
        size: [f64; 2],
        /// Time of one lap, s.
        period: f64,
        /// Heading, rad.
        yaw: f64,
    },
    /// The circle, climbing at a constant rate.
    Helix {
        /// Centre at t = 0, E, m.
        center: Vector3<f64>,
        /// Radius, m.
        radius: f64,
        /// Time of one turn, s.
        period: f64,
        /// Climb rate, m/s.
        climb: f64,
        /// Heading, rad.
        yaw: f64,
    },
    /// Through points at given times (see [`Waypoints`]).
    Waypoints(Waypoints),
}

/// `d^k/dt^k sin(ωt + φ)` for k = 0..4.
fn sin_derivs(omega: f64, t: f64, phase: f64) -> [f64; 5] {
    let mut out = [0.0; 5];
    for (k, o) in out.iter_mut().enumerate() {
        *o = omega.powi(k as i32) * (omega * t + phase + k as f64 * FRAC_PI_2).sin();
    }
    out
}

impl Trajectory {
    /// Every number finite; radii and periods positive; figure-8 sizes not negative.
    /// (Waypoints check themselves when built.)
    ///
    /// # Errors
    /// [`ConfigError`] naming the key as a `[trajectory]` table spells it.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let yaw = match self {
            Self::Hover { position, yaw } => {
                finite3("position", position)?;
                *yaw
            }
            Self::Step { from, to, at, yaw } => {
                finite3("from", from)?;
                finite3("to", to)?;
                finite("at", *at)?;
                *yaw
            }
            Self::Circle {
                center,
                radius,
                period,
                yaw,
            } => {
                finite3("center", center)?;
                positive("radius", *radius)?;
                positive("period", *period)?;
                *yaw
            }
            Self::Figure8 {
                center,
                size,
                period,
                yaw,
            } => {
                for (i, s) in size.iter().enumerate() {
                    if !s.is_finite() || *s < 0.0 {
                        return Err(ConfigError::new(
                            "trajectory.size",
                            format!("entry {} is {s}: must be finite and not negative", i + 1),
                        ));
                    }
                }
                finite3("center", center)?;
                positive("period", *period)?;
                *yaw
            }
            Self::Helix {
                center,
                radius,
                period,
                climb,
                yaw,
            } => {
                finite3("center", center)?;
                positive("radius", *radius)?;
                positive("period", *period)?;
                finite("climb", *climb)?;
                *yaw
            }
            Self::Waypoints(w) => w.headings[0],
        };
        finite("yaw", yaw)
    }

    /// The period of a periodic trajectory (one lap), s.
    #[must_use]
    pub fn period(&self) -> Option<f64> {
        match self {
            Self::Circle { period, .. }
            | Self::Helix { period, .. }
            | Self::Figure8 { period, .. } => Some(*period),
            _ => None,
        }
    }

    /// The flat outputs at time `t`, s.
    #[must_use]
    pub fn sample(&self, t: f64) -> FlatOutput {
        let mut out = FlatOutput::default();
        let yaw = match self {
            Self::Hover { position, yaw } => {
                out.pos[0] = *position;
                *yaw
            }
            Self::Step { from, to, at, yaw } => {
                out.pos[0] = if t < *at { *from } else { *to };
                *yaw
            }
            Self::Circle {
                center,
                radius,
                period,
                yaw,
            }
            | Self::Helix {
                center,
                radius,
                period,
                yaw,
                ..
            } => {
                let w = 2.0 * std::f64::consts::PI / period;
                let c = sin_derivs(w, t, FRAC_PI_2);
                let s = sin_derivs(w, t, 0.0);
                for k in 0..5 {
                    out.pos[k] = Vector3::new(radius * c[k], radius * s[k], 0.0);
                }
                out.pos[0] += center;
                if let Self::Helix { climb, .. } = self {
                    out.pos[0].z += climb * t;
                    out.pos[1].z += climb;
                }
                *yaw
            }
            Self::Figure8 {
                center,
                size,
                period,
                yaw,
            } => {
                let w = 2.0 * std::f64::consts::PI / period;
                let sx = sin_derivs(w, t, 0.0);
                let sy = sin_derivs(2.0 * w, t, 0.0);
                for k in 0..5 {
                    out.pos[k] = Vector3::new(size[0] * sx[k], size[1] * sy[k], 0.0);
                }
                out.pos[0] += center;
                *yaw
            }
            Self::Waypoints(w) => return w.sample(t),
        };
        out.yaw = [yaw, 0.0, 0.0];
        out
    }

    /// The reference's nominal end, s, if it has one (waypoints).
    #[must_use]
    pub fn end_time(&self) -> Option<f64> {
        match self {
            Self::Waypoints(w) => w.times.last().copied(),
            _ => None,
        }
    }
}

/// Waypoints joined by degree-7 polynomial segments per axis: C³ (position to jerk
/// continuous), through each point at its time, with velocity at interior points from
/// the neighbouring chords (Catmull-Rom), acceleration and jerk zero there, and rest at
/// both ends. The vehicle holds the last point after the last time. The heading is one
/// more such axis: constant, or through a heading per point (rad, unwrapped: the
/// segments turn by the differences given, never modulo 2π).
#[derive(Debug, Clone, PartialEq)]
pub struct Waypoints {
    /// The points, E, m.
    pub points: Vec<Vector3<f64>>,
    /// When each is reached, s (increasing).
    pub times: Vec<f64>,
    /// Heading at each point, rad.
    pub headings: Vec<f64>,
    /// Per segment, per axis (x, y, z, heading): coefficients of `Σ c_k τ^k`, τ = t − t_i.
    coeffs: Vec<[SVector<f64, 8>; 4]>,
}

impl Waypoints {
    /// Builds the segments from at least two points with as many finite, strictly
    /// increasing times.
    ///
    /// # Errors
    /// [`ConfigError`] naming `trajectory.points`, `trajectory.times` or
    /// `trajectory.yaw`; also when a segment's Hermite system is numerically singular
    /// (times too close for their magnitude).
    pub fn new(points: Vec<Vector3<f64>>, times: Vec<f64>, yaw: f64) -> Result<Self, ConfigError> {
        finite("yaw", yaw)?;
        let headings = vec![yaw; points.len()];
        Self::with_headings(points, times, headings)
    }

    /// As [`Waypoints::new`], with a heading per point (rad, unwrapped).
    ///
    /// # Errors
    /// As [`Waypoints::new`]; `trajectory.headings` for a list of another length or a
    /// value that is not finite.
    pub fn with_headings(
        points: Vec<Vector3<f64>>,
        times: Vec<f64>,
        headings: Vec<f64>,
    ) -> Result<Self, ConfigError> {
        Self::with_derivatives(points, times, headings, None, None)
    }

    /// As [`Waypoints::with_headings`], passing each point with the velocity and the
    /// acceleration given (a planner's output, followed as given): where none are given,
    /// the velocity is the central difference of the neighbours (zero at the ends) and the
    /// acceleration zero. The jerk at the points is zero either way.
    ///
    /// # Errors
    /// As [`Waypoints::with_headings`]; `trajectory.velocities` or
    /// `trajectory.accelerations` for a list of another length or a value that is not
    /// finite.
    pub fn with_derivatives(
        points: Vec<Vector3<f64>>,
        times: Vec<f64>,
        headings: Vec<f64>,
        velocities: Option<Vec<Vector3<f64>>>,
        accelerations: Option<Vec<Vector3<f64>>>,
    ) -> Result<Self, ConfigError> {
        let n = points.len();
        for (key, given) in [
            ("velocities", &velocities),
            ("accelerations", &accelerations),
        ] {
            let Some(v) = given else { continue };
            if v.len() != n {
                return Err(ConfigError::new(
                    format!("trajectory.{key}"),
                    format!("has {} entries for {n} points", v.len()),
                ));
            }
            for (i, p) in v.iter().enumerate() {
                finite3(&format!("{key}.{i}"), p)?;
            }
        }
        if n < 2 {
            return Err(ConfigError::new(
                "trajectory.points",
                "needs at least 2 points",
            ));
        }
        if times.len() != n {
            return Err(ConfigError::new(
                "trajectory.times",
                format!("has {} entries for {n} points", times.len()),
            ));
        }
        for (i, p) in points.iter().enumerate() {
            finite3(&format!("points.{i}"), p)?;
        }
        for (i, w) in times.windows(2).enumerate() {
            if !(w[0].is_finite() && w[1].is_finite() && w[1] > w[0]) {
                return Err(ConfigError::new(
                    "trajectory.times",
                    format!(
                        "entries {} and {} must be finite and increasing",
                        i + 1,
                        i + 2
                    ),
                ));
            }
        }
        if headings.len() != n {
            return Err(ConfigError::new(
                "trajectory.headings",
                format!("has {} entries for {n} points", headings.len()),
            ));
        }
        for (i, h) in headings.iter().enumerate() {
            finite(&format!("trajectory.headings.{i}"), *h)?;
        }
        // The four axes: x, y, z, heading.
        let value = |i: usize, ax: usize| {
            if ax < 3 {
                points[i][ax]
            } else {
                headings[i]
            }
        };
        let vel: Vec<[f64; 4]> = (0..n)
            .map(|i| {
                std::array::from_fn(|ax| match &velocities {
                    Some(v) if ax < 3 => v[i][ax],
                    _ if i == 0 || i + 1 == n => 0.0,
                    _ => (value(i + 1, ax) - value(i - 1, ax)) / (times[i + 1] - times[i - 1]),
                })
            })
            .collect();
        let acc = |i: usize, ax: usize| match &accelerations {
            Some(a) if ax < 3 => a[i][ax],
            _ => 0.0,
        };
        let mut coeffs = Vec::with_capacity(n.saturating_sub(1));
        for i in 0..n - 1 {
            let h = times[i + 1] - times[i];
            // Rows: value, 1st, 2nd, 3rd derivative at τ = 0 and τ = h.
            let mut m = SMatrix::<f64, 8, 8>::zeros();
            for (row, tau) in [(0usize, 0.0f64), (4, h)] {
                for d in 0..4 {
                    for k in d..8 {
                        let falling: f64 = ((k - d + 1)..=k).map(|j| j as f64).product();
                        m[(row + d, k)] = falling * tau.powi((k - d) as i32);
                    }
                }
            }
            let lu = m.lu();
            let mut axes = [SVector::<f64, 8>::zeros(); 4];
            for (ax, c) in axes.iter_mut().enumerate() {
                let rhs = SVector::<f64, 8>::from_column_slice(&[
                    value(i, ax),
                    vel[i][ax],
                    acc(i, ax),
                    0.0,
                    value(i + 1, ax),
                    vel[i + 1][ax],
                    acc(i + 1, ax),
                    0.0,
                ]);
                *c = match lu.solve(&rhs) {
                    Some(c) if c.iter().all(|v| v.is_finite()) => c,
                    _ => {
                        return Err(ConfigError::new(
                            "trajectory.times",
                            format!(
                            "entries {} and {} ({} s apart) give a numerically singular segment",
                            i + 1,
                            i + 2,
                            h
                        ),
                        ))
                    }
                };
            }
            coeffs.push(axes);
        }
        Ok(Self {
            points,
            times,
            headings,
            coeffs,
        })
    }

    fn sample(&self, t: f64) -> FlatOutput {
        let mut out = FlatOutput::default();
        let last = self.times.len() - 1;
        if t <= self.times[0] || t >= self.times[last] {
            let i = if t <= self.times[0] { 0 } else { last };
            out.pos[0] = self.points[i];
            out.yaw = [self.headings[i], 0.0, 0.0];
            return out;
        }
        let seg = self.times.partition_point(|&ti| ti <= t) - 1;
        let tau = t - self.times[seg];
        for ax in 0..4 {
            let c = &self.coeffs[seg][ax];
            let derivatives = if ax < 3 { 5 } else { 3 };
            for d in 0..derivatives {
                let mut v = 0.0;
                for k in d..8 {
                    let falling: f64 = ((k - d + 1)..=k).map(|j| j as f64).product();
                    v += c[k] * falling * tau.powi((k - d) as i32);
                }
                if ax < 3 {
                    out.pos[d][ax] = v;
                } else {
                    out.yaw[d] = v;
                }
            }
        }
        out
    }
}

/// How a trajectory names itself in files and summaries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum TrajectoryKind {
    /// Hold `position`.
    Hover,
    /// A set-point step: `from` until time `at`, then `to`.
    Step,
    /// A circle of `radius` about `center` in `period` s.
    Circle,
    /// A figure-8 of half-widths `size` about `center` in `period` s.
    Figure8,
    /// A circle of `radius` about `center` in `period` s, climbing at `climb` m/s.
    Helix,
    /// Through `points` at `times`, heading `yaw` or one of `headings` per point.
    Waypoints,
}
