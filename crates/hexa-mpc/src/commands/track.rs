//! The `track` command: fly a problem file, print the summary, write the outputs.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use hexa_control::{ControllerKind, SolverKind};
use hexa_sim::{Flight, Problem, RunOutput, Summary};

use super::{flag_error, load_any, progress_bar, with_horizon};
use crate::output::{self, Staged};
use crate::plots;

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

fn log_csv<const N: usize>(out: &RunOutput<N>) -> String {
    let mut header = hexa_sim::log_header(N);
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
        let worst = |r: Option<f64>| {
            r.map(|r| format!(" (worst KKT residual {r:.1e})"))
                .unwrap_or_default()
        };
        println!(
            "  inexact answers flown: {}{}",
            s.qp_inexact,
            worst(s.qp_worst_kkt_residual)
        );
        if let Some(budget) = s.iteration_budget {
            println!(
                "  deadline: {budget} iterations per solve; {} steps stopped there and flew their best iterate{}",
                s.deadline_exits,
                worst(s.deadline_worst_kkt_residual)
            );
        }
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
    hexa_sim::with_problem!(load_any(&a.problem)?, p => fly(a, p))
}

/// `track` on a problem of `N` rotors.
fn fly<const N: usize>(a: &TrackArgs, mut p: Problem<N>) -> Result<()>
where
    Problem<N>: Flight<N>,
{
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
