//! The measurement update: each reading's scalar rows at the estimate, the gate, and
//! the Joseph-form covariance update.

use super::*;

/// One scalar measurement row: `z ≈ pred + h·δx`, noise variance `r`.
#[derive(Debug, Clone, Copy, Default)]
struct Row {
    h: [(usize, f64); 6],
    nh: usize,
    pred: f64,
    z: f64,
    r: f64,
    angle: bool,
    /// The covariance of the measurement's error with one state, `(index, value)`
    /// (value 0: none): the averaged IMU's error shares the process noise of its period.
    cross: (usize, f64),
}

impl Row {
    fn new(z: f64, pred: f64, r: f64, h: &[(usize, f64)]) -> Self {
        let mut row = Self {
            z,
            pred,
            r,
            nh: h.len(),
            ..Self::default()
        };
        row.h[..h.len()].copy_from_slice(h);
        row
    }
    fn innovation(&self) -> f64 {
        let d = self.z - self.pred;
        if self.angle {
            wrap_angle(d)
        } else {
            d
        }
    }
    #[inline(always)]
    fn times(&self, p: &MatS) -> VecS {
        let mut ph = VecS::zeros();
        for &(i, v) in &self.h[..self.nh] {
            ph.axpy(v, &p.column(i), 1.0);
        }
        ph
    }
    fn dot(&self, v: &VecS) -> f64 {
        self.h[..self.nh].iter().map(|&(i, c)| c * v[i]).sum()
    }
    /// The coefficient of state `i`.
    fn at(&self, i: usize) -> f64 {
        self.h[..self.nh]
            .iter()
            .filter(|e| e.0 == i)
            .map(|e| e.1)
            .sum()
    }
    /// `hᵀ m` of another row's cross-covariance `m`.
    fn cross_with(&self, other: &Row) -> f64 {
        other.cross.1 * self.at(other.cross.0)
    }
}

impl<const ROTORS: usize> Ekf<ROTORS> {
    /// The measurement rows of `obs` at the current estimate, for the filter period that
    /// ends now. Returns how many.
    fn rows(&self, obs: &Observation) -> ([Row; 6], usize) {
        let u = &self.actuation.thrust_before(self.t);
        let mut rows = [Row::default(); 6];
        let x = &self.x;
        let imu = self.spec.imu.expect("checked in new");
        let n = match *obs {
            Observation::Imu {
                gyro,
                accel,
                samples,
            } => {
                // The mean of n samples: variance density² f / n.
                let n = f64::from(samples.max(1));
                let rg = imu.gyro_noise_density.powi(2) * imu.rate_hz / n;
                let ra = imu.accel_noise_density.powi(2) * imu.rate_hz / n;
                let xv = Self::vehicle(x);
                let d = Disturbance {
                    moment_b: Vector3::zeros(),
                    ..Self::disturbance_of(x)
                };
                // The model's domain was checked by the prediction just made.
                let sf = self.model.specific_force(&xv, u, &d).unwrap_or_default();
                let jv = self.model.specific_force_velocity_jacobian(&xv);
                let inv_m = 1.0 / self.model.vehicle.params.m;
                for k in 0..3 {
                    let back = (n - 1.0) / (2.0 * n);
                    let c_var = (n - 1.0) * (2.0 * n - 1.0) / (6.0 * n * n);
                    // The predicted mean's offset from the period's end (see `predict`).
                    let [dg, da] = self.imu_mean_offset;
                    // Ω_mean = Ω_end − back·h·Ω̇: its Jacobian in the rates and the moment.
                    let c = -back * self.h;
                    let ad = &self.rate_dynamics;
                    let inv_j = self.model.inverse_inertia()[k];
                    let on = |j: usize| (RP + j, f64::from(u8::from(j == k)) + c * ad[(k, j)]);
                    // The rates' white noise within the period: the mean's error shares
                    // `back·q h` with the end's rate and adds `c_var·q h` of its own.
                    let q_rate = self.q[RP + k] * self.h;
                    rows[k] = Row::new(
                        gyro[k],
                        x[RP + k] + x[GYRO_BIAS + k] + dg[k],
                        rg + c_var * q_rate,
                        &[
                            on(0),
                            on(1),
                            on(2),
                            (GYRO_BIAS + k, 1.0),
                            (MOMENT + k, c * inv_j),
                        ],
                    );
                    rows[k].cross = (RP + k, -back * q_rate);
                    // The same for the body force's walk, seen as F/m.
                    let q_force = self.q[FORCE + k] * self.h;
                    rows[3 + k] = Row::new(
                        accel[k],
                        sf[k] + x[ACCEL_BIAS + k] + da[k],
                        ra + c_var * q_force * inv_m * inv_m,
                        &[
                            (U, jv[(k, 0)]),
                            (U + 1, jv[(k, 1)]),
                            (U + 2, jv[(k, 2)]),
                            (FORCE + k, inv_m),
                            (ACCEL_BIAS + k, 1.0),
                        ],
                    );
                    rows[3 + k].cross = (FORCE + k, -back * q_force * inv_m);
                }
                6
            }
            Observation::Position(p) => {
                let s = self
                    .spec
                    .position
                    .expect("reading() refuses a position reading without a spec")
                    .sigma;
                for k in 0..3 {
                    rows[k] = Row::new(p[k], x[X + k], s[k] * s[k], &[(X + k, 1.0)]);
                }
                3
            }
            Observation::Attitude(a) => {
                let s = self
                    .spec
                    .attitude
                    .expect("an attitude reading has a spec")
                    .sigma;
                for k in 0..3 {
                    rows[k] = Row::new(a[k], x[PHI + k], s[k] * s[k], &[(PHI + k, 1.0)]);
                    rows[k].angle = true;
                }
                3
            }
            Observation::Velocity(v) => {
                let s = self
                    .spec
                    .velocity
                    .expect("reading() refuses a velocity reading without a spec")
                    .sigma;
                // ξ̇ = R V: the position rows of A are the Jacobian of the E velocity.
                let xv = Self::vehicle(x);
                let Ok(j) = self.model.jacobians(&xv, u, &Disturbance::none()) else {
                    return (rows, 0);
                };
                for k in 0..3 {
                    let a = |c: usize| (c, j.A[(X + k, c)]);
                    rows[k] = Row::new(
                        v[k],
                        j.f[X + k],
                        s[k] * s[k],
                        &[a(U), a(U + 1), a(U + 2), a(PHI), a(PHI + 1), a(PSI)],
                    );
                }
                3
            }
            Observation::Heading(psi) => {
                let s = self
                    .spec
                    .heading
                    .expect("reading() refuses a heading reading without a spec")
                    .sigma;
                rows[0] = Row::new(psi, x[PSI], s * s, &[(PSI, 1.0)]);
                rows[0].angle = true;
                1
            }
            Observation::Altitude(z) => {
                let s = self
                    .spec
                    .baro
                    .expect("reading() refuses a baro reading without a spec")
                    .sigma;
                rows[0] = Row::new(z, x[Z] + x[BARO_BIAS], s * s, &[(Z, 1.0), (BARO_BIAS, 1.0)]);
                1
            }
            Observation::State(_) => 0,
        };
        (rows, n)
    }

    /// Gates and fuses one reading, at the end of the filter period just ended.
    #[inline(always)]
    pub(super) fn fuse(&mut self, obs: &Observation) {
        let kind = obs.kind() as usize;
        let (rows, n) = self.rows(obs);
        if n == 0 {
            return;
        }
        // The whole reading's innovation covariance S = H P Hᵀ + R, for the gate.
        let mut s = SMatrix::<f64, 6, 6>::identity();
        let mut nu = SVector::<f64, 6>::zeros();
        for i in 0..n {
            let ph = rows[i].times(&self.p);
            for j in 0..n {
                s[(j, i)] =
                    rows[j].dot(&ph) + rows[j].cross_with(&rows[i]) + rows[i].cross_with(&rows[j]);
            }
            s[(i, i)] += rows[i].r;
            nu[i] = rows[i].innovation();
        }
        let Some(chol) = s.cholesky() else {
            self.stats[kind].rejected += 1;
            return;
        };
        let nis = nu.dot(&chol.solve(&nu));
        let gate = chi2_quantile(n, self.settings.gate_sigma);
        let st = &mut self.stats[kind];
        // Noise inflation of a forced reading (1: none).
        let mut inflate = 1.0;
        if nis <= gate {
            st.refused_in_a_row = 0;
        } else if !nis.is_finite() || st.refused_in_a_row < GATE_PATIENCE {
            st.rejected += 1;
            st.refused_in_a_row += 1;
            return;
        } else {
            // A sensor refused this long is not an outlier: the filter is what is wrong
            // (a model error its prior did not allow for). Its readings are fused until
            // one passes the gate again, with their noise inflated by NIS / gate so that
            // no single one moves the estimate further than a reading at the gate would;
            // counted.
            st.forced += 1;
            inflate = nis / gate;
        }
        st.fused += 1;
        st.nis_sum += nis;
        // One component at a time (the axes' noises are independent), each predicted at
        // the estimate the previous ones left, to first order about the reading's point.
        let before = self.x;
        for row in &rows[..n] {
            let mut row = *row;
            row.pred += row.dot(&(self.x - before));
            row.r *= inflate;
            self.joseph(&row);
        }
        symmetrise(&mut self.p);
    }

    /// The Joseph form with a measurement error correlated with the state (`m`, the
    /// row's cross-covariance; zero for all but the averaged IMU):
    /// `P⁺ = (I − k hᵀ) P (I − k hᵀ)ᵀ + r k kᵀ − g kᵀ − k gᵀ`, `g = (I − k hᵀ) m`,
    /// `k = (P h + m) / (hᵀ P h + r + 2 hᵀ m)`, as rank-one products on P in place:
    /// `A = P − k (P h)ᵀ` (P symmetric), then `A − (A h − r k + g) kᵀ − k gᵀ`.
    #[inline(always)]
    fn joseph(&mut self, row: &Row) {
        let ph = row.times(&self.p);
        let (ci, cm) = row.cross;
        let hm = cm * row.at(ci);
        let mut phm = ph;
        phm[ci] += cm;
        let s = row.dot(&ph) + row.r + 2.0 * hm;
        let k = phm / s;
        self.x.axpy(row.innovation(), &k, 1.0);
        rank_one_down(&mut self.p, &k, &ph);
        let mut g = -k * hm;
        g[ci] += cm;
        let w = row.times(&self.p) - k * row.r + g;
        rank_one_down(&mut self.p, &w, &k);
        if cm != 0.0 {
            rank_one_down(&mut self.p, &k, &g);
        }
    }
}
