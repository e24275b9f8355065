//! The controllers as a library: build a model, a reference and an MPC, and call it step
//! by step against your own plant (here the model itself, integrated with RK4).
//!
//! cargo run --release -p hexa-control --example circle

use hexa_control::{Controller, FlatnessReference, Mpc, MpcConfig, Reference, Trajectory, Weights};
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
    let cfg = MpcConfig::new(20, period, Weights::interface_defaults())?;
    let mut mpc = Mpc::new(model.clone(), reference.clone(), cfg)?;

    // Start hovering at the circle's first point.
    let (mut x, _) = model.hover(reference.at(0.0).x.fixed_rows::<3>(0).into(), 0.0);
    for k in 0..400 {
        let t = k as f64 * period;
        let out = mpc.step(t, &x)?;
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
    Ok(())
}
