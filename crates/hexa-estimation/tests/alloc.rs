//! The filter allocates nothing once built: readings, commands and estimates of a
//! minute of RTK-and-IMU flight, counted by a global allocator wrapper (per thread).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use hexa_estimation::{Ekf, EkfSettings, Estimator, Observation, Reading, SensorSpec};
use hexa_model::{layout::X, Disturbance, Model};
use nalgebra::Vector3;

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

/// An IMU sample taken and arriving at `t` that reads no rotation and the specific
/// force `sf`.
fn imu_at_rest(t: f64, sf: Vector3<f64>) -> Reading {
    Reading {
        taken: t,
        arrives: t,
        what: Observation::Imu {
            gyro: Vector3::zeros(),
            accel: sf,
            samples: 1,
        },
    }
}

#[test]
fn a_minute_of_filtering_allocates_nothing() {
    let model = Model::default();
    let spec = SensorSpec::gnss_imu(500.0);
    let (x, th) = model.hover(Vector3::new(0.0, 0.0, 4.0), 0.3);
    let sf = model.specific_force(&x, &th, &Disturbance::none()).unwrap();
    let mut ekf = Ekf::new(model, spec, EkfSettings::default(), 0.0, &x, th).unwrap();
    let position = x.fixed_rows::<3>(X).into_owned();
    // In flight: readings whose latency has not passed (a fixed ring, as the loop's).
    let mut in_flight = [None::<Reading>; 64];
    let before = ALLOCS.with(Cell::get);
    let mut estimates = 0;
    for k in 1..=30_000usize {
        let t = k as f64 * 0.002;
        ekf.reading(&imu_at_rest(t, sf)).unwrap();
        if k % 50 == 0 {
            let slot = (k / 50) % in_flight.len();
            in_flight[slot] = Some(Reading {
                taken: t,
                arrives: t + 0.05,
                what: Observation::Position(position),
            });
        }
        for r in in_flight.iter_mut() {
            if r.is_some_and(|r| r.arrives <= t + 1e-9) {
                ekf.reading(&r.take().unwrap()).unwrap();
            }
        }
        if k % 10 == 0 {
            ekf.command(t, &th);
            estimates += usize::from(ekf.estimate(t).is_some());
        }
    }
    let allocated = ALLOCS.with(Cell::get) - before;
    assert_eq!(estimates, 3000);
    assert_eq!(
        allocated, 0,
        "{allocated} allocations in a minute of filtering"
    );
}

/// The same with the thrust changing inside the filter's periods: commands at 62.5 Hz,
/// acting 4 ms after they are sent through a 30 ms rotor lag, so every prediction runs the
/// piecewise, sample-by-sample path of the actuation timeline; and a rotor failing.
#[test]
fn filtering_through_a_delay_and_a_lag_allocates_nothing() {
    let model = Model::default();
    let spec = SensorSpec::mocap(500.0);
    let (x, th) = model.hover(Vector3::new(0.0, 0.0, 4.0), 0.3);
    let sf = model.specific_force(&x, &th, &Disturbance::none()).unwrap();
    let p = &model.vehicle.params;
    let actuator = hexa_model::Actuator::immediate(p.t_min, p.t_max, 62.5)
        .with_delay(0.004)
        .with_lag(0.03);
    let mut ekf = Ekf::new(model.clone(), spec, EkfSettings::default(), 0.0, &x, th)
        .unwrap()
        .with_actuator(actuator)
        .unwrap();
    let position = x.fixed_rows::<3>(X).into_owned();
    let before = ALLOCS.with(Cell::get);
    let mut estimates = 0;
    for k in 1..=30_000usize {
        let t = k as f64 * 0.002;
        ekf.reading(&imu_at_rest(t, sf)).unwrap();
        if k % 5 == 0 {
            ekf.reading(&Reading {
                taken: t - 0.004,
                arrives: t,
                what: Observation::Position(position),
            })
            .unwrap();
        }
        if k == 15_000 {
            ekf.rotor_failed(t, 3);
        }
        if k % 8 == 0 {
            let wiggle = 0.2 * ((k / 8) % 3) as f64;
            let estimate = ekf.estimate(t);
            ekf.command(t, &th.add_scalar(wiggle));
            estimates += usize::from(estimate.is_some());
        }
    }
    let allocated = ALLOCS.with(Cell::get) - before;
    assert_eq!(estimates, 3750);
    assert_eq!(
        allocated, 0,
        "{allocated} allocations in a minute of filtering"
    );
}
