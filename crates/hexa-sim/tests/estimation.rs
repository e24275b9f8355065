//! The estimator in the loop, against independent references: Bar-Shalom's consistency
//! tests (NEES and NIS over seeded Monte Carlo runs whose truth follows the filter's own
//! noise model), the accelerometer against central differences of the plant's states,
//! and late measurements fused when taken against fused on arrival.

use std::collections::VecDeque;

use hexa_control::{Controller, FlatnessReference, LqrController, Trajectory, Weights};
use hexa_estimation::{ekf::NS, Ekf, EkfSettings, Estimator, Reading, SensorKind, SensorSpec};
use hexa_model::{Actuator, Integrator, Model};
use hexa_sim::{plant::Plant, turbulence::Dryden, Sensors, SimulatedSensors};
use nalgebra::{SVector, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The filter's tuning in these runs, and the truth's noise: white angular acceleration
/// on the rates, random walks of the body force and moment (the filter's model exactly;
/// no white force, which the accelerometer would feel and the model could not explain).
fn settings() -> EkfSettings {
    EkfSettings {
        // No white force in the truth: the filter's least (it must be positive).
        velocity_noise: 1e-5,
        rate_noise: 0.01,
        force_walk: 0.2,
        moment_walk: 0.005,
        ..EkfSettings::default()
    }
}

struct Past {
    t: f64,
    truth: SVector<f64, NS>,
}

/// How the commands reach the rotors in a run: every `every` plant steps (2 ms), acting
/// `delay` plant steps after they are sent (the filter told so).
#[derive(Clone, Copy)]
struct Actuation {
    every: usize,
    delay: usize,
}

/// At 50 Hz, acting at once: every command change at a filter period's start.
const ALIGNED: Actuation = Actuation {
    every: 10,
    delay: 0,
};

/// Per control step, the NEES of the full 25-state fused estimate against the truth at
/// its time, of one run; and the filter's sensor statistics at the end.
fn run(
    spec: SensorSpec,
    trajectory: &Trajectory,
    seed: u64,
    seconds: f64,
    act: Actuation,
) -> (Vec<f64>, Vec<hexa_estimation::SensorStats>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut n = || -> f64 { StandardNormal.sample(&mut rng) };
    let model = Model::default();
    let st = settings();
    let mut spec = spec;
    let mut imu = spec.imu.unwrap();
    imu.gyro_bias = Vector3::new(n(), n(), n()) * imu.gyro_bias_sigma;
    imu.accel_bias = Vector3::new(n(), n(), n()) * imu.accel_bias_sigma;
    spec.imu = Some(imu);
    let start = trajectory.sample(0.0).pos[0];
    let (x0, hover) = model.hover(start, 0.0);
    let mut plant = Plant::new(model.clone(), Integrator::Rk4, x0, Dryden::new(0.0, seed));
    let [sf, sm] = st.initial_disturbance_sigma;
    let mut force = Vector3::new(n(), n(), n()) * sf;
    let mut moment = Vector3::new(n(), n(), n()) * sm;
    // The filter's prior of the barometer's bias (whether or not there is one).
    let baro_sigma0 = spec.baro.map_or(1e-3, |b| 10.0 * b.sigma);
    let mut sensors = SimulatedSensors::new(spec, seed).with_baro_bias(baro_sigma0 * n());
    let mut x_est = x0;
    for (i, v) in x_est.iter_mut().enumerate() {
        *v += st.initial_sigma[i / 3] * n();
    }
    let dt = 0.002;
    let period = act.every as f64 * dt;
    let p = &model.vehicle.params;
    let actuator =
        Actuator::immediate(p.t_min, p.t_max, 1.0 / period).with_delay(act.delay as f64 * dt);
    let mut ekf = Ekf::new(model.clone(), spec, st, 0.0, &x_est, hover)
        .unwrap()
        .with_actuator(actuator)
        .unwrap();
    let reference = FlatnessReference::new(trajectory.clone(), model.clone(), Vector3::zeros());
    let mut lqr =
        LqrController::new(&model, reference, &Weights::interface_defaults(), period).unwrap();
    // Commands sent and not yet acting, with the plant step they act from.
    let mut sent: VecDeque<(usize, hexa_model::Thrusts)> = VecDeque::new();
    let inertia = model.vehicle.inertia;
    let mut in_flight: Vec<Reading> = Vec::new();
    let mut past: VecDeque<Past> = VecDeque::new();
    let mut nees = Vec::new();
    let truth =
        |plant: &Plant, force: &Vector3<f64>, moment: &Vector3<f64>, sensors: &SimulatedSensors| {
            let (bg, ba, bb) = sensors.biases();
            let mut v = SVector::<f64, NS>::zeros();
            v.fixed_rows_mut::<12>(0).copy_from(&plant.x);
            v.fixed_rows_mut::<3>(12).copy_from(force);
            v.fixed_rows_mut::<3>(15).copy_from(moment);
            v.fixed_rows_mut::<3>(18).copy_from(&bg);
            v.fixed_rows_mut::<3>(21).copy_from(&ba);
            v[24] = bb;
            v
        };
    let steps = (seconds / dt).round() as usize;
    let mut command = hover;
    let deliver = |t: f64, in_flight: &mut Vec<Reading>, ekf: &mut Ekf| {
        in_flight.retain(|r| {
            if r.arrives <= t + 1e-9 {
                ekf.reading(r).unwrap();
                false
            } else {
                true
            }
        });
    };
    sensors.sample(0.0, &plant, &mut |r| in_flight.push(r));
    deliver(0.0, &mut in_flight, &mut ekf);
    past.push_back(Past {
        t: 0.0,
        truth: truth(&plant, &force, &moment, &sensors),
    });
    for k in 0..steps {
        let t = k as f64 * dt;
        if k % act.every == 0 {
            let est = ekf.estimate(t).expect("the filter has an estimate");
            let fused_t = ekf.time();
            let then = past
                .iter()
                .find(|p| (p.t - fused_t).abs() < 0.5 * dt)
                .expect("truth kept");
            let mut e = ekf.state() - then.truth;
            e[hexa_model::layout::PSI] = hexa_model::wrap_angle(e[hexa_model::layout::PSI]);
            let ch = ekf.covariance().cholesky().expect("P positive definite");
            nees.push(e.dot(&ch.solve(&e)));
            let u = lqr.step(t, &est.state).unwrap().thrusts;
            ekf.command(t, &u);
            sent.push_back((k + act.delay, u));
        }
        while sent.front().is_some_and(|s| s.0 <= k) {
            command = sent.pop_front().expect("a command").1;
        }
        // The truth's noise, as the filter models it.
        force += Vector3::new(n(), n(), n()) * (st.force_walk * dt.sqrt());
        moment += Vector3::new(n(), n(), n()) * (st.moment_walk * dt.sqrt());
        let white =
            Vector3::new(n(), n(), n()).component_mul(&inertia) * (st.rate_noise / dt.sqrt());
        plant.force_b = force;
        plant.moment_b = moment + white;
        plant.step(&command, dt).unwrap();
        let ts = (k + 1) as f64 * dt;
        sensors.sample(ts, &plant, &mut |r| in_flight.push(r));
        deliver(ts, &mut in_flight, &mut ekf);
        past.push_back(Past {
            t: ts,
            truth: truth(&plant, &force, &moment, &sensors),
        });
        if past.len() > 200 {
            past.pop_front();
        }
    }
    (nees, ekf.sensor_stats())
}

/// The two-sided 95 % interval of the mean of `m` χ²(n) draws (Wilson–Hilferty, ample
/// at m n in the hundreds).
fn chi2_mean_bounds(n: usize, m: usize) -> (f64, f64) {
    let k = (n * m) as f64;
    let q = |z: f64| k * (1.0 - 2.0 / (9.0 * k) + z * (2.0 / (9.0 * k)).sqrt()).powi(3) / m as f64;
    (q(-1.959964), q(1.959964))
}

/// What a case must show: the mean NEES within `nees_within` of n (relative) and the
/// per-step mean inside its 95 % interval on at least `inside` of the steps.
struct Expect {
    nees_within: f64,
    inside: f64,
    actuation: Actuation,
}

fn consistency(spec: fn(f64) -> SensorSpec, trajectory: Trajectory, what: &str, expect: Expect) {
    let runs = 100;
    let seconds = 4.0;
    let results: Vec<_> = (0..runs)
        .map(|r| {
            run(
                spec(500.0),
                &trajectory,
                1000 + r,
                seconds,
                expect.actuation,
            )
        })
        .collect();
    let steps = results[0].0.len();
    let (lo, hi) = chi2_mean_bounds(NS, runs as usize);
    let mut inside = 0;
    let mut overall = 0.0;
    for k in 0..steps {
        let mean = results.iter().map(|r| r.0[k]).sum::<f64>() / runs as f64;
        overall += mean / steps as f64;
        inside += usize::from(mean >= lo && mean <= hi);
    }
    let fraction = inside as f64 / steps as f64;
    eprintln!(
        "{what}: mean NEES {overall:.2} (n = {NS}), {:.0} % of steps inside [{lo:.2}, {hi:.2}]",
        fraction * 100.0
    );
    for kind in SensorKind::ALL {
        let (mut sum, mut count) = (0.0, 0);
        let mut rejected = 0;
        for r in &results {
            if let Some(s) = r.1.iter().find(|s| s.kind == kind) {
                sum += s.nis_sum;
                count += s.fused;
                rejected += s.rejected;
            }
        }
        if count == 0 {
            continue;
        }
        let mean = sum / count as f64;
        let dof = kind.dim() as f64;
        eprintln!(
            "{what}: {} mean NIS {mean:.3} (dof {dof}), {count} readings, {rejected} refused",
            kind.name()
        );
        // Thousands of readings: the 95 % interval of their mean is within 2 % of the
        // dimension. Measured: the fixes within 1 %, the IMU 3.5 % low (the one
        // approximation, five samples averaged into each 100 Hz reading); asked: 5 %, which
        // a sensor σ mis-set by 3 % fails.
        assert!(
            (mean / dof - 1.0).abs() < 0.05,
            "{what}: {} NIS {mean} for {dof} dof",
            kind.name()
        );
    }
    // The margins of each case are at its call; a filter whose process noise is off by a
    // factor of two fails both.
    assert!(
        fraction >= expect.inside,
        "{what}: only {:.0} % of steps inside the NEES bounds (asked {:.0} %)",
        fraction * 100.0,
        expect.inside * 100.0
    );
    assert!(
        (overall / NS as f64 - 1.0).abs() < expect.nees_within,
        "{what}: mean NEES {overall} (asked within {} of {NS})",
        expect.nees_within
    );
}

fn figure8() -> Trajectory {
    Trajectory::Figure8 {
        center: Vector3::new(0.0, 0.0, 5.0),
        size: [3.0, 1.5],
        period: 12.0,
        yaw: 0.0,
    }
}

fn hover() -> Trajectory {
    Trajectory::Hover {
        position: Vector3::new(0.0, 0.0, 5.0),
        yaw: 0.3,
    }
}

/// Motion capture: measured (100 runs) mean NEES 23.51 and 23.45 of 25, 6 % conservative
/// (the IMU's NIS is 3.5 % low: the averaged reading's error covariance is modelled to
/// first order in the period), so the per-step mean sits at its interval's lower edge,
/// inside on 40 and 42 % of the steps. Asked: within 7.5 % of n, inside on 33 %.
const MOCAP: Expect = Expect {
    nees_within: 0.075,
    inside: 0.33,
    actuation: ALIGNED,
};

/// RTK GNSS: measured mean NEES 24.11 and 24.08 of 25 (3.6 % low), inside on 84 and
/// 82 % of the steps. Asked: within 5 %, inside on 75 %.
const GNSS: Expect = Expect {
    nees_within: 0.05,
    inside: 0.75,
    actuation: ALIGNED,
};

#[test]
fn the_filter_is_consistent_hovering_with_motion_capture() {
    consistency(SensorSpec::mocap, hover(), "hover/mocap", MOCAP);
}

#[test]
fn the_filter_is_consistent_on_the_figure8_with_motion_capture() {
    consistency(SensorSpec::mocap, figure8(), "figure8/mocap", MOCAP);
}

#[test]
fn the_filter_is_consistent_hovering_with_rtk_gnss() {
    consistency(SensorSpec::gnss_imu, hover(), "hover/gnss", GNSS);
}

#[test]
fn the_filter_is_consistent_on_the_figure8_with_rtk_gnss() {
    consistency(SensorSpec::gnss_imu, figure8(), "figure8/gnss", GNSS);
}

/// Commands at 62.5 Hz acting 4 ms after they are sent: they change inside the filter's
/// 10 ms periods, and the filter reads the thrust that acted from its actuation timeline.
/// The same figures as the aligned cases (measured in the comment of each), the same
/// margins.
#[test]
fn the_filter_is_consistent_when_commands_change_inside_its_periods() {
    let odd = Actuation { every: 8, delay: 2 };
    consistency(
        SensorSpec::gnss_imu,
        figure8(),
        "figure8/gnss, 62.5 Hz, 4 ms",
        Expect {
            actuation: odd,
            ..GNSS
        },
    );
    consistency(
        SensorSpec::mocap,
        figure8(),
        "figure8/mocap, 62.5 Hz, 4 ms",
        Expect {
            actuation: odd,
            ..MOCAP
        },
    );
}

/// The accelerometer's truth on a flown figure-8 (quadratic drag, wind, a body force)
/// against the motion itself: the body-frame acceleration `Rᵀ d(R V)/dt` by central
/// differences of the integrated states, minus gravity in B.
#[test]
fn the_accelerometer_reads_the_motion_minus_gravity_on_the_figure8() {
    let mut p = hexa_model::VehicleParams::default();
    p.drag_area = [0.1, 0.1, 0.15];
    let model: Model = Model::new(hexa_model::Vehicle::new(p).unwrap());
    let traj = figure8();
    let reference =
        FlatnessReference::new(traj.clone(), model.clone(), Vector3::new(2.0, 0.0, 0.0));
    let mut lqr =
        LqrController::new(&model, reference, &Weights::interface_defaults(), 0.02).unwrap();
    let x0 = model.hover(traj.sample(0.0).pos[0], 0.0).0;
    let mut plant = Plant::new(model.clone(), Integrator::Rk4, x0, Dryden::new(0.0, 1));
    plant.mean_wind_e = Vector3::new(2.0, 0.0, 0.0);
    plant.force_b = Vector3::new(0.3, -0.2, 0.5);
    let dt = 1e-4;
    let mut command = lqr.step(0.0, &plant.x).unwrap().thrusts;
    let g = model.vehicle.params.g;
    let mut worst: f64 = 0.0;
    let mut compared = 0;
    for k in 0..60_000 {
        let t = k as f64 * dt;
        if k % 200 == 0 {
            command = lqr.step(t, &plant.x).unwrap().thrusts;
        }
        plant.step(&command, dt).unwrap();
        // Central differences about the step after, away from the command changes.
        if k % 200 == 100 {
            let before = plant.velocity_e();
            let mid = {
                let mut m = plant.clone();
                m.step(&command, dt).unwrap();
                m
            };
            let mut after = mid.clone();
            after.step(&command, dt).unwrap();
            let a_e = (after.velocity_e() - before) / (2.0 * dt);
            let r = hexa_model::dynamics::rotation(&hexa_model::euler(&mid.x));
            let expect = r.transpose() * (a_e + Vector3::new(0.0, 0.0, g));
            worst = worst.max((mid.specific_force().unwrap() - expect).amax());
            compared += 1;
        }
    }
    eprintln!("specific force vs central differences: worst {worst:e} m/s² over {compared} points");
    assert!(compared > 250);
    // Central differences of step 1e-4 s: error ~ jerk·dt²/6, far below 1e-5 m/s².
    assert!(worst < 1e-5, "worst {worst:e}");
}

/// One lap of the figure-8 on RTK GNSS whose fixes arrive `latency` s late, fused as
/// `fusion` says; the summary's estimation figures.
fn lap_with_latency(latency: f64, fusion: &str) -> hexa_sim::EstimationSummary {
    let text = format!(
        r#"
[sim]
duration = 12.0
[trajectory]
kind = "figure8"
center = [0.0, 0.0, 5.0]
size = [3.0, 1.5]
period = 12.0
[controller]
kind = "mpc"
solver = "riccati"
[disturbance]
wind = [2.0, 0.0, 0.0]
turbulence = 0.2
[sensors]
preset = "gnss_imu"
seed = 11
[sensors.position]
latency = {latency}
[sensors.velocity]
latency = {latency}
[sensors.heading]
latency = {latency}
[estimator]
fusion = "{fusion}"
"#
    );
    let p = hexa_sim::parse("late.toml", &text, "late").unwrap();
    let out = p.run(&mut |_, _| {}).unwrap();
    assert!(!out.summary.diverged, "{:?}", out.summary.diverged_reason);
    out.summary.estimation.unwrap()
}

/// PX4's delayed-horizon fusion: 50 ms late fixes fused when they were taken estimate
/// the state almost as well as fixes without latency, and fusing them on arrival, as if
/// just taken, is several times worse (the vehicle moves 5 cm in 50 ms here).
#[test]
fn late_fixes_fused_when_taken_match_no_latency_and_beat_fusing_on_arrival() {
    let none = lap_with_latency(0.0, "when_taken");
    let taken = lap_with_latency(0.05, "when_taken");
    let arrival = lap_with_latency(0.05, "on_arrival");
    eprintln!(
        "position estimation error rms: latency 0 {:.4} m, 50 ms fused when taken {:.4} m, on arrival {:.4} m",
        none.rms_position_error_m, taken.rms_position_error_m, arrival.rms_position_error_m
    );
    assert!(
        none.horizon_s < 0.03 && (taken.horizon_s - 0.05).abs() < 0.011,
        "{} {}",
        none.horizon_s,
        taken.horizon_s
    );
    assert!(taken.rms_position_error_m < 1.3 * none.rms_position_error_m);
    assert!(arrival.rms_position_error_m > 2.0 * taken.rms_position_error_m);
}

/// Three seconds without GNSS (`figure8_gnss_outage.toml`): the filter flies on the IMU,
/// heading and barometer, says its position grows uncertain, and settles again on the
/// first fixes back; 30 position and 30 velocity fixes fewer are fused.
#[test]
fn a_gnss_outage_grows_the_position_sigma_and_the_fixes_that_return_shrink_it() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../problems");
    let with = hexa_sim::load(&dir.join("figure8_gnss_outage.toml"))
        .unwrap()
        .run(&mut |_, _| {})
        .unwrap();
    let without = hexa_sim::load(&dir.join("figure8_gnss.toml"))
        .unwrap()
        .run(&mut |_, _| {})
        .unwrap();
    assert!(!with.summary.diverged);
    let sigma_at = |t: f64| {
        let r = with.rows.iter().find(|r| (r.t - t).abs() < 1e-9).unwrap();
        let e = r.estimate.unwrap();
        (e.sigma[0] * e.sigma[0] + e.sigma[1] * e.sigma[1]).sqrt()
    };
    let (before, end, after) = (sigma_at(7.9), sigma_at(10.98), sigma_at(12.0));
    eprintln!("horizontal position σ: {before:.4} m before, {end:.4} m after 3 s of outage, {after:.4} m 1 s after");
    assert!(end > 5.0 * before, "σ grows: {before} → {end}");
    assert!(after < 2.0 * before, "σ shrinks again: {after}");
    let fused = |o: &hexa_sim::RunOutput, s: &str| {
        o.summary
            .estimation
            .as_ref()
            .unwrap()
            .sensors
            .iter()
            .find(|x| x.sensor == s)
            .unwrap()
            .fused
    };
    assert_eq!(fused(&without, "position") - fused(&with, "position"), 30);
    assert_eq!(fused(&without, "velocity") - fused(&with, "velocity"), 30);
    assert_eq!(fused(&without, "baro"), fused(&with, "baro"));
}

/// The estimator's force is judged against what its own model lacks: a controller that
/// believes the vehicle 20 % heavier needs `F_z = (m_model − m_plant) g` in hover, the
/// closed form, and the EKF finds it. Judged against the plant's loads alone (none here)
/// the same correct estimate would read as an 8 N error.
#[test]
fn a_mass_error_is_a_disturbance_the_filter_estimates_not_an_error() {
    let text = r#"
[sim]
duration = 6.0
[trajectory]
kind = "hover"
position = [0.0, 0.0, 5.0]
[controller]
solver = "riccati"
[controller.vehicle]
m = 4.8
[sensors]
preset = "mocap"
"#;
    let p = hexa_sim::parse("heavy.toml", text, "heavy").unwrap();
    let out = p.run(&mut |_, _| {}).unwrap();
    assert!(!out.summary.diverged, "{:?}", out.summary.diverged_reason);
    let expected = (4.8 - 4.0) * 9.806;
    let settled: Vec<_> = out.rows.iter().filter(|r| r.t >= 4.0).collect();
    assert!(!settled.is_empty());
    let mean = |f: &dyn Fn(&hexa_sim::EstimateRow) -> f64| {
        settled
            .iter()
            .map(|r| f(r.estimate.as_ref().unwrap()))
            .sum::<f64>()
            / settled.len() as f64
    };
    // The lumped force follows the thrust, which the controller moves by ±2 % against the
    // sensors' noise; on average over the last 2 s it is the closed form (seen: 1.1e-3 N
    // off; 1e-2 N allowed).
    let lumped = mean(&|e| e.disturbance_truth[2]);
    assert!(
        (lumped - expected).abs() < 1e-2,
        "mean lumped F_z {lumped} N, closed form {expected} N"
    );
    // The filter finds it (seen: 0.036 N below, 0.5 %; 1 % allowed), and follows it step
    // by step (seen: rms 0.05 N; 0.1 N allowed), where against the plant's loads alone
    // (zero) the same estimate would be 7.8 N wrong.
    let estimated = mean(&|e| e.disturbance[2]);
    assert!(
        (estimated - expected).abs() < 0.01 * expected,
        "mean estimated F_z {estimated} N, closed form {expected} N"
    );
    let rms = mean(&|e| (e.disturbance[2] - e.disturbance_truth[2]).powi(2)).sqrt();
    assert!(rms < 0.1, "rms of estimated − lumped F_z {rms} N");
}
