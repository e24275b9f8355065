//! The flat sparse form of an [`OcpQp`]: its structure once, its values in place.

use super::OcpQp;
use crate::Qp;

impl<const NX: usize, const NU: usize> OcpQp<NX, NU> {
    /// The flat sparse form of this problem (structure and values), as the module docs
    /// lay it out. Allocates; [`Flattened`](super::Flattened) keeps one and rewrites its values in place.
    #[must_use]
    pub fn flatten(&self) -> Qp {
        let mut qp = self.flat_structure();
        self.write_values(&mut qp);
        qp
    }

    /// The flat structure, values zero.
    fn flat_structure(&self) -> Qp {
        let p = &self.pattern;
        let n = p.horizon;
        let (state_row, _) = self.row_offsets();
        let m_in = self.slack_row() + 2 * self.soft_bounds();
        let mut qp = Qp::new(self.flat_vars(), n * NX, m_in);
        let push = |t: &mut crate::Triplets, vals: &mut Vec<f64>, r: usize, c: usize| {
            t.push(r, c);
            vals.push(0.0);
        };
        for k in 0..n {
            for i in 0..NX {
                qp.a.push(k * NX + i, Self::x_col(k + 1) + i);
                qp.a_val.push(1.0);
            }
            if k > 0 {
                for &(i, c) in &p.a {
                    push(&mut qp.a, &mut qp.a_val, k * NX + i, Self::x_col(k) + c);
                }
            }
            for &(i, c) in &p.b {
                push(&mut qp.a, &mut qp.a_val, k * NX + i, Self::u_col(k) + c);
            }
        }
        for k in 0..n {
            for &(i, j) in &p.r {
                push(
                    &mut qp.p,
                    &mut qp.p_val,
                    Self::u_col(k) + i,
                    Self::u_col(k) + j,
                );
            }
            if k > 0 {
                // x_k's columns come before u_k's: (x, u) is in the upper triangle.
                for &(i, j) in &p.s {
                    push(
                        &mut qp.p,
                        &mut qp.p_val,
                        Self::x_col(k) + j,
                        Self::u_col(k) + i,
                    );
                }
            }
            let c = Self::x_col(k + 1);
            for &(i, j) in self.state_cost_entries(k + 1) {
                push(&mut qp.p, &mut qp.p_val, c + i, c + j);
            }
        }
        for col in n * Self::STAGE..self.flat_vars() {
            push(&mut qp.p, &mut qp.p_val, col, col);
        }
        for k in 0..n {
            for i in 0..NU {
                qp.c.push(k * NU + i, Self::u_col(k) + i);
                qp.c_val.push(1.0);
            }
        }
        let mut row = state_row;
        for k in 1..=n {
            for (j, &state) in p.bounded_states.iter().enumerate() {
                qp.c.push(row, Self::x_col(k) + state);
                qp.c_val.push(1.0);
                if let Some(i) = self.soft_index(k, j) {
                    for (upper, v) in [(false, 1.0), (true, -1.0)] {
                        qp.c.push(row, self.slack_col(i, upper));
                        qp.c_val.push(v);
                    }
                }
                row += 1;
            }
        }
        if p.rate {
            for k in 0..n {
                for i in 0..NU {
                    qp.c.push(row, Self::u_col(k) + i);
                    qp.c_val.push(1.0);
                    if k > 0 {
                        qp.c.push(row, Self::u_col(k - 1) + i);
                        qp.c_val.push(-1.0);
                    }
                    row += 1;
                }
            }
        }
        for col in n * Self::STAGE..self.flat_vars() {
            qp.c.push(row, col);
            qp.c_val.push(1.0);
            qp.lo[row] = 0.0;
            row += 1;
        }
        qp
    }

    /// Overwrites the values of `qp` (built by [`OcpQp::flatten`] from a problem of the
    /// same structure) with this problem's, allocating nothing.
    pub fn write_values(&self, qp: &mut Qp) {
        let p = &self.pattern;
        let n = p.horizon;
        let mut s = 0;
        for (k, st) in self.inputs.iter().enumerate() {
            s += NX; // the identity on x_{k+1}
            if k > 0 {
                for &(i, c) in &p.a {
                    qp.a_val[s] = -st.a[(i, c)];
                    s += 1;
                }
            }
            for &(i, c) in &p.b {
                qp.a_val[s] = -st.b[(i, c)];
                s += 1;
            }
            qp.b[k * NX..(k + 1) * NX].copy_from_slice(st.c.as_slice());
        }
        let mut s = 0;
        for (k, st) in self.inputs.iter().enumerate() {
            for &(i, j) in &p.r {
                qp.p_val[s] = st.r[(i, j)];
                s += 1;
            }
            if k > 0 {
                for &(i, j) in &p.s {
                    qp.p_val[s] = st.s[(i, j)];
                    s += 1;
                }
            }
            let next = self.state(k + 1);
            for &(i, j) in self.state_cost_entries(k + 1) {
                qp.p_val[s] = next.q[(i, j)];
                s += 1;
            }
        }
        for k in 1..=n {
            for (j, bound) in self.state(k).bounds.iter().enumerate() {
                if let Some(i) = self.soft_index(k, j) {
                    for upper in [false, true] {
                        let col = self.slack_col(i, upper);
                        qp.p_val[s] = bound.slack_quadratic;
                        qp.q[col] = bound.slack_linear;
                        s += 1;
                    }
                }
            }
        }
        for (k, st) in self.inputs.iter().enumerate() {
            let u = Self::u_col(k);
            qp.q[u..u + NU].copy_from_slice(st.rv.as_slice());
            let x = Self::x_col(k + 1);
            qp.q[x..x + NX].copy_from_slice(self.state(k + 1).qv.as_slice());
            qp.lo[k * NU..(k + 1) * NU].copy_from_slice(st.u_lo.as_slice());
            qp.hi[k * NU..(k + 1) * NU].copy_from_slice(st.u_hi.as_slice());
        }
        let (mut row, _) = self.row_offsets();
        for k in 1..=n {
            for bound in &self.state(k).bounds {
                (qp.lo[row], qp.hi[row]) = (bound.lo, bound.hi);
                row += 1;
            }
        }
        if p.rate {
            for k in 0..n {
                for i in 0..NU {
                    (qp.lo[row], qp.hi[row]) = self.rate_bounds(k, i);
                    row += 1;
                }
            }
        }
        for row in self.slack_row()..qp.lo.len() {
            (qp.lo[row], qp.hi[row]) = (0.0, f64::INFINITY);
        }
    }

    /// Sizes of the flat form: P entries, A entries, bound rows.
    pub(super) fn flat_len(&self) -> (usize, usize, usize) {
        let p = &self.pattern;
        let n = p.horizon;
        let pn = NX * (NX + 1) / 2;
        let slacks = 2 * self.soft_bounds();
        let p_len = n * p.r.len() + (n - 1) * (p.q.len() + p.s.len()) + pn + slacks;
        let a_len = n * NX + (n - 1) * p.a.len() + n * p.b.len();
        (p_len, a_len, self.slack_row() + slacks)
    }
}
