//! The MPC's per-step work of our own (sampling the reference, 20 linearisations and
//! discretisations, the terminal DARE, writing the QP values in place) allocates nothing:
//! counted by a global allocator wrapper, per thread (tests run in parallel). The whole
//! step allocates only what Clarabel's solve does itself, and nothing with the Riccati
//! backend.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

mod common;

use hexa_control::*;
use hexa_model::{Model, State};
use nalgebra::Vector3;

struct Counting;
thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn allocations() -> usize {
    ALLOCS.with(Cell::get)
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

#[test]
fn preparing_a_step_allocates_nothing() {
    let wind = Vector3::new(2.0, 0.0, 0.0);
    let reference = common::figure8_reference(wind);
    let cfg = MpcConfig::new(20, 0.02, Weights::interface_defaults())
        .and_then(|c| c.with_max_tilt(Some(0.5)))
        .and_then(|c| c.with_max_slew(Some(200.0)))
        .unwrap();
    let mut mpc = Mpc::new(Model::default(), reference.clone(), cfg).unwrap();
    mpc.set_wind(wind);
    let mut x: State = reference.at(0.0).x;
    x[0] += 0.1;
    // Warm up (first steps may size buffers lazily), then count.
    for k in 0..3 {
        mpc.step(k as f64 * 0.02, &x).unwrap();
    }
    let before = allocations();
    for k in 3..13 {
        mpc.prepare(k as f64 * 0.02).unwrap();
    }
    let prepare_allocs = allocations() - before;
    assert_eq!(
        prepare_allocs, 0,
        "prepare allocated {prepare_allocs} times in 10 steps"
    );
    let before = allocations();
    for k in 13..23 {
        mpc.step(k as f64 * 0.02, &x).unwrap();
    }
    let step_allocs = allocations() - before;
    // Clarabel 0.11's solve() allocates once per call (measured on a two-variable QP:
    // update 0, solve 1); nothing else in the step may.
    assert!(
        step_allocs <= 10,
        "{step_allocs} allocations in 10 whole steps"
    );
}

/// The Riccati backend allocates nothing in a whole step, on the active-set path (small
/// offset) and through the interior point (a large offset saturates rotors), with and
/// without slew bounds (the augmented-state backend), and with the KKT verification.
#[test]
fn riccati_steps_allocate_nothing() {
    let wind = Vector3::new(2.0, 0.0, 0.0);
    let reference = common::figure8_reference(wind);
    let cfg = MpcConfig::new(20, 0.02, Weights::interface_defaults())
        .and_then(|c| c.with_max_tilt(Some(0.5)))
        .unwrap()
        .with_solver(SolverKind::Riccati);
    for (offset, slew) in [
        (0.1, None),
        (3.0, None),
        (0.1, Some(200.0)),
        (3.0, Some(200.0)),
    ] {
        // With slew bounds, also every answer checked against its KKT residuals.
        let cfg = cfg
            .clone()
            .with_max_slew(slew)
            .unwrap()
            .with_verify(slew.is_some());
        let mut mpc = Mpc::new(Model::default(), reference.clone(), cfg).unwrap();
        mpc.set_wind(wind);
        let mut x: State = reference.at(0.0).x;
        x[0] += offset;
        for k in 0..3 {
            mpc.step(k as f64 * 0.02, &x).unwrap();
        }
        let before = allocations();
        let mut most_iterations = 0;
        for k in 3..13 {
            let out = mpc.step(k as f64 * 0.02, &x).unwrap();
            assert!(out.stats.fallback.is_none());
            most_iterations = most_iterations.max(out.stats.iterations);
        }
        let allocs = allocations() - before;
        assert_eq!(
            allocs, 0,
            "offset {offset}: {allocs} allocations in 10 steps"
        );
        // The paths the doc names were the ones taken (the active-set step reports its
        // guesses, at most 3; the interior point its iterations).
        assert_eq!(
            most_iterations > 3,
            offset > 1.0,
            "offset {offset}: {most_iterations}"
        );
    }
}

/// The wrappers read and write their actuation timelines in place: a Riccati MPC behind
/// the lag prefilter (30 ms) and the delay compensation (0.1 s, five commands in flight)
/// allocates nothing per step, a rotor failure included.
#[test]
fn delay_and_lag_compensation_allocate_nothing() {
    let wind = Vector3::new(2.0, 0.0, 0.0);
    let reference = common::figure8_reference(wind);
    let model = Model::default();
    let cfg = MpcConfig::new(20, 0.02, Weights::interface_defaults())
        .unwrap()
        .with_solver(SolverKind::Riccati);
    let mpc = Mpc::new(model.clone(), reference.clone(), cfg).unwrap();
    let p = &model.vehicle.params;
    let hover = model.vehicle.hover_thrusts();
    let lagged = LagCompensated::new(mpc, 0.03, 0.02, p.t_min, p.t_max, hover).unwrap();
    let actuator = hexa_model::Actuator::immediate(p.t_min, p.t_max, 50.0)
        .with_delay(0.1)
        .with_lag(0.03);
    let mut ctl =
        DelayCompensated::new(lagged, Box::new(reference.clone()), model, actuator, hover).unwrap();
    ctl.set_wind(wind);
    let mut x: State = reference.at(0.0).x;
    x[0] += 0.05;
    for k in 0..10 {
        ctl.step(k as f64 * 0.02, &x).unwrap();
    }
    let before = allocations();
    for k in 10..40 {
        if k == 25 {
            ctl.rotor_failed(2);
        }
        ctl.prepare(k as f64 * 0.02).unwrap();
        ctl.step(k as f64 * 0.02, &x).unwrap();
    }
    let allocs = allocations() - before;
    assert_eq!(allocs, 0, "{allocs} allocations in 30 steps");
}

/// Ten whole Riccati steps of an MPC of `model` (after three to warm up), from 10 cm off a
/// figure-8 in wind, with slew bounds or without: the allocations counted.
fn riccati_allocations<const N: usize>(model: Model<N>, slew: Option<f64>) -> usize {
    let wind = Vector3::new(2.0, 0.0, 0.0);
    let reference = FlatnessReference::new(common::figure8(0.0), model.clone(), wind);
    let cfg = MpcConfig::<N>::new(20, 0.02, Weights::interface_defaults())
        .and_then(|c| c.with_max_tilt(Some(0.5)))
        .and_then(|c| c.with_max_slew(slew))
        .unwrap()
        .with_solver(SolverKind::Riccati);
    let mut mpc = Mpc::new(model, reference.clone(), cfg).unwrap();
    mpc.set_wind(wind);
    let mut x: State = reference.at(0.0).x;
    x[0] += 0.1;
    for k in 0..3 {
        mpc.step(k as f64 * 0.02, &x).unwrap();
    }
    let before = allocations();
    for k in 3..13 {
        let out = mpc.step(k as f64 * 0.02, &x).unwrap();
        assert!(
            out.stats.fallback.is_none(),
            "{N} rotors: a fallback at step {k}"
        );
    }
    allocations() - before
}

fn preset<const N: usize>(airframe: &str) -> Model<N> {
    let params: hexa_model::VehicleParams =
        toml::from_str(&format!("airframe = \"{airframe}\"")).unwrap();
    Model::new(hexa_model::Vehicle::new(params).unwrap())
}

/// The Riccati backend's step allocates nothing for any rotor count: a quad-X, an octo-X
/// and a twelve-rotor table, with and without slew bounds (each count's own augmented
/// backend).
#[test]
fn riccati_steps_allocate_nothing_for_every_rotor_count() {
    let mut twelve = String::new();
    for i in 0..12 {
        let (s, c) = (i as f64 * std::f64::consts::TAU / 12.0).sin_cos();
        let spin = if i % 2 == 0 { "ccw" } else { "cw" };
        twelve += &format!(
            "[[rotors]]\nposition = [{}, {}, 0.0]\nspin = \"{spin}\"\n",
            0.3 * c,
            0.3 * s
        );
    }
    let twelve: hexa_model::VehicleParams = toml::from_str(&twelve).unwrap();
    let twelve = Model::<12>::new(hexa_model::Vehicle::new(twelve).unwrap());
    for slew in [None, Some(200.0)] {
        let counts = [
            riccati_allocations(preset::<4>("quad_x"), slew),
            riccati_allocations(preset::<8>("octo_x"), slew),
            riccati_allocations(twelve.clone(), slew),
        ];
        assert_eq!(
            counts, [0; 3],
            "slew {slew:?}: allocations for 4, 8, 12 rotors"
        );
    }
}
