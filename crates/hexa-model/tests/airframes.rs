//! The airframes against closed forms written from their geometry: each preset's hover
//! thrusts, the canted hexacopter's yaw and lateral authority, the coaxial pairs' moments,
//! a rotor table transcribing docs/model.md's giving its wrench map bit for bit, and the
//! errors a bad table gets.

use hexa_model::layout::*;
use hexa_model::*;
use nalgebra::Vector3;

fn vehicle(toml_text: &str) -> Vehicle {
    let p: VehicleParams = toml::from_str(toml_text).unwrap();
    Vehicle::new(p).unwrap()
}

fn refused(toml_text: &str) -> String {
    let p: VehicleParams = toml::from_str(toml_text).unwrap();
    Vehicle::new(p).unwrap_err().to_string()
}

/// docs/model.md's rotor table, written as a problem file's `[[vehicle.rotors]]`.
const MODEL_MD_TABLE: &str = r#"
[[rotors]]
position = [-0.36, 0.0, 0.0]
spin = "cw"
[[rotors]]
position = [0.36, 0.0, 0.0]
spin = "ccw"
[[rotors]]
position = [-0.18, 0.31176914536239786, 0.0]
spin = "ccw"
[[rotors]]
position = [0.18, -0.31176914536239786, 0.0]
spin = "cw"
[[rotors]]
position = [-0.18, -0.31176914536239786, 0.0]
spin = "ccw"
[[rotors]]
position = [0.18, 0.31176914536239786, 0.0]
spin = "cw"
"#;

#[test]
fn the_model_md_table_is_the_default_bit_for_bit() {
    let default = Vehicle::default();
    let table = vehicle(MODEL_MD_TABLE);
    assert_eq!(
        0.36 * 3f64.sqrt() / 2.0,
        0.31176914536239786,
        "the table's y entries are (√3/2) l"
    );
    assert_eq!(table.rotors.wrench_map(), default.rotors.wrench_map());
    assert_eq!(Model::new(table.clone()).b(), Model::default().b());
    assert_eq!(table.hover_thrusts(), default.hover_thrusts());
    // And naming the preset is the default.
    let named = vehicle("airframe = \"hexa\"");
    assert_eq!(named.rotors, default.rotors);
    assert!(!default.rotors.lateral());
}

/// Hover against a closed form per preset: equal thrusts `m g / (n_eff cos c)` where the
/// efficiencies and the cant shrink the lift per rotor, and f = 0 there (forces and
/// moments balanced, checked by the model's own equations, to rounding).
#[test]
fn each_preset_hovers_on_its_closed_form_thrusts() {
    let p = VehicleParams::default();
    let weight = p.m * p.g;
    let cases = [
        ("airframe = \"hexa\"", weight / 6.0),
        ("airframe = \"hexa_x\"", weight / 6.0),
        ("airframe = \"coax_y6\"", weight / 6.0),
        (
            "airframe = \"coax_y6\"\ncoax_efficiency = 0.8",
            weight / (3.0 * 1.8),
        ),
        ("cant = 0.2", weight / (6.0 * 0.2f64.cos())),
        (
            "airframe = \"hexa_x\"\ncant = -0.3",
            weight / (6.0 * 0.3f64.cos()),
        ),
        // The lower rotors' weaker thrust leaves their cant's lateral force and yaw moment
        // unbalanced at equal thrusts: the least-squares thrusts hold it instead.
        (
            "airframe = \"coax_y6\"\ncoax_efficiency = 0.75\ncant = 0.1",
            f64::NAN,
        ),
    ];
    for (text, closed_form) in cases {
        let v = vehicle(text);
        let hover = v.hover_thrusts();
        if closed_form.is_nan() {
            assert!(hover.max() - hover.min() > 0.1, "{text}: {hover}");
        } else {
            assert!(
                hover.iter().all(|t| (t - closed_form).abs() < 1e-12),
                "{text}: {hover} vs {closed_form}"
            );
        }
        let m = Model::new(v);
        let (x, t) = m.hover(Vector3::new(0.0, 0.0, 3.0), 0.4);
        let f = m.f(&x, &t, &Disturbance::none()).unwrap();
        // Moments of a few N m cancelling, over J ≈ 4e-3 kg m²: rounding leaves 2e-13.
        assert!(f.amax() < 1e-12, "{text}: f at hover {f}");
    }
}

/// The hexa-X is the hexacopter turned 30° about z_B: its roll and pitch moments are the
/// hexacopter's rotated, `M_X = R(30°) M_hexa` for the same thrusts, and its yaw moment
/// the same.
#[test]
fn hexa_x_is_the_hexacopter_turned_thirty_degrees() {
    let hexa = Vehicle::default();
    let x = vehicle("airframe = \"hexa_x\"");
    let (s, c) = std::f64::consts::FRAC_PI_6.sin_cos();
    for k in 0..NU {
        let mut t = Thrusts::zeros();
        t[k] = 1.0;
        let (a, b) = (hexa.rotors.wrench(&t), x.rotors.wrench(&t));
        let turned = (c * a[1] - s * a[2], s * a[1] + c * a[2]);
        assert!((b[1] - turned.0).abs() < 1e-15 && (b[2] - turned.1).abs() < 1e-15);
        assert_eq!((a[0], a[3]), (b[0], b[3]));
        // Every hub at radius l, 30° off the hexacopter's arms.
        let r = x.rotors.rotors()[k].position;
        assert!((r.norm() - 0.36).abs() < 1e-15);
        let off = (r.y.atan2(r.x).to_degrees() + 360.0) % 60.0;
        assert!((off - 30.0).abs() < 1e-9, "rotor {} at {off}°", k + 1);
    }
}

/// A canted hexacopter: rotor i tilted by c about its arm, towards its spin's tangent,
/// gives per unit thrust the lift `cos c`, a lateral force `s_i sin c` along the tangent,
/// and a yaw moment `s_i (κ cos c + l sin c)`; its roll and pitch moments are the
/// untilted ones times `cos c` plus the reaction torque's part `κ s_i² sin c` along the
/// tangent. Six independent directions: differential thrust gives every force and moment.
#[test]
fn a_canted_hexacopter_gains_yaw_and_lateral_authority() {
    let cant: f64 = 0.25;
    let flat = Vehicle::default();
    let v = vehicle(&format!("cant = {cant}"));
    let kappa = v.k_torque / v.k_thrust;
    let l = v.params.l;
    let (sc, cc) = cant.sin_cos();
    let w = v.rotors.wrench_map();
    for (i, rotor) in v.rotors.rotors().iter().enumerate() {
        let s = if flat.rotors.wrench_map()[(5, i)] > 0.0 {
            1.0
        } else {
            -1.0
        };
        let r = rotor.position;
        let tangent = Vector3::new(-r.y, r.x, 0.0) / l;
        let force = Vector3::new(0.0, 0.0, cc) + tangent * (s * sc);
        let roll_pitch = Vector3::new(r.y, -r.x, 0.0) * cc + tangent * (kappa * sc);
        let expect = [
            force.x,
            force.y,
            force.z,
            roll_pitch.x,
            roll_pitch.y,
            s * (kappa * cc + l * sc),
        ];
        for (row, e) in expect.iter().enumerate() {
            assert!(
                (w[(row, i)] - e).abs() < 1e-15,
                "rotor {} row {row}: {} vs {e}",
                i + 1,
                w[(row, i)]
            );
        }
    }
    let svd = w.svd(false, false);
    let smallest = svd.singular_values.min();
    assert!(smallest > 0.05, "fully actuated: σ_min = {smallest}");
    assert!(v.rotors.lateral());
    // Yaw authority per unit thrust: l sin c + κ cos c against κ, 8.6 times at 0.25 rad.
    let gain = (l * sc + kappa * cc) / kappa;
    assert!((w[(5, 0)].abs() / flat.rotors.wrench_map()[(5, 0)].abs() - gain).abs() < 1e-12);
}

/// The Y6: each arm's coaxial pair at the arm's end, the upper rotor clockwise and the
/// lower counter-clockwise at `η` of its thrust; per unit thrust the upper gives the
/// moment `(y, −x, κ)`, the lower `(η y, −η x, −κ)`, and equal thrusts on a pair give the
/// arm a lift `(1 + η) T` and no yaw moment.
#[test]
fn the_y6_pairs_act_at_their_arms_with_the_lower_rotors_efficiency() {
    let eta = 0.8;
    let v = vehicle(&format!("airframe = \"coax_y6\"\ncoax_efficiency = {eta}"));
    let kappa = v.k_torque / v.k_thrust;
    let l = v.params.l;
    let w = v.rotors.wrench_map();
    for (arm, deg) in [60.0f64, 180.0, 300.0].into_iter().enumerate() {
        let (x, y) = (l * deg.to_radians().cos(), l * deg.to_radians().sin());
        for (k, (e, s)) in [(1.0, 1.0), (eta, -1.0)].into_iter().enumerate() {
            let i = 2 * arm + k;
            let expect = [0.0, 0.0, e, e * y, -e * x, s * kappa];
            for (row, want) in expect.iter().enumerate() {
                assert!(
                    (w[(row, i)] - want).abs() < 1e-15,
                    "rotor {} row {row}: {} vs {want}",
                    i + 1,
                    w[(row, i)]
                );
            }
        }
    }
    assert!(!v.rotors.lateral());
    // The lower rotors sit below the upper ones.
    let r = v.rotors.rotors();
    assert!(r[0].position.z > 0.0 && r[1].position.z < 0.0);
}

/// A failed rotor's column is what the failure removes; with a preset named, the numbering
/// is the preset's. Errors name the rotor (from 1) and the key.
#[test]
fn a_bad_table_or_preset_key_is_refused_naming_the_rotor_and_key() {
    let row = |extra: &str| {
        let mut rows = String::new();
        for i in 0..NU {
            let a = i as f64;
            rows += &format!(
                "[[rotors]]\nposition = [{}, {}, 0.0]\nspin = \"{}\"\n",
                a.cos(),
                a.sin(),
                if i % 2 == 0 { "cw" } else { "ccw" }
            );
            if i == 2 {
                rows += extra;
            }
        }
        rows
    };
    let cases = [
        (
            row("axis = [0.0, 0.0, 0.0]\n"),
            "vehicle.rotors: rotor 3 axis [0.0, 0.0, 0.0]: must not be zero",
        ),
        (
            row("efficiency = 1.5\n"),
            "vehicle.rotors: rotor 3 efficiency 1.5: must be in (0, 1]",
        ),
        (
            row("k_torque = -1e-7\n"),
            "vehicle.rotors: rotor 3 k_torque -0.0000001: must be positive",
        ),
        (
            row("").replacen("[[rotors]]\nposition = [1, 0, 0.0]\nspin = \"cw\"\n", "", 1),
            "vehicle.rotors: 5 rows: the vehicle has 6 rotors",
        ),
        (
            format!("airframe = \"hexa_x\"\n{}", row("")),
            "vehicle.airframe: \"hexa_x\" and a rotor table both given",
        ),
        (
            format!("cant = 0.1\n{}", row("")),
            "vehicle.cant: shapes a preset",
        ),
        (
            "coax_efficiency = 0.8".to_string(),
            "vehicle.coax_efficiency = 0.8: only a coaxial airframe",
        ),
        (
            "airframe = \"coax_y6\"\ncoax_efficiency = 0".to_string(),
            "vehicle.coax_efficiency = 0: must be in (0, 1]",
        ),
        (
            "cant = 1.3".to_string(),
            "vehicle.cant = 1.3: must be finite and below 1.2 rad",
        ),
    ];
    for (text, expect) in cases {
        let e = refused(&text);
        assert!(e.starts_with(expect), "{text}\n→ {e}\nwanted {expect}");
    }
    // A table whose rotors cannot hold the vehicle still: every axis tilted the same way
    // leaves a lateral force no thrust cancels.
    let tilted = row("").replace("spin", "axis = [0.5, 0.0, 1.0]\nspin");
    assert!(refused(&tilted).starts_with("vehicle.rotors: no thrusts hold the vehicle level"));
    // Unknown keys in a row, and a spin that is neither way, are refused by the parse.
    for text in [
        row("thrust_axis = [0.0, 0.0, 1.0]\n"),
        row("").replacen("\"cw\"", "\"left\"", 1),
    ] {
        assert!(toml::from_str::<VehicleParams>(&text).is_err(), "{text}");
    }
}
