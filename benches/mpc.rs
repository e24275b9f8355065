//! `mpc/step/<backend>/N=<horizon>`: the whole MPC step (sample the reference,
//! linearise, discretise, terminal DARE, update the QP in place, solve) along the first
//! 100 control steps of the figure-8 closed loop, cycled.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use hexa_benches::{closed_loop_states, figure8};
use hexa_control::{Controller, SolverKind};

fn bench(c: &mut Criterion) {
    let states = closed_loop_states(100);
    let mut group = c.benchmark_group("mpc/step");
    for &solver in SolverKind::available() {
        for n in [10, 20, 40, 80] {
            let p = figure8()
                .with_solver(solver)
                .with_horizon(n)
                .expect("horizon within the limits");
            let mut mpc = p.build_mpc().expect("MPC builds");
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

criterion_group! { name = benches; config = hexa_benches::criterion(); targets = bench }
criterion_main!(benches);
