//! The actuation timeline: what every command sent does to the rotors, and when.
//!
//! A command sent at `t` starts to act at `t + delay` (computation and transport). From
//! then on each rotor's thrust follows it through a first-order lag `Ṫ = (u − T)/τ`
//! (none when τ = 0), limited to what the rotor can give: `t_min..t_max`, and nothing
//! once the rotor has failed. So the thrust acting at any instant is a function of the
//! commands sent, and [`Timeline`] is that function: the plant, the estimators, the delay
//! predictor and the lag prefilter each read the thrust that acts over an interval from
//! it, never the command as sent, and given the same [`Actuator`] and the same commands
//! they agree by construction.
//!
//! Between two changes (a command starting to act, a rotor failing) the thrust is
//! `u + (T₀ − u) e^{−(t − t₀)/τ}` exactly; [`Timeline::integrate`] carries a state across
//! an interval piecewise, breaking its steps at every change inside it and evaluating the
//! lagged thrust at each Runge-Kutta stage, so a prediction is exact to the integrator
//! whatever the control rate, the delay and the filter period.
//!
//! Capacity: the commands in flight (`delay × rate`) and those a reader still looks back
//! at (`history`) are kept; [`Timeline::new`] sizes the buffer for them, so a loop at the
//! [`Actuator`]'s rate never allocates, and a caller that sends faster makes it grow
//! rather than lose a command.

use std::collections::VecDeque;

use crate::dynamics::{Disturbance, Model};
use crate::error::{ConfigError, ModelError};
use crate::layout::{State, Thrusts, NU};

/// Two times closer than this are the same instant, s (times here are sums of decimal
/// periods).
const SAME_TIME: f64 = 1e-9;

/// How commands become thrust, as one side of the loop knows it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuator {
    /// From sending a command to its acting, s.
    pub delay: f64,
    /// Rotor time constant, s (0: the thrust is the command).
    pub tau: f64,
    /// Lowest thrust of a working rotor, N.
    pub t_min: f64,
    /// Highest thrust of a working rotor, N.
    pub t_max: f64,
    /// Commands per second (the control rate), for sizing the timeline.
    pub rate: f64,
}

impl Actuator {
    /// An actuator that gives each command at once, without lag, within `t_min..t_max`,
    /// at `rate` commands per second.
    #[must_use]
    pub fn immediate(t_min: f64, t_max: f64, rate: f64) -> Self {
        Self {
            delay: 0.0,
            tau: 0.0,
            t_min,
            t_max,
            rate,
        }
    }

    /// The same with a delay, s.
    #[must_use]
    pub fn with_delay(self, delay: f64) -> Self {
        Self { delay, ..self }
    }

    /// The same with a rotor lag, s.
    #[must_use]
    pub fn with_lag(self, tau: f64) -> Self {
        Self { tau, ..self }
    }

    /// Checks every figure (`controller.delay`, `vehicle.motor_tau`, `controller.rate`,
    /// `vehicle.t_min`/`t_max`).
    ///
    /// # Errors
    /// [`ConfigError`] for the first that is out of range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.delay.is_finite() && (0.0..=1.0).contains(&self.delay)) {
            return Err(ConfigError::new(
                "controller.delay",
                format!("{} s: must be between 0 and 1 s", self.delay),
            ));
        }
        if !(self.tau.is_finite() && self.tau >= 0.0) {
            return Err(ConfigError::new(
                "vehicle.motor_tau",
                format!("{} s: must be finite and not negative", self.tau),
            ));
        }
        if !(self.rate.is_finite() && self.rate > 0.0) {
            return Err(ConfigError::new(
                "controller.rate",
                format!("{} Hz: must be positive and finite", self.rate),
            ));
        }
        if !(self.t_min.is_finite() && self.t_max.is_finite() && self.t_min <= self.t_max) {
            return Err(ConfigError::new(
                "vehicle.t_max",
                format!(
                    "{}..{} N: the limits must be finite with t_min <= t_max",
                    self.t_min, self.t_max
                ),
            ));
        }
        Ok(())
    }

    /// Commands a timeline holds at once when its readers look `history` s back: those
    /// in flight over the delay, those acting over the history, and the one acting at
    /// its start.
    #[must_use]
    pub fn capacity(&self, history: f64) -> usize {
        ((self.delay + history.max(0.0)) * self.rate).ceil() as usize + 4
    }
}

/// One piece of the timeline: from `from` on (until the next piece) the rotors follow
/// `target`, having had the thrusts `start` at `from`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Piece<const ROTORS: usize> {
    from: f64,
    target: Thrusts<ROTORS>,
    start: Thrusts<ROTORS>,
}

/// The thrust that acts at every instant, from the commands sent (module docs).
#[derive(Debug, Clone)]
pub struct Timeline<const ROTORS: usize = NU> {
    actuator: Actuator,
    /// Rotors that have failed.
    failed: [bool; ROTORS],
    /// Rotors reported failed without a time, to fail at the next [`Timeline::step_to`].
    failing: [bool; ROTORS],
    /// In time order; the first acts at or before every time still asked about.
    pieces: VecDeque<Piece<ROTORS>>,
}

impl<const ROTORS: usize> Timeline<ROTORS> {
    /// A timeline whose rotors give `initial` until the first command acts, sized for
    /// readers that look `history` s back (see [`Actuator::capacity`]).
    #[must_use]
    pub fn new(actuator: Actuator, initial: Thrusts<ROTORS>, history: f64) -> Self {
        let mut pieces = VecDeque::with_capacity(actuator.capacity(history));
        pieces.push_back(Piece {
            from: f64::NEG_INFINITY,
            target: initial,
            start: initial,
        });
        Self {
            actuator,
            failed: [false; ROTORS],
            failing: [false; ROTORS],
            pieces,
        }
    }

    /// How it turns commands into thrust.
    #[must_use]
    pub fn actuator(&self) -> &Actuator {
        &self.actuator
    }

    /// What the rotors can give of `command`: within the limits, nothing from a failed one.
    fn realisable(&self, command: &Thrusts<ROTORS>) -> Thrusts<ROTORS> {
        let a = &self.actuator;
        Thrusts::<ROTORS>::from_fn(|i, _| {
            if self.failed[i] {
                0.0
            } else {
                command[i].clamp(a.t_min, a.t_max)
            }
        })
    }

    /// The piece acting at `t` (a change at exactly `t` counts as acting).
    fn piece_at(&self, t: f64) -> &Piece<ROTORS> {
        self.pieces
            .iter()
            .rev()
            .find(|p| p.from <= t + SAME_TIME)
            .unwrap_or(&self.pieces[0])
    }

    /// The thrusts of `piece` at `t` (at or after its start).
    fn thrust_of(&self, piece: &Piece<ROTORS>, t: f64) -> Thrusts<ROTORS> {
        let tau = self.actuator.tau;
        if tau <= 0.0 || !piece.from.is_finite() {
            return piece.target;
        }
        let decay = (-(t - piece.from).max(0.0) / tau).exp();
        piece.target + (piece.start - piece.target) * decay
    }

    /// The rotors' thrusts at `t`, N.
    #[must_use]
    pub fn thrust_at(&self, t: f64) -> Thrusts<ROTORS> {
        self.thrust_of(self.piece_at(t), t)
    }

    /// The rotors' thrusts just before `t` (a change at exactly `t` has not acted yet):
    /// what a sensor sampling at the end of an interval felt over it.
    #[must_use]
    pub fn thrust_before(&self, t: f64) -> Thrusts<ROTORS> {
        let piece = self
            .pieces
            .iter()
            .rev()
            .find(|p| p.from < t - SAME_TIME)
            .unwrap_or(&self.pieces[0]);
        self.thrust_of(piece, t)
    }

    /// The command the rotors follow at `t` (what they settle to), N.
    #[must_use]
    pub fn target_at(&self, t: f64) -> Thrusts<ROTORS> {
        self.piece_at(t).target
    }

    /// The first change strictly after `t` and before `until`, if any.
    #[must_use]
    pub fn next_change(&self, t: f64, until: f64) -> Option<f64> {
        self.pieces
            .iter()
            .map(|p| p.from)
            .find(|&from| from > t + SAME_TIME && from < until - SAME_TIME)
    }

    /// Inserts a change at `from` whose target `edit` makes from the one acting then, and
    /// makes every later piece consistent with it (their starts, and `edit` applied to
    /// their targets when `later` says so).
    fn insert(&mut self, from: f64, edit: impl Fn(&mut Thrusts<ROTORS>), later: bool) {
        let at = self
            .pieces
            .iter()
            .rposition(|p| p.from <= from + SAME_TIME)
            .unwrap_or(0);
        let start = self.thrust_of(&self.pieces[at], from);
        let mut target = self.pieces[at].target;
        edit(&mut target);
        let piece = Piece {
            from,
            target,
            start,
        };
        let i = if (self.pieces[at].from - from).abs() <= SAME_TIME {
            self.pieces[at] = Piece {
                start: self.pieces[at].start,
                ..piece
            };
            at
        } else {
            self.pieces.insert(at + 1, piece);
            at + 1
        };
        for j in i + 1..self.pieces.len() {
            if later {
                edit(&mut self.pieces[j].target);
            }
            let start = self.thrust_of(&self.pieces[j - 1], self.pieces[j].from);
            self.pieces[j].start = start;
        }
    }

    /// `command` was sent at `t`; returns when it acts. Commands are sent in time order.
    pub fn send(&mut self, t: f64, command: &Thrusts<ROTORS>) -> f64 {
        let acts = t + self.actuator.delay;
        let target = self.realisable(command);
        self.insert(acts, |u| *u = target, false);
        acts
    }

    /// Rotor `index` gives nothing from `t` on (commands in flight included).
    pub fn fail(&mut self, t: f64, index: usize) {
        if index >= ROTORS || self.failed[index] {
            return;
        }
        self.failed[index] = true;
        self.insert(t, |u| u[index] = 0.0, true);
    }

    /// Rotor `index` has failed, told without a time (a controller learns it between two
    /// steps): it gives nothing from the next [`Timeline::step_to`] on.
    pub fn fail_at_next_step(&mut self, index: usize) {
        if index < ROTORS {
            self.failing[index] = true;
        }
    }

    /// A step at `t` begins: forgets what acted wholly before it, and fails from `t` the
    /// rotors [`Timeline::fail_at_next_step`] was told of.
    pub fn step_to(&mut self, t: f64) {
        self.forget_before(t);
        for (i, failing) in std::mem::replace(&mut self.failing, [false; ROTORS])
            .into_iter()
            .enumerate()
        {
            if failing {
                self.fail(t, i);
            }
        }
    }

    /// Forgets what acted wholly before `t` (the piece acting at `t` stays).
    pub fn forget_before(&mut self, t: f64) {
        while self.pieces.len() > 1 && self.pieces[1].from <= t + SAME_TIME {
            self.pieces.pop_front();
        }
    }

    /// The state `x` at `t0` carried to `t1` by RK4 under `model` with the disturbance `d`
    /// and the thrust this timeline gives: steps of at most `max_step` s, broken at every
    /// change inside the interval, the lagged thrust evaluated at every stage. Each
    /// interval between changes is cut into equal steps.
    ///
    /// # Errors
    /// [`ModelError`] when the state leaves the model's domain.
    pub fn integrate(
        &self,
        model: &Model<ROTORS>,
        x: &State,
        d: &Disturbance,
        t0: f64,
        t1: f64,
        max_step: f64,
    ) -> Result<State, ModelError> {
        let mut x = *x;
        let mut a = t0;
        while a < t1 - SAME_TIME {
            let b = self.next_change(a, t1).unwrap_or(t1);
            let n = ((b - a) / max_step - 1e-9).ceil().max(1.0) as usize;
            // Whole steps of `max_step` where the interval is that (up to the rounding of
            // its ends' sums), so aligned intervals give the same bits as fixed steps.
            let h = if ((b - a) - n as f64 * max_step).abs() <= SAME_TIME {
                max_step
            } else {
                (b - a) / n as f64
            };
            // The piece acting over (a, b): the same for every stage of these steps.
            let piece = *self.piece_at(a);
            for k in 0..n {
                let s = a + k as f64 * h;
                x = if self.actuator.tau > 0.0 && piece.from.is_finite() {
                    let u0 = self.thrust_of(&piece, s);
                    let um = self.thrust_of(&piece, s + 0.5 * h);
                    let u1 = self.thrust_of(&piece, s + h);
                    rk4_varying(model, &x, d, [&u0, &um, &u1], h)?
                } else {
                    let u = piece.target;
                    crate::Integrator::Rk4.step(|x: &State| model.f(x, &u, d), &x, h)?
                };
            }
            a = b;
        }
        Ok(x)
    }
}

/// One classical RK4 step with the thrusts at the step's start, middle and end.
fn rk4_varying<const ROTORS: usize>(
    model: &Model<ROTORS>,
    x: &State,
    d: &Disturbance,
    [u0, um, u1]: [&Thrusts<ROTORS>; 3],
    h: f64,
) -> Result<State, ModelError> {
    let k1 = model.f(x, u0, d)?;
    let k2 = model.f(&(x + k1 * (0.5 * h)), um, d)?;
    let k3 = model.f(&(x + k2 * (0.5 * h)), um, d)?;
    let k4 = model.f(&(x + k3 * h), u1, d)?;
    Ok(x + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn actuator() -> Actuator {
        Actuator::immediate(0.0, 13.0, 50.0)
    }

    #[test]
    fn a_command_acts_after_the_delay_and_not_before() {
        let mut tl: Timeline =
            Timeline::new(actuator().with_delay(0.03), Thrusts::repeat(6.0), 0.0);
        assert_eq!(tl.send(0.0, &Thrusts::repeat(8.0)), 0.03);
        tl.send(0.02, &Thrusts::repeat(9.0));
        assert_eq!(tl.thrust_at(0.029), Thrusts::<NU>::repeat(6.0));
        assert_eq!(tl.thrust_at(0.03), Thrusts::<NU>::repeat(8.0));
        assert_eq!(tl.thrust_before(0.03), Thrusts::<NU>::repeat(6.0));
        assert_eq!(tl.thrust_at(0.049), Thrusts::<NU>::repeat(8.0));
        assert_eq!(tl.thrust_at(0.05), Thrusts::<NU>::repeat(9.0));
        assert_eq!(tl.next_change(0.0, 1.0), Some(0.03));
        assert_eq!(tl.next_change(0.03, 0.05), None);
    }

    #[test]
    fn the_lag_is_the_exact_exponential_and_continuous_across_commands() {
        let tau = 0.05;
        let mut tl: Timeline = Timeline::new(actuator().with_lag(tau), Thrusts::repeat(6.0), 0.0);
        tl.send(0.0, &Thrusts::repeat(10.0));
        tl.send(0.02, &Thrusts::repeat(2.0));
        // Closed form: T(0.02) = 10 − 4 e^{−0.4}; then towards 2 from there.
        let t1 = 10.0 - 4.0 * (-0.4f64).exp();
        assert!((tl.thrust_at(0.02)[0] - t1).abs() < 1e-12);
        assert!((tl.thrust_before(0.02)[0] - t1).abs() < 1e-12);
        let t2 = 2.0 + (t1 - 2.0) * (-0.2f64).exp();
        assert!((tl.thrust_at(0.03)[0] - t2).abs() < 1e-12);
    }

    #[test]
    fn commands_are_clipped_and_a_failed_rotor_gives_nothing_even_in_flight() {
        let mut tl: Timeline =
            Timeline::new(actuator().with_delay(0.04), Thrusts::repeat(6.0), 0.0);
        tl.send(0.0, &Thrusts::repeat(20.0));
        tl.send(0.02, &Thrusts::repeat(-1.0));
        tl.fail(0.01, 2);
        assert_eq!(tl.thrust_at(0.005)[2], 6.0);
        assert_eq!(tl.thrust_at(0.01)[2], 0.0);
        assert_eq!(tl.thrust_at(0.045)[2], 0.0);
        assert_eq!(tl.thrust_at(0.045)[0], 13.0);
        assert_eq!(tl.thrust_at(0.07)[0], 0.0);
        tl.send(0.04, &Thrusts::repeat(7.0));
        assert_eq!(tl.thrust_at(0.09)[2], 0.0);
        assert_eq!(tl.thrust_at(0.09)[1], 7.0);
    }

    #[test]
    fn a_failure_told_without_a_time_counts_from_the_next_step() {
        let mut tl: Timeline =
            Timeline::new(actuator().with_delay(0.04), Thrusts::repeat(6.0), 0.0);
        tl.send(0.0, &Thrusts::repeat(8.0));
        tl.fail_at_next_step(4);
        assert_eq!(tl.thrust_at(0.05)[4], 8.0, "failed before the step began");
        tl.step_to(0.02);
        assert_eq!(tl.thrust_at(0.019)[4], 6.0);
        assert_eq!(tl.thrust_at(0.02)[4], 0.0);
        assert_eq!(tl.thrust_at(0.05)[4], 0.0, "the command in flight too");
        assert_eq!(tl.thrust_at(0.05)[3], 8.0);
    }

    #[test]
    fn forgetting_keeps_the_piece_acting() {
        let mut tl: Timeline = Timeline::new(actuator(), Thrusts::repeat(6.0), 0.0);
        for k in 0..10 {
            tl.send(f64::from(k) * 0.02, &Thrusts::repeat(f64::from(k)));
        }
        tl.forget_before(0.05);
        assert_eq!(tl.thrust_at(0.05), Thrusts::<NU>::repeat(2.0));
        assert_eq!(tl.thrust_at(0.19), Thrusts::<NU>::repeat(9.0));
        assert_eq!(tl.pieces.len(), 8);
    }

    #[test]
    fn integrating_across_a_change_is_the_two_halves_integrated_apart() {
        // Independent of the breaking logic: the two halves by the crate's own RK4.
        let model = Model::default();
        let x = crate::state_from_parts(
            nalgebra::Vector3::new(0.0, 0.0, 5.0),
            nalgebra::Vector3::new(1.0, 0.2, 0.0),
            nalgebra::Vector3::new(0.05, -0.02, 0.3),
            nalgebra::Vector3::new(0.1, 0.0, -0.1),
        );
        let d = Disturbance::none();
        let mut tl: Timeline =
            Timeline::new(actuator().with_delay(0.004), Thrusts::repeat(6.0), 0.0);
        let u = Thrusts::from_column_slice(&[5.0, 7.0, 6.5, 6.0, 5.5, 7.5]);
        tl.send(0.0, &u);
        let got = tl.integrate(&model, &x, &d, 0.0, 0.01, 0.01).unwrap();
        let rk4 = |x: &State, u: Thrusts, h: f64| {
            crate::Integrator::Rk4
                .step(|x: &State| model.f(x, &u, &d), x, h)
                .unwrap()
        };
        let want = rk4(&rk4(&x, Thrusts::repeat(6.0), 0.004), u, 0.006);
        assert!(
            (got - want).abs().max() < 1e-15,
            "{}",
            (got - want).abs().max()
        );
    }

    #[test]
    fn the_capacity_covers_the_commands_in_flight_and_looked_back_at() {
        let a = actuator().with_delay(0.3);
        let mut tl: Timeline = Timeline::new(a, Thrusts::repeat(6.0), 0.1);
        let cap = tl.pieces.capacity();
        for k in 0..1000 {
            let t = f64::from(k) / a.rate;
            tl.forget_before(t - 0.1);
            tl.send(t, &Thrusts::repeat(f64::from(k % 7)));
        }
        assert_eq!(tl.pieces.capacity(), cap, "grew beyond its sizing");
        let t = 999.0 / a.rate;
        assert_eq!(tl.thrust_at(t + 0.3)[0], f64::from(999 % 7));
    }
}
