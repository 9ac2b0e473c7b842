//! The shift-invert operator `Op = M^{1/2} (W - sigma M)^{-1} M^{1/2}` over faer's sparse
//! Cholesky factorization (AMD ordering, supernodal, analysed once).
//!
//! The solves run through our row-major block solve ([`crate::supernodal`]) at the AVX2 and
//! AVX-512 levels when the factor is supernodal, and through faer's solve otherwise
//! ([`SimdLevel::Portable`], small simplicial factors).

use std::sync::Mutex;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymbolicCholeskyRaw, SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::SparseColMat;
use faer::{Conj, MatMut, Par, Side};

use crate::error::SpectralError;
use crate::kernels::{simd_level, Kernel};
use crate::sparse;
use crate::supernodal::{self, BlockFactor, TreeSplit};

/// Without a [`TreeSplit`], from this many columns a block is split into two halves solved
/// on two threads (when the caller allows it). The block solve rounds every column the same
/// whichever columns share its half, so the split never changes a result.
const SPLIT_MIN_COLS: usize = 4;

/// A factorized `K = W - sigma M` and `sqrt(M)`, applied to blocks of vectors.
pub(crate) struct ShiftInvert {
    symbolic: SymbolicCholesky<usize>,
    values: Vec<f64>,
    sqrt_m: Vec<f64>,
    /// Nonzeros of the Cholesky factor.
    pub(crate) factor_nnz: usize,
    /// Whether the supernodal variant was selected.
    pub(crate) _supernodal: bool,
    /// `1 / L[j, j]` of a supernodal factor (for [`supernodal::solve`]); empty otherwise.
    rdiag: Vec<f64>,
    /// The fill-reducing permutation: row `i` of the factor is row `perm[i]` of `K`.
    perm: Vec<usize>,
    /// The two-thread split of the supernodal tree, when it has one.
    split: Option<TreeSplit>,
    /// The row-major block and the tree split's second buffer, kept between solves (fresh
    /// pages cost a fault and a clear each; 2-3 % of a k = 64 run). A concurrent caller
    /// (the column split) finds it locked and allocates its own.
    scratch: Mutex<(Vec<f64>, Vec<f64>)>,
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
        let split = match symbolic.raw() {
            SymbolicCholeskyRaw::Supernodal(sym) => TreeSplit::new(sym),
            SymbolicCholeskyRaw::Simplicial(_) => None,
        };
        let rdiag = match symbolic.raw() {
            SymbolicCholeskyRaw::Supernodal(sym) => supernodal::reciprocal_diagonal(sym, &values),
            SymbolicCholeskyRaw::Simplicial(_) => Vec::new(),
        };
        let perm = match symbolic.perm() {
            Some(p) => p.arrays().0.to_vec(),
            None => (0..n).collect(),
        };
        let factor_nnz = values.len();
        Ok(Self {
            symbolic,
            values,
            sqrt_m: mass.iter().map(|m| m.sqrt()).collect(),
            factor_nnz,
            _supernodal: supernodal,
            rdiag,
            perm,
            split,
            scratch: Mutex::new((Vec::new(), Vec::new())),
        })
    }

    /// The two-thread split of the supernodal tree, if any.
    #[cfg(test)]
    pub(crate) fn tree_split(&self) -> Option<&TreeSplit> {
        self.split.as_ref()
    }

    /// Forgets the tree split (tests of the unsplit solve and of the column split).
    #[cfg(test)]
    pub(crate) fn drop_tree_split(&mut self) {
        self.split = None;
    }

    /// The factor for our block solve, when it is supernodal.
    pub(crate) fn block_factor(&self) -> Option<BlockFactor<'_>> {
        match self.symbolic.raw() {
            SymbolicCholeskyRaw::Supernodal(sym) => {
                Some(BlockFactor::new(sym, &self.values, &self.rdiag))
            }
            SymbolicCholeskyRaw::Simplicial(_) => None,
        }
    }

    /// `x <- M^{1/2} K^{-1} M^{1/2} x` (`x`: n x b, column-major) through our block solve,
    /// in chunks of at most [`supernodal::MAX_COLS`] columns (split evenly). Each chunk is
    /// gathered into a row-major `n x width` block in the factor's order (scaled by
    /// `M^{1/2}`), solved ([`supernodal::solve_split`] through the tree split, its two parts
    /// on two threads when `parallel`; else [`supernodal::solve`]), and scattered back
    /// (scaled again).
    pub(crate) fn apply_block(
        &self,
        kernel: Kernel,
        factor: &BlockFactor<'_>,
        mut x: MatMut<'_, f64>,
        parallel: bool,
    ) {
        let (n, b) = (x.nrows(), x.ncols());
        if b == 0 {
            return;
        }
        let chunks = b.div_ceil(supernodal::MAX_COLS);
        let per = b.div_ceil(chunks);
        let mut guard = self.scratch.try_lock().ok();
        let mut own = (Vec::new(), Vec::new());
        let (buf, spare) = match guard.as_deref_mut() {
            Some((buf, spare)) => (buf, spare),
            None => (&mut own.0, &mut own.1),
        };
        let mut j0 = 0;
        while j0 < b {
            let c = per.min(b - j0);
            let width = supernodal::padded_width(kernel, c);
            // Every lane is written below (the padding lanes zero), so old contents are fine.
            buf.resize(n * width, 0.0);
            let cols: Vec<&[f64]> = (j0..j0 + c)
                .map(|j| x.rb().col(j).try_as_col_major().expect("contiguous column").as_slice())
                .collect();
            for (row, &r) in buf.chunks_exact_mut(width).zip(&self.perm) {
                let s = self.sqrt_m[r];
                for (v, col) in row.iter_mut().zip(&cols) {
                    *v = col[r] * s;
                }
                row[c..].fill(0.0);
            }
            match &self.split {
                Some(split) => {
                    // The split writes every row of `spare` it reads.
                    spare.resize(n * width, 0.0);
                    supernodal::solve_split(kernel, factor, split, buf, spare, width, parallel);
                }
                None => supernodal::solve(kernel, factor, buf, width),
            }
            for j in 0..c {
                let col = x.rb_mut().col_mut(j0 + j).try_as_col_major_mut().expect("contiguous");
                let col = col.as_slice_mut();
                for (i, &r) in self.perm.iter().enumerate() {
                    col[r] = buf[i * width + j] * self.sqrt_m[r];
                }
            }
            j0 += c;
        }
    }

    /// `x <- M^{1/2} K^{-1} M^{1/2} x`, in place, sequentially, through faer's solve.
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

    /// `x <- M^{1/2} K^{-1} M^{1/2} x`, on two threads when `parallel`. Our block solve
    /// splits the supernodal tree ([`TreeSplit`]: each thread streams half of the factor)
    /// or, without a split, the columns into two halves (each column rounds the same
    /// whichever columns share its block); faer's (the portable level) splits the columns
    /// from 8 on, a boundary that depends on the block width alone. Either way the result
    /// does not depend on the thread count.
    pub(crate) fn apply(&self, x: MatMut<'_, f64>, parallel: bool) {
        let ncols = x.ncols();
        match (Kernel::new(simd_level()), self.block_factor()) {
            (Some(kernel), Some(factor)) => {
                if parallel && self.split.is_none() && ncols >= SPLIT_MIN_COLS {
                    let (a, b) = x.split_at_col_mut(ncols / 2);
                    rayon::join(
                        || self.apply_block(kernel, &factor, a, false),
                        || self.apply_block(kernel, &factor, b, false),
                    );
                } else {
                    self.apply_block(kernel, &factor, x, parallel);
                }
            }
            _ if parallel && ncols >= 8 => {
                let (a, b) = x.split_at_col_mut(ncols / 2);
                rayon::join(|| self.apply_in_place(a), || self.apply_in_place(b));
            }
            _ => self.apply_in_place(x),
        }
    }
}

fn fe(e: faer::sparse::FaerError) -> SpectralError {
    SpectralError::Factorization(format!("{e:?}"))
}
