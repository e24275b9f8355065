//! `hexa-mpc`: parses, calls the library crates, prints. See docs/cli.md.
// The doc comments of the argument structs are clap's `--help` text, written for a
// terminal (`out/<name>/`, `[sweep]`), not rustdoc markup.
#![allow(rustdoc::invalid_html_tags, rustdoc::broken_intra_doc_links)]

mod commands;
mod output;
mod plots;
mod report;
mod sweep;
mod vectors;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "hexa-mpc",
    version,
    about = "Optimal control and trajectory tracking of a hexacopter"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Fly the closed loop on the full nonlinear plant; write summary.json, log.csv, plots.
    Track(commands::TrackArgs),
    /// Print f(x, T, d) and the analytic Jacobians A = ∂f/∂x, B = ∂f/∂T.
    Linearize(commands::LinearizeArgs),
    /// LQR about hover at the origin, zero yaw: T = T_hover − K (x − x_hover).
    Lqr(commands::LqrArgs),
    /// Time the controller step along the closed loop (solve and whole step, µs).
    Bench(commands::BenchArgs),
    /// Validate a problem file: print what is wrong, or `ok`.
    Check(commands::CheckArgs),
    /// Print the flatness reference (states and thrusts) at the control rate, as CSV.
    Reference(commands::ReferenceArgs),
    /// Monte Carlo over seeds and the file's [sweep] ranges, in parallel; shard and merge.
    Sweep(sweep::SweepArgs),
    /// Print the JSON Schema of problem files (or, with --markdown, the key reference).
    Schema(commands::SchemaArgs),
}

/// Rust ignores SIGPIPE, so printing into a closed pipe (`hexa-mpc linearize … | head`)
/// would panic; end quietly instead, as Unix tools do.
fn default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of one signal before any thread starts.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> ExitCode {
    default_sigpipe();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            if e.use_stderr() {
                // One line: clap's first line names the argument; usage follows on --help.
                // Keep one line; where clap's first line ends in ':' (as in "required
                // arguments were not provided:") the names follow on the next.
                let text = e.to_string();
                let mut lines = text.lines().map(str::trim).filter(|l| !l.is_empty());
                let mut first = lines.next().unwrap_or("bad arguments").to_string();
                if first.ends_with(':') {
                    if let Some(next) = lines.next() {
                        first = format!("{first} {next}");
                    }
                }
                eprintln!("{first} (see hexa-mpc --help)");
                return ExitCode::from(2);
            }
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
    };
    let result = match cli.command {
        Command::Track(a) => commands::track(&a),
        Command::Linearize(a) => commands::linearize(&a),
        Command::Lqr(a) => commands::lqr(&a),
        Command::Bench(a) => commands::bench(&a),
        Command::Check(a) => commands::check(&a),
        Command::Reference(a) => commands::reference(&a),
        Command::Sweep(a) => sweep::sweep(&a),
        Command::Schema(a) => commands::schema(&a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.downcast_ref::<output::Diverged>().is_some() => {
            eprintln!("diverged: {e}");
            ExitCode::from(output::DIVERGED_EXIT)
        }
        Err(e) => {
            let msg = format!("{e:#}");
            eprintln!(
                "error: {}",
                msg.split_whitespace().collect::<Vec<_>>().join(" ")
            );
            ExitCode::FAILURE
        }
    }
}
