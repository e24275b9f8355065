//! Offset-free control needs the disturbance model detectable: for the augmented system
//! `[x; d]` with `x⁺ = Φ x + G d`, `d⁺ = d`, measured through `H`, the modes at λ = 1
//! (the disturbances, the biases, the positions and the yaw, all integrators) must be
//! observable: the PBH rank `rank [[I − Φ_a], [H_a]] = n` (Pannocchia & Bemporad 2007:
//! `rank [[I − A, −B_d], [C, C_d]] = n + n_d`). Checked at hover for the observer (the
//! full state measured) and for the EKF's 25 states with each preset, and shown to fail
//! where it must.

use hexa_estimation::{
    ekf::{ACCEL_BIAS, BARO_BIAS, FORCE, GYRO_BIAS, NS},
    SensorSpec,
};
use hexa_model::{
    layout::{P, PHI, PSI, U, X, Z},
    Discretiser, Disturbance, Model,
};
use nalgebra::{DMatrix, Vector3};

/// The rank of `[[I − Φ_a], [H]]` relative to its largest singular value.
fn pbh_rank(phi: &DMatrix<f64>, h: &DMatrix<f64>) -> (usize, f64) {
    let n = phi.nrows();
    let mut m = DMatrix::zeros(n + h.nrows(), n);
    m.view_mut((0, 0), (n, n))
        .copy_from(&(DMatrix::identity(n, n) - phi));
    m.view_mut((n, 0), (h.nrows(), n)).copy_from(h);
    let sv = m.singular_values();
    let largest = sv.max();
    let rank = sv.iter().filter(|&&s| s > 1e-9 * largest).count();
    (rank, sv.min() / largest)
}

/// Φ of the EKF's 25 states at hover over 10 ms.
fn augmented_phi(model: &Model) -> DMatrix<f64> {
    let (x, t) = model.hover(Vector3::new(0.0, 0.0, 3.0), 0.2);
    let j = model.jacobians(&x, &t, &Disturbance::none()).unwrap();
    let (lin, gamma) = Discretiser::Exact.discretise_with_gamma(&j, 0.01);
    let mut phi = DMatrix::identity(NS, NS);
    phi.view_mut((0, 0), (12, 12)).copy_from(&lin.Ad);
    phi.view_mut((0, FORCE), (12, 6))
        .copy_from(&(gamma * model.disturbance_matrix()));
    phi
}

/// The rows a preset's sensors give (each a row of H over the 25 states).
fn rows(model: &Model, spec: &SensorSpec) -> DMatrix<f64> {
    let mut r: Vec<Vec<(usize, f64)>> = Vec::new();
    let inv_m = 1.0 / model.vehicle.params.m;
    let jv = model.specific_force_velocity_jacobian(&hexa_model::State::zeros());
    if spec.imu.is_some() {
        for k in 0..3 {
            r.push(vec![(P + k, 1.0), (GYRO_BIAS + k, 1.0)]);
            r.push(vec![
                (U, jv[(k, 0)]),
                (U + 1, jv[(k, 1)]),
                (U + 2, jv[(k, 2)]),
                (FORCE + k, inv_m),
                (ACCEL_BIAS + k, 1.0),
            ]);
        }
    }
    if spec.position.is_some() {
        (0..3).for_each(|k| r.push(vec![(X + k, 1.0)]));
    }
    if spec.attitude.is_some() {
        (0..3).for_each(|k| r.push(vec![(PHI + k, 1.0)]));
    }
    if spec.velocity.is_some() {
        // At hover with yaw 0.2 the E velocity is R V: rows of the yaw rotation.
        let (s, c) = 0.2f64.sin_cos();
        r.push(vec![(U, c), (U + 1, -s)]);
        r.push(vec![(U, s), (U + 1, c)]);
        r.push(vec![(U + 2, 1.0)]);
    }
    if spec.heading.is_some() {
        r.push(vec![(PSI, 1.0)]);
    }
    if spec.baro.is_some() {
        r.push(vec![(Z, 1.0), (BARO_BIAS, 1.0)]);
    }
    let mut h = DMatrix::zeros(r.len(), NS);
    for (i, row) in r.iter().enumerate() {
        for &(c, v) in row {
            h[(i, c)] = v;
        }
    }
    h
}

#[test]
fn the_observers_disturbance_model_is_detectable_with_the_state_measured() {
    // x (12) and d (6): C = [I 0], C_d = 0. The condition reduces to rank G = 6.
    let model = Model::default();
    let phi25 = augmented_phi(&model);
    let phi = phi25.view((0, 0), (18, 18)).into_owned();
    let mut h = DMatrix::zeros(12, 18);
    h.view_mut((0, 0), (12, 12)).fill_with_identity();
    let (rank, ratio) = pbh_rank(&phi, &h);
    assert_eq!(rank, 18, "smallest/largest singular value {ratio:e}");
    // Measuring only the positions and attitude, the moment still shows in the rates it
    // drives: detectable too.
    let h_pose = h.rows(0, 3).into_owned().resize_vertically(6, 0.0);
    let mut h_pose = h_pose;
    h_pose.view_mut((3, 6), (3, 3)).fill_with_identity();
    assert_eq!(pbh_rank(&phi, &h_pose).0, 18);
}

#[test]
fn the_ekfs_states_are_detectable_with_each_preset_and_not_without_a_position() {
    let model = Model::default();
    let phi = augmented_phi(&model);
    // Motion capture: every mode but the baro's bias, which exists in the state without
    // a baro (neither driven nor seen: it stays at its prior).
    let (rank, ratio) = pbh_rank(&phi, &rows(&model, &SensorSpec::mocap(500.0)));
    assert_eq!(
        rank,
        NS - 1,
        "mocap: smallest/largest singular value {ratio:e}"
    );
    // RTK GNSS at hover: two modes short, a tilt (roll or pitch) with the horizontal body
    // force that cancels its push and the accelerometer bias that hides that force: they
    // change neither the motion nor any reading. Harmless to the prediction the
    // controller uses (it is the same either way); told apart only by motion (turns,
    // accelerations) or an attitude fix.
    let h = rows(&model, &SensorSpec::gnss_imu(500.0));
    let (rank, _) = pbh_rank(&phi, &h);
    assert_eq!(rank, NS - 2, "gnss_imu");
    let n = phi.nrows();
    let mut m = DMatrix::zeros(n + h.nrows(), n);
    m.view_mut((0, 0), (n, n))
        .copy_from(&(DMatrix::identity(n, n) - &phi));
    m.view_mut((n, 0), (h.nrows(), n)).copy_from(&h);
    let svd = m.svd(false, true);
    let vt = svd.v_t.unwrap();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| svd.singular_values[a].total_cmp(&svd.singular_values[b]));
    for &i in &order[..2] {
        let v = vt.row(i);
        let inside: f64 = [PHI, PHI + 1, FORCE, FORCE + 1, ACCEL_BIAS, ACCEL_BIAS + 1]
            .iter()
            .map(|&c| v[c] * v[c])
            .sum();
        assert!(
            inside > 1.0 - 1e-6,
            "the hidden mode is tilt, force and bias: {v}"
        );
    }
    // Without a position fix three more: x and y are integrators nothing sees, and the
    // baro sees z only together with its own bias.
    let mut blind = SensorSpec::gnss_imu(500.0);
    blind.position = None;
    let (rank, _) = pbh_rank(&phi, &rows(&model, &blind));
    assert_eq!(rank, NS - 5, "no position fix: rank {rank}");
}
