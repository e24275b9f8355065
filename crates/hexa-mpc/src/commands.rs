//! The subcommands. Each parses its arguments, calls the library and prints.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use hexa_control::{
    ConfigError, ControlOutput, ControllerKind, Inspected, Mpc, Reference, SolverKind, Weights,
};
use hexa_model::{Disturbance, Model, State, Thrusts, Vehicle, NU, NX, STATE_NAMES, THRUST_NAMES};
use hexa_sim::{Problem, RunOutput, Summary};
use nalgebra::Vector3;
use serde_json::json;

use crate::output::{self, Staged};
use crate::plots;
use crate::vectors::{self, Numbers};

/// Exit status: 0 when the flight ends as planned; 3 when it diverged (its outputs are
/// written all the same); 1 on bad input or an error.
#[derive(Args)]
pub struct TrackArgs {
    /// Problem file (TOML).
    problem: PathBuf,
    /// Output directory [default: out/<name>/].
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long, value_enum)]
    controller: Option<ControllerKind>,
    #[arg(long, value_enum)]
    solver: Option<SolverKind>,
    /// MPC horizon (stages).
    #[arg(long)]
    horizon: Option<usize>,
    /// Seed of the turbulence.
    #[arg(long)]
    seed: Option<u64>,
    /// Fly only this long, s (shorter than the problem's duration).
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// Print nothing but errors.
    #[arg(long)]
    quiet: bool,
    /// Write over an output directory that holds another problem file's results.
    #[arg(long)]
    force: bool,
}

#[derive(Args)]
pub struct LinearizeArgs {
    /// State x y z u v w phi theta psi p q r (12 numbers).
    #[arg(long, value_parser = vectors::numbers, allow_hyphen_values = true)]
    state: Numbers,
    /// Rotor thrusts T1..T6, N.
    #[arg(long, value_parser = vectors::numbers, allow_hyphen_values = true)]
    thrust: Numbers,
    /// Wind in E, m/s.
    #[arg(long, value_parser = vectors::numbers, allow_hyphen_values = true)]
    wind: Option<Numbers>,
    /// Body force, N.
    #[arg(long, value_parser = vectors::numbers, allow_hyphen_values = true)]
    force: Option<Numbers>,
    /// Body moment, N m.
    #[arg(long, value_parser = vectors::numbers, allow_hyphen_values = true)]
    moment: Option<Numbers>,
    /// Vehicle parameters: a TOML file with a [vehicle] table (a problem file works) or
    /// the vehicle keys at its top level.
    #[arg(long)]
    vehicle: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct LqrArgs {
    /// Diagonal of Q (12 numbers, or one to broadcast).
    #[arg(long, value_parser = vectors::numbers, allow_hyphen_values = true)]
    q: Numbers,
    /// Diagonal of R (6 numbers, or one to broadcast).
    #[arg(long, value_parser = vectors::numbers, allow_hyphen_values = true)]
    r: Numbers,
    /// Sampling period for the discrete LQR of the zero-order hold, s; continuous without.
    #[arg(long, allow_negative_numbers = true)]
    dt: Option<f64>,
    #[arg(long)]
    vehicle: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
#[command(
    after_help = "QP backends: clarabel (interior point, default), osqp (ADMM; in builds with --features osqp), riccati (exact active-set step, then interior point, by Riccati recursions over the stages)"
)]
pub struct BenchArgs {
    /// Problem file [default: the built-in figure-8].
    problem: Option<PathBuf>,
    /// Control steps to time.
    #[arg(long, default_value_t = 500)]
    steps: usize,
    /// QP backend: clarabel, osqp, riccati.
    #[arg(long, value_enum)]
    solver: Option<SolverKind>,
    /// MPC horizon (overrides the problem's).
    #[arg(long)]
    horizon: Option<usize>,
    /// Also write each step's QP (solver-neutral JSON, docs/cli.md) into DIR.
    #[arg(long)]
    export_qp: Option<PathBuf>,
    /// Check every answer against KKT residuals from the QP data (what it costs shows in
    /// the whole step).
    #[arg(long)]
    verify: bool,
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
pub struct ReferenceArgs {
    /// Problem file (TOML).
    problem: PathBuf,
    /// Samples per second [default: the controller's rate].
    #[arg(long, allow_negative_numbers = true)]
    rate: Option<f64>,
    /// Seconds past the problem's duration to cover [default: one MPC horizon].
    #[arg(long, allow_negative_numbers = true)]
    beyond: Option<f64>,
}

#[derive(Args)]
pub struct SchemaArgs {
    /// Print the key reference (docs/problem-files.md) instead of the JSON Schema.
    #[arg(long)]
    markdown: bool,
}

/// `hexa-mpc schema`: the problem-file format, as a JSON Schema or as the key reference.
pub fn schema(a: &SchemaArgs) -> Result<()> {
    if a.markdown {
        print!("{}", hexa_sim::schema::key_reference());
    } else {
        println!(
            "{}",
            serde_json::to_string_pretty(&hexa_sim::schema::file_schema())?
        );
    }
    Ok(())
}

#[derive(Args)]
pub struct CheckArgs {
    /// Problem file (TOML).
    problem: PathBuf,
}

/// A problem file, its `[sweep]` table checked too: every command refuses a file with a
/// bad table, whether or not it sweeps.
pub(crate) fn load(path: &Path) -> Result<Problem> {
    hexa_sim::sweep::load(path)
        .map(|sw| sw.problem)
        .map_err(anyhow::Error::from)
}

/// A flag's value refused by the library's check: `--flag value: reason`.
fn flag_error(flag: &str, value: impl std::fmt::Display, e: &ConfigError) -> anyhow::Error {
    anyhow::anyhow!("{flag} {value}: {}", e.reason)
}

fn with_horizon(p: Problem, h: Option<usize>) -> Result<Problem> {
    match h {
        Some(h) => p
            .with_horizon(h)
            .map_err(|e| flag_error("--horizon", h, &e)),
        None => Ok(p),
    }
}

fn vehicle(path: Option<&Path>) -> Result<Vehicle> {
    match path {
        None => Ok(Vehicle::default()),
        Some(p) => hexa_sim::load_vehicle(p).map_err(anyhow::Error::from),
    }
}

pub(crate) fn progress_bar(total: usize, unit: &str, quiet: bool) -> indicatif::ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(&format!(
            "{{spinner}} flying [{{bar:30}}] {{pos}}/{{len}} {unit}, {{eta}} left"
        ))
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar
}

fn log_csv(out: &RunOutput) -> String {
    let mut header = hexa_sim::log_header();
    if out.rows.first().is_some_and(|r| r.estimate.is_some()) {
        header.extend(hexa_sim::estimate_header());
    }
    header.extend(hexa_sim::run::FLAG_HEADER);
    let mut s = header.join(",");
    s.push('\n');
    for r in &out.rows {
        let mut vals: Vec<String> = r.values().iter().map(|v| format!("{v}")).collect();
        vals.extend(r.flags());
        s.push_str(&vals.join(","));
        s.push('\n');
    }
    s
}

fn print_summary(s: &Summary, files: &[PathBuf]) {
    let ctl = match (&s.solver, s.horizon) {
        (Some(sv), Some(n)) => format!("{} ({sv}, N = {n})", s.controller),
        _ => s.controller.clone(),
    };
    println!(
        "{}: {ctl}, {} control steps over {:.2} s (wall {:.2} s)",
        s.problem, s.steps, s.duration_s, s.wall_s
    );
    let lap = s
        .rms_position_error_last_lap_m
        .map(|e| format!(", last lap rms {e:.4} m"))
        .unwrap_or_default();
    let settled = s
        .rms_position_error_second_half_m
        .map(|e| format!(" (second half {e:.4} m)"))
        .unwrap_or_default();
    println!(
        "  position error: rms {:.4} m{settled}, max {:.4} m, final {:.4} m{lap}",
        s.rms_position_error_m, s.max_position_error_m, s.final_position_error_m
    );
    println!(
        "  yaw error rms {:.4} rad, min altitude {:.3} m",
        s.rms_yaw_error_rad, s.min_altitude_m
    );
    if s.solver.is_some() {
        println!(
            "  QP solve: p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; whole step p50 {:.0} µs; qp failures {} (fallbacks: {} shifted plan, {} lqr)",
            s.solve_us.p50, s.solve_us.p99, s.solve_us.max, s.step_us.p50, s.qp_failures, s.fallbacks.shifted_plan, s.fallbacks.lqr
        );
        let worst = s
            .qp_worst_kkt_residual
            .map(|r| format!(" (worst KKT residual {r:.1e})"))
            .unwrap_or_default();
        println!("  inexact answers flown: {}{worst}", s.qp_inexact);
        println!(
            "  real-time split: prepare p50 {:.0} µs (before the measurement), feedback p50 {:.1} µs, p99 {:.1} µs (measurement to command)",
            s.prepare_us.p50, s.feedback_us.p50, s.feedback_us.p99
        );
    }
    println!(
        "  commands clipped to the rotors' limits on {:.1} % of steps; a rotor at a limit on {:.1} %",
        100.0 * s.saturated_fraction,
        100.0 * s.at_limit_fraction
    );
    if !s.events.is_empty() {
        let events: Vec<String> = s
            .events
            .iter()
            .map(|e| format!("{} at {} s", e.what, e.at))
            .collect();
        println!("  events: {}", events.join("; "));
    }
    if let Some(slack) = s.max_slack {
        println!(
            "  soft bounds: slack active on {} of {} steps, largest planned violation {slack:.4}; largest tilt flown {:.4} rad",
            s.slack_active_steps, s.steps, s.max_tilt_rad
        );
    }
    if let Some(e) = &s.estimation {
        print_estimation(e);
    }
    match &s.diverged_reason {
        Some(why) => println!("  DIVERGED: {why}"),
        None => println!("  diverged: no"),
    }
    if let Some(first) = files.first() {
        let dir = first
            .parent()
            .map(|d| d.display().to_string())
            .unwrap_or_default();
        let names: Vec<String> = files
            .iter()
            .filter_map(|f| f.file_name())
            .map(|n| n.to_string_lossy().into_owned())
            .collect();
        println!("  wrote {dir}/: {}", names.join(", "));
    }
}

fn print_estimation(e: &hexa_sim::EstimationSummary) {
    let (Some(force), Some(moment), Some(nees)) =
        (e.rms_force_error_n, e.rms_moment_error_nm, e.mean_nees)
    else {
        // The disturbance observer: the true state, and no fused estimate to judge.
        println!(
            "  estimation: disturbance observer on the true state; estimator p50 {:.1} µs per control step",
            e.estimate_us.p50
        );
        return;
    };
    println!(
        "  estimation (EKF, fused {:.0} ms behind): error rms position {:.4} m, velocity {:.4} m/s, attitude {:.4} rad; against the disturbance its model lacks, force {:.3} N, moment {:.4} N m",
        e.horizon_s * 1e3,
        e.rms_position_error_m,
        e.rms_velocity_error_m_s,
        e.rms_attitude_error_rad,
        force,
        moment
    );
    let sensors: Vec<String> = e
        .sensors
        .iter()
        .map(|x| {
            let nis = x.mean_nis.map_or("-".into(), |n| format!("{n:.2}"));
            let forced = if x.forced > 0 {
                format!(", {} forced", x.forced)
            } else {
                String::new()
            };
            format!(
                "{} {nis}/{} ({} refused, {} late{forced})",
                x.sensor, x.nis_dof, x.rejected, x.late
            )
        })
        .collect();
    println!(
        "  consistency: mean NEES {:.1} of {}; mean NIS {}",
        nees,
        e.nees_dof,
        sensors.join(", ")
    );
    println!(
        "  estimator: p50 {:.1} µs per control step ({:.1} per filter period), step with it p50 {:.0} µs",
        e.estimate_us.p50, e.estimate_us_per_period_p50, e.step_with_estimate_us.p50
    );
}

/// What `track` writes that a run of another problem file must not replace unasked.
const TRACK_OUTPUTS: [&str; 2] = ["summary.json", "log.csv"];

pub fn track(a: &TrackArgs) -> Result<()> {
    let mut p = load(&a.problem)?;
    if let Some(c) = a.controller {
        p = p
            .with_controller_kind(c)
            .map_err(|e| anyhow::anyhow!("--controller {}: {}", c.name(), e.reason))?;
    }
    if let Some(s) = a.solver {
        p = p.with_solver(s);
    }
    p = with_horizon(p, a.horizon)?;
    if let Some(seed) = a.seed {
        p = p.with_seed(seed);
    }
    if let Some(d) = a.duration {
        let full = p.scenario().duration();
        if !(d.is_finite() && d > 0.0 && d <= full) {
            bail!("--duration {d}: must be positive and at most the problem's {full} s");
        }
        p = p
            .with_duration(d)
            .map_err(|e| flag_error("--duration", d, &e))?;
    }
    let dir = a
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("out").join(p.name()));
    let marker = output::claim_dir(&dir, &a.problem, a.force, &TRACK_OUTPUTS)?;
    let total = p.scenario().control_steps();
    let bar = progress_bar(total, "control steps", a.quiet);
    let out = p
        .run(&mut |done, _| bar.set_position(done as u64))
        .with_context(|| format!("{}", a.problem.display()))?;
    bar.finish_and_clear();
    let summary = serde_json::to_string_pretty(&out.summary)?;
    let mut staged = vec![
        Staged::write(&dir, "summary.json", (summary + "\n").as_bytes())?,
        Staged::write(&dir, "log.csv", log_csv(&out).as_bytes())?,
        marker,
    ];
    let vp = &p.scenario().vehicle().params;
    let page = crate::report::html(&out.rows, &out.summary, vp.t_min, vp.t_max);
    staged.push(Staged::write(&dir, "report.html", page.as_bytes())?);
    let with_solver = out.summary.solver.is_some();
    staged.extend(plots::write_all(
        &dir,
        &out.rows,
        vp.t_min,
        vp.t_max,
        with_solver,
    )?);
    let mut files = output::commit_all(staged)?;
    files.retain(|f| !f.ends_with(output::SOURCE));
    if !a.quiet {
        print_summary(&out.summary, &files);
        let (delay, compensated) = p.delay();
        if delay > 0.0 {
            let how = if compensated {
                "compensated"
            } else {
                "not compensated"
            };
            println!(
                "  delay: commands act {:.0} ms after they are computed ({how})",
                delay * 1e3
            );
        }
    }
    if out.summary.diverged {
        return Err(output::Diverged(format!(
            "{}: {} (outputs written to {}/; exit status {})",
            p.name(),
            out.summary
                .diverged_reason
                .as_ref()
                .map_or_else(|| "the run stopped early".into(), ToString::to_string),
            dir.display(),
            output::DIVERGED_EXIT
        ))
        .into());
    }
    Ok(())
}

fn rows<const R: usize, const C: usize>(m: &nalgebra::SMatrix<f64, R, C>) -> Vec<Vec<f64>> {
    (0..R)
        .map(|i| (0..C).map(|j| m[(i, j)]).collect())
        .collect()
}

fn print_matrix(
    title: &str,
    row_names: &[&str],
    col_names: &[&str],
    get: impl Fn(usize, usize) -> f64,
) {
    println!("{title}");
    print!("{:>8}", "");
    for c in col_names {
        print!(" {c:>11}");
    }
    println!();
    for (i, r) in row_names.iter().enumerate() {
        print!("{r:>8}");
        for j in 0..col_names.len() {
            print!(" {:>11.4e}", get(i, j));
        }
        println!();
    }
}

pub fn linearize(a: &LinearizeArgs) -> Result<()> {
    let x = State::from(vectors::sized::<NX>("--state", &a.state.0, false)?);
    let t = Thrusts::from(vectors::sized::<NU>("--thrust", &a.thrust.0, false)?);
    let v3 = |name: &str, v: &Option<Numbers>| -> Result<Vector3<f64>> {
        Ok(match v {
            Some(v) => Vector3::from(vectors::sized::<3>(name, &v.0, false)?),
            None => Vector3::zeros(),
        })
    };
    let d = Disturbance {
        wind_e: v3("--wind", &a.wind)?,
        force_b: v3("--force", &a.force)?,
        moment_b: v3("--moment", &a.moment)?,
    };
    let model = Model::new(vehicle(a.vehicle.as_deref())?);
    let j = model.jacobians(&x, &t, &d).context("--state/--thrust")?;
    if a.json {
        let sf = model
            .specific_force(&x, &t, &d)
            .context("--state/--thrust")?;
        let v = json!({
            "f": j.f.as_slice(), "A": rows(&j.A), "B": rows(&j.B),
            "E": rows(&model.disturbance_matrix()),
            "specific_force": sf.as_slice(),
            "specific_force_dv": rows(&model.specific_force_velocity_jacobian(&x)),
        });
        println!("{v}");
    } else {
        let names: Vec<String> = STATE_NAMES.iter().map(|n| format!("d{n}/dt")).collect();
        let row_names: Vec<&str> = names.iter().map(String::as_str).collect();
        print_matrix("f(x, T, d)", &row_names, &["value"], |i, _| j.f[i]);
        println!();
        print_matrix("A = df/dx", &row_names, &STATE_NAMES, |i, c| j.A[(i, c)]);
        println!();
        print_matrix("B = df/dT", &row_names, &THRUST_NAMES, |i, c| j.B[(i, c)]);
    }
    Ok(())
}

pub fn lqr(a: &LqrArgs) -> Result<()> {
    let q = vectors::sized::<NX>("--q", &a.q.0, true)?;
    let r = vectors::sized::<NU>("--r", &a.r.0, true)?;
    if let Some(dt) = a.dt {
        if !(dt.is_finite() && dt > 0.0) {
            bail!("--dt {dt}: must be a positive number of seconds");
        }
    }
    let w = Weights::new(State::from(q), Thrusts::from(r)).map_err(|e| {
        let flag = if e.field == "weights.thrust" {
            "--r"
        } else {
            "--q"
        };
        anyhow::anyhow!("{flag}: {}", e.reason)
    })?;
    let model = Model::new(vehicle(a.vehicle.as_deref())?);
    let design = hexa_control::hover_lqr(&model, &w, 0.0, a.dt).context("LQR")?;
    if a.json {
        println!("{}", json!({ "K": rows(&design.K), "P": rows(&design.P) }));
    } else {
        let kind = match a.dt {
            Some(dt) => format!("discrete LQR of the ZOH at dt = {dt} s"),
            None => "continuous LQR".into(),
        };
        println!("{kind}, hover at the origin, zero yaw; T = T_hover - K (x - x_hover)");
        print_matrix("K", &THRUST_NAMES, &STATE_NAMES, |i, c| design.K[(i, c)]);
        println!();
        print_matrix("P", &STATE_NAMES, &STATE_NAMES, |i, c| design.P[(i, c)]);
    }
    Ok(())
}

const BUILTIN_FIGURE8: &str = include_str!("../../../problems/figure8.toml");

fn triplets_json(t: &hexa_control::Triplets, v: &[f64]) -> serde_json::Value {
    json!({ "nrows": t.nrows, "ncols": t.ncols, "rows": t.rows, "cols": t.cols, "vals": v })
}

fn bound_json(v: &[f64]) -> Vec<Option<f64>> {
    v.iter().map(|x| x.is_finite().then_some(*x)).collect()
}

/// Writes the QP an MPC step solved, in the `hexa-mpc-qp/1` format.
fn export_qp(dir: &Path, k: usize, t: f64, mpc: &Mpc, out: &ControlOutput) -> Result<()> {
    let qp = mpc.qp().flatten();
    let (_, plan_u) = mpc.plan();
    let v = json!({
        "format": "hexa-mpc-qp/1",
        "step": k, "t": t, "n": qp.n,
        "P": triplets_json(&qp.p, &qp.p_val), "q": qp.q,
        "A": triplets_json(&qp.a, &qp.a_val), "b": qp.b,
        "C": triplets_json(&qp.c, &qp.c_val), "lo": bound_json(&qp.lo), "hi": bound_json(&qp.hi),
        "status": out.stats.qp_status.map(|s| format!("{s:?}")),
        "first_move": plan_u.first().map(|u| u.as_slice().to_vec()),
        "reference_thrusts": out.reference.thrusts.as_slice(),
        "solve_us": out.stats.solve_us,
    });
    Staged::write(dir, &format!("qp_{k:05}.json"), v.to_string().as_bytes())?.commit()?;
    Ok(())
}

pub fn bench(a: &BenchArgs) -> Result<()> {
    let mut p = match &a.problem {
        Some(path) => load(path)?,
        None => hexa_sim::parse("<built-in figure8>", BUILTIN_FIGURE8, "figure8")
            .map_err(anyhow::Error::from)?,
    };
    // Solver and horizon first: the run's length is checked against the horizon last.
    if let Some(s) = a.solver {
        p = p.with_solver(s);
    }
    if a.verify {
        let cfg = p.mpc_config().clone().with_verify(true);
        p = p
            .with_mpc_config(cfg)
            .map_err(|e| anyhow::anyhow!("--verify: {}", e.reason))?;
    }
    p = with_horizon(p, a.horizon)?;
    if a.steps == 0 || a.steps > 1_000_000 {
        bail!("--steps {}: must be between 1 and 1000000", a.steps);
    }
    // Time along the closed loop: as many steps as asked, repeating the problem's
    // duration if it is shorter (a bench measures, it does not judge the flight).
    let duration = a.steps as f64 / p.scenario().control_rate();
    p = p
        .with_controller_kind(ControllerKind::Mpc)
        .and_then(|p| p.with_duration(duration))
        .map_err(|e| flag_error("--steps", a.steps, &e))?;
    let out = match &a.export_qp {
        None => p.run(&mut |_, _| {})?,
        Some(dir) => {
            output::prepare_dir(dir)?;
            let (mut k, mut error) = (0, None);
            let mut ex = Inspected::new(p.build_mpc()?, |mpc, out| {
                if error.is_none() {
                    error = export_qp(dir, k, out.t, mpc, out).err();
                }
                k += 1;
            });
            let out = p.run_with(&mut ex, &mut |_, _| {})?;
            drop(ex);
            if let Some(e) = error {
                return Err(e.context(format!("--export-qp {}", dir.display())));
            }
            out
        }
    };
    let s = &out.summary;
    let v = json!({
        "problem": s.problem, "steps": s.steps, "solver": s.solver, "horizon": s.horizon,
        "solve_us": s.solve_us, "step_us": s.step_us, "prepare_us": s.prepare_us,
        "feedback_us": s.feedback_us, "phases_p50_us": s.phases_p50_us,
        "prepared_misses": s.prepared_misses,
        "prepared_miss_fraction": s.prepared_misses as f64 / s.steps.max(1) as f64,
        "feedback_us_missed": s.feedback_us_missed, "terminal_solves": s.terminal_solves,
        "relinearised_steps": s.relinearised_steps,
        "stages_linearised_per_step": s.stages_linearised as f64 / s.steps.max(1) as f64,
        "qp_iterations": s.qp_iterations,
        "qp_failures": s.qp_failures, "qp_inexact": s.qp_inexact, "qp_worst_kkt_residual": s.qp_worst_kkt_residual,
        "verify": a.verify, "rms_position_error_m": s.rms_position_error_m, "diverged": s.diverged,
        "delay_s": p.delay().0, "delay_compensation": p.delay().1,
        "estimate_us": s.estimation.as_ref().map(|e| e.estimate_us),
        "estimate_us_per_period_p50": s.estimation.as_ref().map(|e| e.estimate_us_per_period_p50),
        "step_with_estimate_us": s.estimation.as_ref().map(|e| e.step_with_estimate_us),
    });
    if a.json {
        println!("{v}");
    } else {
        println!(
            "{}: {} steps, solver {}, N = {}",
            s.problem,
            s.steps,
            s.solver.as_deref().unwrap_or("-"),
            s.horizon.unwrap_or(0)
        );
        for (name, pc) in [
            ("QP solve", &s.solve_us),
            ("prepare", &s.prepare_us),
            ("feedback", &s.feedback_us),
            ("whole step", &s.step_us),
        ] {
            println!(
                "  {name:>10}: p50 {:>8.1} µs  p90 {:>8.1}  p99 {:>8.1}  max {:>8.1}",
                pc.p50, pc.p90, pc.p99, pc.max
            );
        }
        let ph = &s.phases_p50_us;
        println!(
            "  phases p50 (µs): reference {:.1}, linearise {:.1}, terminal {:.1}, qp prepare {:.1} | qp feedback {:.1}, verify {:.1}",
            ph.reference, ph.linearise, ph.terminal, ph.qp_prepare, ph.qp_feedback, ph.verify
        );
        println!(
            "  inside the backend p50 (µs): update {:.1}, backward {:.1} | forward {:.1}, iterative solve {:.1}",
            ph.qp_update, ph.qp_backward, ph.qp_forward, ph.qp_solve
        );
        println!(
            "  terminal cost solved on {} of {} steps; stage 0 linearised again at the measurement on {}; {:.2} of {} stages linearised per step",
            s.terminal_solves,
            s.steps,
            s.relinearised_steps,
            s.stages_linearised as f64 / s.steps.max(1) as f64,
            s.horizon.unwrap_or(0)
        );
        if s.solver.as_deref() == Some("riccati") {
            println!(
                "  prepared guess missed on {} of {} steps (feedback p50 there {:.1} µs)",
                s.prepared_misses, s.steps, s.feedback_us_missed.p50
            );
        }
        if let Some(e) = &s.estimation {
            for (name, pc) in [
                ("estimator", &e.estimate_us),
                ("with it", &e.step_with_estimate_us),
            ] {
                println!(
                    "  {name:>10}: p50 {:>8.1} µs  p90 {:>8.1}  p99 {:>8.1}  max {:>8.1}",
                    pc.p50, pc.p90, pc.p99, pc.max
                );
            }
            println!(
                "  estimator per filter period (prediction, fusion): p50 {:.1} µs",
                e.estimate_us_per_period_p50
            );
        }
        println!("  qp failures {}, diverged {}", s.qp_failures, s.diverged);
    }
    Ok(())
}

/// Prints the reference the controller tracks (trajectory through the flatness map, with
/// the known wind) as CSV: t, the 12 reference states, the 6 reference thrusts.
pub fn reference(a: &ReferenceArgs) -> Result<()> {
    let p = load(&a.problem)?;
    let sc = p.scenario();
    let rate = a.rate.unwrap_or(sc.control_rate());
    if !(rate.is_finite() && rate > 0.0 && rate <= 1e4) {
        bail!("--rate {rate}: must be positive and at most 10000 per second");
    }
    let beyond = a
        .beyond
        .unwrap_or(p.mpc_config().horizon() as f64 * p.mpc_config().period());
    if !(beyond.is_finite() && (0.0..=3600.0).contains(&beyond)) {
        bail!("--beyond {beyond}: must be between 0 and 3600 s");
    }
    let span = sc.duration() + beyond;
    let samples = (span * rate).round() + 1.0;
    if samples > MAX_REFERENCE_SAMPLES {
        bail!(
            "--rate {rate} over {span} s is {samples:.3e} samples, more than the limit of {MAX_REFERENCE_SAMPLES:.0e}"
        );
    }
    let r = p.reference();
    // Streamed row by row: the output's size never sits in memory.
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let mut header = vec!["t"];
    header.extend(STATE_NAMES);
    header.extend(THRUST_NAMES);
    writeln!(out, "{}", header.join(","))?;
    for k in 0..samples as usize {
        let t = k as f64 / rate;
        let pt = r.at(t);
        let values = std::iter::once(t)
            .chain(pt.x.iter().copied())
            .chain(pt.thrusts.iter().copied());
        for (i, v) in values.enumerate() {
            if i > 0 {
                out.write_all(b",")?;
            }
            write!(out, "{v:e}")?;
        }
        out.write_all(b"\n")?;
    }
    out.flush()?;
    Ok(())
}

/// Most rows `reference` prints (about 400 MB of CSV).
const MAX_REFERENCE_SAMPLES: f64 = 1e6;

pub fn check(a: &CheckArgs) -> Result<()> {
    let p = load(&a.problem)?;
    p.build_controller()
        .with_context(|| format!("{}: controller", a.problem.display()))?;
    let lines = physics(&a.problem, p.scenario().vehicle())?;
    println!("ok");
    for l in lines {
        println!("{l}");
    }
    Ok(())
}

/// Below this thrust-to-weight the vehicle cannot hold altitude at 45° of tilt (√2):
/// `check` warns.
const THRUST_MARGIN: f64 = std::f64::consts::SQRT_2;

/// What `check` says of the plant's vehicle: its thrust-to-weight and hover point, a
/// warning below [`THRUST_MARGIN`], and which single rotor failures leave it able to hold
/// altitude (every moment balanced, or only roll and pitch: yaw given up). A vehicle that
/// cannot hover at all is an error naming `vehicle.t_max`.
fn physics(file: &Path, vehicle: &Vehicle) -> Result<Vec<String>> {
    let model = Model::new(vehicle.clone());
    let p = &vehicle.params;
    let weight = p.m * p.g;
    let authority = |failed| {
        hexa_control::hover_authority(&model, failed)
            .with_context(|| format!("{}: hover authority", file.display()))
    };
    let healthy = authority([false; NU])?;
    let Some(ratio) = healthy.balanced.filter(|r| *r >= 1.0) else {
        bail!(
            "{}: vehicle.t_max: the rotors give at most {:.1} N with the moments balanced (t_max = {} N each), less than the weight {:.1} N (m = {} kg): the vehicle cannot hover",
            file.display(),
            healthy.balanced.unwrap_or(0.0) * weight,
            p.t_max,
            weight,
            p.m
        );
    };
    let mut lines = vec![format!(
        "vehicle: thrust-to-weight {ratio:.2} ({:.1} N of rotor thrust against {weight:.1} N), hovering at {:.2} N per rotor ({:.0} % of t_max)",
        ratio * weight,
        vehicle.hover_thrust(),
        100.0 * vehicle.hover_thrust() / p.t_max
    )];
    if ratio < THRUST_MARGIN {
        lines.push(format!(
            "warning: thrust-to-weight {ratio:.2} is below {THRUST_MARGIN:.2}: the vehicle cannot hold altitude at 45° of tilt, and has little thrust left for control"
        ));
    }
    // Rotors whose failure reads the same are listed together.
    let mut verdicts: Vec<(String, Vec<usize>)> = Vec::new();
    for i in 0..NU {
        let mut failed = [false; NU];
        failed[i] = true;
        let a = authority(failed)?;
        let verdict = match (a.holds(), a.holds_spinning()) {
            (true, _) => format!(
                "holds altitude, every moment balanced (at most {:.2} x weight)",
                a.balanced.unwrap_or(0.0)
            ),
            (false, true) => format!(
                "holds altitude only with yaw given up (at most {:.2} x weight with roll and pitch balanced)",
                a.yaw_free.unwrap_or(0.0)
            ),
            (false, false) => format!(
                "cannot hold altitude (at most {:.2} x weight with roll and pitch balanced)",
                a.yaw_free.unwrap_or(0.0)
            ),
        };
        match verdicts.iter_mut().find(|v| v.0 == verdict) {
            Some(v) => v.1.push(i + 1),
            None => verdicts.push((verdict, vec![i + 1])),
        }
    }
    for (verdict, rotors) in verdicts {
        let names: Vec<String> = rotors.iter().map(ToString::to_string).collect();
        let who = if rotors.len() == 1 { "rotor" } else { "rotors" };
        lines.push(format!("failure of {who} {}: {verdict}", names.join(", ")));
    }
    Ok(lines)
}
