//! `mpc/step/<backend>/N=<horizon>`: the whole MPC step (sample the reference,
//! linearise, discretise, terminal cost, update the QP in place, solve) along the first
//! 100 control steps of the figure-8 closed loop, cycled. `mpc/prepare/…` and
//! `mpc/feedback/…`: the two phases of the same steps, each timed alone (the real-time
//! split: before the measurement, and from the measurement to the command).

use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use hexa_benches::{closed_loop_states, figure8};
use hexa_control::{Controller, SolverKind};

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

criterion_group! { name = benches; config = hexa_benches::criterion(); targets = bench, phases }
criterion_main!(benches);
