//! Triplet patterns and their conversion to compressed sparse columns, with the map from
//! triplet order to CSC order that in-place value updates need.

use crate::QpError;

/// A sparsity pattern as `(row, column)` pairs, in the caller's order.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Triplets {
    /// Rows of the matrix.
    pub nrows: usize,
    /// Columns of the matrix.
    pub ncols: usize,
    /// Row of each entry.
    pub rows: Vec<usize>,
    /// Column of each entry.
    pub cols: Vec<usize>,
}

impl Triplets {
    #[must_use]
    /// An empty `nrows` × `ncols` pattern.
    pub fn new(nrows: usize, ncols: usize) -> Self {
        Self {
            nrows,
            ncols,
            rows: Vec::new(),
            cols: Vec::new(),
        }
    }

    /// Appends an entry and returns its index (the slot its value goes in).
    pub fn push(&mut self, row: usize, col: usize) -> usize {
        self.rows.push(row);
        self.cols.push(col);
        self.rows.len() - 1
    }

    #[must_use]
    /// Number of entries.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    #[must_use]
    /// Whether there are no entries.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Index ranges and uniqueness of entries.
    ///
    /// # Errors
    /// [`QpError::Structure`].
    pub fn check(&self) -> Result<(), QpError> {
        if self.rows.iter().any(|&r| r >= self.nrows) || self.cols.iter().any(|&c| c >= self.ncols)
        {
            return Err(QpError::Structure {
                what: "entry out of range".into(),
            });
        }
        let mut seen: Vec<(usize, usize)> = self
            .cols
            .iter()
            .copied()
            .zip(self.rows.iter().copied())
            .collect();
        seen.sort_unstable();
        if seen.windows(2).any(|w| w[0] == w[1]) {
            return Err(QpError::Structure {
                what: "duplicate entry".into(),
            });
        }
        Ok(())
    }
}

/// A CSC pattern and, for each stored entry, which source slot fills it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CscPattern {
    /// Rows of the matrix.
    pub nrows: usize,
    /// Columns of the matrix.
    pub ncols: usize,
    /// Start of each column in `rowval`, and the end.
    pub colptr: Vec<usize>,
    /// Row of each stored entry.
    pub rowval: Vec<usize>,
    /// `source[k]`: index of the caller's slot whose value goes into stored entry k.
    pub source: Vec<usize>,
}

impl CscPattern {
    /// Sorts `(row, col, source)` entries into CSC order.
    #[must_use]
    pub fn from_entries(
        nrows: usize,
        ncols: usize,
        mut entries: Vec<(usize, usize, usize)>,
    ) -> Self {
        entries.sort_unstable_by_key(|&(r, c, _)| (c, r));
        let mut colptr = vec![0; ncols + 1];
        for &(_, c, _) in &entries {
            colptr[c + 1] += 1;
        }
        for j in 0..ncols {
            colptr[j + 1] += colptr[j];
        }
        Self {
            nrows,
            ncols,
            colptr,
            rowval: entries.iter().map(|e| e.0).collect(),
            source: entries.iter().map(|e| e.2).collect(),
        }
    }

    /// Fills `out` (CSC order) from the caller's slot values.
    pub fn gather(&self, values: &[f64], out: &mut [f64]) {
        for (o, &s) in out.iter_mut().zip(&self.source) {
            *o = values[s];
        }
    }
}

/// A backend's copy of P and of its stacked constraint matrix, with the maps that refill
/// them from a [`Qp`](crate::Qp) in place. The stacked matrix's entries each name a slot of
/// the concatenation `[a_val, c_val]` and a sign (Clarabel stores `−C` for lower bounds).
#[derive(Debug, Clone)]
pub(crate) struct Gathered {
    pub p_map: CscPattern,
    pub p_buf: Vec<f64>,
    pub a_map: CscPattern,
    a_sign: Vec<f64>,
    a_src: Vec<f64>,
    pub a_buf: Vec<f64>,
}

impl Gathered {
    /// `stacked`: `(row, col, slot in [a_val, c_val], sign)` for each stored entry.
    pub fn new(qp: &crate::Qp, nrows: usize, stacked: Vec<(usize, usize, usize, f64)>) -> Self {
        let p_map = CscPattern::from_entries(
            qp.n,
            qp.n,
            (0..qp.p.len())
                .map(|k| (qp.p.rows[k], qp.p.cols[k], k))
                .collect(),
        );
        let signs: Vec<f64> = stacked.iter().map(|e| e.3).collect();
        let mut a_map = CscPattern::from_entries(
            nrows,
            qp.n,
            stacked
                .iter()
                .enumerate()
                .map(|(k, e)| (e.0, e.1, k))
                .collect(),
        );
        // Entry k of `stacked` now sits at CSC position j with source k: keep its sign
        // there and point the source at its value slot.
        let a_sign = a_map.source.iter().map(|&k| signs[k]).collect();
        for s in &mut a_map.source {
            *s = stacked[*s].2;
        }
        Self {
            p_buf: vec![0.0; p_map.source.len()],
            a_buf: vec![0.0; a_map.source.len()],
            a_src: vec![0.0; qp.a.len() + qp.c.len()],
            p_map,
            a_map,
            a_sign,
        }
    }

    /// Refills both matrices from `qp`'s values.
    ///
    /// # Errors
    /// [`QpError::Update`] when `qp` no longer has the set-up's structure.
    pub fn fill(&mut self, backend: &'static str, qp: &crate::Qp) -> Result<(), QpError> {
        if qp.p_val.len() != self.p_buf.len() || qp.a_val.len() + qp.c_val.len() != self.a_src.len()
        {
            return Err(QpError::Update {
                backend,
                what: "structure differs from set-up".into(),
            });
        }
        self.p_map.gather(&qp.p_val, &mut self.p_buf);
        let na = qp.a_val.len();
        self.a_src[..na].copy_from_slice(&qp.a_val);
        self.a_src[na..].copy_from_slice(&qp.c_val);
        self.a_map.gather(&self.a_src, &mut self.a_buf);
        for (v, s) in self.a_buf.iter_mut().zip(&self.a_sign) {
            *v *= s;
        }
        Ok(())
    }
}
