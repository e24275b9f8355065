//! The closed loop on the full nonlinear plant: targets, determinism, failures, the
//! paper's scenario against a closed form, and the turbulence's statistics.

use std::path::PathBuf;

use hexa_control::ControllerKind;
use hexa_sim::turbulence::{low_altitude, Dryden};
use hexa_sim::{load, Problem};
use nalgebra::Vector3;

fn problem(name: &str) -> Problem {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../problems/{name}.toml"));
    load(&path).unwrap_or_else(|e| panic!("{e}"))
}

fn fly(p: &Problem) -> hexa_sim::RunOutput {
    p.run(&mut |_, _| {}).unwrap()
}

#[test]
fn figure8_mpc_meets_its_target_and_beats_the_lqr() {
    let p = problem("figure8");
    let mpc = fly(&p).summary;
    let pl = p.clone().with_controller_kind(ControllerKind::Lqr).unwrap();
    let lqr = fly(&pl).summary;
    for s in [&mpc, &lqr] {
        assert!(!s.diverged, "{s:?}");
        assert_eq!(s.steps, 1200);
    }
    assert_eq!(mpc.qp_failures, 0);
    assert!(
        mpc.rms_position_error_m <= 0.07,
        "MPC rms {}",
        mpc.rms_position_error_m
    );
    assert!(
        lqr.rms_position_error_m < 0.15,
        "LQR rms {}",
        lqr.rms_position_error_m
    );
    assert!(
        mpc.rms_position_error_m <= lqr.rms_position_error_m,
        "{} > {}",
        mpc.rms_position_error_m,
        lqr.rms_position_error_m
    );
    // The second lap: disturbance rejection once the start-up transient has gone.
    assert!(mpc.rms_position_error_last_lap_m.unwrap() < 0.01);
}

fn without_timing(rows: &[hexa_sim::LogRow]) -> Vec<Vec<f64>> {
    // The measured times end the row.
    let n = hexa_sim::log_header(hexa_model::NU).len() - hexa_sim::TIMED_COLUMNS.len();
    rows.iter().map(|r| r.values()[..n].to_vec()).collect()
}

#[test]
fn same_seed_same_log_other_seed_other_log() {
    let p = problem("hover_wind").with_duration(2.0).unwrap();
    let a = fly(&p);
    let b = fly(&p);
    assert_eq!(without_timing(&a.rows), without_timing(&b.rows));
    let seed = p.scenario().disturbance().seed;
    let c = fly(&p.with_seed(seed + 1));
    assert_ne!(without_timing(&a.rows), without_timing(&c.rows));
}

#[test]
fn rotor_failure_run_finishes_in_the_air() {
    let p = problem("rotor_failure");
    let out = fly(&p);
    let s = &out.summary;
    assert!(!s.diverged, "{s:?}");
    assert!(s.min_altitude_m > 4.0, "{s:?}");
    assert_eq!(s.steps, 1200);
    // After the failure rotor 3 gives nothing: the plan itself respects its zero bound
    // (checked before the command is clipped to the limits), on every step from the QP.
    let mut checked = 0;
    let mut mpc = hexa_control::Inspected::new(p.build_mpc().unwrap(), |mpc, o| {
        if o.t >= 8.0 {
            assert!(o.stats.fallback.is_none(), "t={}: {:?}", o.t, o.stats);
            let (_, plan_u) = mpc.plan();
            for (k, u) in plan_u.iter().enumerate() {
                assert!(
                    u[2].abs() < 1e-6,
                    "t={} stage {k}: planned T3={}",
                    o.t,
                    u[2]
                );
            }
            checked += 1;
        }
    });
    let again = p.run_with(&mut mpc, &mut |_, _| {}).unwrap();
    drop(mpc);
    assert_eq!(checked, 800);
    assert_eq!(without_timing(&again.rows), without_timing(&out.rows));
}

#[test]
fn paper_scenario_falls_as_the_closed_form_says() {
    // With u_T = 1230 rpm every rotor gives k_T ω² ≈ 0.50 N: the vehicle accelerates
    // down at g − ΣT/m (drag at these speeds changes the time by well under a step).
    let p = problem("paper_fig3");
    let out = fly(&p);
    let s = &out.summary;
    assert!(s.diverged);
    assert!(
        matches!(
            s.diverged_reason,
            Some(hexa_sim::ExitReason::Envelope {
                limit: hexa_sim::Envelope::Ground(_),
                ..
            })
        ),
        "{:?}",
        s.diverged_reason
    );
    let v = p.scenario().vehicle();
    let omega = 1230.0 * std::f64::consts::PI / 30.0;
    // The paper's mixer adds ±u_p to some rotors; the sum of thrusts is what matters.
    let w = hexa_model::paper_mixer(10.0, 0.0, 0.0, 1230.0);
    let total: f64 = w
        .iter()
        .map(|wi| v.thrust_from_speed(wi * std::f64::consts::PI / 30.0))
        .sum();
    assert!((v.thrust_from_speed(omega) * 6.0 - 3.0).abs() < 0.05);
    let a = v.params.g - total / v.params.m;
    let t_hit = (2.0 * 5.0 / a).sqrt();
    let t_end = out.rows.last().unwrap().t + 0.05;
    assert!(
        (t_end - t_hit).abs() <= 0.05 + 1e-9,
        "hit at {t_end} s, closed form {t_hit} s"
    );
}

#[test]
fn dryden_turbulence_has_the_intensity_asked_for() {
    let sigma = 1.0;
    let mut d = Dryden::new(sigma, 42);
    let dt = 0.01;
    let z = 20.0;
    // At 20 m/s the longest time constant L_u/V is about 6 s, so 4000 s of samples hold
    // some 700 correlation times: the sample std is then within a few per cent of σ and
    // the sample mean within about 0.05 σ of zero (bounds below at 2-4 standard errors).
    let mean = Vector3::new(20.0, 0.0, 0.0);
    let n = 400_000;
    let (mut s2, mut mean_acc) = (Vector3::zeros(), Vector3::zeros());
    for _ in 0..n {
        let g = d.step(dt, z, 20.0, &mean);
        s2 += g.component_mul(&g);
        mean_acc += g;
    }
    let std = (s2 / n as f64).map(f64::sqrt);
    let (_, sig) = low_altitude(z, sigma);
    for i in 0..3 {
        let rel = (std[i] - sig[i]).abs() / sig[i];
        assert!(rel < 0.1, "axis {i}: std {} vs {}", std[i], sig[i]);
        assert!(
            (mean_acc[i] / n as f64).abs() < 0.2 * sig[i],
            "axis {i}: mean {}",
            mean_acc[i] / n as f64
        );
    }
    // Off means off.
    let mut calm = Dryden::new(0.0, 1);
    assert_eq!(calm.step(dt, z, 5.0, &mean), Vector3::zeros());
}

#[test]
fn model_mismatch_degrades_tracking_without_losing_the_vehicle() {
    let nominal = fly(&problem("figure8")).summary;
    let p = problem("model_mismatch");
    assert!((p.controller_vehicle().params.m - 4.8).abs() < 1e-12);
    assert!((p.scenario().vehicle().params.m - 4.0).abs() < 1e-12);
    let s = fly(&p).summary;
    assert!(!s.diverged, "{s:?}");
    // A heavier believed mass is a constant thrust surplus: an altitude offset the
    // controller, without integral action, does not remove.
    let lap = s.rms_position_error_last_lap_m.unwrap();
    assert!(
        lap > 10.0 * nominal.rms_position_error_last_lap_m.unwrap(),
        "{lap}"
    );
    assert!(lap < 0.2, "{lap}");
}

#[test]
fn controller_vehicle_overrides_only_the_keys_it_names() {
    let text = "[sim]\nduration = 1.0\n[trajectory]\nkind = \"hover\"\nposition = [0.0, 0.0, 2.0]\n\
                [vehicle]\nm = 5.0\ndrag_area = [0.1, 0.1, 0.1]\n[controller.vehicle]\njz = 7.5e-3\n";
    let p = hexa_sim::parse("x.toml", text, "x").unwrap();
    assert_eq!(p.controller_vehicle().params.m, 5.0);
    assert_eq!(p.controller_vehicle().params.drag_area, [0.1; 3]);
    assert_eq!(p.controller_vehicle().params.jz, 7.5e-3);
    assert_eq!(p.scenario().vehicle().params.jz, 7.1e-3);
}

/// The loop's stages are the ones given: sensors that read the altitude 0.1 m high make
/// the controller hold the measured altitude on the reference, so the true altitude settles
/// 0.1 m low; an estimator that knows the offset removes it; a recorder sees every step.
#[test]
fn sensors_estimator_and_recorder_are_the_ones_given() {
    use hexa_estimation::{Estimate, Observation};
    use hexa_model::layout::Z;
    use hexa_sim::{Estimator, Reading, Recorder, Sensors, Simulation, StepRecord};
    struct HighAltimeter;
    impl Sensors for HighAltimeter {
        fn sample(&mut self, t: f64, plant: &hexa_sim::plant::Plant, out: &mut dyn FnMut(Reading)) {
            let mut x = plant.x;
            x[Z] += 0.1;
            out(Reading {
                taken: t,
                arrives: t,
                what: Observation::State(x),
            });
        }
    }
    #[derive(Default)]
    struct KnowsTheOffset(Option<hexa_model::State>);
    impl Estimator for KnowsTheOffset {
        fn reading(&mut self, r: &Reading) -> Result<(), hexa_estimation::ReadingError> {
            if let Observation::State(mut x) = r.what {
                x[Z] -= 0.1;
                self.0 = Some(x);
            }
            Ok(())
        }
        fn command(&mut self, _: f64, _: &hexa_model::Thrusts) {}
        fn estimate(&mut self, _: f64) -> Option<Estimate> {
            self.0.map(|state| Estimate {
                state,
                disturbance: None,
                fused: None,
            })
        }
    }
    #[derive(Default)]
    struct Count(usize, f64);
    impl Recorder for Count {
        fn record(&mut self, s: &StepRecord<'_>) {
            self.0 += 1;
            self.1 = s.estimate[Z] - s.truth[Z];
        }
    }
    let p = problem("hover_wind").with_duration(3.0).unwrap();
    let sc = p
        .scenario()
        .clone()
        .with_disturbance(hexa_sim::DisturbanceSettings::default())
        .unwrap();
    let z_ref = p.trajectory().sample(3.0).pos[0].z;
    let final_z = |sensors: Box<dyn Sensors>, est: Option<KnowsTheOffset>| {
        let mut ctl = p.build_controller().unwrap();
        let mut sim = Simulation::new(&sc, ctl.as_mut()).unwrap();
        sim = sim.with_sensors(sensors);
        if let Some(e) = est {
            sim = sim.with_estimator(e);
        }
        sim.run(&mut |_, _| {}).rows.last().unwrap().x[Z]
    };
    let biased = final_z(Box::new(HighAltimeter), None);
    assert!(
        (biased - (z_ref - 0.1)).abs() < 1e-3,
        "{biased} vs {}",
        z_ref - 0.1
    );
    let corrected = final_z(Box::new(HighAltimeter), Some(KnowsTheOffset::default()));
    assert!((corrected - z_ref).abs() < 1e-3, "{corrected} vs {z_ref}");
    let mut ctl = p.build_controller().unwrap();
    let mut count = Count::default();
    let end = Simulation::new(&sc, ctl.as_mut())
        .unwrap()
        .with_sensors(HighAltimeter)
        .fly(&mut count, &mut |_, _| {});
    assert!(end.exit.is_none());
    assert_eq!(count.0, sc.control_steps());
    assert!((count.1 - 0.1).abs() < 1e-12);
}
