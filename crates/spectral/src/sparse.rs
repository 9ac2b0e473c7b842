//! The stored entries of a compressed sparse column matrix, in storage order.

use faer::sparse::SparseColMat;

/// One stored entry of a [`SparseColMat`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct Entry {
    /// Position in `w.val()`.
    pub(crate) idx: usize,
    pub(crate) row: usize,
    pub(crate) col: usize,
    pub(crate) val: f64,
}

/// Every stored entry of `w`, column by column, each column's rows in storage order (the
/// order of `w.val()`, so sums over it are the same as a hand-written loop over
/// `(col_ptr, row_idx, val)`).
pub(crate) fn entries(w: &SparseColMat<usize, f64>) -> impl Iterator<Item = Entry> + '_ {
    let (cp, ri, val) = (w.symbolic().col_ptr(), w.symbolic().row_idx(), w.val());
    (0..w.ncols()).flat_map(move |col| {
        (cp[col]..cp[col + 1]).map(move |idx| Entry { idx, row: ri[idx], col, val: val[idx] })
    })
}

/// The stored diagonal entries of `w`, in storage order.
pub(crate) fn diagonal(w: &SparseColMat<usize, f64>) -> impl Iterator<Item = Entry> + '_ {
    entries(w).filter(|e| e.row == e.col)
}
