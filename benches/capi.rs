//! The C interface's cost over the Rust call it wraps (the guard against panics, the
//! pointer checks, the copies in and out, the statistics converted):
//! `capi/model_f/{rust,c}`: `f` at a point of the figure-8; `capi/feedback/{rust,c}`: the
//! real-time step's second half (measurement to command) of the figure-8's MPC with the
//! Riccati backend, along closed-loop steps 100 to 199 (the catch-up from rest over: the
//! prepared guess holds, as on most steps), `prepare` untimed. Both sides
//! use the same boxed controller `track` builds, so the difference is the boundary.

use std::ffi::CString;
use std::ptr::{null, null_mut};
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use hexa_benches::{closed_loop_states, figure8};
use hexa_capi::*;
use hexa_control::SolverKind;
use hexa_model::{Disturbance, Thrusts};

fn ok(s: HexaStatus) {
    assert_eq!(s, HexaStatus::HexaOk);
}

fn model_f(c: &mut Criterion) {
    let (_, x) = closed_loop_states(20)[19];
    let u = Thrusts::repeat(6.5);
    let model = hexa_model::Model::default();
    let mut handle = null_mut();
    ok(unsafe { hexa_model_default(&mut handle) });
    let mut group = c.benchmark_group("capi/model_f");
    group.bench_function("rust", |b| {
        b.iter(|| model.f(&x, &u, &Disturbance::none()).expect("f"))
    });
    let mut dx = [0.0; 12];
    group.bench_function("c", |b| {
        b.iter(|| {
            ok(unsafe { hexa_model_f(handle, x.as_ptr(), u.as_ptr(), null(), dx.as_mut_ptr()) });
            dx[0]
        })
    });
    group.finish();
    unsafe { hexa_model_free(handle) };
}

fn lqr_step(c: &mut Criterion) {
    let states = closed_loop_states(200).split_off(100);
    let problem = figure8()
        .with_controller_kind(hexa_control::ControllerKind::Lqr)
        .expect("the LQR flies the figure-8");
    let mut group = c.benchmark_group("capi/lqr_step");
    let mut rust = problem.build_controller().expect("LQR builds");
    let mut k = 0;
    group.bench_function("rust", |b| {
        b.iter(|| {
            let (t, x) = states[k % states.len()];
            k += 1;
            rust.step(t, &x).expect("step")
        })
    });
    let text = include_str!("../problems/figure8.toml");
    let (text, name) = (
        CString::new(text).unwrap(),
        CString::new("figure8").unwrap(),
    );
    let mut p = null_mut();
    ok(unsafe { hexa_problem_parse(text.as_ptr(), name.as_ptr(), &mut p) });
    let mut lqr = null_mut();
    ok(unsafe { hexa_lqr_from_problem(p, &mut lqr) });
    let mut k = 0;
    let mut u = [0.0; 6];
    let mut stats = std::mem::MaybeUninit::<HexaStepStats>::uninit();
    group.bench_function("c", |b| {
        b.iter(|| {
            let (t, x) = states[k % states.len()];
            k += 1;
            ok(unsafe { hexa_lqr_step(lqr, t, x.as_ptr(), u.as_mut_ptr(), stats.as_mut_ptr()) });
            u[0]
        })
    });
    group.finish();
    unsafe {
        hexa_lqr_free(lqr);
        hexa_problem_free(p);
    }
}

fn feedback(c: &mut Criterion) {
    let states = closed_loop_states(200).split_off(100);
    let problem = figure8().with_solver(SolverKind::Riccati);
    let mut group = c.benchmark_group("capi/feedback");
    let mut rust = problem.build_controller().expect("MPC builds");
    let mut k = 0;
    group.bench_function("rust", |b| {
        b.iter_custom(|iters| {
            let mut spent = Duration::ZERO;
            for _ in 0..iters {
                let (t, x) = states[k % states.len()];
                k += 1;
                rust.prepare(t).expect("prepare");
                let start = Instant::now();
                let out = rust.step(t, &x).expect("feedback");
                spent += start.elapsed();
                std::hint::black_box(out);
            }
            spent
        })
    });
    let text = include_str!("../problems/figure8.toml").replace("\"clarabel\"", "\"riccati\"");
    let (text, name) = (
        CString::new(text).unwrap(),
        CString::new("figure8").unwrap(),
    );
    let mut p = null_mut();
    ok(unsafe { hexa_problem_parse(text.as_ptr(), name.as_ptr(), &mut p) });
    let mut mpc = null_mut();
    ok(unsafe { hexa_mpc_from_problem(p, &mut mpc) });
    let mut k = 0;
    let mut u = [0.0; 6];
    let mut stats = std::mem::MaybeUninit::<HexaStepStats>::uninit();
    group.bench_function("c", |b| {
        b.iter_custom(|iters| {
            let mut spent = Duration::ZERO;
            for _ in 0..iters {
                let (t, x) = states[k % states.len()];
                k += 1;
                ok(unsafe { hexa_mpc_prepare(mpc, t) });
                let start = Instant::now();
                ok(unsafe {
                    hexa_mpc_feedback(mpc, x.as_ptr(), u.as_mut_ptr(), stats.as_mut_ptr())
                });
                spent += start.elapsed();
            }
            spent
        })
    });
    group.finish();
    unsafe {
        hexa_mpc_free(mpc);
        hexa_problem_free(p);
    }
}

criterion_group! { name = benches; config = hexa_benches::criterion(); targets = model_f, lqr_step, feedback }
criterion_main!(benches);
