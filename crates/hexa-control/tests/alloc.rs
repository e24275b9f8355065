//! The MPC's per-step work of our own (sampling the reference, 20 linearisations and
//! discretisations, the terminal DARE, writing the QP values in place) allocates nothing:
//! counted by a global allocator wrapper. The whole step allocates only what Clarabel's
//! solve does itself.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

mod common;

use hexa_control::*;
use hexa_model::State;
use nalgebra::Vector3;

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn preparing_a_step_allocates_nothing() {
    let wind = Vector3::new(2.0, 0.0, 0.0);
    let reference = common::figure8_reference(wind);
    let mut cfg = MpcConfig::new(20, 0.02, Weights::interface_defaults());
    cfg.max_tilt = Some(0.5);
    cfg.max_slew = Some(200.0);
    let mut mpc = Mpc::new(reference.clone(), cfg).unwrap();
    mpc.set_wind(wind);
    let mut x: State = reference.at(0.0).x;
    x[0] += 0.1;
    // Warm up (first steps may size buffers lazily), then count.
    for k in 0..3 {
        mpc.step(k as f64 * 0.02, &x).unwrap();
    }
    let before = ALLOCS.load(Ordering::Relaxed);
    for k in 3..13 {
        mpc.prepare(k as f64 * 0.02, &x).unwrap();
    }
    let prepare_allocs = ALLOCS.load(Ordering::Relaxed) - before;
    assert_eq!(
        prepare_allocs, 0,
        "prepare allocated {prepare_allocs} times in 10 steps"
    );
    let before = ALLOCS.load(Ordering::Relaxed);
    for k in 13..23 {
        mpc.step(k as f64 * 0.02, &x).unwrap();
    }
    let step_allocs = ALLOCS.load(Ordering::Relaxed) - before;
    // Clarabel 0.11's solve() allocates once per call (measured on a two-variable QP:
    // update 0, solve 1); nothing else in the step may.
    assert!(
        step_allocs <= 10,
        "{step_allocs} allocations in 10 whole steps"
    );
}
