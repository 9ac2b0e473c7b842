//! Verification and the final assembly of a [`Spectrum`]: exact pencil residuals of every
//! pair, the sign convention, ascending order and the `M`-orthonormality check.

use faer::reborrow::{Reborrow, ReborrowMut};
use faer::sparse::SparseColMat;
use faer::{Mat, MatMut, MatRef};

use super::{Pencil, SolveStats, Spectrum};
use crate::blas;
use crate::error::SpectralError;
use crate::sparse;

pub(super) fn col_slice(m: MatRef<'_, f64>, c: usize) -> &[f64] {
    m.col(c).try_as_col_major().expect("contiguous column").as_slice()
}

/// Columns per chunk when residuals are computed (bounds the temporary memory).
const CHUNK_COLS: usize = 32;

/// Columns per chunk of the `M`-orthonormality check (the upper triangle of `G` by chunks).
const ORTH_CHUNK_COLS: usize = 16;

/// The checks of one column `phi` (`M`-normalised or not).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct PairCheck {
    /// The Rayleigh quotient `phi^T W phi / phi^T M phi`.
    pub(super) rayleigh: f64,
    /// The relative residual `|W phi - lambda M phi| / |W phi|`.
    pub(super) rel_residual: f64,
    /// `|W phi|`.
    pub(super) w_norm: f64,
}

/// [`PairCheck`] of every column of `x`, read as `phi = scale .* x` (`scale` = `M^{-1/2}`
/// for y-space vectors, all ones for `phi` itself). Chunks of columns; the two halves of the
/// chunks run on two threads when `parallel` (each column is computed the same way either
/// way, so the result does not depend on it).
fn pencil_residuals(
    w: &SparseColMat<usize, f64>,
    mass: &[f64],
    x: MatRef<'_, f64>,
    scale: Option<&[f64]>,
    parallel: bool,
) -> Vec<PairCheck> {
    let k = x.ncols();
    let n_chunks = k.div_ceil(CHUNK_COLS);
    let n = x.nrows();
    let run = |chunks: std::ops::Range<usize>| -> Vec<PairCheck> {
        let mut out = Vec::new();
        // Row-major copies of the chunk (`phi`) and of `W phi`: every stored entry of `W`
        // then updates a whole row of the chunk at once (vectorised), not one column.
        let mut xt = vec![0.0f64; n * CHUNK_COLS];
        let mut wt = vec![0.0f64; n * CHUNK_COLS];
        let (cp, ri, val) = (w.symbolic().col_ptr(), w.symbolic().row_idx(), w.val());
        pulp::Arch::new().dispatch(|| {
            for ch in chunks {
                let c0 = ch * CHUNK_COLS;
                let cols = CHUNK_COLS.min(k - c0);
                let (xt, wt) = (&mut xt[..n * cols], &mut wt[..n * cols]);
                for c in 0..cols {
                    let src = col_slice(x, c0 + c);
                    match scale {
                        Some(sc) => {
                            for v in 0..n {
                                xt[v * cols + c] = src[v] * sc[v];
                            }
                        }
                        None => {
                            for v in 0..n {
                                xt[v * cols + c] = src[v];
                            }
                        }
                    }
                }
                wt.fill(0.0);
                for j in 0..n {
                    let xj = &xt[j * cols..(j + 1) * cols];
                    for idx in cp[j]..cp[j + 1] {
                        let (r, a) = (ri[idx], val[idx]);
                        for (o, &xv) in wt[r * cols..(r + 1) * cols].iter_mut().zip(xj) {
                            *o += a * xv;
                        }
                    }
                }
                let (mut num, mut den) = ([0.0f64; CHUNK_COLS], [0.0f64; CHUNK_COLS]);
                for v in 0..n {
                    let (xr, wr, m) =
                        (&xt[v * cols..(v + 1) * cols], &wt[v * cols..(v + 1) * cols], mass[v]);
                    for c in 0..cols {
                        num[c] += xr[c] * wr[c];
                        den[c] += xr[c] * xr[c] * m;
                    }
                }
                let lam: [f64; CHUNK_COLS] = std::array::from_fn(|c| num[c] / den[c]);
                let (mut r2, mut w2) = ([0.0f64; CHUNK_COLS], [0.0f64; CHUNK_COLS]);
                for v in 0..n {
                    let (xr, wr, m) =
                        (&xt[v * cols..(v + 1) * cols], &wt[v * cols..(v + 1) * cols], mass[v]);
                    for c in 0..cols {
                        let r = wr[c] - lam[c] * m * xr[c];
                        r2[c] += r * r;
                        w2[c] += wr[c] * wr[c];
                    }
                }
                for c in 0..cols {
                    let wn = w2[c].sqrt();
                    out.push(PairCheck {
                        rayleigh: lam[c],
                        rel_residual: r2[c].sqrt() / wn.max(f64::MIN_POSITIVE),
                        w_norm: wn,
                    });
                }
            }
        });
        out
    };
    if parallel && n_chunks >= 2 {
        let h = n_chunks / 2;
        let (mut a, b) = rayon::join(|| run(0..h), || run(h..n_chunks));
        a.extend(b);
        a
    } else {
        run(0..n_chunks)
    }
}

/// The checks of the y-space vectors `y` (`phi = M^{-1/2} y`) and the largest residual.
pub(super) fn check_y(
    w: &SparseColMat<usize, f64>,
    mass: &[f64],
    inv_sqrt_m: &[f64],
    y: MatRef<'_, f64>,
    parallel: bool,
) -> (Vec<PairCheck>, f64) {
    let checks = pencil_residuals(w, mass, y, Some(inv_sqrt_m), parallel);
    let worst = checks.iter().fold(0.0f64, |a, c| a.max(c.rel_residual));
    (checks, worst)
}

fn col_slice_mut(m: MatMut<'_, f64>, c: usize) -> &mut [f64] {
    m.col_mut(c).try_as_col_major_mut().expect("contiguous column").as_slice_mut()
}

/// From y-space vectors (zero modes first) to the final spectrum: phi = M^{-1/2} y, Rayleigh
/// quotients, residuals, a sign convention, ascending order. `known` holds the checks of the
/// nonzero modes (columns `n_zero..`) when the caller already computed them on these very
/// vectors (they are then not recomputed: the scaling to `phi` is the same operation).
pub(super) fn finish(
    p: &Pencil<'_>,
    y: Mat<f64>,
    n_zero: usize,
    known: Option<Vec<PairCheck>>,
    mut stats: SolveStats,
    parallel: bool,
) -> Result<Spectrum, SpectralError> {
    let (w, mass, inv_sqrt) = (p.w, p.mass, p.inv_sqrt);
    let (n, k) = (y.nrows(), y.ncols());
    let mut phi = y;
    for c in 0..k {
        for (x, f) in col_slice_mut(phi.as_mut(), c).iter_mut().zip(inv_sqrt) {
            *x *= f;
        }
    }
    let diag_max =
        sparse::diagonal(w).fold(0.0f64, |d, e| d.max(e.val.abs())).max(f64::MIN_POSITIVE);
    let res = match known {
        Some(nonzero) if nonzero.len() == k - n_zero => {
            let mut r = pencil_residuals(w, mass, phi.as_ref().subcols(0, n_zero), None, parallel);
            r.extend(nonzero);
            r
        }
        _ => pencil_residuals(w, mass, phi.as_ref(), None, parallel),
    };
    let mut pairs: Vec<(f64, usize, f64)> = Vec::with_capacity(k);
    for (c, check) in res.iter().enumerate() {
        if c < n_zero {
            let pn = blas::norm2(col_slice(phi.as_ref(), c)).max(f64::MIN_POSITIVE);
            pairs.push((0.0, c, check.w_norm / (diag_max * pn)));
        } else {
            pairs.push((check.rayleigh.max(0.0), c, check.rel_residual));
        }
    }
    // Ascending; zero modes (exact 0) first in component order.
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut values = Vec::with_capacity(k);
    let mut residuals = Vec::with_capacity(k);
    let mut vectors = vec![0.0f64; n * k];
    let mut max_rel: f64 = 0.0;
    let mut max_zero: f64 = 0.0;
    for (dst, &(lam, src, res)) in vectors.chunks_exact_mut(n.max(1)).zip(&pairs) {
        let p = col_slice(phi.as_ref(), src);
        // Sign convention: the entry of largest magnitude (first such) is positive.
        let mut best = 0;
        for v in 1..n {
            if p[v].abs() > p[best].abs() {
                best = v;
            }
        }
        let sgn = if p[best] < 0.0 { -1.0 } else { 1.0 };
        for (d, &x) in dst.iter_mut().zip(p) {
            *d = sgn * x;
        }
        values.push(lam);
        residuals.push(res);
        if src < n_zero {
            max_zero = max_zero.max(res);
        } else {
            max_rel = max_rel.max(res);
        }
    }
    drop(phi);
    // M-orthonormality check, G = Phi^T M Phi by chunks of columns. G is symmetric: each
    // chunk takes the rows up to its end, so the chunks cover the upper triangle; chunks of
    // 16 columns do about half the work of the whole square (2 n k^2 flops; 5-10 ms at
    // k = 64 on 15k-28k vertices).
    let all = MatRef::from_column_major_slice(&vectors, n, k);
    let mut orth: f64 = 0.0;
    let mut c0 = 0;
    let mut mphi_all = Mat::<f64>::zeros(n, ORTH_CHUNK_COLS.min(k));
    while c0 < k {
        let cols = ORTH_CHUNK_COLS.min(k - c0);
        let mut mphi = mphi_all.as_mut().subcols_mut(0, cols);
        for c in 0..cols {
            let src = &vectors[(c0 + c) * n..(c0 + c + 1) * n];
            for ((d, &x), &m) in col_slice_mut(mphi.rb_mut(), c).iter_mut().zip(src).zip(mass) {
                *d = x * m;
            }
        }
        let rows = c0 + cols;
        let mut g = Mat::<f64>::zeros(rows, cols);
        blas::qt_z(g.as_mut(), all.subcols(0, rows), mphi.rb(), parallel);
        for c in 0..cols {
            for r in 0..rows {
                let target = if r == c0 + c { 1.0 } else { 0.0 };
                orth = orth.max((g[(r, c)] - target).abs());
            }
        }
        c0 += cols;
    }
    stats.max_rel_residual = max_rel;
    stats.max_zero_mode_residual = max_zero;
    stats.max_orthogonality_error = orth;
    Ok(Spectrum { values, vectors, n, residuals, stats })
}
