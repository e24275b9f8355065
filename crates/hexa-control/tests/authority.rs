//! The hover authority's linear programmes against an enumeration of their vertices: the
//! optimum of a linear programme over {box, moments zero} sits at a vertex, where every
//! rotor but as many as there are balanced moments is at a limit; solving for the rest
//! at every such choice and keeping the feasible best is independent of Clarabel.

use hexa_control::hover_authority;
use hexa_model::{Model, Vehicle, VehicleParams, NU};
use nalgebra::{DMatrix, DVector};

/// The best lift (`Σ F_z,i T_i`, `Σ T` for rotors along z_B) over the weight at the
/// vertices, `None` if no vertex is feasible.
fn by_vertices<const N: usize>(
    model: &Model<N>,
    failed: [bool; N],
    moments: &[usize],
) -> Option<f64> {
    let w = model.vehicle.rotors.allocation();
    let p = &model.vehicle.params;
    let limits = |j: usize| {
        if failed[j] {
            (0.0, 0.0)
        } else {
            (p.t_min, p.t_max)
        }
    };
    let m = moments.len();
    let mut best: Option<f64> = None;
    // Each rotor: 0 at its lower limit, 1 at its upper, 2 free (exactly m free).
    for code in 0..3usize.pow(N as u32) {
        let state: Vec<usize> = (0..N).map(|j| code / 3usize.pow(j as u32) % 3).collect();
        let free: Vec<usize> = (0..N).filter(|&j| state[j] == 2).collect();
        if free.len() != m {
            continue;
        }
        let mut t = [0.0; N];
        for j in 0..N {
            let (lo, hi) = limits(j);
            t[j] = if state[j] == 1 { hi } else { lo };
        }
        // Σ_free w[k, j] T_j = −Σ_fixed w[k, j] T_j for each balanced moment k.
        let a = DMatrix::from_fn(m, m, |r, c| w[(moments[r], free[c])]);
        let b = DVector::from_fn(m, |r, _| {
            -(0..N)
                .filter(|j| state[*j] != 2)
                .map(|j| w[(moments[r], j)] * t[j])
                .sum::<f64>()
        });
        let Some(x) = a.lu().solve(&b) else { continue };
        for (c, &j) in free.iter().enumerate() {
            t[j] = x[c];
        }
        let inside = (0..N).all(|j| {
            let (lo, hi) = limits(j);
            t[j] >= lo - 1e-9 && t[j] <= hi + 1e-9
        });
        if inside {
            let r = (0..N).map(|j| w[(0, j)] * t[j]).sum::<f64>() / (p.m * p.g);
            best = Some(best.map_or(r, |b: f64| b.max(r)));
        }
    }
    best
}

fn close(a: Option<f64>, b: Option<f64>) -> bool {
    match (a, b) {
        (Some(a), Some(b)) => (a - b).abs() < 1e-6,
        (None, None) => true,
        _ => false,
    }
}

#[test]
fn the_healthy_hexacopter_has_six_rotors_at_full_thrust() {
    let model = Model::default();
    let a = hover_authority(&model, [false; NU]).unwrap();
    let p = &model.vehicle.params;
    let closed = 6.0 * p.t_max / (p.m * p.g);
    assert!(
        (a.balanced.unwrap() - closed).abs() < 1e-6,
        "{a:?} vs {closed}"
    );
    assert!((a.yaw_free.unwrap() - closed).abs() < 1e-6, "{a:?}");
    assert!(a.holds());
}

#[test]
fn every_single_failure_agrees_with_the_vertex_enumeration() {
    let airframe = |text: &str| toml::from_str::<VehicleParams>(text).unwrap();
    for params in [
        airframe("airframe = \"hexa_x\""),
        airframe("cant = 0.3"),
        airframe("airframe = \"coax_y6\"\ncoax_efficiency = 0.8\nt_max = 16.0"),
        VehicleParams::default(),
        VehicleParams {
            t_min: 0.5,
            ..VehicleParams::default()
        },
        VehicleParams {
            m: 6.5,
            t_max: 9.0,
            ..VehicleParams::default()
        },
    ] {
        let label = format!("t_min {} t_max {}", params.t_min, params.t_max);
        single_failures_agree(&Model::new(Vehicle::<NU>::new(params).unwrap()), &label);
    }
}

/// Every single failure of `model`'s rotors, by Clarabel, against the enumeration.
fn single_failures_agree<const N: usize>(
    model: &Model<N>,
    label: &str,
) -> Vec<hexa_control::HoverAuthority> {
    (0..N)
        .map(|i| {
            let mut failed = [false; N];
            failed[i] = true;
            let a = hover_authority(model, failed).unwrap();
            let balanced = by_vertices(model, failed, &[1, 2, 3]);
            let yaw_free = by_vertices(model, failed, &[1, 2]);
            assert!(
                close(a.balanced, balanced),
                "{label}, rotor {i}: {a:?} vs {balanced:?}"
            );
            assert!(
                close(a.yaw_free, yaw_free),
                "{label}, rotor {i}: {a:?} vs {yaw_free:?}"
            );
            eprintln!("{label}, rotor {} failed: {a:?}", i + 1);
            a
        })
        .collect()
}

/// The Y6 with lower rotors at η = 0.8 and 16 N rotors, worked by hand: the arms at 120°
/// must lift equally (F each) to balance roll and pitch. A lower rotor failed: its arm's
/// upper rotor alone gives F ≤ 16 N, and the other arms balance the yaw moment with
/// upper thrusts F/3 and lower 5F/6 (within limits), so 3 × 16 = 48 N. An upper rotor
/// failed: the lower alone gives F = 0.8 T ≤ 12.8 N, 38.4 N, short of the weight.
#[test]
fn the_y6s_failures_are_its_closed_forms() {
    let p: VehicleParams =
        toml::from_str("airframe = \"coax_y6\"\ncoax_efficiency = 0.8\nt_max = 16.0").unwrap();
    let weight = p.m * p.g;
    let model = Model::new(Vehicle::new(p).unwrap());
    let mut lower = [false; NU];
    lower[1] = true;
    let a = hover_authority(&model, lower).unwrap();
    assert!((a.balanced.unwrap() - 48.0 / weight).abs() < 1e-6, "{a:?}");
    let mut upper = [false; NU];
    upper[0] = true;
    let a = hover_authority(&model, upper).unwrap();
    assert!((a.balanced.unwrap() - 38.4 / weight).abs() < 1e-6, "{a:?}");
    assert!(!a.holds() && !a.holds_spinning());
}

#[test]
fn a_vehicle_too_heavy_for_its_rotors_cannot_hover() {
    let params = VehicleParams {
        m: 6.5,
        t_max: 9.0,
        ..VehicleParams::default()
    };
    let model = Model::new(Vehicle::new(params).unwrap());
    let a = hover_authority(&model, [false; NU]).unwrap();
    // 54 N against 63.7 N.
    assert!(
        (a.balanced.unwrap() - 54.0 / (6.5 * 9.806)).abs() < 1e-6,
        "{a:?}"
    );
    assert!(!a.holds() && !a.holds_spinning());
}

/// Every single failure of the four- and eight-rotor presets against the enumeration,
/// with the quadrotor's closed forms: one rotor out, roll and pitch balance only with the
/// opposite rotor off too and the diagonal pair equal, `2 t_max` of lift, whose yaw
/// moment (both turning the same way) no thrust cancels but zero.
#[test]
fn the_four_and_eight_rotor_presets_failures_agree_with_the_vertex_enumeration() {
    fn agree<const N: usize>(text: &str) -> Vec<hexa_control::HoverAuthority> {
        let p: VehicleParams = toml::from_str(text).unwrap();
        single_failures_agree(&Model::new(Vehicle::<N>::new(p).unwrap()), text)
    }
    for text in [
        "airframe = \"quad_x\"\nt_max = 20.0",
        "airframe = \"quad_plus\"",
    ] {
        let p: VehicleParams = toml::from_str(text).unwrap();
        let weight = p.m * p.g;
        for a in agree::<4>(text) {
            assert!(
                (a.yaw_free.unwrap() - 2.0 * p.t_max / weight).abs() < 1e-6,
                "{a:?}"
            );
            assert!(a.balanced.unwrap().abs() < 1e-6, "{a:?}");
        }
    }
    agree::<4>("airframe = \"quad_x\"\ncant = 0.2\nt_max = 20.0");
    for a in agree::<8>("airframe = \"octo_x\"") {
        assert!(a.holds(), "{a:?}");
    }
    agree::<8>("airframe = \"coax_x8\"\ncoax_efficiency = 0.8");
}
