//! Nothing allocates after construction: a whole closed loop through the C interface
//! (the Riccati-backed MPC in the real-time split, the plant, its simulated sensors
//! sampled, the EKF fed and asked, the reference and the model sampled), counted by a
//! global allocator wrapper, per thread. With Clarabel the only allocation is its solve's own (one per
//! solve, as `hexa-control/tests/alloc.rs` measures).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::ptr::{null, null_mut};

use hexa_capi::*;

mod common;
use common::{ok, parse};

struct Counting;
thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> usize {
    ALLOCS.with(Cell::get)
}

/// A step up by 0.5 m, so that the solver has work on every step of the count.
fn problem(solver: &str) -> *mut HexaProblem {
    let text = format!(
        r#"
name = "alloc"
[sim]
duration = 4.0
dt = 0.002
[trajectory]
kind = "step"
from = [0.0, 0.0, 5.0]
to = [0.5, 0.0, 5.5]
at = 0.2
yaw = 0.0
[controller]
kind = "mpc"
rate = 50.0
horizon = 20
solver = "{solver}"
max_tilt = 0.3
[sensors]
preset = "mocap"
"#
    );
    parse(&text)
}

/// Allocations in steps `from..to` of the loop, the handles built before.
fn allocations_flying(solver: &str, warm: usize, counted: usize) -> usize {
    let problem = problem(solver);
    let (mut mpc, mut plant, mut ekf, mut model) = (null_mut(), null_mut(), null_mut(), null_mut());
    ok(unsafe { hexa_mpc_from_problem(problem, &mut mpc) });
    ok(unsafe { hexa_plant_from_problem(problem, &mut plant) });
    ok(unsafe { hexa_ekf_from_problem(problem, &mut ekf) });
    ok(unsafe { hexa_model_from_problem(problem, &mut model) });
    let mut sensors = null_mut();
    ok(unsafe { hexa_sensors_from_problem(problem, &mut sensors) });
    let mut readings = [HexaReading::default(); HEXA_MAX_READINGS];
    let (mut x, mut u, mut reference, mut dx) = ([0.0; 12], [0.0; 6], [0.0; 12], [0.0; 12]);
    let (mut a, mut b, mut accel) = ([0.0; 144], [0.0; 72], [0.0; 3]);
    let mut stats = std::mem::MaybeUninit::<HexaStepStats>::uninit();
    let mut est = std::mem::MaybeUninit::<HexaEstimate>::uninit();
    let mut before = 0;
    for k in 0..warm + counted {
        if k == warm {
            before = allocations();
        }
        let t = k as f64 * 0.02;
        unsafe {
            ok(hexa_mpc_prepare(mpc, t));
            ok(hexa_plant_state(plant, x.as_mut_ptr()));
            ok(hexa_mpc_feedback(
                mpc,
                x.as_ptr(),
                u.as_mut_ptr(),
                stats.as_mut_ptr(),
            ));
            ok(hexa_ekf_command(ekf, t, u.as_ptr()));
            ok(hexa_ekf_estimate(ekf, t, est.as_mut_ptr()));
            ok(hexa_problem_reference(
                problem,
                t,
                reference.as_mut_ptr(),
                null_mut(),
            ));
            ok(hexa_model_f(
                model,
                x.as_ptr(),
                u.as_ptr(),
                null(),
                dx.as_mut_ptr(),
            ));
            ok(hexa_model_jacobians(
                model,
                x.as_ptr(),
                u.as_ptr(),
                null(),
                a.as_mut_ptr(),
                b.as_mut_ptr(),
            ));
            for s in 1..=10 {
                let ts = t + s as f64 * 0.002;
                ok(hexa_plant_step(plant, u.as_ptr()));
                ok(hexa_plant_state(plant, x.as_mut_ptr()));
                ok(hexa_plant_sense(plant, accel.as_mut_ptr(), null_mut()));
                ok(hexa_ekf_imu(ekf, ts, ts, x[9..].as_ptr(), accel.as_ptr()));
                // The simulated sensors too (readings that have arrived by now are fed).
                let mut n = 0;
                ok(hexa_sensors_sample(
                    sensors,
                    ts,
                    plant,
                    readings.as_mut_ptr(),
                    readings.len(),
                    &mut n,
                ));
                for r in readings[..n].iter().filter(|r| r.arrives <= ts) {
                    ok(hexa_ekf_reading(ekf, r));
                }
                if s % 5 == 0 {
                    ok(hexa_ekf_fix(ekf, HEXA_FIX_POSITION, ts, ts, x.as_ptr()));
                    ok(hexa_ekf_fix(
                        ekf,
                        HEXA_FIX_ATTITUDE,
                        ts,
                        ts,
                        x[6..].as_ptr(),
                    ));
                }
            }
        }
    }
    let n = allocations() - before;
    unsafe {
        hexa_mpc_free(mpc);
        hexa_plant_free(plant);
        hexa_ekf_free(ekf);
        hexa_sensors_free(sensors);
        hexa_model_free(model);
        hexa_problem_free(problem);
    }
    n
}

#[test]
fn a_closed_loop_through_the_c_interface_allocates_nothing() {
    // Warm-up: the first steps may size buffers lazily; the count spans the step at 0.2 s.
    let n = allocations_flying("riccati", 3, 60);
    assert_eq!(n, 0, "{n} allocations in 60 control steps");
}

#[test]
fn with_clarabel_only_its_solve_allocates() {
    let n = allocations_flying("clarabel", 3, 60);
    assert!(
        n <= 60,
        "{n} allocations in 60 control steps (one per solve allowed)"
    );
}
