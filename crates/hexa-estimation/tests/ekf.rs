//! The EKF against closed forms: its covariance recursion at hover against the DARE of
//! the filter Riccati equation (the project's SDA solver, a different algorithm), and
//! its bookkeeping (gate, late readings, averaging, allocation).

use hexa_estimation::{
    ekf::{ACCEL_BIAS, BARO_BIAS, FORCE, GYRO_BIAS, MOMENT},
    Ekf, EkfSettings, Estimator, FixSpec, Observation, Reading, ScalarSpec, SensorSpec, NS,
};
use hexa_model::{
    layout::{P, PHI, U, X, Z},
    Discretiser, Disturbance, Model,
};
use nalgebra::{SMatrix, Vector3};

const NM: usize = 13;

/// Every sensor at the filter's rate (100 Hz), no latency, biases walking.
fn spec() -> SensorSpec {
    let mut imu = hexa_estimation::spec::mems_imu(100.0);
    imu.gyro_bias = Vector3::zeros();
    imu.accel_bias = Vector3::zeros();
    let fix = |sigma: f64| FixSpec {
        rate_hz: 100.0,
        sigma: Vector3::repeat(sigma),
        latency_s: 0.0,
    };
    SensorSpec {
        imu: Some(imu),
        position: Some(fix(0.01)),
        attitude: Some(fix(0.005)),
        baro: Some(ScalarSpec {
            rate_hz: 100.0,
            sigma: 0.1,
            latency_s: 0.0,
            bias_walk: 0.01,
        }),
        ..SensorSpec::default()
    }
}

/// With every innovation zero the estimate stays at hover, so A and H are constant and
/// the covariance follows the filter Riccati recursion exactly; its fixed point is the
/// DARE `P⁻ = Φ P⁻ Φᵀ + Q − Φ P⁻ Hᵀ (H P⁻ Hᵀ + R)⁻¹ H P⁻ Φᵀ`, i.e. the control DARE of
/// `(Φᵀ, Hᵀ)` by duality, and the filter's P (after the update) is its posterior.
#[test]
fn steady_state_covariance_is_the_filter_dare_solution() {
    let model = Model::default();
    let spec = spec();
    let settings = EkfSettings::default();
    let (xh, th) = model.hover(Vector3::new(0.0, 0.0, 3.0), 0.2);
    let mut ekf = Ekf::new(model.clone(), spec, settings, 0.0, &xh, th).unwrap();
    let h = ekf.step_length();
    assert_eq!(h, 0.01);
    let sf = model
        .specific_force(&xh, &th, &Disturbance::none())
        .unwrap();
    let steps = 80000;
    for k in 1..=steps {
        let t = k as f64 * h;
        let reading = |what| Reading {
            taken: t,
            arrives: t,
            what,
        };
        ekf.reading(&reading(Observation::Imu {
            gyro: Vector3::zeros(),
            accel: sf,
            samples: 1,
        }))
        .unwrap();
        ekf.reading(&reading(Observation::Position(
            xh.fixed_rows::<3>(X).into_owned(),
        )))
        .unwrap();
        ekf.reading(&reading(Observation::Attitude(
            xh.fixed_rows::<3>(PHI).into_owned(),
        )))
        .unwrap();
        ekf.reading(&reading(Observation::Altitude(xh[Z]))).unwrap();
        ekf.estimate(t).unwrap();
    }
    // The estimate did not move: the linearisation is the hover one throughout.
    assert!((ekf.state().fixed_rows::<12>(0) - xh).amax() < 1e-9);

    // Φ and H of the augmented model, built here from the exact ZOH.
    let j = model.jacobians(&xh, &th, &Disturbance::none()).unwrap();
    let (lin, gamma) = Discretiser::Exact.discretise_with_gamma(&j, h);
    let mut phi = SMatrix::<f64, NS, NS>::identity();
    phi.fixed_view_mut::<12, 12>(0, 0).copy_from(&lin.Ad);
    phi.fixed_view_mut::<12, 6>(0, FORCE)
        .copy_from(&(gamma * model.disturbance_matrix()));
    let imu = spec.imu.unwrap();
    let mut hm = SMatrix::<f64, NM, NS>::zeros();
    let mut r = SMatrix::<f64, NM, NM>::zeros();
    let jv = model.specific_force_velocity_jacobian(&xh);
    for k in 0..3 {
        hm[(k, P + k)] = 1.0;
        hm[(k, GYRO_BIAS + k)] = 1.0;
        r[(k, k)] = imu.gyro_noise_density.powi(2) * imu.rate_hz;
        for c in 0..3 {
            hm[(3 + k, U + c)] = jv[(k, c)];
        }
        hm[(3 + k, FORCE + k)] = 1.0 / model.vehicle.params.m;
        hm[(3 + k, ACCEL_BIAS + k)] = 1.0;
        r[(3 + k, 3 + k)] = imu.accel_noise_density.powi(2) * imu.rate_hz;
        hm[(6 + k, X + k)] = 1.0;
        r[(6 + k, 6 + k)] = 0.01f64.powi(2);
        hm[(9 + k, PHI + k)] = 1.0;
        r[(9 + k, 9 + k)] = 0.005f64.powi(2);
    }
    hm[(12, Z)] = 1.0;
    hm[(12, BARO_BIAS)] = 1.0;
    r[(12, 12)] = 0.01;
    let mut q = SMatrix::<f64, NS, NS>::zeros();
    for k in 0..3 {
        q[(U + k, U + k)] = settings.velocity_noise.powi(2);
        q[(P + k, P + k)] = settings.rate_noise.powi(2);
        q[(FORCE + k, FORCE + k)] = settings.force_walk.powi(2);
        q[(MOMENT + k, MOMENT + k)] = settings.moment_walk.powi(2);
        q[(GYRO_BIAS + k, GYRO_BIAS + k)] = imu.gyro_bias_walk.powi(2);
        q[(ACCEL_BIAS + k, ACCEL_BIAS + k)] = imu.accel_bias_walk.powi(2);
    }
    q[(BARO_BIAS, BARO_BIAS)] = 0.01f64.powi(2);
    q *= h;
    let prior = hexa_control::riccati::dare(&phi.transpose(), &hm.transpose(), &q, &r).unwrap();
    let s = hm * prior * hm.transpose() + r;
    let posterior = prior - prior * hm.transpose() * s.cholesky().unwrap().solve(&(hm * prior));
    let p = ekf.covariance();
    let mut worst: f64 = 0.0;
    for i in 0..NS {
        for k in 0..NS {
            let scale = (posterior[(i, i)] * posterior[(k, k)]).sqrt();
            worst = worst.max((p[(i, k)] - posterior[(i, k)]).abs() / scale);
        }
    }
    eprintln!("EKF P vs DARE posterior: worst {worst:e} of sqrt(P_ii P_kk)");
    // The slowest mode (the force against the accelerometer bias, told apart only through
    // the position) takes minutes: after 400 s the gap is 2.5e-7, after 800 s 1.2e-13,
    // round-off of the two algorithms (the EKF's series ZOH is within 1e-12 of the exact).
    assert!(worst < 1e-10, "worst relative difference {worst:e}");
    // Not trivially: the first steps are far from it.
    let fresh = Ekf::new(model, spec, settings, 0.0, &xh, th).unwrap();
    let first = (fresh.covariance() - posterior).amax();
    assert!(
        first > 1e-4,
        "the prior is not already the steady state ({first:e})"
    );
}

/// A hover filter with the RTK preset, fed the exact readings of a vehicle at rest
/// (each with its latency) for `seconds`.
fn hover_filter(seconds: f64) -> (Ekf, hexa_model::State, f64) {
    let model = Model::default();
    let spec = SensorSpec::gnss_imu(500.0);
    let (xh, th) = model.hover(Vector3::new(1.0, 2.0, 3.0), 0.0);
    let mut ekf = Ekf::new(model.clone(), spec, EkfSettings::default(), 0.0, &xh, th).unwrap();
    let sf = model
        .specific_force(&xh, &th, &Disturbance::none())
        .unwrap();
    let t = feed(&mut ekf, &spec, &xh, sf, 0.0, seconds);
    (ekf, xh, t)
}

/// Feeds exact readings of the state `x` (specific force `sf`) from `t0` for `seconds`,
/// each arriving after its latency, and asks for an estimate at every 20 ms.
fn feed(
    ekf: &mut Ekf,
    spec: &SensorSpec,
    x: &hexa_model::State,
    sf: Vector3<f64>,
    t0: f64,
    seconds: f64,
) -> f64 {
    let dt = 0.002;
    let steps = (seconds / dt).round() as usize;
    let mut in_flight: Vec<Reading> = Vec::new();
    let mut t = t0;
    for k in 1..=steps {
        t = t0 + k as f64 * dt;
        let due = |rate: f64| ((t * rate) - (t * rate).round()).abs() < 1e-6;
        let mut take = |latency: f64, what| {
            in_flight.push(Reading {
                taken: t,
                arrives: t + latency,
                what,
            })
        };
        take(
            0.0,
            Observation::Imu {
                gyro: Vector3::zeros(),
                accel: sf,
                samples: 1,
            },
        );
        if let Some(p) = spec.position {
            if due(p.rate_hz) {
                take(
                    p.latency_s,
                    Observation::Position(x.fixed_rows::<3>(X).into_owned()),
                );
            }
        }
        if let Some(h) = spec.heading {
            if due(h.rate_hz) {
                take(
                    h.latency_s,
                    Observation::Heading(x[hexa_model::layout::PSI]),
                );
            }
        }
        if let Some(b) = spec.baro {
            if due(b.rate_hz) {
                take(b.latency_s, Observation::Altitude(x[Z]));
            }
        }
        in_flight.retain(|r| {
            if r.arrives <= t + 1e-9 {
                ekf.reading(r).unwrap();
                false
            } else {
                true
            }
        });
        if k % 10 == 0 {
            ekf.estimate(t).unwrap();
        }
    }
    t
}

fn stats(ekf: &Ekf, kind: hexa_estimation::SensorKind) -> hexa_estimation::SensorStats {
    ekf.sensor_stats()
        .into_iter()
        .find(|s| s.kind == kind)
        .expect("the sensor was seen")
}

#[test]
fn the_gate_refuses_an_outlier_and_nothing_else() {
    use hexa_estimation::SensorKind;
    let (mut ekf, xh, t) = hover_filter(5.0);
    assert_eq!(stats(&ekf, SensorKind::Position).rejected, 0);
    assert_eq!(stats(&ekf, SensorKind::Imu).rejected, 0);
    // Exact readings: the 10 Hz fixes up to the 50 ms horizon behind t = 5 s, all fused.
    assert_eq!(stats(&ekf, SensorKind::Position).fused, 49);
    let before = *ekf.state();
    // A fix 1 m off, 100 σ: refused, and the estimate does not move.
    let t1 = t + 0.1;
    let mut off = xh.fixed_rows::<3>(X).into_owned();
    off[0] += 1.0;
    ekf.reading(&Reading {
        taken: t1,
        arrives: t1,
        what: Observation::Position(off),
    })
    .unwrap();
    ekf.estimate(t1 + 0.06).unwrap();
    let after_outlier = stats(&ekf, SensorKind::Position);
    assert_eq!(after_outlier.rejected, 1);
    assert!(
        (ekf.state()[X] - before[X]).abs() < 1e-9,
        "the outlier moved x"
    );
    // One 3 σ off is fused (the gate is 5 σ).
    let sigma = SensorSpec::gnss_imu(500.0).position.unwrap().sigma[0];
    let t2 = t1 + 0.1;
    let mut near = xh.fixed_rows::<3>(X).into_owned();
    near[0] += 3.0 * sigma;
    ekf.reading(&Reading {
        taken: t2,
        arrives: t2,
        what: Observation::Position(near),
    })
    .unwrap();
    ekf.estimate(t2 + 0.06).unwrap();
    let s = stats(&ekf, SensorKind::Position);
    assert_eq!((s.fused, s.rejected), (after_outlier.fused + 1, 1));
    assert!(
        ekf.state()[X] > before[X] + 1e-4,
        "a 3 σ fix pulls the estimate"
    );
}

#[test]
fn readings_later_than_the_horizon_are_counted_and_dropped() {
    use hexa_estimation::SensorKind;
    let (mut ekf, xh, t) = hover_filter(1.0);
    // The RTK preset's largest latency is 50 ms: the horizon is 50 ms behind.
    assert!((ekf.horizon() - 0.05).abs() < 1e-12);
    let old = t - 0.2;
    ekf.reading(&Reading {
        taken: old,
        arrives: t,
        what: Observation::Position(xh.fixed_rows::<3>(X).into_owned()),
    })
    .unwrap();
    ekf.estimate(t + 0.02).unwrap();
    assert_eq!(stats(&ekf, SensorKind::Position).late, 1);
    // 500 Hz IMU samples are averaged in fives into the 100 Hz filter's readings.
    assert_eq!(ekf.step_length(), 0.01);
    let imu = stats(&ekf, SensorKind::Imu);
    let expected = ((t + 0.02 - 0.05) / 0.01).round() as usize;
    assert_eq!(
        imu.fused, expected,
        "one IMU reading per filter period up to the horizon"
    );
}

#[test]
fn rates_that_do_not_fit_are_refused_by_name() {
    let model = Model::default();
    let spec = SensorSpec::gnss_imu(500.0);
    let (x, t) = model.hover(Vector3::zeros(), 0.0);
    let bad = |rate| {
        let s = EkfSettings {
            rate_hz: Some(rate),
            ..EkfSettings::default()
        };
        Ekf::new(model.clone(), spec, s, 0.0, &x, t).unwrap_err()
    };
    let e = bad(300.0);
    assert_eq!(e.field, "estimator.rate");
    assert!(e.reason.contains("divide the IMU rate"), "{}", e.reason);
    let e = bad(20.0); // the baro's 50 Hz does not divide it
    assert!(e.reason.contains("baro"), "{}", e.reason);
    assert!(Ekf::new(
        model.clone(),
        SensorSpec::default(),
        EkfSettings::default(),
        0.0,
        &x,
        t
    )
    .is_err());
}

/// A sensor the gate refuses ten times running is taken anyway (a model error, not an
/// outlier): with the IMU exact, position fixes that jump 0.3 m and stay there are
/// refused ten times, then fused with their noise inflated; the estimate follows them
/// without a kick to the attitude (without the patience it would never take one again).
#[test]
fn a_sensor_refused_ten_times_running_is_taken_anyway() {
    use hexa_estimation::{ekf::GATE_PATIENCE, SensorKind};
    let model = Model::default();
    let mut spec = SensorSpec::gnss_imu(500.0);
    spec.velocity = None;
    let (xh, th) = model.hover(Vector3::new(1.0, 2.0, 3.0), 0.0);
    let mut ekf = Ekf::new(model.clone(), spec, EkfSettings::default(), 0.0, &xh, th).unwrap();
    let sf = model
        .specific_force(&xh, &th, &Disturbance::none())
        .unwrap();
    let t = feed(&mut ekf, &spec, &xh, sf, 0.0, 2.0);
    assert_eq!(stats(&ekf, SensorKind::Position).rejected, 0);
    let mut moved = xh;
    moved[X + 1] += 0.3;
    // The position sensor now says y + 0.3 m; the IMU still says "at rest".
    let mut fed = SensorSpec {
        heading: None,
        baro: None,
        ..spec
    };
    fed.imu = spec.imu;
    let t = feed(&mut ekf, &fed, &moved, sf, t, 3.0);
    let s = stats(&ekf, SensorKind::Position);
    assert!(
        s.rejected >= GATE_PATIENCE,
        "refused until the patience ran out: {s:?}"
    );
    assert!(s.forced >= 1, "then taken: {s:?}");
    // Not locked out: fixes get in again (11 of the 30), and the estimate has moved most of
    // the way (measured: 0.27 of 0.3 m after 3 s; the IMU, saying "at rest", holds it).
    assert!(s.fused >= 19 + 10, "{s:?}");
    assert!(
        ekf.state()[X + 1] - xh[X + 1] > 0.25,
        "the estimate follows: y = {}",
        ekf.state()[X + 1]
    );
    assert!(
        ekf.state()[PHI].abs() < 0.05,
        "no kick to the roll: {}",
        ekf.state()[PHI]
    );
    let _ = t;
    eprintln!("{s:?}; y error {:.4} m", ekf.state()[X + 1] - moved[X + 1]);
}

/// A reading from a sensor the filter was not set up with is an error the caller sees,
/// not a panic, and it changes nothing.
#[test]
fn a_reading_of_a_sensor_without_a_spec_is_an_error() {
    use hexa_estimation::{ReadingError, SensorKind};
    let model = Model::default();
    let mut spec = SensorSpec::mocap(500.0);
    spec.attitude = None;
    let (x, t) = model.hover(Vector3::new(0.0, 0.0, 2.0), 0.0);
    let mut ekf = Ekf::new(model, spec, EkfSettings::default(), 0.0, &x, t).unwrap();
    let e = ekf
        .reading(&Reading {
            taken: 0.01,
            arrives: 0.01,
            what: Observation::Attitude(Vector3::zeros()),
        })
        .unwrap_err();
    assert_eq!(e, ReadingError::UnknownSensor(SensorKind::Attitude));
    assert!(e.to_string().contains("no attitude sensor"), "{e}");
    let e = ekf
        .reading(&Reading {
            taken: f64::NAN,
            arrives: 0.01,
            what: Observation::Position(Vector3::zeros()),
        })
        .unwrap_err();
    assert_eq!(e, ReadingError::NonFiniteTime(SensorKind::Position));
    let est = ekf.estimate(0.1).unwrap();
    assert!((est.state - x).abs().max() < 1e-9);
}

/// Figures whose square overflows the covariance are refused by name, not flown into a
/// first step of infinities.
#[test]
fn absurd_sigmas_are_refused_by_name() {
    let model = Model::default();
    let (x, t) = model.hover(Vector3::zeros(), 0.0);
    let mut spec = SensorSpec::mocap(500.0);
    spec.position.as_mut().unwrap().sigma[1] = 1e300;
    let e = Ekf::new(model.clone(), spec, EkfSettings::default(), 0.0, &x, t).unwrap_err();
    assert_eq!(e.field, "sensors.position.sigma", "{e}");
    let s = EkfSettings {
        initial_sigma: [0.02, 1e300, 0.02, 0.02],
        ..EkfSettings::default()
    };
    let e = Ekf::new(model.clone(), SensorSpec::mocap(500.0), s, 0.0, &x, t).unwrap_err();
    assert_eq!(e.field, "estimator.initial_sigma", "{e}");
    let mut spec = SensorSpec::mocap(500.0);
    spec.imu.as_mut().unwrap().gyro_bias[2] = -1e300;
    let e = Ekf::new(model, spec, EkfSettings::default(), 0.0, &x, t).unwrap_err();
    assert_eq!(e.field, "sensors.imu.gyro_bias", "{e}");
}

/// The IMU samples of a period cut short by an outage are not averaged into the first
/// period after it: a sample of 100 m/s² taken just before the outage leaves no trace.
#[test]
fn an_imu_period_cut_by_an_outage_is_not_averaged_with_the_next() {
    use hexa_estimation::SensorKind;
    let model = Model::default();
    let mut spec = SensorSpec::mocap(500.0);
    spec.position = None;
    spec.attitude = None;
    let (x, t) = model.hover(Vector3::new(0.0, 0.0, 2.0), 0.0);
    let sf = model.specific_force(&x, &t, &Disturbance::none()).unwrap();
    let fly = |glitch: bool| {
        let mut ekf = Ekf::new(model.clone(), spec, EkfSettings::default(), 0.0, &x, t).unwrap();
        for k in 1..=100u32 {
            let at = f64::from(k) * 0.002;
            // Samples at 2, 4, 6 ms of the period ending at 10 ms, then none until 20 ms.
            let out = (4..=10).contains(&k);
            let accel = if glitch && k == 3 { sf * 10.0 } else { sf };
            if !out && (glitch || k > 10) {
                ekf.reading(&Reading {
                    taken: at,
                    arrives: at,
                    what: Observation::Imu {
                        gyro: Vector3::zeros(),
                        accel,
                        samples: 1,
                    },
                })
                .unwrap();
            }
        }
        ekf.estimate(0.2).unwrap();
        (stats(&ekf, SensorKind::Imu).fused, *ekf.state())
    };
    let (fused_glitch, with) = fly(true);
    let (fused_clean, without) = fly(false);
    // The cut periods (the first, and the second with no sample) give no reading.
    assert_eq!(fused_glitch, fused_clean);
    assert_eq!(
        with, without,
        "the cut period's samples leaked into a later mean"
    );
}
