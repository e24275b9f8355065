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
    Vehicle::<NU>::new(p).unwrap_err().to_string()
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
            "vehicle.rotors: 5 rows: a rotor table has 4, 6, 8 or 12 rows",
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
            "vehicle.coax_efficiency = 0.8: only a coaxial airframe (coax_y6, coax_x8)",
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

fn vehicle_of<const N: usize>(toml_text: &str) -> Vehicle<N> {
    let p: VehicleParams = toml::from_str(toml_text).unwrap();
    assert_eq!(p.rotor_count(), N, "{toml_text}");
    Vehicle::<N>::new(p).unwrap()
}

/// Hover holds on equal thrusts and f = 0 there, for `N` rotors.
fn hovers_on<const N: usize>(toml_text: &str, closed_form: f64) {
    let v = vehicle_of::<N>(toml_text);
    let hover = v.hover_thrusts();
    assert!(
        hover.iter().all(|t| (t - closed_form).abs() < 1e-12),
        "{toml_text}: {hover} vs {closed_form}"
    );
    let m = Model::new(v);
    let (x, t) = m.hover(Vector3::new(0.0, 0.0, 3.0), -0.7);
    let f = m.f(&x, &t, &Disturbance::none()).unwrap();
    assert!(f.amax() < 1e-12, "{toml_text}: f at hover {f}");
}

/// The four- and eight-rotor presets hover on `m g / (n_eff cos c)` each, as the
/// hexacopters do: the quads' and the octo's spins alternate round the frame (the X8's
/// pairs counter-rotate, diagonal arms alike), so equal thrusts leave no moment and, with
/// cant, no lateral force.
#[test]
fn the_four_and_eight_rotor_presets_hover_on_their_closed_forms() {
    let p = VehicleParams::default();
    let weight = p.m * p.g;
    hovers_on::<4>("airframe = \"quad_x\"", weight / 4.0);
    hovers_on::<4>("airframe = \"quad_plus\"", weight / 4.0);
    hovers_on::<4>(
        "airframe = \"quad_x\"\ncant = 0.15",
        weight / (4.0 * 0.15f64.cos()),
    );
    hovers_on::<8>("airframe = \"octo_x\"", weight / 8.0);
    hovers_on::<8>(
        "airframe = \"octo_x\"\ncant = -0.2",
        weight / (8.0 * 0.2f64.cos()),
    );
    hovers_on::<8>("airframe = \"coax_x8\"", weight / 8.0);
    hovers_on::<8>(
        "airframe = \"coax_x8\"\ncoax_efficiency = 0.8",
        weight / (4.0 * 1.8),
    );
}

/// Each flat preset's wrench map against its geometry: rotor i at angle θᵢ on radius l
/// (height ±l/8 for the X8's pairs) gives per unit thrust the lift ηᵢ, the moments
/// `ηᵢ (l sin θᵢ, −l cos θᵢ)` and the yaw moment `sᵢ κ`.
#[test]
fn the_flat_presets_wrench_maps_follow_from_their_arms_and_spins() {
    fn check<const N: usize>(text: &str, arms: [(f64, f64, f64); N]) {
        let v = vehicle_of::<N>(text);
        let kappa = v.k_torque / v.k_thrust;
        let l = v.params.l;
        let w = v.rotors.wrench_map();
        for (i, (deg, spin, eta)) in arms.into_iter().enumerate() {
            let (s, c) = deg.to_radians().sin_cos();
            let expect = [0.0, 0.0, eta, eta * l * s, -eta * l * c, spin * kappa];
            for (row, want) in expect.iter().enumerate() {
                assert!(
                    (w[(row, i)] - want).abs() < 1e-15,
                    "{text}: rotor {} row {row}: {} vs {want}",
                    i + 1,
                    w[(row, i)]
                );
            }
        }
        assert!(!v.rotors.lateral());
        assert_eq!(v.rotors.count(), N);
    }
    let (cw, ccw) = (1.0, -1.0);
    check::<4>(
        "airframe = \"quad_x\"",
        [
            (45.0, cw, 1.0),
            (135.0, ccw, 1.0),
            (225.0, cw, 1.0),
            (315.0, ccw, 1.0),
        ],
    );
    check::<4>(
        "airframe = \"quad_plus\"",
        [
            (0.0, cw, 1.0),
            (90.0, ccw, 1.0),
            (180.0, cw, 1.0),
            (270.0, ccw, 1.0),
        ],
    );
    let octo: [(f64, f64, f64); 8] = std::array::from_fn(|i| {
        (
            22.5 + 45.0 * i as f64,
            if i % 2 == 0 { cw } else { ccw },
            1.0,
        )
    });
    check::<8>("airframe = \"octo_x\"", octo);
    let eta = 0.85;
    let x8: [(f64, f64, f64); 8] = std::array::from_fn(|i| {
        let (arm, lower) = (i / 2, i % 2 == 1);
        let upper_spin = if arm % 2 == 0 { cw } else { ccw };
        (
            45.0 + 90.0 * arm as f64,
            if lower { -upper_spin } else { upper_spin },
            if lower { eta } else { 1.0 },
        )
    });
    check::<8>(
        &format!("airframe = \"coax_x8\"\ncoax_efficiency = {eta}"),
        x8,
    );
    // The X8's lower rotors sit l/8 below the upper ones.
    let v = vehicle_of::<8>("airframe = \"coax_x8\"");
    let r = v.rotors.rotors();
    assert!((r[0].position.z - 0.045).abs() < 1e-15 && (r[1].position.z + 0.045).abs() < 1e-15);
}

/// A vehicle type built for one count refuses a table or preset of another, and a table of
/// a count no type is built for is refused whatever the type.
#[test]
fn a_rotor_count_other_than_the_types_is_refused_by_name() {
    let refused_as = |text: &str| {
        let p: VehicleParams = toml::from_str(text).unwrap();
        Vehicle::<NU>::new(p).unwrap_err().to_string()
    };
    let e = refused_as("airframe = \"quad_x\"");
    assert!(
        e.starts_with("vehicle.airframe: \"quad_x\" has 4 rotors: this vehicle is built for 6"),
        "{e}"
    );
    let rows = |n: usize| {
        (0..n)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / n as f64;
                format!(
                    "[[rotors]]\nposition = [{}, {}, 0.0]\nspin = \"{}\"\n",
                    0.3 * a.cos(),
                    0.3 * a.sin(),
                    if i % 2 == 0 { "cw" } else { "ccw" }
                )
            })
            .collect::<String>()
    };
    let e = refused_as(&rows(8));
    assert!(
        e.starts_with("vehicle.rotors: 8 rows: this vehicle is built for 6"),
        "{e}"
    );
    let p: VehicleParams = toml::from_str(&rows(10)).unwrap();
    let e = Vehicle::<8>::new(p).unwrap_err().to_string();
    assert!(
        e.starts_with("vehicle.rotors: 10 rows: a rotor table has 4, 6, 8 or 12 rows"),
        "{e}"
    );
    // The right type takes them.
    assert_eq!(vehicle_of::<8>(&rows(8)).rotors.count(), 8);
    assert_eq!(vehicle_of::<12>(&rows(12)).rotors.count(), 12);
}

/// Twelve rotors made of the hexacopter's six each split into two coincident halves are
/// the hexacopter: its B columns twice over, and the exact ZOH (taken through Γ for twelve
/// rotors, through B in the exponential for six) the same map to rounding.
#[test]
fn twelve_rotors_splitting_the_hexacopters_six_are_the_hexacopter() {
    let hexa = Model::default();
    let mut table = String::new();
    for r in hexa.vehicle.rotors.rotors() {
        let spin = if r.torque_per_thrust > 0.0 {
            "cw"
        } else {
            "ccw"
        };
        for _ in 0..2 {
            table += &format!(
                "[[rotors]]\nposition = [{}, {}, {}]\nspin = \"{spin}\"\n",
                r.position.x, r.position.y, r.position.z
            );
        }
    }
    let twelve = Model::new(vehicle_of::<12>(&table));
    for i in 0..12 {
        assert_eq!(twelve.b().column(i), hexa.b().column(i / 2), "column {i}");
    }
    let x = state_from_parts(
        Vector3::new(1.0, -2.0, 3.0),
        Vector3::new(2.0, -1.0, 0.5),
        Vector3::new(0.3, -0.2, 0.9),
        Vector3::new(0.5, 0.4, -0.3),
    );
    let t6 = Thrusts::<NU>::from_fn(|i, _| 5.0 + i as f64 * 0.4);
    let t12 = Thrusts::<12>::from_fn(|i, _| t6[i / 2] / 2.0);
    let d = Disturbance {
        wind_e: Vector3::new(3.0, -1.0, 0.5),
        ..Disturbance::none()
    };
    let (j6, j12) = (
        hexa.jacobians(&x, &t6, &d).unwrap(),
        twelve.jacobians(&x, &t12, &d).unwrap(),
    );
    assert!((j6.f - j12.f).amax() < 1e-13);
    for zoh in [Discretiser::Exact, Discretiser::default()] {
        let (a, b) = (zoh.discretise(&j6, 0.02), zoh.discretise(&j12, 0.02));
        assert!((a.Ad - b.Ad).amax() < 1e-14, "{zoh:?} Ad");
        assert!((a.drift - b.drift).amax() < 1e-14, "{zoh:?} drift");
        for i in 0..12 {
            assert!(
                (a.Bd.column(i / 2) - b.Bd.column(i)).amax() < 1e-15,
                "{zoh:?} Bd {i}"
            );
        }
    }
}

/// The actuation timeline for four rotors: a failed rotor gives nothing, the others their
/// commands.
#[test]
fn a_quadrotors_timeline_fails_its_rotor() {
    let mut tl: Timeline<4> = Timeline::new(
        Actuator::immediate(0.0, 13.0, 50.0),
        Thrusts::<4>::repeat(9.8),
        0.0,
    );
    tl.send(0.0, &Thrusts::<4>::new(9.0, 10.0, 11.0, 12.0));
    tl.fail(0.01, 3);
    assert_eq!(
        tl.thrust_at(0.005),
        Thrusts::<4>::new(9.0, 10.0, 11.0, 12.0)
    );
    assert_eq!(tl.thrust_at(0.02), Thrusts::<4>::new(9.0, 10.0, 11.0, 0.0));
}
