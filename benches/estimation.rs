//! `estimation/control_step/<preset>`: the EKF's work for one 50 Hz control step (two
//! 100 Hz filter periods, ten 500 Hz IMU samples averaged into two readings, and the
//! preset's fixes as they come due), on the readings of a 20 s figure-8 recorded once
//! from the closed loop with the ideal measurement and replayed in time order.

use criterion::{criterion_group, criterion_main, Criterion};
use hexa_control::{Controller, FlatnessReference, LqrController, Trajectory, Weights};
use hexa_estimation::{Ekf, EkfSettings, Estimator, Reading, SensorSpec};
use hexa_model::{Integrator, Model, Thrusts};
use hexa_sim::{plant::Plant, turbulence::Dryden, Sensors, SimulatedSensors};
use nalgebra::Vector3;

/// Per control step: its time, the readings that arrived before it, the command sent.
type Steps = Vec<(f64, Vec<Reading>, Thrusts)>;

fn record(spec: SensorSpec) -> Steps {
    let model = Model::default();
    let traj = Trajectory::Figure8 {
        center: Vector3::new(0.0, 0.0, 5.0),
        size: [3.0, 1.5],
        period: 12.0,
        yaw: 0.0,
    };
    let reference = FlatnessReference::new(traj.clone(), model.clone(), Vector3::zeros());
    let mut lqr =
        LqrController::new(&model, reference, &Weights::interface_defaults(), 0.02).expect("LQR");
    let x0 = model.hover(traj.sample(0.0).pos[0], 0.0).0;
    let mut plant = Plant::new(model, Integrator::Rk4, x0, Dryden::new(0.2, 1));
    let mut sensors = SimulatedSensors::new(spec, 1);
    let mut in_flight: Vec<Reading> = Vec::new();
    let mut steps = Vec::new();
    let mut arrived = Vec::new();
    sensors.sample(0.0, &plant, &mut |r| in_flight.push(r));
    for k in 0..1000 {
        let t = k as f64 * 0.02;
        in_flight.retain(|r| {
            let due = r.arrives <= t + 1e-9;
            if due {
                arrived.push(*r);
            }
            !due
        });
        let u = lqr.step(t, &plant.x).expect("LQR step").thrusts;
        steps.push((t, std::mem::take(&mut arrived), u));
        for s in 0..10 {
            plant.step(&u, 0.002).expect("plant");
            let ts = t + (s + 1) as f64 * 0.002;
            sensors.sample(ts, &plant, &mut |r| in_flight.push(r));
            in_flight.retain(|r| {
                let due = r.arrives <= ts + 1e-9;
                if due {
                    arrived.push(*r);
                }
                !due
            });
        }
    }
    steps
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("estimation/control_step");
    for (name, spec) in [
        ("mocap", SensorSpec::mocap(500.0)),
        ("gnss_imu", SensorSpec::gnss_imu(500.0)),
    ] {
        let steps = record(spec);
        let model = Model::default();
        let (x0, hover) = model.hover(Vector3::new(0.0, 0.0, 5.0), 0.0);
        let fresh = Ekf::new(model, spec, EkfSettings::default(), 0.0, &x0, hover).expect("EKF");
        let mut ekf = fresh.clone();
        let mut k = 0;
        group.bench_function(name, |b| {
            b.iter(|| {
                if k == steps.len() {
                    // Start the replay again (rare: once per 1000 steps).
                    ekf = fresh.clone();
                    k = 0;
                }
                let (t, readings, u) = &steps[k];
                for r in readings {
                    ekf.reading(r).expect("a reading of the EKF's sensors");
                }
                let e = ekf.estimate(*t);
                ekf.command(*t, u);
                k += 1;
                e
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
