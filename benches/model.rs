//! `model/f`, `model/jacobians`, and the zero-order hold: `model/zoh/series` (the hot
//! path's adaptive series) against `model/zoh/exact` (19 × 19 matrix exponential); and
//! `control/dare`, the MPC's per-step terminal cost.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use hexa_benches::closed_loop_states;
use hexa_model::{Discretiser, Disturbance, Model, Thrusts};
use nalgebra::Vector3;

fn bench(c: &mut Criterion) {
    let model = Model::default();
    let states = closed_loop_states(50);
    let t = Thrusts::from_fn(|i, _| 6.2 + 0.1 * i as f64);
    let d = Disturbance {
        wind_e: Vector3::new(2.0, 0.0, 0.0),
        ..Disturbance::none()
    };
    let x = states[25].1;
    c.bench_function("model/f", |b| {
        b.iter(|| model.f(black_box(&x), black_box(&t), black_box(&d)))
    });
    c.bench_function("model/jacobians", |b| {
        b.iter(|| model.jacobians(black_box(&x), black_box(&t), black_box(&d)))
    });
    let j = model.jacobians(&x, &t, &d).unwrap();
    c.bench_function("model/zoh/series", |b| {
        b.iter(|| Discretiser::default().discretise(black_box(&j), 0.02))
    });
    c.bench_function("model/zoh/exact", |b| {
        b.iter(|| Discretiser::Exact.discretise(black_box(&j), 0.02))
    });
    // The MPC's terminal cost: the DARE of the last stage's pair, every step.
    let zoh = Discretiser::default().discretise(&j, 0.02);
    let w = hexa_control::Weights::interface_defaults();
    let (q, r) = (w.q_matrix(), w.r_matrix());
    c.bench_function("control/dare", |b| {
        b.iter(|| hexa_control::riccati::dare(black_box(&zoh.Ad), black_box(&zoh.Bd), &q, &r))
    });
}

criterion_group! { name = benches; config = hexa_benches::criterion(); targets = bench }
criterion_main!(benches);
