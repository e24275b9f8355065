//! The `check` command: a problem file checked, with its physics.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Args;
use hexa_model::{Model, Vehicle};
use hexa_sim::{Flight, Problem};

use super::load_any;

#[derive(Args)]
pub struct CheckArgs {
    /// Problem file (TOML).
    problem: PathBuf,
}

/// Below this thrust-to-weight the vehicle cannot hold altitude at 45° of tilt (√2):
/// `check` warns.
const THRUST_MARGIN: f64 = std::f64::consts::SQRT_2;

pub fn check(a: &CheckArgs) -> Result<()> {
    hexa_sim::with_problem!(load_any(&a.problem)?, p => check_problem(&a.problem, &p))
}

/// The checks of a problem of `N` rotors: its controller built, its physics reported.
fn check_problem<const N: usize>(file: &Path, p: &Problem<N>) -> Result<()>
where
    Problem<N>: Flight<N>,
{
    p.build_controller()
        .with_context(|| format!("{}: controller", file.display()))?;
    let lines = physics(file, p.scenario().vehicle())?;
    println!("ok");
    for l in lines {
        println!("{l}");
    }
    Ok(())
}

/// What `check` says of the plant's vehicle: its thrust-to-weight and hover point, a
/// warning below [`THRUST_MARGIN`], and which single rotor failures leave it able to hold
/// altitude (every moment balanced, or only roll and pitch: yaw given up). A vehicle that
/// cannot hover at all is an error naming `vehicle.t_max`.
fn physics<const N: usize>(file: &Path, vehicle: &Vehicle<N>) -> Result<Vec<String>> {
    let model = Model::new(vehicle.clone());
    let p = &vehicle.params;
    let weight = p.m * p.g;
    let authority = |failed| {
        hexa_control::hover_authority(&model, failed)
            .with_context(|| format!("{}: hover authority", file.display()))
    };
    let healthy = authority([false; N])?;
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
    let hover = vehicle.hover_thrusts();
    let (low, high) = (hover.min(), hover.max());
    let per_rotor = if high - low <= 1e-9 * high {
        format!(
            "{high:.2} N per rotor ({:.0} % of t_max)",
            100.0 * high / p.t_max
        )
    } else {
        format!(
            "{low:.2} to {high:.2} N per rotor (up to {:.0} % of t_max)",
            100.0 * high / p.t_max
        )
    };
    let mut lines = vec![format!(
        "vehicle: {}, thrust-to-weight {ratio:.2} ({:.1} N of rotor thrust against {weight:.1} N), hovering at {per_rotor}",
        airframe(vehicle),
        ratio * weight,
    )];
    if ratio < THRUST_MARGIN {
        lines.push(format!(
            "warning: thrust-to-weight {ratio:.2} is below {THRUST_MARGIN:.2}: the vehicle cannot hold altitude at 45° of tilt, and has little thrust left for control"
        ));
    }
    // Rotors whose failure reads the same are listed together.
    let mut verdicts: Vec<(String, Vec<usize>)> = Vec::new();
    for i in 0..N {
        let mut failed = [false; N];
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

/// The airframe as the problem file gives it: its preset (with its cant), or its table.
fn airframe<const N: usize>(vehicle: &Vehicle<N>) -> String {
    let p = &vehicle.params;
    let lateral = if vehicle.rotors.lateral() {
        ", tilted: differential thrust gives a lateral force"
    } else {
        ""
    };
    match (&p.rotors, p.airframe.unwrap_or_default()) {
        (Some(_), _) => format!("rotor table ({N} rotors{lateral})"),
        (None, a) if p.cant != 0.0 => {
            format!("{}, cant {} rad ({N} rotors{lateral})", a.name(), p.cant)
        }
        (None, a) => format!("{} ({N} rotors)", a.name()),
    }
}
