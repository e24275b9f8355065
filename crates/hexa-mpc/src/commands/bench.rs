//! The `bench` command: the solve time per control step, and the QPs exported.

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use clap::Args;
use hexa_control::{ControlOutput, ControllerKind, Inspected, Mpc, SolverKind};
use hexa_sim::{Flight, Problem};
use serde_json::json;

use super::{flag_error, load_any, with_horizon};
use crate::output::{self, Staged};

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

const BUILTIN_FIGURE8: &str = include_str!("../../../../problems/figure8.toml");

fn triplets_json(t: &hexa_control::Triplets, v: &[f64]) -> serde_json::Value {
    json!({ "nrows": t.nrows, "ncols": t.ncols, "rows": t.rows, "cols": t.cols, "vals": v })
}

fn bound_json(v: &[f64]) -> Vec<Option<f64>> {
    v.iter().map(|x| x.is_finite().then_some(*x)).collect()
}

/// Writes the QP an MPC step solved, in the `hexa-mpc-qp/1` format.
fn export_qp<const N: usize>(
    dir: &Path,
    k: usize,
    t: f64,
    mpc: &Mpc<N>,
    out: &ControlOutput<N>,
) -> Result<()> {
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
    let any = match &a.problem {
        Some(path) => load_any(path)?,
        None => hexa_sim::parse("<built-in figure8>", BUILTIN_FIGURE8, "figure8")
            .map(hexa_sim::AnyProblem::Six)
            .map_err(anyhow::Error::from)?,
    };
    hexa_sim::with_problem!(any, p => bench_problem(a, p))
}

/// `bench` on a problem of `N` rotors.
fn bench_problem<const N: usize>(a: &BenchArgs, mut p: Problem<N>) -> Result<()>
where
    Problem<N>: Flight<N>,
{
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
        "solve_paths": s.solve_paths, "worst_step": s.worst_step,
        "relinearised_steps": s.relinearised_steps,
        "stages_linearised_per_step": s.stages_linearised as f64 / s.steps.max(1) as f64,
        "qp_iterations": s.qp_iterations,
        "qp_failures": s.qp_failures, "qp_inexact": s.qp_inexact, "qp_worst_kkt_residual": s.qp_worst_kkt_residual,
        "iteration_budget": s.iteration_budget, "deadline_exits": s.deadline_exits,
        "deadline_worst_kkt_residual": s.deadline_worst_kkt_residual,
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
            "  terminal cost updated on {} of {} steps; stage 0 linearised again at the measurement on {}; {:.2} of {} stages linearised per step",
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
        for (name, p) in &s.solve_paths.paths {
            println!(
                "  {name:>14}: {:>5.1} % of steps, whole step p50 {:>8.1} µs  p99 {:>8.1}  max {:>8.1}; per iteration p50 {:>6.1} µs  p99 {:>6.1}",
                100.0 * p.fraction, p.step_us.p50, p.step_us.p99, p.step_us.max,
                p.us_per_iteration.p50, p.us_per_iteration.p99
            );
        }
        if let Some(w) = &s.worst_step {
            println!(
                "  worst step at t = {:.3} s: {:.1} µs, path {}, {} iterations",
                w.t,
                w.step_us,
                w.path.unwrap_or("-"),
                w.iterations.map_or("-".into(), |i| i.to_string()),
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
        if let Some(budget) = s.iteration_budget {
            println!(
                "  deadline: {} iterations per solve; {} steps stopped there and flew their best iterate (worst KKT residual {})",
                budget,
                s.deadline_exits,
                s.deadline_worst_kkt_residual.map_or("-".into(), |r| format!("{r:.2e}"))
            );
        }
        println!("  qp failures {}, diverged {}", s.qp_failures, s.diverged);
    }
    Ok(())
}
