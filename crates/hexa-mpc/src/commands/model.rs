//! The `linearize` and `lqr` commands: the model's Jacobians and the hover LQR.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use hexa_control::Weights;
use hexa_model::{
    with_vehicle, Disturbance, Model, State, Thrusts, Vehicle, NX, ROTOR_THRUST_NAMES, STATE_NAMES,
};
use nalgebra::Vector3;
use serde_json::json;

use super::any_vehicle;
use crate::vectors::{self, Numbers};

#[derive(Args)]
pub struct LinearizeArgs {
    /// State x y z u v w phi theta psi p q r (12 numbers).
    #[arg(long, value_parser = vectors::numbers, allow_hyphen_values = true)]
    state: Numbers,
    /// Rotor thrusts T1..Tn, N (one per rotor of the vehicle: six for the hexacopter).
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
    /// Diagonal of R (one number per rotor, or one to broadcast).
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
    let any = any_vehicle(a.vehicle.as_deref())?;
    with_vehicle!(any, v => linearize_for(a, v))
}

fn linearize_for<const N: usize>(a: &LinearizeArgs, vehicle: Vehicle<N>) -> Result<()> {
    let x = State::from(vectors::sized::<NX>("--state", &a.state.0, false)?);
    let t = Thrusts::<N>::from(vectors::sized::<N>("--thrust", &a.thrust.0, false)?);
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
    let model = Model::new(vehicle);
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
        print_matrix("B = df/dT", &row_names, &ROTOR_THRUST_NAMES[..N], |i, c| {
            j.B[(i, c)]
        });
    }
    Ok(())
}

pub fn lqr(a: &LqrArgs) -> Result<()> {
    let any = any_vehicle(a.vehicle.as_deref())?;
    with_vehicle!(any, v => lqr_for(a, v))
}

fn lqr_for<const N: usize>(a: &LqrArgs, vehicle: Vehicle<N>) -> Result<()> {
    let q = vectors::sized::<NX>("--q", &a.q.0, true)?;
    let r = vectors::sized::<N>("--r", &a.r.0, true)?;
    if let Some(dt) = a.dt {
        if !(dt.is_finite() && dt > 0.0) {
            bail!("--dt {dt}: must be a positive number of seconds");
        }
    }
    let w = Weights::<N>::new(State::from(q), Thrusts::<N>::from(r)).map_err(|e| {
        let flag = if e.field == "weights.thrust" {
            "--r"
        } else {
            "--q"
        };
        anyhow::anyhow!("{flag}: {}", e.reason)
    })?;
    let model = Model::new(vehicle);
    let design = hexa_control::hover_lqr(&model, &w, 0.0, a.dt).context("LQR")?;
    if a.json {
        println!("{}", json!({ "K": rows(&design.K), "P": rows(&design.P) }));
    } else {
        let kind = match a.dt {
            Some(dt) => format!("discrete LQR of the ZOH at dt = {dt} s"),
            None => "continuous LQR".into(),
        };
        println!("{kind}, hover at the origin, zero yaw; T = T_hover - K (x - x_hover)");
        print_matrix("K", &ROTOR_THRUST_NAMES[..N], &STATE_NAMES, |i, c| {
            design.K[(i, c)]
        });
        println!();
        print_matrix("P", &STATE_NAMES, &STATE_NAMES, |i, c| design.P[(i, c)]);
    }
    Ok(())
}
