//! The shift-invert operator `Op = M^{1/2} (W - sigma M)^{-1} M^{1/2}` over faer's sparse
//! Cholesky factorization (AMD ordering, supernodal, analysed once).

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::reborrow::ReborrowMut;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymbolicCholeskyRaw, SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::SparseColMat;
use faer::{Conj, MatMut, Par, Side};

use crate::error::SpectralError;
use crate::sparse;

/// A factorized `K = W - sigma M` and `sqrt(M)`, applied to blocks of vectors.
pub(crate) struct ShiftInvert {
    symbolic: SymbolicCholesky<usize>,
    values: Vec<f64>,
    sqrt_m: Vec<f64>,
    /// Nonzeros of the Cholesky factor.
    pub(crate) factor_nnz: usize,
    /// Whether the supernodal variant was selected.
    pub(crate) _supernodal: bool,
}

impl ShiftInvert {
    /// Factorizes `W - sigma M` (`sigma < 0`, so the matrix is positive definite).
    pub(crate) fn new(
        w: &SparseColMat<usize, f64>,
        mass: &[f64],
        sigma: f64,
    ) -> Result<Self, SpectralError> {
        let n = w.nrows();
        // K = W - sigma M: same pattern as W, whose diagonal is always stored.
        let mut val = w.val().to_vec();
        let mut has_diag = vec![false; n];
        for e in sparse::diagonal(w) {
            val[e.idx] -= sigma * mass[e.col];
            has_diag[e.col] = true;
        }
        if let Some(c) = has_diag.iter().position(|&d| !d) {
            return Err(SpectralError::DimensionMismatch(format!(
                "the stiffness matrix has no stored diagonal entry in column {c}"
            )));
        }
        let k = SparseColMat::new(w.symbolic().to_owned().map_err(fe)?, val);
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: if n >= 2000 {
                SupernodalThreshold::FORCE_SUPERNODAL
            } else {
                SupernodalThreshold::AUTO
            },
            ..Default::default()
        };
        let symbolic =
            factorize_symbolic_cholesky(k.symbolic(), Side::Lower, SymmetricOrdering::Amd, params)
                .map_err(fe)?;
        let mut values = vec![0.0f64; symbolic.len_val()];
        // Sequential numeric factorization: its result must not depend on the thread count.
        let par = Par::Seq;
        let req = symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default());
        let mut buf =
            MemBuffer::try_new(req).map_err(|e| SpectralError::Factorization(format!("{e:?}")))?;
        symbolic
            .factorize_numeric_llt::<f64>(
                &mut values,
                k.as_ref(),
                Side::Lower,
                LltRegularization::default(),
                par,
                MemStack::new(&mut buf),
                Default::default(),
            )
            .map_err(|e| SpectralError::Factorization(format!("{e:?}")))?;
        let supernodal = matches!(symbolic.raw(), SymbolicCholeskyRaw::Supernodal(_));
        let factor_nnz = values.len();
        Ok(Self {
            symbolic,
            values,
            sqrt_m: mass.iter().map(|m| m.sqrt()).collect(),
            factor_nnz,
            _supernodal: supernodal,
        })
    }

    /// `x <- M^{1/2} K^{-1} M^{1/2} x`, in place, sequentially.
    pub(crate) fn apply_in_place(&self, mut x: MatMut<'_, f64>) {
        let ncols = x.ncols();
        if ncols == 0 {
            return;
        }
        for j in 0..ncols {
            let col = x.rb_mut().col_mut(j).try_as_col_major_mut().expect("contiguous column");
            for (v, s) in col.as_slice_mut().iter_mut().zip(&self.sqrt_m) {
                *v *= s;
            }
        }
        let par = Par::Seq;
        let req = self.symbolic.solve_in_place_scratch::<f64>(ncols, par);
        let mut buf = MemBuffer::new(req);
        LltRef::new(&self.symbolic, &self.values).solve_in_place_with_conj(
            Conj::No,
            x.rb_mut(),
            par,
            MemStack::new(&mut buf),
        );
        for j in 0..ncols {
            let col = x.rb_mut().col_mut(j).try_as_col_major_mut().expect("contiguous column");
            for (v, s) in col.as_slice_mut().iter_mut().zip(&self.sqrt_m) {
                *v *= s;
            }
        }
    }

    /// As [`Self::apply_in_place`], the columns split into two fixed halves solved on two
    /// threads when `parallel` (the split depends only on the block width, never on the
    /// thread count, so the result is the same either way).
    pub(crate) fn apply(&self, x: MatMut<'_, f64>, parallel: bool) {
        let ncols = x.ncols();
        if parallel && ncols >= 8 {
            let (a, b) = x.split_at_col_mut(ncols / 2);
            rayon::join(|| self.apply_in_place(a), || self.apply_in_place(b));
        } else {
            self.apply_in_place(x);
        }
    }
}

fn fe(e: faer::sparse::FaerError) -> SpectralError {
    SpectralError::Factorization(format!("{e:?}"))
}
