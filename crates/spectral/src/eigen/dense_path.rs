//! The dense path: every eigenpair of `A = M^{-1/2} W M^{-1/2}` from faer's self-adjoint
//! EVD, for problems too small (or too close to `k = n`) for the Krylov solver.

use std::time::Instant;

use faer::Mat;

use super::verify::col_slice;
use super::{with_zero_modes, Pencil, Plan, SolveStats, DENSE_MAX_VERTICES};
use crate::blas;
use crate::dense::sym_eigen;
use crate::error::SpectralError;
use crate::sparse;

/// The y-space vectors (zero modes first, then the `plan.nev` smallest nonzero modes) of
/// the dense decomposition; sets `stats.iterate_s`.
pub(super) fn solve(
    p: &Pencil<'_>,
    plan: &Plan,
    stats: &mut SolveStats,
) -> Result<Mat<f64>, SpectralError> {
    let defl = p.defl;
    let (n, k, c, nev) = (plan.n, plan.k, plan.zero_modes, plan.nev);
    if n > DENSE_MAX_VERTICES {
        return Err(SpectralError::TooManyEigenpairs {
            k,
            reason: format!(
                "with {n} vertices the Krylov basis would span most of the space, and the \
                 dense fallback is limited to {DENSE_MAX_VERTICES} vertices"
            ),
        });
    }
    let t0 = Instant::now();
    let a = scaled_stiffness(p.w, p.inv_sqrt);
    let (_vals, vecs) = sym_eigen(a.as_ref())?;
    // The c smallest are the null space (returned exactly instead); keep the next nev.
    let mut ydense = Mat::<f64>::zeros(n, nev);
    for i in 0..nev {
        ydense.as_mut().col_mut(i).copy_from(vecs.as_ref().col(c + i));
    }
    // Make them exactly orthogonal to the exact zero modes.
    defl.apply(ydense.as_mut());
    for i in 0..nev {
        let nrm = blas::norm2(col_slice(ydense.as_ref(), i));
        for v in 0..n {
            ydense[(v, i)] /= nrm;
        }
    }
    let y_all = with_zero_modes(defl, n, k, ydense.as_ref());
    stats.iterate_s = t0.elapsed().as_secs_f64();
    Ok(y_all)
}

/// `A = M^{-1/2} W M^{-1/2}` as a dense matrix, symmetrised exactly.
fn scaled_stiffness(w: &faer::sparse::SparseColMat<usize, f64>, inv_sqrt: &[f64]) -> Mat<f64> {
    let n = w.nrows();
    let mut a = Mat::<f64>::zeros(n, n);
    for e in sparse::entries(w) {
        a[(e.row, e.col)] += e.val * inv_sqrt[e.row] * inv_sqrt[e.col];
    }
    for col in 0..n {
        for r in col + 1..n {
            let s = 0.5 * (a[(r, col)] + a[(col, r)]);
            a[(r, col)] = s;
            a[(col, r)] = s;
        }
    }
    a
}
