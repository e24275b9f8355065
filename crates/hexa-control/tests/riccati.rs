//! Riccati solvers against closed forms and their own defining equations (residuals),
//! and the closed loops they give.

use hexa_control::riccati::*;
use hexa_model::{Discretiser, Disturbance, MatA, MatB, Model, NU, NX};
use nalgebra::{DMatrix, SMatrix, Vector3};

#[test]
fn scalar_dare_matches_closed_form() {
    for (a, b, q, r) in [
        (1.0f64, 1.0, 1.0, 1.0),
        (1.2, 0.5, 2.0, 0.3),
        (0.9, 2.0, 0.1, 5.0),
    ] {
        let c = r - a * a * r - q * b * b;
        let expect = (-c + (c * c + 4.0 * b * b * q * r).sqrt()) / (2.0 * b * b);
        let p = dare(
            &SMatrix::<f64, 1, 1>::new(a),
            &SMatrix::<f64, 1, 1>::new(b),
            &SMatrix::<f64, 1, 1>::new(q),
            &SMatrix::<f64, 1, 1>::new(r),
        )
        .unwrap()[0];
        assert!((p - expect).abs() < 1e-12 * expect, "{p} vs {expect}");
    }
}

#[test]
fn scalar_care_matches_closed_form() {
    for (a, b, q, r) in [
        (0.0f64, 1.0, 1.0, 1.0),
        (1.5, 0.5, 2.0, 0.3),
        (-2.0, 2.0, 0.1, 5.0),
    ] {
        let expect = r * (a + (a * a + b * b * q / r).sqrt()) / (b * b);
        let m = |v: f64| DMatrix::from_element(1, 1, v);
        let p = care(&m(a), &m(b), &m(q), &m(r)).unwrap()[(0, 0)];
        assert!((p - expect).abs() < 1e-10 * expect, "{p} vs {expect}");
    }
}

fn hover_linearisation() -> (MatA, MatB) {
    let model = Model::default();
    let (x, t) = model.hover(Vector3::new(0.0, 0.0, 5.0), 0.0);
    let j = model.jacobians(&x, &t, &Disturbance::none()).unwrap();
    (j.A, j.B)
}

fn weights() -> (MatA, SMatrix<f64, NU, NU>) {
    let q = SMatrix::<f64, NX, 1>::from_column_slice(&[
        50.0, 50.0, 50.0, 5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 0.5, 0.5, 0.5,
    ]);
    (
        MatA::from_diagonal(&q),
        SMatrix::<f64, NU, NU>::identity() * 0.01,
    )
}

#[test]
fn hover_dare_residual_and_closed_loop() {
    let model = Model::default();
    let (x, t) = model.hover(Vector3::new(0.0, 0.0, 5.0), 0.0);
    let j = model.jacobians(&x, &t, &Disturbance::none()).unwrap();
    let (q, r) = weights();
    for h in [0.01, 0.02, 0.05] {
        let d = Discretiser::Exact.discretise(&j, h);
        let p = dare(&d.Ad, &d.Bd, &q, &r).unwrap();
        let k = dlqr_gain(&d.Ad, &d.Bd, &r, &p).unwrap();
        let btp = d.Bd.transpose() * p;
        let s = r + btp * d.Bd;
        let res = d.Ad.transpose() * p * d.Ad
            - d.Ad.transpose() * p * d.Bd * s.try_inverse().unwrap() * btp * d.Ad
            + q
            - p;
        // SDA stops early on a predicted error of 1e-12 (measured residuals ≤ 5e-14).
        assert!(
            res.amax() < 1e-12 * p.amax(),
            "DARE residual {}",
            res.amax()
        );
        // (dare() returns a symmetrised P, so its symmetry proves nothing: the residual
        // above, evaluated with the full P, is the test.)
        assert!(p.symmetric_eigenvalues().min() > 0.0);
        let cl = d.Ad - d.Bd * k;
        let rho = cl
            .complex_eigenvalues()
            .iter()
            .map(|e| e.norm())
            .fold(0.0, f64::max);
        assert!(rho < 1.0, "spectral radius {rho}");
    }
}

#[test]
fn hover_care_residual_and_closed_loop() {
    let (a, b) = hover_linearisation();
    let (q, r) = weights();
    let dm = |m: &dyn Fn(usize, usize) -> f64, n, c| DMatrix::from_fn(n, c, |i, j| m(i, j));
    let a = dm(&|i, j| a[(i, j)], NX, NX);
    let b = dm(&|i, j| b[(i, j)], NX, NU);
    let q = dm(&|i, j| q[(i, j)], NX, NX);
    let r = dm(&|i, j| r[(i, j)], NU, NU);
    let p = care(&a, &b, &q, &r).unwrap();
    let res = a.transpose() * &p + &p * &a
        - &p * &b * r.clone().try_inverse().unwrap() * b.transpose() * &p
        + &q;
    assert!(res.amax() < 1e-7 * p.amax(), "CARE residual {}", res.amax());
    let k = lqr_gain(&b, &r, &p).unwrap();
    let cl = &a - &b * k;
    let worst = cl
        .complex_eigenvalues()
        .iter()
        .map(|e| e.re)
        .fold(f64::MIN, f64::max);
    assert!(worst < 0.0, "closed-loop eigenvalue with real part {worst}");
}

#[test]
fn dare_refuses_indefinite_r() {
    let (_, b) = hover_linearisation();
    let (q, mut r) = weights();
    r[(2, 2)] = -1.0;
    assert_eq!(
        dare(&MatA::identity(), &(b * 0.02), &q, &r),
        Err(RiccatiError::RNotPositiveDefinite)
    );
}

/// A Cholesky factor reads one triangle: `[[1, 5], [0, 1]]` would pass for the identity.
/// Every solver refuses a Q or R that is not symmetric, naming it and the pair.
#[test]
fn the_solvers_refuse_weights_that_are_not_symmetric() {
    let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.1, 0.0, 1.0]);
    let b = DMatrix::identity(2, 2);
    let eye = DMatrix::<f64>::identity(2, 2);
    let lopsided = DMatrix::from_row_slice(2, 2, &[1.0, 5.0, 0.0, 1.0]);
    let refused = |e: RiccatiError, name: &str| match e {
        RiccatiError::NotSymmetric { name: n, gap, .. } => {
            assert_eq!(n, name);
            assert_eq!(gap, 5.0);
        }
        other => panic!("{other:?}"),
    };
    refused(dare(&a, &b, &eye, &lopsided).unwrap_err(), "R");
    refused(dare(&a, &b, &lopsided, &eye).unwrap_err(), "Q");
    refused(care(&a, &b, &eye, &lopsided).unwrap_err(), "R");
    refused(care(&a, &b, &lopsided, &eye).unwrap_err(), "Q");
    refused(dlqr_gain(&a, &b, &lopsided, &eye).unwrap_err(), "R");
    refused(lqr_gain(&b, &lopsided, &eye).unwrap_err(), "R");
    let e = dare(&a, &b, &eye, &lopsided).unwrap_err().to_string();
    assert!(e.contains("R is not symmetric"), "{e}");
    // Symmetric to rounding passes.
    let mut nearly = eye.clone();
    nearly[(0, 1)] = 1e-17;
    assert!(dare(&a, &b, &eye, &nearly).is_ok());
}
