//! Triplet patterns and their conversion to compressed sparse columns, with the map from
//! triplet order to CSC order that in-place value updates need.

use crate::QpError;

/// A sparsity pattern as `(row, column)` pairs, in the caller's order.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Triplets {
    pub nrows: usize,
    pub ncols: usize,
    pub rows: Vec<usize>,
    pub cols: Vec<usize>,
}

impl Triplets {
    #[must_use]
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
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    #[must_use]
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
            return Err(QpError::Structure("entry out of range".into()));
        }
        let mut seen: Vec<(usize, usize)> = self
            .cols
            .iter()
            .copied()
            .zip(self.rows.iter().copied())
            .collect();
        seen.sort_unstable();
        if seen.windows(2).any(|w| w[0] == w[1]) {
            return Err(QpError::Structure("duplicate entry".into()));
        }
        Ok(())
    }
}

/// A CSC pattern and, for each stored entry, which source slot fills it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CscPattern {
    pub nrows: usize,
    pub ncols: usize,
    pub colptr: Vec<usize>,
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
