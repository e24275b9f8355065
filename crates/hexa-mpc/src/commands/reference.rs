//! The `reference` command: the flatness reference sampled.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::Args;
use hexa_control::Reference;
use hexa_model::{STATE_NAMES, THRUST_NAMES};

use super::load;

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

/// Most rows `reference` prints (about 400 MB of CSV).
const MAX_REFERENCE_SAMPLES: f64 = 1e6;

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
