//! Monte Carlo sweeps: run i of a sweep draws its disturbances and vehicle scalings from a
//! generator seeded by `(sweep seed, i)` alone, so any subset of the runs (a shard) gives
//! exactly the rows a single machine would, and joining the shards' rows gives the same
//! aggregate.

use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::problem::{self, Problem, SweepFile};
use crate::run::Percentiles;
use crate::scenario::{Event, EventKind};
use crate::source::{read_text, ProblemError, Source};

/// Most runs a sweep may ask for.
pub const MAX_RUNS: usize = 1_000_000;

/// Checked sweep ranges (`None`: keep the problem's value).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SweepSettings {
    /// Mean wind speed, m/s, horizontal.
    pub wind_speed: Option<[f64; 2]>,
    /// Direction the wind blows towards, degrees from +x towards +y.
    pub wind_direction: Option<[f64; 2]>,
    /// Turbulence intensity, m/s.
    pub turbulence: Option<[f64; 2]>,
    /// Multiplier of the plant's mass (the controller keeps its model).
    pub mass_scale: Option<[f64; 2]>,
    /// Multiplier of the plant's three inertias.
    pub inertia_scale: Option<[f64; 2]>,
    /// With this probability a run loses one rotor, at a time and index drawn from these.
    pub rotor_failure_probability: f64,
    /// When the failure happens, s: uniform in this range.
    pub rotor_failure_time: [f64; 2],
    /// Which rotor fails, 1-based: uniform in this range.
    pub rotor_failure_index: [usize; 2],
    /// Seed of the draws (run i draws from (seed, i)).
    pub seed: u64,
}

/// A problem and what its sweep varies.
#[derive(Debug, Clone)]
pub struct Sweep {
    /// The problem every run starts from.
    pub problem: Problem,
    /// What the runs vary.
    pub settings: SweepSettings,
}

/// The problem file's top level as far as the sweep reads it: its `[sweep]` table.
#[derive(Debug, Deserialize, JsonSchema)]
struct SweepTable {
    sweep: Option<SweepFile>,
}

/// Reads a problem file and its `[sweep]` table (only the seed varies without one).
///
/// # Errors
/// [`ProblemError`] naming the file, key and line of the first problem found.
pub fn load(path: &Path) -> Result<Sweep, ProblemError> {
    let (file, text) = read_text(path)?;
    parse(&file, &text, &problem::stem(path))
}

/// Parses problem text and its `[sweep]` table; arguments as [`problem::parse`].
///
/// # Errors
/// As [`load`].
pub fn parse(file: &str, text: &str, stem: &str) -> Result<Sweep, ProblemError> {
    let problem = problem::parse(file, text, stem)?;
    let settings = settings(&Source::new(file, text), &problem)?;
    Ok(Sweep { problem, settings })
}

/// The checked `[sweep]` table of `problem`'s text (none: only the seed varies).
fn settings(src: &Source, problem: &Problem) -> Result<SweepSettings, ProblemError> {
    let err = |path: &[&str], msg: String| src.err(path, msg);
    let settings = match &sweep_table(src)?.sweep {
        Some(sw) => check(sw, &err)?,
        None => SweepSettings::default(),
    };
    check_corners(problem.scenario().vehicle(), &settings, &err)?;
    Ok(settings)
}

/// A problem file of any rotor count and what its sweep varies: a hexacopter's read as
/// [`load`] reads it, its `[sweep]` table checked; another's `[sweep]` table refused
/// (sweeps fly six rotors), so its settings are the defaults.
///
/// # Errors
/// As [`load`], and `sweep` for a table on another rotor count.
pub fn load_any(path: &Path) -> Result<(problem::AnyProblem, SweepSettings), ProblemError> {
    let (file, text) = read_text(path)?;
    parse_any(&file, &text, &problem::stem(path))
}

/// Problem text of any rotor count, as [`load_any`] reads a file; arguments as
/// [`problem::parse`].
///
/// # Errors
/// As [`load_any`].
pub fn parse_any(
    file: &str,
    text: &str,
    stem: &str,
) -> Result<(problem::AnyProblem, SweepSettings), ProblemError> {
    let src = Source::new(file, text);
    let any = problem::parse_any(file, text, stem)?;
    if let problem::AnyProblem::Six(p) = &any {
        let settings = settings(&src, p)?;
        return Ok((any, settings));
    }
    if sweep_table(&src)?.sweep.is_some() {
        let n = any.rotor_count();
        return Err(src.err(
            &["sweep"],
            format!("sweeps fly six-rotor vehicles: this one has {n} (track and bench fly it without the table)"),
        ));
    }
    Ok((any, SweepSettings::default()))
}

/// The file's `[sweep]` table, if it has one.
fn sweep_table(src: &Source) -> Result<SweepTable, ProblemError> {
    let de = toml::de::Deserializer::parse(src.text).map_err(|e| src.toml_error(&e, ""))?;
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        src.toml_error(&e.into_inner(), &path)
    })
}

/// The plant of a run: `base` with its mass and its three inertias scaled.
fn scaled_vehicle(
    base: &hexa_model::Vehicle,
    mass_scale: f64,
    inertia_scale: f64,
) -> Result<hexa_model::Vehicle, hexa_model::ModelError> {
    let mut vp = base.params.clone();
    vp.m *= mass_scale;
    vp.jx *= inertia_scale;
    vp.jy *= inertia_scale;
    vp.jz *= inertia_scale;
    hexa_model::Vehicle::new(vp)
}

/// Every run's plant is a valid vehicle: checked at the corners of the scaling ranges
/// (the scalings enter the vehicle's checks monotonically), so no run can fail to set up.
fn check_corners(
    base: &hexa_model::Vehicle,
    s: &SweepSettings,
    err: &ErrFn,
) -> Result<(), ProblemError> {
    let range = |r: Option<[f64; 2]>| r.unwrap_or([1.0, 1.0]);
    for m in range(s.mass_scale) {
        for j in range(s.inertia_scale) {
            if let Err(e) = scaled_vehicle(base, m, j) {
                let key = match &e {
                    hexa_model::ModelError::BadParameter { key, .. } if key.starts_with('j') => {
                        "inertia_scale"
                    }
                    _ => "mass_scale",
                };
                return Err(err(
                    &["sweep", key],
                    format!("at mass scale {m} and inertia scale {j} the plant is invalid: {e}"),
                ));
            }
        }
    }
    Ok(())
}

type ErrFn<'a> = dyn Fn(&[&str], String) -> ProblemError + 'a;

fn check(f: &SweepFile, err: &ErrFn) -> Result<SweepSettings, ProblemError> {
    let range = |key: &str,
                 r: Option<[f64; 2]>,
                 lo: f64,
                 hi: f64|
     -> Result<Option<[f64; 2]>, ProblemError> {
        match r {
            None => Ok(None),
            Some([a, b]) if a.is_finite() && b.is_finite() && a <= b && a >= lo && b <= hi => {
                Ok(Some([a, b]))
            }
            Some([a, b]) => Err(err(
                &["sweep", key],
                format!("[{a}, {b}]: must be finite, in order, and within [{lo}, {hi}]"),
            )),
        }
    };
    let p = f.rotor_failure_probability;
    if !(0.0..=1.0).contains(&p) {
        return Err(err(
            &["sweep", "rotor_failure_probability"],
            format!("{p}: must be within [0, 1]"),
        ));
    }
    if f.seed < 0 {
        return Err(err(
            &["sweep", "seed"],
            format!("{}: must not be negative", f.seed),
        ));
    }
    let idx = f.rotor_failure_index.unwrap_or([1, 6]);
    if !(1 <= idx[0] && idx[0] <= idx[1] && idx[1] <= 6) {
        return Err(err(
            &["sweep", "rotor_failure_index"],
            format!("{idx:?}: must be within 1..6, in order"),
        ));
    }
    Ok(SweepSettings {
        wind_speed: range("wind_speed", f.wind_speed, 0.0, 50.0)?,
        wind_direction: range("wind_direction", f.wind_direction, -360.0, 720.0)?,
        turbulence: range("turbulence", f.turbulence, 0.0, 10.0)?,
        mass_scale: range("mass_scale", f.mass_scale, 0.1, 10.0)?,
        inertia_scale: range("inertia_scale", f.inertia_scale, 0.1, 10.0)?,
        rotor_failure_probability: p,
        rotor_failure_time: range("rotor_failure_time", f.rotor_failure_time, 0.0, f64::MAX)?
            .unwrap_or([0.0, 0.0]),
        rotor_failure_index: [idx[0] as usize, idx[1] as usize],
        seed: f.seed as u64,
    })
}

/// One run's draw and outcome: a row of `runs.csv`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunRecord {
    /// Run index within the sweep.
    pub index: usize,
    /// The run's turbulence seed.
    pub seed: u64,
    /// Mean wind speed drawn, m/s.
    pub wind_speed: f64,
    /// Wind direction drawn, degrees.
    pub wind_direction: f64,
    /// Turbulence intensity drawn, m/s.
    pub turbulence: f64,
    /// Plant mass scale drawn.
    pub mass_scale: f64,
    /// Plant inertia scale drawn.
    pub inertia_scale: f64,
    /// 1-based rotor index, 0 for none.
    pub failed_rotor: usize,
    /// Time of the failure, s (0 for none).
    pub failure_time: f64,
    /// RMS position error, m.
    pub rms_position_error_m: f64,
    /// Largest position error, m.
    pub max_position_error_m: f64,
    /// Control steps flown.
    pub steps: usize,
    /// Whether the run stopped early.
    pub diverged: bool,
    /// Steps whose QP gave no usable answer.
    pub qp_failures: usize,
    /// RMS position error of the estimate flown on, m (NaN without an estimator).
    pub estimation_rms_position_m: f64,
    /// Mean NEES of the fused vehicle states (of 12; NaN without an estimator).
    pub mean_nees: f64,
    /// Median QP solve time, µs.
    pub solve_us_p50: f64,
    /// 99th percentile QP solve time, µs.
    pub solve_us_p99: f64,
}

/// The `runs.csv` columns, in order.
pub const RUN_COLUMNS: [&str; 18] = [
    "index",
    "seed",
    "wind_speed",
    "wind_direction",
    "turbulence",
    "mass_scale",
    "inertia_scale",
    "failed_rotor",
    "failure_time",
    "rms_position_error_m",
    "max_position_error_m",
    "steps",
    "diverged",
    "qp_failures",
    "estimation_rms_position_m",
    "mean_nees",
    "solve_us_p50",
    "solve_us_p99",
];

impl RunRecord {
    /// The row in [`RUN_COLUMNS`] order. Floats print in Rust's shortest round-trip form, so
    /// a row read back is bit-identical.
    #[must_use]
    pub fn csv_row(&self) -> String {
        format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            self.index,
            self.seed,
            self.wind_speed,
            self.wind_direction,
            self.turbulence,
            self.mass_scale,
            self.inertia_scale,
            self.failed_rotor,
            self.failure_time,
            self.rms_position_error_m,
            self.max_position_error_m,
            self.steps,
            self.diverged,
            self.qp_failures,
            self.estimation_rms_position_m,
            self.mean_nees,
            self.solve_us_p50,
            self.solve_us_p99
        )
    }

    /// Parses a row written by [`RunRecord::csv_row`].
    ///
    /// # Errors
    /// A message naming the column that does not parse.
    pub fn parse_csv_row(line: &str) -> Result<Self, String> {
        let f: Vec<&str> = line.trim_end().split(',').collect();
        if f.len() != RUN_COLUMNS.len() {
            return Err(format!(
                "{} columns, expected {}",
                f.len(),
                RUN_COLUMNS.len()
            ));
        }
        let num = |i: usize| {
            f[i].parse::<f64>()
                .map_err(|_| format!("column {}: {:?} is not a number", RUN_COLUMNS[i], f[i]))
        };
        let int = |i: usize| {
            f[i].parse::<usize>()
                .map_err(|_| format!("column {}: {:?} is not a count", RUN_COLUMNS[i], f[i]))
        };
        Ok(Self {
            index: int(0)?,
            seed: f[1]
                .parse()
                .map_err(|_| format!("column seed: {:?}", f[1]))?,
            wind_speed: num(2)?,
            wind_direction: num(3)?,
            turbulence: num(4)?,
            mass_scale: num(5)?,
            inertia_scale: num(6)?,
            failed_rotor: int(7)?,
            failure_time: num(8)?,
            rms_position_error_m: num(9)?,
            max_position_error_m: num(10)?,
            steps: int(11)?,
            diverged: f[12]
                .parse()
                .map_err(|_| format!("column diverged: {:?}", f[12]))?,
            qp_failures: int(13)?,
            estimation_rms_position_m: num(14)?,
            mean_nees: num(15)?,
            solve_us_p50: num(16)?,
            solve_us_p99: num(17)?,
        })
    }
}

/// The generator of run `index`: depends on the sweep seed and the index only.
fn rng_for(seed: u64, index: usize) -> ChaCha8Rng {
    let mut r = ChaCha8Rng::seed_from_u64(seed);
    r.set_stream(index as u64);
    r
}

fn draw(r: &mut ChaCha8Rng, range: Option<[f64; 2]>, default: f64) -> f64 {
    match range {
        Some([a, b]) if b > a => r.random_range(a..b),
        Some([a, _]) => a,
        None => default,
    }
}

impl Sweep {
    /// The problem of run `index`, and its record with the outcome still empty; `Err`
    /// with the message when the scaled plant is not a valid vehicle.
    ///
    /// # Errors
    /// A message naming the scaling that makes the plant invalid.
    pub fn sample(&self, index: usize) -> Result<(Problem, RunRecord), String> {
        let (base, s) = (&self.problem, &self.settings);
        let mut r = rng_for(s.seed, index);
        let mut p = base.clone();
        let d0 = *base.scenario().disturbance();
        let w0 = d0.wind_e;
        let speed = draw(&mut r, s.wind_speed, w0.xy().norm());
        let dir = draw(&mut r, s.wind_direction, w0.y.atan2(w0.x).to_degrees());
        let (sd, cd) = dir.to_radians().sin_cos();
        let sc = p.scenario_mut();
        let d = sc.disturbance_mut();
        d.wind_e = nalgebra::Vector3::new(speed * cd, speed * sd, w0.z);
        d.turbulence = draw(&mut r, s.turbulence, d0.turbulence);
        d.seed = r.random::<u32>() as u64;
        let d = *d;
        let mass_scale = draw(&mut r, s.mass_scale, 1.0);
        let inertia_scale = draw(&mut r, s.inertia_scale, 1.0);
        let plant =
            scaled_vehicle(base.scenario().vehicle(), mass_scale, inertia_scale).map_err(|e| {
                format!("run {index}: mass scale {mass_scale}, inertia scale {inertia_scale}: {e}")
            })?;
        *sc = sc.clone().with_vehicle(plant);
        // The sensors' errors are drawn anew with the turbulence (the same seed, a
        // different stream inside the sensors).
        p = p.with_seed(d.seed);
        let sc = p.scenario_mut();
        let (mut failed_rotor, mut failure_time) = (0, 0.0);
        if r.random::<f64>() < s.rotor_failure_probability {
            failure_time = draw(&mut r, Some(s.rotor_failure_time), 0.0);
            failed_rotor = r.random_range(s.rotor_failure_index[0]..=s.rotor_failure_index[1]);
            let events = sc.events_mut();
            events.push(Event {
                at: failure_time,
                kind: EventKind::RotorFailure(failed_rotor - 1),
            });
            events.sort_by(|a, b| a.at.total_cmp(&b.at));
        }
        Ok((
            p,
            RunRecord::drawn(
                index,
                &d,
                [speed, dir, mass_scale, inertia_scale],
                failed_rotor,
                failure_time,
            ),
        ))
    }

    /// Flies run `index`. A run that cannot be set up (its plant or its controller)
    /// counts as diverged.
    #[must_use]
    pub fn fly(&self, index: usize) -> RunRecord {
        let (p, mut rec) = match self.sample(index) {
            Ok(drawn) => drawn,
            Err(_) => {
                let d = self.problem.scenario().disturbance();
                let mut rec = RunRecord::drawn(index, d, [f64::NAN; 4], 0, 0.0);
                rec.diverged = true;
                return rec;
            }
        };
        match p.run(&mut |_, _| {}) {
            Ok(out) => {
                let s = out.summary;
                rec.rms_position_error_m = s.rms_position_error_m;
                rec.max_position_error_m = s.max_position_error_m;
                rec.steps = s.steps;
                rec.diverged = s.diverged;
                rec.qp_failures = s.qp_failures;
                rec.solve_us_p50 = s.solve_us.p50;
                rec.solve_us_p99 = s.solve_us.p99;
                if let Some(e) = &s.estimation {
                    rec.estimation_rms_position_m = e.rms_position_error_m;
                    rec.mean_nees = e.mean_nees.unwrap_or(f64::NAN);
                }
            }
            Err(_) => rec.diverged = true,
        }
        rec
    }

    /// Flies `indices` on `jobs` threads; `done()` is called after each run. Rows come
    /// back sorted by index, whatever order the threads finished in.
    ///
    /// # Errors
    /// If the thread pool cannot be built.
    pub fn fly_all(
        &self,
        indices: &[usize],
        jobs: usize,
        done: &(dyn Fn() + Sync),
    ) -> Result<Vec<RunRecord>, String> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(jobs)
            .build()
            .map_err(|e| e.to_string())?;
        let mut rows: Vec<RunRecord> = pool.install(|| {
            indices
                .par_iter()
                .map(|&k| {
                    let r = self.fly(k);
                    done();
                    r
                })
                .collect()
        });
        rows.sort_by_key(|r| r.index);
        Ok(rows)
    }
}

impl RunRecord {
    /// A run's draw, the outcome still empty. `draw` is wind speed, wind direction, mass
    /// scale, inertia scale.
    fn drawn(
        index: usize,
        d: &crate::scenario::DisturbanceSettings,
        draw: [f64; 4],
        failed_rotor: usize,
        failure_time: f64,
    ) -> Self {
        let [speed, dir, mass_scale, inertia_scale] = draw;
        Self {
            index,
            seed: d.seed,
            wind_speed: speed,
            wind_direction: dir,
            turbulence: d.turbulence,
            mass_scale,
            inertia_scale,
            failed_rotor,
            failure_time,
            rms_position_error_m: f64::NAN,
            max_position_error_m: f64::NAN,
            steps: 0,
            diverged: false,
            qp_failures: 0,
            solve_us_p50: 0.0,
            solve_us_p99: 0.0,
            estimation_rms_position_m: f64::NAN,
            mean_nees: f64::NAN,
        }
    }
}

/// Rows of one sweep's shards joined, sorted by run index; `Err(index)` for a run that
/// appears twice.
///
/// # Errors
/// The index of the first run given twice.
pub fn join_rows(mut rows: Vec<RunRecord>) -> Result<Vec<RunRecord>, usize> {
    rows.sort_by_key(|r| r.index);
    match rows.windows(2).find(|w| w[0].index == w[1].index) {
        Some(w) => Err(w[0].index),
        None => Ok(rows),
    }
}

/// The indices of shard `i` of `n` (1-based: `1/4` … `4/4`) among `runs`.
#[must_use]
pub fn shard_indices(runs: usize, shard: (usize, usize)) -> Vec<usize> {
    let (i, n) = shard;
    (0..runs).filter(|k| k % n == i - 1).collect()
}

/// `sweep.json`: the aggregate over all runs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Aggregate {
    /// The problem's name.
    pub problem: String,
    /// Runs aggregated.
    pub runs: usize,
    /// Percentiles of the per-run RMS position error, over the runs that did not diverge.
    pub rms_position_error_m: Percentiles,
    /// Percentiles of the per-run largest position error, over the runs that did not diverge.
    pub max_position_error_m: Percentiles,
    /// Fraction of runs that diverged.
    pub divergence_rate: f64,
    /// Fraction of runs with at least one QP failure.
    pub qp_failure_rate: f64,
    /// QP failures over all runs.
    pub qp_failures_total: usize,
    /// Runs that lost a rotor.
    pub runs_with_rotor_failure: usize,
    /// Fraction of those that diverged.
    pub divergence_rate_with_rotor_failure: Option<f64>,
    /// Percentiles over the runs of each run's median and p99 solve time, µs (measured
    /// times: they differ between machines and repetitions, unlike everything else here).
    pub solve_us_p50: Percentiles,
    /// As `solve_us_p50`, of each run's p99.
    pub solve_us_p99: Percentiles,
    /// Simulated time over all runs, s.
    pub simulated_s: f64,
}

/// Aggregates rows (in any order; duplicates are the caller's to refuse).
#[must_use]
pub fn aggregate(problem: &str, rows: &[RunRecord], control_period: f64) -> Aggregate {
    let mut rows = rows.to_vec();
    rows.sort_by_key(|r| r.index);
    let n = rows.len().max(1) as f64;
    let ok: Vec<&RunRecord> = rows.iter().filter(|r| !r.diverged).collect();
    let pick = |f: &dyn Fn(&RunRecord) -> f64, from: &[&RunRecord]| {
        Percentiles::of(&from.iter().map(|r| f(r)).collect::<Vec<_>>())
    };
    let all: Vec<&RunRecord> = rows.iter().collect();
    let failed: Vec<&RunRecord> = rows.iter().filter(|r| r.failed_rotor > 0).collect();
    Aggregate {
        problem: problem.to_string(),
        runs: rows.len(),
        rms_position_error_m: pick(&|r| r.rms_position_error_m, &ok),
        max_position_error_m: pick(&|r| r.max_position_error_m, &ok),
        divergence_rate: rows.iter().filter(|r| r.diverged).count() as f64 / n,
        qp_failure_rate: rows.iter().filter(|r| r.qp_failures > 0).count() as f64 / n,
        qp_failures_total: rows.iter().map(|r| r.qp_failures).sum(),
        runs_with_rotor_failure: failed.len(),
        divergence_rate_with_rotor_failure: (!failed.is_empty())
            .then(|| failed.iter().filter(|r| r.diverged).count() as f64 / failed.len() as f64),
        solve_us_p50: pick(&|r| r.solve_us_p50, &all),
        solve_us_p99: pick(&|r| r.solve_us_p99, &all),
        simulated_s: rows.iter().map(|r| r.steps as f64 * control_period).sum(),
    }
}
