//! What the loop hands a recorder each control step, and the rows of `log.csv`
//! and `estimate.csv` made from it.

use hexa_control::{ControlOutput, Fallback, QpStatus, SolvePath};
use hexa_estimation::{Estimate, Fused};
use hexa_model::{State, Thrusts, NU};

/// One control step as the loop saw it, handed to a [`Recorder`].
#[derive(Debug, Clone, Copy)]
pub struct StepRecord<'a, const ROTORS: usize = NU> {
    /// Control step index.
    pub k: usize,
    /// Time, s.
    pub t: f64,
    /// The plant's true state.
    pub truth: &'a State,
    /// The state the controller flew on.
    pub estimate: &'a State,
    /// What the controller returned.
    pub output: &'a ControlOutput<ROTORS>,
    /// Wall time of the controller's step, µs: `prepare_us + feedback_us`.
    pub step_us: f64,
    /// Wall time of [`Controller::prepare`](hexa_control::Controller::prepare), before the measurement, µs.
    pub prepare_us: f64,
    /// Wall time from the estimate to the command ([`Controller::step`](hexa_control::Controller::step) after the
    /// prepare), µs.
    pub feedback_us: f64,
    /// What the estimator gave, when it is more than the measured state.
    pub estimation: Option<EstimationRecord<'a>>,
    /// Which of the plant's rotors work.
    pub working: [bool; ROTORS],
}

/// An estimator's step, for the recorder.
#[derive(Debug, Clone, Copy)]
pub struct EstimationRecord<'a> {
    /// The estimate flown on, with its fused part.
    pub estimate: &'a Estimate,
    /// The fused estimate, and the plant's state and equivalent disturbance (body force,
    /// body moment) at its time, if the loop still had them.
    pub fused_truth: Option<(&'a Fused, &'a State, [f64; 6])>,
    /// Wall time of the estimator's step, µs.
    pub estimate_us: f64,
}

/// Sees every control step of a loop.
pub trait Recorder<const ROTORS: usize = NU> {
    /// Called once per control step, after the controller and before the plant moves.
    fn record(&mut self, step: &StepRecord<'_, ROTORS>);
}

/// One row of `log.csv`: one control step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogRow<const ROTORS: usize = NU> {
    /// Time, s.
    pub t: f64,
    /// The plant's state.
    pub x: State,
    /// Reference position (E, m) and yaw (rad).
    pub reference: [f64; 4],
    /// Commanded thrusts, N (as held over the step; the plant clips them to what the
    /// rotors can give).
    pub thrusts: Thrusts<ROTORS>,
    /// Time in the QP solver call, µs.
    pub solve_us: f64,
    /// Time of the whole controller step, µs: `prepare_us + feedback_us`.
    pub step_us: f64,
    /// Its part before the measurement, µs.
    pub prepare_us: f64,
    /// Its part from the measurement (the estimate) to the command, µs.
    pub feedback_us: f64,
    /// The estimate, when an estimator flew.
    pub estimate: Option<EstimateRow>,
    /// The QP's outcome, if the controller solved one.
    pub qp_status: Option<QpStatus>,
    /// The fallback flown instead of this step's answer, if one was.
    pub fallback: Option<Fallback>,
    /// The solve stopped at the deadline's budget and its best iterate flew.
    pub deadline_exit: bool,
    /// Which of the plant's rotors work.
    pub working: [bool; ROTORS],
    /// Which commands were clipped to the rotors' limits ([`hexa_control::Clip::cut`]).
    pub clipped: [bool; ROTORS],
    /// How the QP's answer was reached, if the controller's backend says.
    pub qp_path: Option<SolvePath>,
    /// The QP solver's iterations (active-set recursions, interior-point or ADMM
    /// iterations), if a QP was solved.
    pub qp_iterations: Option<u32>,
    /// The bound sides the answer holds or leaves against the shifted plan it started
    /// from ([`hexa_control::StepStats::active_changes`]).
    pub qp_active_changes: Option<usize>,
}

/// The estimator's columns of a log row.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateRow {
    /// The state the controller flew on.
    pub x: State,
    /// Body force (B, N) and moment (B, N m) estimates.
    pub disturbance: [f64; 6],
    /// Standard deviations of position (m) and attitude (rad) of the fused estimate.
    pub sigma: [f64; 6],
    /// Standard deviations of the force and moment estimates.
    pub disturbance_sigma: [f64; 6],
    /// The lumped body force and moment the estimator's model lacks at the fused
    /// estimate's time ([`Plant::lumped_disturbance`](crate::plant::Plant::lumped_disturbance); NaN where the loop no longer had it).
    pub disturbance_truth: [f64; 6],
}

/// The columns [`log_header`] ends with: measured times, µs, which differ between two runs
/// that otherwise fly the same bits.
pub const TIMED_COLUMNS: [&str; 4] = ["solve_us", "step_us", "prepare_us", "feedback_us"];

/// The log's column names for a vehicle of `rotors` rotors, in order: t, the states, the
/// reference, the thrusts (`T1` … `T<rotors>`), `solve_us`, `step_us` and its two parts
/// `prepare_us`, `feedback_us` (the timed columns, last).
#[must_use]
pub fn log_header(rotors: usize) -> Vec<&'static str> {
    let mut h = vec!["t"];
    h.extend(hexa_model::STATE_NAMES);
    h.extend(["x_ref", "y_ref", "z_ref", "psi_ref"]);
    h.extend(&hexa_model::ROTOR_THRUST_NAMES[..rotors]);
    h.extend(TIMED_COLUMNS);
    h
}

/// The columns an estimator adds after [`log_header`]'s: the estimated states
/// (`x_est` … `r_est`), disturbance (`Fx_est` … `Mz_est`), the σ of position and
/// attitude (`sigma_x` … `sigma_psi`) and of the disturbance (`sigma_Fx` … `sigma_Mz`),
/// and the plant's equivalent disturbance at the fused time (`Fx_true` … `Mz_true`).
#[must_use]
pub fn estimate_header() -> Vec<&'static str> {
    vec![
        "x_est",
        "y_est",
        "z_est",
        "u_est",
        "v_est",
        "w_est",
        "phi_est",
        "theta_est",
        "psi_est",
        "p_est",
        "q_est",
        "r_est",
        "Fx_est",
        "Fy_est",
        "Fz_est",
        "Mx_est",
        "My_est",
        "Mz_est",
        "sigma_x",
        "sigma_y",
        "sigma_z",
        "sigma_phi",
        "sigma_theta",
        "sigma_psi",
        "sigma_Fx",
        "sigma_Fy",
        "sigma_Fz",
        "sigma_Mx",
        "sigma_My",
        "sigma_Mz",
        "Fx_true",
        "Fy_true",
        "Fz_true",
        "Mx_true",
        "My_true",
        "Mz_true",
    ]
}

/// The columns that end every log row, after the numbers: what happened at the step, as
/// words ([`LogRow::flags`]).
pub const FLAG_HEADER: [&str; 7] = [
    "qp_status",
    "flown",
    "rotors",
    "clipped",
    "qp_path",
    "qp_iterations",
    "qp_active_changes",
];

/// Rotors as the digits of those set (`"12456"`; rotors 10 to 12 as `a`, `b`, `c`), `-`
/// for none.
fn rotor_digits<const ROTORS: usize>(set: &[bool; ROTORS]) -> String {
    let s: String = (0..ROTORS)
        .filter(|&i| set[i])
        .map(|i| char::from_digit(i as u32 + 1, 36).unwrap_or('?'))
        .collect();
    if s.is_empty() {
        "-".into()
    } else {
        s
    }
}

impl<const ROTORS: usize> LogRow<ROTORS> {
    /// The step's [`FLAG_HEADER`] columns: the QP's status (`solved`, `almost_solved`,
    /// `max_iterations`, …; `-` without a QP), what flew (`plan`; `best-iterate`, the
    /// iterate a deadline stopped; or the fallback: `shifted-plan`, `lqr`), the working
    /// rotors and the clipped ones as digits, how the answer was reached (`held`,
    /// `active_set`, `interior_point`, `admm`), the solver's iterations and the bound
    /// sides that changed against the plan; `-` where there is none.
    #[must_use]
    pub fn flags(&self) -> [String; 7] {
        [
            self.qp_status.map_or("-", QpStatus::name).to_string(),
            match (self.fallback, self.deadline_exit) {
                (Some(f), _) => f.name(),
                (None, true) => "best-iterate",
                (None, false) => "plan",
            }
            .to_string(),
            rotor_digits(&self.working),
            rotor_digits(&self.clipped),
            self.qp_path.map_or("-", SolvePath::name).to_string(),
            self.qp_iterations.map_or("-".into(), |i| i.to_string()),
            self.qp_active_changes.map_or("-".into(), |i| i.to_string()),
        ]
    }

    /// The row's values in [`log_header`] order, then [`estimate_header`]'s if it has
    /// an estimate.
    #[must_use]
    pub fn values(&self) -> Vec<f64> {
        let mut v = Vec::with_capacity(63);
        v.push(self.t);
        v.extend(self.x.iter());
        v.extend(self.reference);
        v.extend(self.thrusts.iter());
        v.extend([
            self.solve_us,
            self.step_us,
            self.prepare_us,
            self.feedback_us,
        ]);
        if let Some(e) = &self.estimate {
            v.extend(e.x.iter());
            v.extend(e.disturbance);
            v.extend(e.sigma);
            v.extend(e.disturbance_sigma);
            v.extend(e.disturbance_truth);
        }
        v
    }
}
