//! The subcommands. Each parses its arguments, calls the library and prints.

use std::io::IsTerminal;
use std::path::Path;

use anyhow::Result;
use hexa_control::ConfigError;
use hexa_model::{AnyVehicle, Vehicle};
use hexa_sim::{AnyProblem, Problem};

mod bench;
mod check;
mod model;
mod reference;
mod schema;
mod track;

pub use bench::{bench, BenchArgs};
pub use check::{check, CheckArgs};
pub use model::{linearize, lqr, LinearizeArgs, LqrArgs};
pub use reference::{reference, ReferenceArgs};
pub use schema::{schema, SchemaArgs};
pub use track::{track, TrackArgs};

/// A problem file, its `[sweep]` table checked too: every command refuses a file with a
/// bad table, whether or not it sweeps.
pub(crate) fn load(path: &Path) -> Result<Problem> {
    hexa_sim::sweep::load(path)
        .map(|sw| sw.problem)
        .map_err(anyhow::Error::from)
}

/// A flag's value refused by the library's check: `--flag value: reason`.
pub(super) fn flag_error(
    flag: &str,
    value: impl std::fmt::Display,
    e: &ConfigError,
) -> anyhow::Error {
    anyhow::anyhow!("{flag} {value}: {}", e.reason)
}

/// A problem file of any rotor count (4, 6, 8 or 12), its `[sweep]` table checked (a
/// hexacopter's) or refused (another's: sweeps fly six rotors).
pub(crate) fn load_any(path: &Path) -> Result<AnyProblem> {
    hexa_sim::sweep::load_any(path)
        .map(|(p, _)| p)
        .map_err(anyhow::Error::from)
}

pub(super) fn with_horizon<const N: usize>(p: Problem<N>, h: Option<usize>) -> Result<Problem<N>> {
    match h {
        Some(h) => p
            .with_horizon(h)
            .map_err(|e| flag_error("--horizon", h, &e)),
        None => Ok(p),
    }
}

/// The vehicle of `--vehicle FILE` (the paper's hexacopter without one), any rotor count.
pub(super) fn any_vehicle(path: Option<&Path>) -> Result<AnyVehicle> {
    match path {
        None => Ok(AnyVehicle::Six(Vehicle::default())),
        Some(p) => hexa_sim::load_any_vehicle(p).map_err(anyhow::Error::from),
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
