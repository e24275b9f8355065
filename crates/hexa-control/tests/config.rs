//! Checked settings: every setter refuses what the problem loader refuses, naming the
//! setting as a problem file spells it.

use hexa_control::*;
use hexa_model::{State, Thrusts, NU};

fn cfg() -> MpcConfig {
    MpcConfig::new(20, 0.02, Weights::interface_defaults()).unwrap()
}

fn field(e: ConfigError) -> String {
    e.field
}

#[test]
fn mpc_config_refuses_out_of_range_values_by_name() {
    let w = Weights::<NU>::interface_defaults();
    for h in [0, MAX_HORIZON + 1] {
        assert_eq!(field(MpcConfig::new(h, 0.02, w).unwrap_err()), "horizon");
        assert_eq!(field(cfg().with_horizon(h).unwrap_err()), "horizon");
    }
    assert_eq!(
        cfg().with_horizon(MAX_HORIZON).unwrap().horizon(),
        MAX_HORIZON
    );
    for p in [0.0, -0.02, f64::NAN, f64::INFINITY] {
        assert_eq!(field(MpcConfig::new(20, p, w).unwrap_err()), "period");
    }
    for t in [0.0, -0.1, 1.5, 2.0, f64::NAN] {
        assert_eq!(field(cfg().with_max_tilt(Some(t)).unwrap_err()), "max_tilt");
    }
    assert_eq!(
        cfg().with_max_tilt(Some(1.49)).unwrap().max_tilt(),
        Some(1.49)
    );
    for s in [0.0, -1.0, f64::INFINITY] {
        assert_eq!(field(cfg().with_max_slew(Some(s)).unwrap_err()), "max_slew");
    }
    for b in [-1e-3, f64::NAN, f64::INFINITY] {
        assert_eq!(
            field(cfg().with_linearisation_reuse(b).unwrap_err()),
            "linearisation_reuse"
        );
    }
    assert_eq!(
        cfg()
            .with_linearisation_reuse(0.0)
            .unwrap()
            .linearisation_reuse(),
        0.0
    );
    let bad = QpSettings {
        eps_abs: 0.0,
        ..QpSettings::default()
    };
    assert_eq!(
        field(cfg().with_qp_settings(bad).unwrap_err()),
        "qp.eps_abs"
    );
    let bad = QpSettings {
        max_iter: 0,
        ..QpSettings::default()
    };
    assert_eq!(
        field(cfg().with_qp_settings(bad).unwrap_err()),
        "qp.max_iter"
    );
    // A refused change leaves nothing half-set: the value kept is the checked one.
    let c = cfg().with_max_tilt(Some(0.3)).unwrap();
    assert!(c.clone().with_max_tilt(Some(9.0)).is_err());
    assert_eq!(c.max_tilt(), Some(0.3));
}

#[test]
fn choosing_a_solver_brings_its_tolerances() {
    for &s in SolverKind::available() {
        let c = cfg().with_solver(s);
        assert_eq!(c.solver(), s);
        assert_eq!(*c.qp(), s.default_settings());
        assert!(c.qp().validate().is_ok());
    }
}

#[test]
fn weights_name_the_block_and_entry_that_is_wrong() {
    let mut q = *Weights::<NU>::interface_defaults().q();
    q[7] = f64::NAN; // theta, in the attitude block
    let e = Weights::<NU>::new(q, Thrusts::<NU>::repeat(0.01)).unwrap_err();
    assert_eq!(e.field, "weights.attitude");
    assert!(e.reason.starts_with("entry 2 is NaN"), "{}", e.reason);
    let e = Weights::<NU>::new(
        State::repeat(1.0),
        Thrusts::from_fn(|i, _| if i == 4 { 0.0 } else { 1.0 }),
    )
    .unwrap_err();
    assert_eq!(e.field, "weights.thrust");
    assert!(
        e.reason.contains("entry 5") && e.reason.contains("R > 0"),
        "{}",
        e.reason
    );
    let mut q = State::repeat(1.0);
    q[0] = -1.0;
    assert_eq!(
        Weights::<NU>::new(q, Thrusts::<NU>::repeat(1.0))
            .unwrap_err()
            .field,
        "weights.position"
    );
    // Q may be singular (a zero weight), R may not.
    assert!(Weights::<NU>::new(State::zeros(), Thrusts::<NU>::repeat(1e-6)).is_ok());
}

#[test]
fn open_loop_inputs_and_lqr_periods_are_checked() {
    let bad = OpenLoopInputs {
        u_p: 10.0,
        u_r: f64::NAN,
        u_y: 0.0,
        u_t: 1230.0,
    };
    assert_eq!(bad.validate().unwrap_err().field, "open_loop.u_r");
    let m = hexa_model::Model::default();
    let w = Weights::interface_defaults();
    match hover_lqr(&m, &w, 0.0, Some(0.0)) {
        Err(ControlError::Config(e)) => assert_eq!(e.field, "dt"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn setting_names_round_trip_through_serde() {
    #[derive(serde::Deserialize)]
    struct T {
        solver: SolverKind,
        kind: ControllerKind,
        linearisation: Linearisation,
    }
    for &s in SolverKind::available() {
        let text = format!(
            "solver = \"{}\"\nkind = \"open-loop\"\nlinearisation = \"previous\"",
            s.name()
        );
        let t: T = toml_from(&text);
        assert_eq!(t.solver, s);
        assert_eq!(t.kind, ControllerKind::OpenLoop);
        assert_eq!(t.kind.name(), "open-loop");
        assert_eq!(t.linearisation, Linearisation::PreviousSolution);
    }
}

fn toml_from<T: serde::de::DeserializeOwned>(text: &str) -> T {
    toml::from_str(text).unwrap()
}

/// The deadline's budget from the reference machine's cost per iteration, computed here
/// from the documented figures (docs/performance.md, "The deadline"), not read back.
#[test]
fn a_deadline_becomes_the_iterations_that_fit() {
    let base = || MpcConfig::new(20, 0.02, Weights::interface_defaults()).unwrap();
    let with = |cfg: MpcConfig, d: f64| cfg.with_deadline(Some(Deadline::new(d, None).unwrap()));
    // Riccati, N = 20: 90 + 20 × 3.6 = 162 µs; with slew bounds 130 + 20 × 8.4 = 298 µs.
    let riccati = base().with_solver(SolverKind::Riccati);
    assert_eq!(
        with(riccati.clone(), 1e-3)
            .unwrap()
            .iteration_budget()
            .unwrap(),
        Some(6)
    );
    let slew = riccati.clone().with_max_slew(Some(40.0)).unwrap();
    assert_eq!(
        with(slew, 2e-3).unwrap().iteration_budget().unwrap(),
        Some(6)
    );
    // Clarabel, N = 80: 150 + 80 × 15 = 1350 µs: one in 2 ms, none in 1 ms.
    let clarabel = base().with_horizon(80).unwrap();
    assert_eq!(
        with(clarabel.clone(), 2e-3)
            .unwrap()
            .iteration_budget()
            .unwrap(),
        Some(1)
    );
    let e = with(clarabel, 1e-3).unwrap_err();
    assert_eq!(e.field, "deadline");
    assert!(e.reason.contains("clarabel at horizon 80"), "{e}");
    // No deadline, no budget; the settings' limit cut to it.
    assert_eq!(base().iteration_budget().unwrap(), None);
    let cut = with(riccati, 1e-3).unwrap().solve_settings().unwrap();
    assert_eq!(cut.max_iter, 6);
}

/// The paper's mixer gives rotor speeds; each rotor's own k_T turns them into thrust: a
/// table whose rotors differ in k_T gets `k_T,i ω_i²`, not the shared coefficient's.
#[test]
fn the_open_loop_mixer_takes_each_rotors_thrust_coefficient() {
    let v = hexa_model::Vehicle::default();
    let mut table = String::new();
    for (i, r) in v.rotors.rotors().iter().enumerate() {
        let spin = if r.torque_per_thrust > 0.0 {
            "cw"
        } else {
            "ccw"
        };
        table += &format!(
            "[[rotors]]\nposition = [{}, {}, 0.0]\nspin = \"{spin}\"\nk_thrust = {}\n",
            r.position.x,
            r.position.y,
            v.k_thrust * (1.0 + 0.05 * i as f64)
        );
    }
    let p: hexa_model::VehicleParams = toml::from_str(&table).unwrap();
    let model = hexa_model::Model::new(hexa_model::Vehicle::<NU>::new(p).unwrap());
    let inputs = OpenLoopInputs {
        u_p: 0.0,
        u_r: 0.0,
        u_y: 0.0,
        u_t: 4000.0,
    };
    let hover = Trajectory::Hover {
        position: nalgebra::Vector3::new(0.0, 0.0, 5.0),
        yaw: 0.0,
    };
    let reference = FlatnessReference::new(hover, model.clone(), nalgebra::Vector3::zeros());
    let mixer = OpenLoopMixer::new(&model, reference, inputs).unwrap();
    let omega = 4000.0 * std::f64::consts::PI / 30.0;
    for (i, t) in mixer.thrusts().iter().enumerate() {
        let want = v.k_thrust * (1.0 + 0.05 * i as f64) * omega * omega;
        assert!(
            (t - want).abs() < 1e-12 * want,
            "rotor {}: {t} vs {want}",
            i + 1
        );
    }
}
