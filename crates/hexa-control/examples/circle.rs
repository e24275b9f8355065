//! The controllers as a library: build a model, a reference and an MPC, and call it step
//! by step against your own plant (here the model itself, integrated with RK4), the way
//! a flight computer would: each step's preparation before the state is measured, then
//! the feedback from the measurement to the command.
//!
//! cargo run --release -p hexa-control --example circle

use std::time::Instant;

use hexa_control::{FlatnessReference, Mpc, MpcConfig, Reference, SolverKind, Trajectory, Weights};
use hexa_model::{Disturbance, Integrator, Model, State};
use nalgebra::Vector3;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let model = Model::default();
    let circle = Trajectory::Circle {
        center: Vector3::new(0.0, 0.0, 4.0),
        radius: 2.0,
        period: 8.0,
        yaw: 0.0,
    };
    let reference = FlatnessReference::new(circle, model.clone(), Vector3::zeros());
    let period = 0.02; // 50 Hz
    let cfg =
        MpcConfig::new(20, period, Weights::interface_defaults())?.with_solver(SolverKind::Riccati);
    let mut mpc = Mpc::new(model.clone(), reference.clone(), cfg)?;

    // Start hovering at the circle's first point.
    let (mut x, _) = model.hover(reference.at(0.0).x.fixed_rows::<3>(0).into(), 0.0);
    let steps = 400;
    let (mut prepare_us, mut feedback_us) = (Vec::with_capacity(steps), Vec::with_capacity(steps));
    for k in 0..steps {
        let t = k as f64 * period;
        // Before the measurement: the stages along the shifted plan, the QP's backward
        // recursion. (`mpc.step(t, &x)` does both halves in one call.)
        let start = Instant::now();
        mpc.prepare(t)?;
        prepare_us.push(start.elapsed().as_secs_f64() * 1e6);
        // The measurement (here the plant's true state), and from it the command.
        let start = Instant::now();
        let out = mpc.feedback(&x)?;
        feedback_us.push(start.elapsed().as_secs_f64() * 1e6);
        if k % 50 == 0 {
            let e = (x.fixed_rows::<3>(0) - out.reference.x.fixed_rows::<3>(0)).norm();
            println!(
                "t = {t:5.2} s  error = {e:.4} m  thrusts = {:.2?}",
                out.thrusts.as_slice()
            );
        }
        let u = out.thrusts;
        for _ in 0..10 {
            x = Integrator::Rk4.step(
                |x: &State| model.f(x, &u, &Disturbance::none()),
                &x,
                period / 10.0,
            )?;
        }
    }
    println!(
        "median prepare {:.1} µs (before the measurement), feedback {:.1} µs (measurement to command)",
        median(&mut prepare_us),
        median(&mut feedback_us)
    );
    Ok(())
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
