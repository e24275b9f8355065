//! Control allocation with saturation priorities, as PX4's multirotor allocator does it:
//! a wrench `[ΣT, Mx, My, Mz]` becomes rotor thrusts by the minimum-norm inverse of the
//! wrench map over the working rotors. When that asks a rotor for more (or less) than it
//! can give, the airframe's redundancy is used first: six rotors have two thrust patterns
//! that give no wrench (one with a rotor out), and a mix of them within the limits gives
//! the whole wrench if one exists. Only when none does is something given up: the yaw
//! moment first, then the collective thrust is moved (so that roll and pitch, which set
//! the thrust's direction, keep their authority), and only then are roll and pitch scaled
//! down together. Every step is a scalar interval computed in closed form, or a bisection
//! or ternary search over one: deterministic, and nothing allocates.

use nalgebra::{SMatrix, Vector4};

use hexa_model::rotors::{pseudo_inverse, Allocation};
use hexa_model::{Model, Thrusts, NU};

use crate::controller::{StepStats, ThrustLimits};

/// Bisection steps for the roll-pitch scale: 2⁻⁴⁰ of the moment, far below any rounding
/// that matters.
const BISECTIONS: usize = 40;

/// Ternary-search steps over the first null pattern: (2/3)^80 of the span, 1e-14 of it.
const TERNARY: usize = 80;

/// How far inside the limits an allocation must be to count as within them, N.
const SLACK: f64 = 1e-9;

/// What an allocation had to give up to stay within the rotors' limits.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Priorities {
    /// The share of the yaw moment kept, 0 to 1.
    pub yaw: f64,
    /// The collective thrust flown minus the one asked for, N.
    pub collective_shift: f64,
    /// The share of the roll and pitch moments kept, 0 to 1.
    pub roll_pitch: f64,
}

impl Priorities {
    /// Nothing given up.
    #[must_use]
    pub fn all() -> Self {
        Self {
            yaw: 1.0,
            collective_shift: 0.0,
            roll_pitch: 1.0,
        }
    }
}

/// Thrusts for wrenches, within limits, with PX4's priorities.
#[derive(Debug, Clone)]
pub struct PrioritisedAllocation<const ROTORS: usize = NU> {
    wrench_map: Allocation<ROTORS>,
    /// Minimum-norm right inverse of the wrench map over the working rotors (6 × 4).
    inverse: SMatrix<f64, ROTORS, 4>,
    /// An orthonormal basis of the working rotors' thrust patterns that give no wrench
    /// (the null space of the map, failed rotors held at zero); `null_dim` of them used.
    null: [Thrusts<ROTORS>; 2],
    null_dim: usize,
    limits: ThrustLimits<ROTORS>,
}

/// The interval of s over which `a + s b` stays within `[lo, hi]` in every entry (empty
/// when `lo > hi` comes back). An entry `b` does not move and that lies outside its
/// limits by v empties it by `2 K v`, so that `hi − lo` stays concave in `a` (which the
/// searches over it need) and negative exactly when no s fits.
fn interval<const ROTORS: usize>(
    a: &Thrusts<ROTORS>,
    b: &Thrusts<ROTORS>,
    limits: &ThrustLimits<ROTORS>,
) -> (f64, f64) {
    const K: f64 = 1e6;
    let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
    for i in 0..ROTORS {
        let (l, h) = (limits.lo[i] - SLACK, limits.hi[i] + SLACK);
        if b[i].abs() < 1e-15 {
            let v = (l - a[i]).max(a[i] - h);
            if v > 0.0 {
                lo = lo.max(K * v);
                hi = hi.min(-K * v);
            }
            continue;
        }
        let (s0, s1) = ((l - a[i]) / b[i], (h - a[i]) / b[i]);
        lo = lo.max(s0.min(s1));
        hi = hi.min(s0.max(s1));
    }
    (lo, hi)
}

impl<const ROTORS: usize> PrioritisedAllocation<ROTORS> {
    /// The allocation of `model`'s rotors within its thrust limits, every rotor working.
    #[must_use]
    pub fn new(model: &Model<ROTORS>) -> Self {
        let p = &model.vehicle.params;
        let mut a = Self {
            wrench_map: *model.vehicle.rotors.allocation(),
            inverse: SMatrix::zeros(),
            null: [Thrusts::<ROTORS>::zeros(); 2],
            null_dim: 0,
            limits: ThrustLimits::new(p.t_min, p.t_max),
        };
        a.derive();
        a
    }

    /// Rotor `index` (0-based) gives nothing from now on: its thrust is held at zero and
    /// the others share its work.
    pub fn fail(&mut self, index: usize) {
        self.limits.fail(index);
        self.derive();
    }

    /// The limits it allocates within.
    #[must_use]
    pub fn limits(&self) -> &ThrustLimits<ROTORS> {
        &self.limits
    }

    fn derive(&mut self) {
        let mut e = self.wrench_map;
        for (i, ok) in self.limits.healthy().iter().enumerate() {
            if !ok {
                e.column_mut(i).fill(0.0);
            }
        }
        self.inverse = pseudo_inverse(&e);
        // The null space: I − E⁺E over the working rotors, orthonormalised column by
        // column (Gram-Schmidt keeps the columns that add a new direction).
        let healthy = self.limits.healthy();
        let projector = SMatrix::<f64, ROTORS, ROTORS>::identity() - self.inverse * e;
        self.null_dim = 0;
        for j in 0..ROTORS {
            if self.null_dim == self.null.len() || !healthy[j] {
                continue;
            }
            let mut v: Thrusts<ROTORS> = projector.column(j).into_owned();
            for i in 0..ROTORS {
                if !healthy[i] {
                    v[i] = 0.0;
                }
            }
            for k in 0..self.null_dim {
                v -= self.null[k] * self.null[k].dot(&v);
            }
            if v.norm() > 1e-6 {
                self.null[self.null_dim] = v.normalize();
                self.null_dim += 1;
            }
        }
    }

    /// How much room thrusts `a` leave, concave in `a`: without a redundant pattern the
    /// least distance to a limit; with one, the width of the interval of its moves that
    /// bring `a` within the limits. Non-negative exactly when `a` can be made to fit.
    fn margin(&self, a: &Thrusts<ROTORS>) -> f64 {
        if self.null_dim == 0 {
            (0..ROTORS)
                .map(|i| (a[i] - self.limits.lo[i]).min(self.limits.hi[i] - a[i]))
                .fold(f64::INFINITY, f64::min)
        } else {
            let (lo, hi) = interval(a, &self.null[0], &self.limits);
            hi - lo
        }
    }

    /// Whether thrusts `a` are within the limits.
    fn fits(&self, a: &Thrusts<ROTORS>) -> bool {
        (0..ROTORS).all(|i| a[i] >= self.limits.lo[i] - SLACK && a[i] <= self.limits.hi[i] + SLACK)
    }

    /// Thrusts `a` moved within the null space into the limits, if a move exists (one
    /// pattern: its interval; two: a ternary search over the first for the widest
    /// interval of the second, which is concave in it). The move closest to none is
    /// taken along the last pattern.
    fn within_limits(&self, a: &Thrusts<ROTORS>) -> Option<Thrusts<ROTORS>> {
        match self.null_dim {
            0 => None,
            1 => {
                let (lo, hi) = interval(a, &self.null[0], &self.limits);
                (lo <= hi).then(|| a + self.null[0] * 0.0_f64.clamp(lo, hi))
            }
            _ => {
                let (n0, n1) = (&self.null[0], &self.null[1]);
                let width = |s: f64| {
                    let (lo, hi) = interval(&(a + n0 * s), n1, &self.limits);
                    hi - lo
                };
                // Unit patterns move a rotor by at most 1 N per unit: the limits' span
                // bounds every useful move.
                let span = 2.0 * (self.limits.hi.max() - self.limits.lo.min()).max(1.0);
                let (mut lo, mut hi) = (-span, span);
                for _ in 0..TERNARY {
                    let (m1, m2) = (lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0);
                    if width(m1) < width(m2) {
                        lo = m1;
                    } else {
                        hi = m2;
                    }
                }
                let s0 = 0.5 * (lo + hi);
                let b = a + n0 * s0;
                let (l1, h1) = interval(&b, n1, &self.limits);
                (l1 <= h1).then(|| b + n1 * 0.0_f64.clamp(l1, h1))
            }
        }
    }

    /// The wrench the thrusts `t` give.
    #[must_use]
    pub fn wrench(&self, t: &Thrusts<ROTORS>) -> Vector4<f64> {
        self.wrench_map * t
    }

    /// The thrusts for `wrench` ([`PrioritisedAllocation::allocate`]) and the step's
    /// statistics: clipped where the minimum-norm thrusts lay beyond a limit (what the
    /// controller asked of the rotors), at a limit where the thrusts flown are.
    #[must_use]
    pub fn command(&self, wrench: &Vector4<f64>) -> (Thrusts<ROTORS>, StepStats<ROTORS>) {
        let (thrusts, _) = self.allocate(wrench);
        let mut asked = self.unconstrained(wrench);
        let mut stats = StepStats::default();
        stats.note(self.limits.clip(&mut asked));
        stats.saturated |= self.limits.clip(&mut thrusts.clone()).at_limit;
        (thrusts, stats)
    }

    /// The minimum-norm thrusts for `wrench` over the working rotors, limits ignored:
    /// what the wrench asks of the rotors.
    #[must_use]
    pub fn unconstrained(&self, wrench: &Vector4<f64>) -> Thrusts<ROTORS> {
        self.inverse * wrench
    }

    /// Thrusts for `wrench = [ΣT, Mx, My, Mz]` within the limits, and what was given up.
    #[must_use]
    pub fn allocate(&self, wrench: &Vector4<f64>) -> (Thrusts<ROTORS>, Priorities) {
        let inv = &self.inverse;
        let column = |k: usize| -> Thrusts<ROTORS> { inv.column(k).into_owned() };
        let (f, mx, my, mz) = (wrench[0], wrench[1], wrench[2], wrench[3]);
        let roll_pitch = column(1) * mx + column(2) * my;
        let base = column(0) * f + roll_pitch;
        // 0. The whole wrench, by the minimum-norm thrusts or a mix of the patterns that
        // give no wrench.
        let mut whole = base + column(3) * mz;
        if self.fits(&whole) {
            self.limits.clip(&mut whole);
            return (whole, Priorities::all());
        }
        if let Some(mut t) = self.within_limits(&whole) {
            self.limits.clip(&mut t);
            return (t, Priorities::all());
        }
        // 1. Yaw given up: the yaw moment closest to the one asked for that fits beside
        // the rest (with a rotor out that can be a yaw moment other than zero: the
        // opposite rotor sits at its limit in hover, and roll then needs yaw).
        let yaw_column = column(3);
        let margin = |y: f64| self.margin(&(base + yaw_column * y));
        let reach = 2.0
            * (self.limits.hi.max() - self.limits.lo.min()).max(1.0)
            * self.wrench_map.row(3).abs().sum()
            + mz.abs();
        let (mut lo, mut hi) = (-reach, reach);
        for _ in 0..TERNARY {
            let (m1, m2) = (lo + (hi - lo) / 3.0, hi - (hi - lo) / 3.0);
            if margin(m1) < margin(m2) {
                lo = m1;
            } else {
                hi = m2;
            }
        }
        let best = 0.5 * (lo + hi);
        if margin(best) >= 0.0 {
            // The feasible yaw moments are an interval holding `best`: its end towards
            // the one asked for.
            let (mut ok, mut bad) = (best, mz);
            for _ in 0..BISECTIONS {
                let mid = 0.5 * (ok + bad);
                if margin(mid) >= 0.0 {
                    ok = mid;
                } else {
                    bad = mid;
                }
            }
            let a = base + yaw_column * ok;
            let mut t = self.within_limits(&a).unwrap_or(a);
            self.limits.clip(&mut t);
            return (
                t,
                Priorities {
                    yaw: if mz == 0.0 { 1.0 } else { ok / mz },
                    collective_shift: 0.0,
                    roll_pitch: 1.0,
                },
            );
        }
        // 2. No yaw; the collective thrust moved as little as roll and pitch need.
        let thrust = column(0);
        let fit = |share: f64| -> Option<f64> {
            let a = column(0) * f + roll_pitch * share;
            let (lo, hi) = interval(&a, &thrust, &self.limits);
            (lo <= hi).then(|| 0.0_f64.clamp(lo, hi))
        };
        let (share, shift) = match fit(1.0) {
            Some(shift) => (1.0, shift),
            None => {
                // 3. Roll and pitch scaled down together: the largest share that fits
                // with some collective thrust (the feasible shares form an interval that
                // holds 0 whenever hover is within the limits).
                let (mut ok, mut bad) = (0.0, 1.0);
                for _ in 0..BISECTIONS {
                    let mid = 0.5 * (ok + bad);
                    if fit(mid).is_some() {
                        ok = mid;
                    } else {
                        bad = mid;
                    }
                }
                (ok, fit(ok).unwrap_or(0.0))
            }
        };
        // What yaw still fits beside them (the interval holds 0, where they fit).
        let kept = column(0) * (f + shift) + roll_pitch * share;
        let (_, hi) = interval(&kept, &(column(3) * mz), &self.limits);
        let yaw = hi.clamp(0.0, 1.0);
        let mut t = kept + column(3) * (mz * yaw);
        self.limits.clip(&mut t);
        (
            t,
            Priorities {
                yaw,
                collective_shift: shift,
                roll_pitch: share,
            },
        )
    }
}
