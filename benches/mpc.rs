//! `mpc/step/<backend>/N=<horizon>`: the whole MPC step (sample the reference,
//! linearise, discretise, terminal cost, update the QP in place, solve) along the first
//! 100 control steps of the figure-8 closed loop, cycled. `mpc/prepare/…` and
//! `mpc/feedback/…`: the two phases of the same steps, each timed alone (the real-time
//! split: before the measurement, and from the measurement to the command).
//! `riccati/update|prepare|feedback/N=<horizon>`: the Riccati backend's own phases on one
//! QP of that flight, once its catch-up is over (taking the values; those and the
//! active-set guess's backward recursion; the forward pass from a measured stage 0 with
//! the guess prepared).

use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use hexa_benches::{closed_loop_states, figure8};
use hexa_control::{Controller, SolverKind};
use hexa_qp::{OcpBackend, QpSettings, RiccatiBackend};

/// The figure-8's MPC with this backend and horizon.
fn mpc(solver: SolverKind, n: usize) -> hexa_control::Mpc {
    figure8()
        .with_solver(solver)
        .with_horizon(n)
        .expect("horizon within the limits")
        .build_mpc()
        .expect("MPC builds")
}

fn bench(c: &mut Criterion) {
    let states = closed_loop_states(100);
    let mut group = c.benchmark_group("mpc/step");
    for &solver in SolverKind::available() {
        for n in [10, 20, 40, 80] {
            let mut mpc = mpc(solver, n);
            let mut k = 0;
            group.bench_function(BenchmarkId::new(solver.name(), format!("N={n}")), |b| {
                b.iter(|| {
                    let (t, x) = states[k % states.len()];
                    k += 1;
                    mpc.step(t, &x).expect("step")
                })
            });
        }
    }
    group.finish();
}

/// Times one phase of each step (`prepare` when `feedback_phase` is false), running both.
fn phases(c: &mut Criterion) {
    let states = closed_loop_states(100);
    for (name, feedback_phase) in [("mpc/prepare", false), ("mpc/feedback", true)] {
        let mut group = c.benchmark_group(name);
        for &solver in SolverKind::available() {
            for n in [20, 80] {
                let mut mpc = mpc(solver, n);
                let mut k = 0;
                let id = BenchmarkId::new(solver.name(), format!("N={n}"));
                group.bench_function(id, |b| {
                    b.iter_custom(|iters| {
                        let mut spent = Duration::ZERO;
                        for _ in 0..iters {
                            let (t, x) = states[k % states.len()];
                            k += 1;
                            let start = Instant::now();
                            mpc.prepare(t).expect("prepare");
                            let prepared = Instant::now();
                            mpc.feedback(&x).expect("feedback");
                            spent += if feedback_phase {
                                prepared.elapsed()
                            } else {
                                prepared - start
                            };
                        }
                        spent
                    })
                });
            }
        }
        group.finish();
    }
}

/// The Riccati backend's phases on the QP of step 80 of the flight (the catch-up from
/// rest is over by then: the active-set guess holds, as on most steps).
fn backend_phases(c: &mut Criterion) {
    let states = closed_loop_states(81);
    for n in [20, 80] {
        let mut mpc = mpc(SolverKind::Riccati, n);
        for &(t, x) in &states {
            mpc.step(t, &x).expect("step");
        }
        let qp = mpc.qp().clone();
        let b0 = qp.inputs[0].c;
        let mut backend = RiccatiBackend::<{ hexa_model::NX }, { hexa_model::NU }>::new(
            &qp,
            &QpSettings::default(),
        )
        .expect("backend builds");
        let id = |phase: &str| format!("riccati/{phase}/N={n}");
        c.bench_function(&id("update"), |b| {
            b.iter(|| backend.update(&qp).expect("update"))
        });
        c.bench_function(&id("prepare"), |b| {
            b.iter(|| backend.prepare(&qp).expect("prepare"))
        });
        c.bench_function(&id("feedback"), |b| {
            b.iter_custom(|iters| {
                let mut spent = Duration::ZERO;
                for _ in 0..iters {
                    backend.prepare(&qp).expect("prepare");
                    let start = Instant::now();
                    let answer = backend.feedback(&b0).expect("feedback");
                    spent += start.elapsed();
                    assert!(answer.status.is_usable());
                }
                spent
            })
        });
    }
}

criterion_group! { name = benches; config = hexa_benches::criterion(); targets = bench, phases, backend_phases }
criterion_main!(benches);
