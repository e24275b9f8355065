//! The settings space as a whole: control rate, delay, rotor lag, estimator, controller
//! (the MPC on two backends, the LQR, and the two baselines with their default gains),
//! sensor latency, the start (at rest, or on the reference) and a deadline on the MPC's
//! solve, combined the way a user changes them one at a time, each cell
//! judged against the ideal loop (the same controller at the same rate on the true state,
//! without delay or lag) on the same short figure-8 (8 s, 2 m/s wind, light turbulence).
//!
//! - `every_pair_of_settings_flies` (the test command): a pairwise covering array (every
//!   pair of values of every two settings in at least one cell).
//! - `the_full_matrix` (ignored; `docs/reproduce compose` runs it in release and prints
//!   the table): every cell.
//!
//! A cell passes when (with the ideal loop flying):
//! - it does not diverge;
//! - its RMS position error is within [`RMS_FACTOR`] of the ideal's, and its second half
//!   (the catch-up from rest over) within [`SETTLED_FACTOR`] of the ideal's or
//!   [`SETTLED_FLOOR_M`], whichever is larger;
//! - no QP failed;
//! - with a deadline: no solve took more iterations than its budget ([`DEADLINE`]);
//! - with an EKF: mean NEES below [`NEES_BOUND`] (the truth here has turbulence and an
//!   unmodelled wind drag, so it does not follow the filter's noise model: the seeded
//!   consistency test in `estimation.rs` checks the χ² band where it does), no reading
//!   fused against the gate (no forced fusion) and none dropped as late.

use std::collections::BTreeMap;

use hexa_sim::problem::{parse, parse_any};
use hexa_sim::{RunOutput, Summary};

/// A cell's RMS over the ideal's, at most. The largest over the full matrix is 2.20
/// (`docs/combinations.md`): the SE(3) tracker with a 0.1 s delay and the lag prefilter.
/// A delay adds a cost of its own to the catch-up from rest (no command acts for its
/// first 0.1 s, while the reference moves 0.22 m away), about 0.05 m of RMS for every
/// controller, and the SE(3) tracker's ideal is the tightest (0.05 m against the MPC's
/// 0.08-0.10 m, whose worst cell is at 1.87).
const RMS_FACTOR: f64 = 2.5;
/// The second half's RMS over the ideal's, at most (or the floor below).
const SETTLED_FACTOR: f64 = 3.0;
/// A second-half RMS every cell may have whatever the ideal's, m: an estimate's
/// millimetre of noise on a tenth of a millimetre of ideal tracking is not a failure.
/// The largest over the full matrix outside the GNSS cells is 3.6 mm (25 Hz, a 0.1 s
/// delay, motion capture 30 ms late: the estimate is carried 0.13 s ahead).
const SETTLED_FLOOR_M: f64 = 0.005;
/// The floor of the GNSS cells, m: the preset's fixes (1 cm-class at 10 Hz) leave the
/// estimate, and so the tracking, with 15 to 24 mm over the full matrix
/// (`figure8_gnss.toml`: 14.8 mm over its last lap).
const GNSS_FLOOR_M: f64 = 0.03;
/// Mean NEES (12 degrees of freedom) at most: the dimension, i.e. on average no more
/// confident than a consistent filter (the filter is tuned conservative for these
/// disturbances: 5.9 to 7.4 over the full matrix).
const NEES_BOUND: f64 = 12.0;
/// The deadline cells' `[controller]` keys: 2 ms at 0.25 ms per iteration, a budget of 8
/// iterations (given, so the budget is the same on every machine). It binds: Clarabel
/// takes 5 to 10 iterations a step on this figure-8, the Riccati backend's interior point
/// 10 to 12 on the catch-up from rest.
const DEADLINE: &str = "deadline = 2e-3\niteration_time = 2.5e-4\n";
const BUDGET: u32 = 8;

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Estimator {
    Truth,
    Observer,
    EkfMocap,
    EkfGnss,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Control {
    MpcClarabel,
    MpcRiccati,
    Lqr,
    /// The geometric SE(3) tracker, its default gains.
    Se3,
    /// The PX4-style cascade, its default gains.
    Cascade,
}

/// The vehicle's rotors: the matrix flies the paper's hexacopter; the airframe test the
/// others.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Frame {
    Hexa,
    HexaX,
    /// The hexacopter, rotors canted 0.2 rad: a lateral force from differential thrust.
    Canted,
    /// The coaxial Y6, lower rotors at 80 %.
    Y6,
    /// A quadrotor in X with 20 N rotors (thrust-to-weight 2.04, as the hexacopter's).
    QuadX,
    /// An octocopter in X.
    OctoX,
}

impl Frame {
    fn keys(self) -> &'static str {
        match self {
            Self::Hexa => "",
            Self::HexaX => "airframe = \"hexa_x\"\n",
            Self::Canted => "cant = 0.2\n",
            Self::Y6 => "airframe = \"coax_y6\"\ncoax_efficiency = 0.8\n",
            Self::QuadX => "airframe = \"quad_x\"\nt_max = 20.0\n",
            Self::OctoX => "airframe = \"octo_x\"\n",
        }
    }
}

/// One combination.
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd)]
struct Cell {
    /// Control rate, Hz.
    rate: f64,
    /// Command delay, s (compensated).
    delay: f64,
    /// A 30 ms rotor lag, known and prefiltered.
    lag: bool,
    estimator: Estimator,
    control: Control,
    /// The fixes' latency several filter periods longer than the preset's (EKF only).
    long_latency: bool,
    /// Started on the reference (`[initial] from = "reference"`) instead of at rest.
    on_reference: bool,
    /// The MPC's solve under [`DEADLINE`] (ignored by the other controllers).
    deadline: bool,
    /// The airframe (the same for the plant and the controller).
    frame: Frame,
}

/// How many settings a cell combines.
const F: usize = 8;

const RATES: [f64; 5] = [25.0, 50.0, 62.5, 125.0, 250.0];
/// None, shorter than a filter period (10 ms), several periods, many commands in flight.
const DELAYS: [f64; 4] = [0.0, 0.004, 0.03, 0.1];
const ESTIMATORS: [Estimator; 4] = [
    Estimator::Truth,
    Estimator::Observer,
    Estimator::EkfMocap,
    Estimator::EkfGnss,
];
const CONTROLS: [Control; 5] = [
    Control::MpcClarabel,
    Control::MpcRiccati,
    Control::Lqr,
    Control::Se3,
    Control::Cascade,
];

/// The levels of each setting, by index: rate, delay, lag, estimator, control, latency,
/// start, deadline.
fn levels() -> [usize; F] {
    [
        RATES.len(),
        DELAYS.len(),
        2,
        ESTIMATORS.len(),
        CONTROLS.len(),
        2,
        2,
        2,
    ]
}

fn cell(l: [usize; F]) -> Cell {
    Cell {
        rate: RATES[l[0]],
        delay: DELAYS[l[1]],
        lag: l[2] == 1,
        estimator: ESTIMATORS[l[3]],
        control: CONTROLS[l[4]],
        long_latency: l[5] == 1,
        on_reference: l[6] == 1,
        deadline: l[7] == 1,
        frame: Frame::Hexa,
    }
}

/// A pairwise covering array, greedily: each row starts from the first pair not yet
/// covered and takes, setting by setting, the level that covers most new pairs with the
/// levels already chosen (ties: the lowest). Deterministic.
fn covering_array() -> Vec<[usize; F]> {
    let n = levels();
    let f = n.len();
    let mut uncovered = std::collections::BTreeSet::new();
    for i in 0..f {
        for j in i + 1..f {
            for a in 0..n[i] {
                for b in 0..n[j] {
                    uncovered.insert((i, a, j, b));
                }
            }
        }
    }
    let mut rows = Vec::new();
    while let Some(&(i, a, j, b)) = uncovered.iter().next() {
        let mut row: [Option<usize>; F] = [None; F];
        row[i] = Some(a);
        row[j] = Some(b);
        for k in 0..f {
            if row[k].is_some() {
                continue;
            }
            let gain = |v: usize| {
                (0..f)
                    .filter_map(|m| row[m].map(|w| (m, w)))
                    .filter(|&(m, w)| {
                        let key = if m < k { (m, w, k, v) } else { (k, v, m, w) };
                        uncovered.contains(&key)
                    })
                    .count()
            };
            let best = (0..n[k]).max_by_key(|&v| (gain(v), std::cmp::Reverse(v)));
            row[k] = best;
        }
        let row = row.map(|v| v.expect("every setting chosen"));
        for p in 0..f {
            for q in p + 1..f {
                uncovered.remove(&(p, row[p], q, row[q]));
            }
        }
        rows.push(row);
    }
    rows
}

/// The problem file of a cell.
fn problem_text(c: &Cell) -> String {
    let (kind, solver) = match c.control {
        Control::MpcClarabel => ("mpc", "clarabel"),
        Control::MpcRiccati => ("mpc", "riccati"),
        Control::Lqr => ("lqr", "clarabel"),
        Control::Se3 => ("se3", "clarabel"),
        Control::Cascade => ("cascade", "clarabel"),
    };
    let mut s = format!(
        r#"name = "compose"
[sim]
duration = 8.0
dt = 0.002
[trajectory]
kind = "figure8"
center = [0.0, 0.0, 5.0]
size = [3.0, 1.5]
period = 12.0
[controller]
kind = "{kind}"
solver = "{solver}"
rate = {rate}
horizon = 20
delay = {delay}
lag_compensation = {lag}
{deadline}[disturbance]
wind = [2.0, 0.0, 0.0]
turbulence = 0.2
seed = 1
"#,
        rate = c.rate,
        delay = c.delay,
        lag = c.lag,
        deadline = if c.deadline { DEADLINE } else { "" },
    );
    s += "[vehicle]\n";
    s += c.frame.keys();
    if c.lag {
        s += "motor_tau = 0.03\n";
    }
    if c.on_reference {
        s += "[initial]\nfrom = \"reference\"\n";
    }
    match c.estimator {
        Estimator::Truth => {}
        Estimator::Observer => s += "[estimator]\nkind = \"observer\"\n",
        Estimator::EkfMocap => {
            s += "[sensors]\npreset = \"mocap\"\n";
            if c.long_latency {
                s += "[sensors.position]\nlatency = 0.03\n[sensors.attitude]\nlatency = 0.03\n";
            }
        }
        Estimator::EkfGnss => {
            s += "[sensors]\npreset = \"gnss_imu\"\n";
            if c.long_latency {
                s += "[sensors.position]\nlatency = 0.15\n[sensors.velocity]\nlatency = 0.15\n\
                      [sensors.heading]\nlatency = 0.15\n";
            }
        }
    }
    s
}

/// What a flight of a cell gave, whatever its rotor count.
struct Flown {
    summary: Summary,
    /// RMS position error over the second half, m.
    settled: f64,
    /// The most iterations a solve took.
    most_iterations: Option<u32>,
}

fn fly(c: &Cell) -> Flown {
    let text = problem_text(c);
    let any = parse_any("compose.toml", &text, "compose")
        .unwrap_or_else(|e| panic!("{c:?} is a legal combination, refused: {e}\n{text}"));
    hexa_sim::with_problem!(any, p => {
        let out = p
            .run(&mut |_, _| {})
            .unwrap_or_else(|e| panic!("{c:?}: no controller: {e}"));
        Flown {
            settled: second_half_rms(&out),
            most_iterations: out.rows.iter().filter_map(|r| r.qp_iterations).max(),
            summary: out.summary,
        }
    })
}

/// RMS position error over the second half of the flight, m.
fn second_half_rms<const N: usize>(out: &RunOutput<N>) -> f64 {
    let rows = &out.rows;
    let half = &rows[rows.len() / 2..];
    let sum: f64 = half
        .iter()
        .map(|r| {
            (0..3)
                .map(|k| (r.x[k] - r.reference[k]).powi(2))
                .sum::<f64>()
        })
        .sum();
    (sum / half.len() as f64).sqrt()
}

/// What a cell flew, beside its ideal.
struct Outcome {
    cell: Cell,
    rms: f64,
    settled: f64,
    ideal_rms: f64,
    ideal_settled: f64,
    nees: Option<f64>,
    failures: Vec<String>,
}

/// What a cell's ideal is told apart by: rate, controller, start, airframe.
type IdealKey = (u64, Control, bool, Frame);

fn ideal_key(c: &Cell) -> IdealKey {
    (c.rate.to_bits(), c.control, c.on_reference, c.frame)
}

fn judge(c: &Cell, ideals: &BTreeMap<IdealKey, Flown>) -> Outcome {
    let out = fly(c);
    let ideal = &ideals[&ideal_key(c)];
    let s = &out.summary;
    let mut failures = Vec::new();
    let (rms, settled) = (s.rms_position_error_m, out.settled);
    let (ideal_rms, ideal_settled) = (ideal.summary.rms_position_error_m, ideal.settled);
    if !ideal.summary.diverged {
        if s.diverged {
            failures.push(format!("diverged: {:?}", s.diverged_reason));
        }
        let floor = if c.estimator == Estimator::EkfGnss {
            GNSS_FLOOR_M
        } else {
            SETTLED_FLOOR_M
        };
        // Started on the reference the ideal's RMS is a fraction of a millimetre: an
        // estimate's noise there is held to the floor, as over the second half.
        if rms > (RMS_FACTOR * ideal_rms).max(floor) {
            failures.push(format!(
                "rms {rms:.4} m > {RMS_FACTOR} x ideal {ideal_rms:.4}"
            ));
        }
        let bound = (SETTLED_FACTOR * ideal_settled).max(floor);
        if settled > bound {
            failures.push(format!("second half {settled:.5} m > {bound:.5}"));
        }
    }
    if s.qp_failures > 0 {
        failures.push(format!("{} QP failures", s.qp_failures));
    }
    let mpc = matches!(c.control, Control::MpcClarabel | Control::MpcRiccati);
    if c.deadline && mpc {
        if s.iteration_budget != Some(BUDGET) {
            failures.push(format!("budget {:?}, not {BUDGET}", s.iteration_budget));
        }
        let most = out.most_iterations;
        if most > Some(BUDGET) {
            failures.push(format!("a solve took {most:?} iterations"));
        }
    }
    let nees = s.estimation.as_ref().and_then(|e| {
        if matches!(c.estimator, Estimator::Truth | Estimator::Observer) {
            return None;
        }
        match e.mean_nees {
            Some(nees) if nees <= NEES_BOUND => {}
            Some(nees) => failures.push(format!("mean NEES {nees:.1} > {NEES_BOUND}")),
            None => failures.push("no NEES from the EKF".into()),
        }
        for sensor in &e.sensors {
            if sensor.forced > 0 || sensor.late > 0 {
                failures.push(format!(
                    "{}: {} forced, {} late",
                    sensor.sensor, sensor.forced, sensor.late
                ));
            }
        }
        e.mean_nees
    });
    Outcome {
        cell: *c,
        rms,
        settled,
        ideal_rms,
        ideal_settled,
        nees,
        failures,
    }
}

/// Flies `cells` and their ideals on the machine's cores.
fn run(cells: &[Cell]) -> Vec<Outcome> {
    use rayon::prelude::*;
    let mut keys: Vec<IdealKey> = cells.iter().map(ideal_key).collect();
    keys.sort();
    keys.dedup();
    let ideals: BTreeMap<_, _> = keys
        .par_iter()
        .map(|&(rate, control, on_reference, frame)| {
            let ideal = Cell {
                rate: f64::from_bits(rate),
                delay: 0.0,
                lag: false,
                estimator: Estimator::Truth,
                control,
                long_latency: false,
                on_reference,
                deadline: false,
                frame,
            };
            ((rate, control, on_reference, frame), fly(&ideal))
        })
        .collect();
    cells.par_iter().map(|c| judge(c, &ideals)).collect()
}

fn table<'a>(outcomes: impl IntoIterator<Item = &'a Outcome>) -> String {
    let mut t = String::from(
        "| rate Hz | delay s | lag | estimator | controller | latency | deadline | airframe | rms m | ideal | second half m | ideal | NEES | |\n\
         |---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for o in outcomes {
        let c = &o.cell;
        t += &format!(
            "| {} | {} | {} | {:?} | {:?}{} | {} | {} | {:?} | {:.4} | {:.4} | {:.5} | {:.5} | {} | {} |\n",
            c.rate,
            c.delay,
            if c.lag { "30 ms" } else { "none" },
            c.estimator,
            c.control,
            if c.on_reference {
                ", from the reference"
            } else {
                ""
            },
            if c.long_latency { "long" } else { "preset" },
            if c.deadline { "2 ms" } else { "none" },
            c.frame,
            o.rms,
            o.ideal_rms,
            o.settled,
            o.ideal_settled,
            o.nees.map_or("-".into(), |n| format!("{n:.1}")),
            if o.failures.is_empty() {
                "ok".into()
            } else {
                o.failures.join("; ")
            },
        );
    }
    t
}

fn check(outcomes: &[Outcome]) {
    let failed: Vec<_> = outcomes.iter().filter(|o| !o.failures.is_empty()).collect();
    assert!(
        failed.is_empty(),
        "{} of {} cells fail:\n{}",
        failed.len(),
        outcomes.len(),
        table(failed.iter().copied())
    );
}

#[test]
fn the_covering_array_covers_every_pair() {
    // Independent of the greedy construction: count the pairs the rows hold.
    let rows = covering_array();
    let n = levels();
    for i in 0..F {
        for j in i + 1..F {
            for a in 0..n[i] {
                for b in 0..n[j] {
                    assert!(
                        rows.iter().any(|r| r[i] == a && r[j] == b),
                        "settings {i}={a} and {j}={b} never together"
                    );
                }
            }
        }
    }
    // The lower bound is the largest product of two settings' levels (5 rates x 5
    // controllers); greedy construction is allowed 40 % above it.
    assert!(rows.len() >= 25 && rows.len() <= 35, "{} rows", rows.len());
}

#[test]
fn every_pair_of_settings_flies() {
    let cells: Vec<Cell> = covering_array().into_iter().map(cell).collect();
    let outcomes = run(&cells);
    eprintln!("{}", table(&outcomes));
    check(&outcomes);
}

/// Every airframe but the paper's (which the matrix flies), four and eight rotors too,
/// with every controller and estimator, and with each controller under a delay and the
/// lag prefilter together,
/// each cell against the same airframe's ideal. The one combination refused (the LQR
/// through the lag prefilter on canted rotors) is refused with its message.
#[test]
fn every_airframe_flies_with_every_controller_and_estimator() {
    let base = cell([1, 0, 0, 0, 0, 0, 0, 0]);
    let mut cells = Vec::new();
    for frame in [
        Frame::HexaX,
        Frame::Canted,
        Frame::Y6,
        Frame::QuadX,
        Frame::OctoX,
    ] {
        for control in CONTROLS {
            for estimator in ESTIMATORS {
                cells.push(Cell {
                    estimator,
                    control,
                    frame,
                    ..base
                });
            }
            let lagged = Cell {
                delay: 0.03,
                lag: true,
                control,
                frame,
                ..base
            };
            if frame == Frame::Canted && control == Control::Lqr {
                let e = parse("compose.toml", &problem_text(&lagged), "compose")
                    .unwrap()
                    .run(&mut |_, _| {})
                    .err()
                    .map(|e| e.to_string())
                    .unwrap_or_default();
                assert!(
                    e.contains("controller.lag_compensation: the LQR is not flown through the lag prefilter"),
                    "{e}"
                );
                continue;
            }
            cells.push(lagged);
        }
    }
    let outcomes = run(&cells);
    eprintln!("{}", table(&outcomes));
    check(&outcomes);
}

#[test]
#[ignore = "the full matrix, 1680 flights: docs/reproduce compose"]
fn the_full_matrix() {
    let n = levels();
    let mut cells = Vec::new();
    for r in 0..n[0] {
        for d in 0..n[1] {
            for l in 0..n[2] {
                for e in 0..n[3] {
                    for c in 0..n[4] {
                        for lat in 0..n[5] {
                            for dl in 0..n[7] {
                                // From rest: the start is crossed with every pair of
                                // the others in the covering array.
                                let cell = cell([r, d, l, e, c, lat, 0, dl]);
                                let ekf = matches!(
                                    cell.estimator,
                                    Estimator::EkfMocap | Estimator::EkfGnss
                                );
                                let mpc = matches!(
                                    cell.control,
                                    Control::MpcClarabel | Control::MpcRiccati
                                );
                                // Latency is a sensor setting, the deadline the MPC's:
                                // without them, no cell.
                                if (lat == 1 && !ekf) || (dl == 1 && !mpc) {
                                    continue;
                                }
                                cells.push(cell);
                            }
                        }
                    }
                }
            }
        }
    }
    let outcomes = run(&cells);
    println!("{}", table(&outcomes));
    let failed = outcomes.iter().filter(|o| !o.failures.is_empty()).count();
    let worst = |f: fn(&Outcome) -> f64| outcomes.iter().map(f).fold(0.0, f64::max);
    println!(
        "{} cells, {failed} failing; worst rms / ideal {:.2}, worst second half / ideal {:.2}, worst second half {:.5} m, worst NEES {:.1}",
        outcomes.len(),
        worst(|o| o.rms / o.ideal_rms),
        worst(|o| o.settled / o.ideal_settled),
        worst(|o| o.settled),
        worst(|o| o.nees.unwrap_or(0.0)),
    );
    check(&outcomes);
}

/// Beyond the matrix, the one combination known to diverge: the LQR with a 0.3 s delay,
/// starting at rest on the moving figure-8. Its first commands are planned for where the
/// reference will be 0.3 s on (half a metre away); unconstrained, it saturates the rotors
/// and tumbles. It is the catch-up, not the delay: started on the reference's velocity it
/// flies (measured RMS 7.2 mm over these 8 s), and the MPC, whose constraints plan the
/// catch-up, flies it from rest (measured 0.23 m). Asked: diverged; under 1 cm; no
/// divergence.
#[test]
fn an_lqr_with_a_long_delay_diverges_only_on_the_catch_up_from_rest() {
    let lqr = Cell {
        rate: 50.0,
        delay: 0.3,
        lag: false,
        estimator: Estimator::Truth,
        control: Control::Lqr,
        long_latency: false,
        on_reference: false,
        deadline: false,
        frame: Frame::Hexa,
    };
    let fly_text = |text: &str| {
        parse("compose.toml", text, "compose")
            .unwrap()
            .run(&mut |_, _| {})
            .unwrap()
            .summary
    };
    let from_rest = fly_text(&problem_text(&lqr));
    assert!(from_rest.diverged, "{from_rest:?}");
    // The figure-8's velocity at t = 0 (1.5708 m/s along x and y), yaw 0: body = world.
    let moving = problem_text(&lqr) + "[initial]\nvelocity = [1.5708, 1.5708, 0.0]\n";
    let s = fly_text(&moving);
    eprintln!(
        "LQR, 0.3 s delay, started moving: rms {:.4} m",
        s.rms_position_error_m
    );
    assert!(!s.diverged && s.rms_position_error_m < 0.01, "{s:?}");
    let mpc = Cell {
        control: Control::MpcRiccati,
        ..lqr
    };
    let s = fly_text(&problem_text(&mpc));
    eprintln!(
        "MPC, 0.3 s delay, from rest: rms {:.4} m",
        s.rms_position_error_m
    );
    assert!(!s.diverged, "{s:?}");
}
