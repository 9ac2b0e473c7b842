//! The generalized eigenproblem `W phi = lambda M phi` with lumped (diagonal) `M`.
//!
//! Substituting `y = M^{1/2} phi` gives the standard symmetric problem for
//! `A = M^{-1/2} W M^{-1/2}`. Its smallest eigenvalues are the largest of the shift-invert
//! operator `Op = M^{1/2} (W - sigma M)^{-1} M^{1/2}` (`mu = 1 / (lambda - sigma)`), found by
//! our block Krylov-Schur solver ([`crate::krylov`]) over faer's sparse Cholesky. The exact
//! null space of `W` (the constant vector on every connected component) is deflated
//! explicitly. Small problems use a dense decomposition.

use std::time::Instant;

use faer::sparse::SparseColMat;
use faer::{Mat, MatMut, MatRef};
use tdsearch_mesh::TriMesh;

use crate::blas;
use crate::dense::sym_eigen;
use crate::error::SpectralError;
use crate::krylov::{BlockKrylov, Deflation, KrylovParams};
use crate::laplacian::{cotan_laplacian, matrix_components, vertex_lumped_mass, MassKind};
use crate::shift_invert::ShiftInvert;

/// The solver aims this factor below [`EigenConfig::tol`].
pub const AIM_FACTOR: f64 = 1e-1;

/// [`EigenConfig::accept_tol`] for descriptors: a residual of 1e-5 moves no vertex of a TD
/// histogram by a measurable amount, and every mesh with long thin triangles stays
/// describable (their floor is above the strict 1e-8 for any double-precision solver).
pub const DESCRIPTOR_ACCEPT_TOL: f64 = 1e-5;

/// The largest problem the dense fallback accepts (an `n` by `n` matrix is formed).
pub const DENSE_MAX_VERTICES: usize = 6000;

/// Parameters of [`generalized_eigen`].
#[derive(Debug, Clone, PartialEq)]
pub struct EigenConfig {
    /// Number of eigenpairs (smallest eigenvalues, zero modes included).
    pub k: usize,
    /// Required relative residual `|W phi - lambda M phi| / |W phi|` of every returned pair
    /// (default `1e-8`). The solver aims `AIM_FACTOR` (1/10) below it and stops early only
    /// at the solver's attainable floor (about 4e-10 on a 50k-vertex TOSCA mesh, where ARPACK
    /// reaches 1e-11).
    pub tol: f64,
    /// The largest residual accepted when the iteration stops improving above `tol` (its
    /// attainable floor); `None` (the default) makes `tol` a hard bound. Meshes with long
    /// thin triangles have floors above 1e-8 for any double-precision solver (a 1 x 1e-3
    /// plane: 2e-6 here, 7e-7 for ARPACK; a cylinder of 500:1 triangles: 7e-8 here, 1.7e-8
    /// for ARPACK), because the floor grows like `eps * lambda_max / lambda`. Descriptors,
    /// insensitive at that level, set it (`tdsearch-descriptor` uses 1e-5); the reported
    /// [`SolveStats::max_rel_residual`] is always the residual reached.
    pub accept_tol: Option<f64>,
    /// Seed of the ChaCha start block (the output is a deterministic function of the input
    /// and this seed).
    pub seed: u64,
    /// Initial block size of the Krylov solver; `None` chooses `ceil(sqrt(k))` clamped to
    /// `[8, 16]` (small blocks converge in fewer solves). The block grows when a converged
    /// cluster of equal eigenvalues fills it (a sphere has `2l + 1` copies of `l(l+1)`,
    /// about `2 sqrt(k)` at the k-th eigenvalue), up to `max_block_size`.
    pub block_size: Option<usize>,
    /// Largest basis size before a thick restart; `None` chooses `2 k + 2 b`.
    pub max_basis: Option<usize>,
    /// The block grows up to this size when a converged cluster of equal eigenvalues is as
    /// large as the block (so copies may be missing). Default 64.
    pub max_block_size: usize,
    /// Restart budget before [`SpectralError::NotConverged`].
    pub max_restarts: usize,
    /// Problems with at most this many vertices are solved densely.
    pub dense_below: usize,
    /// The shift `sigma < 0`; `None` uses the reference's
    /// `-1e-3 * trace(W) / trace(M) / N`.
    pub sigma: Option<f64>,
    /// Use two threads for the block solves and products (results are identical either way).
    pub parallel: bool,
    /// Refuse problems whose basis and factor would need more memory than this.
    pub max_memory_bytes: usize,
}

impl Default for EigenConfig {
    fn default() -> Self {
        Self {
            k: 100,
            tol: 1e-8,
            accept_tol: None,
            seed: 0x7d5e_a2c4,
            block_size: None,
            max_basis: None,
            max_block_size: 64,
            max_restarts: 200,
            dense_below: 600,
            sigma: None,
            parallel: true,
            max_memory_bytes: 8 << 30,
        }
    }
}

impl EigenConfig {
    /// The default configuration for `k` eigenpairs.
    pub fn with_k(k: usize) -> Self {
        Self { k, ..Self::default() }
    }
}

/// Which algorithm produced a [`Spectrum`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolveMethod {
    /// Dense symmetric eigendecomposition of `M^{-1/2} W M^{-1/2}`.
    Dense,
    /// Shift-invert block Krylov-Schur over a sparse Cholesky factorization.
    ShiftInvertBlockKrylov,
}

impl SolveMethod {
    /// A short stable name (`dense`, `shift-invert-block-krylov`).
    pub fn as_str(self) -> &'static str {
        match self {
            SolveMethod::Dense => "dense",
            SolveMethod::ShiftInvertBlockKrylov => "shift-invert-block-krylov",
        }
    }
}

/// What a solve cost and how it went. Times are wall-clock seconds.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveStats {
    /// The algorithm used.
    pub method: SolveMethod,
    /// Matrix size.
    pub n: usize,
    /// Eigenpairs returned.
    pub k: usize,
    /// The shift used (0 for the dense method).
    pub sigma: f64,
    /// Connected components of `W`'s graph whose constant vector was deflated exactly.
    pub zero_modes: usize,
    /// Krylov block size (0 for dense).
    pub block_size: usize,
    /// Krylov basis size at restart (0 for dense).
    pub max_basis: usize,
    /// Thick restarts performed.
    pub restarts: usize,
    /// Block applications of the shift-invert operator.
    pub block_solves: usize,
    /// Columns solved in total (`block_solves * block_size`).
    pub column_solves: usize,
    /// Nonzeros of the Cholesky factor.
    pub factor_nnz: usize,
    /// Largest relative residual `|W phi - lambda M phi| / |W phi|` over the nonzero modes.
    pub max_rel_residual: f64,
    /// Largest `|W phi| / (max_i W_ii |phi|)` over the zero modes (an absolute criterion:
    /// their relative residual is meaningless).
    pub max_zero_mode_residual: f64,
    /// Largest `|phi_i^T M phi_j - delta_ij|`.
    pub max_orthogonality_error: f64,
    /// Seconds to factorize `W - sigma M` (symbolic and numeric).
    pub factorize_s: f64,
    /// Seconds in the iteration (or the dense decomposition).
    pub iterate_s: f64,
    /// Of which: applying the operator (block solves).
    pub op_s: f64,
    /// Of which: orthogonalisation.
    pub orth_s: f64,
    /// Of which: Rayleigh-Ritz.
    pub rayleigh_ritz_s: f64,
    /// Of which: restarts and forming Ritz vectors.
    pub restart_s: f64,
    /// Seconds computing residuals and final Rayleigh quotients.
    pub verify_s: f64,
    /// Seconds for the whole [`generalized_eigen`] call.
    pub total_s: f64,
    /// Seconds to assemble `W` and `M` (only set by [`laplace_beltrami_spectrum`]).
    pub assemble_s: f64,
    /// Every exact verification: (operator tolerance used, largest pencil residual found).
    pub verify_history: Vec<(f64, f64)>,
}

/// Eigenpairs of `W phi = lambda M phi`: eigenvalues ascending, eigenvectors `M`-orthonormal.
#[derive(Debug, Clone)]
pub struct Spectrum {
    values: Vec<f64>,
    /// Column-major `n` by `k`.
    vectors: Vec<f64>,
    n: usize,
    residuals: Vec<f64>,
    stats: SolveStats,
}

impl Spectrum {
    /// Eigenvalues, ascending (zero modes first, reported as exactly 0).
    pub fn eigenvalues(&self) -> &[f64] {
        &self.values
    }

    /// Eigenvector `i` (`#V` entries), `M`-normalised. Panics if `i >= self.len()`.
    pub fn eigenvector(&self, i: usize) -> &[f64] {
        &self.vectors[i * self.n..(i + 1) * self.n]
    }

    /// Number of vertices (rows of every eigenvector).
    pub fn n_vertices(&self) -> usize {
        self.n
    }

    /// Number of eigenpairs.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether there are no eigenpairs.
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Largest relative residual `|W phi - lambda M phi| / |W phi|` over the nonzero modes.
    pub fn max_rel_residual(&self) -> f64 {
        self.stats.max_rel_residual
    }

    /// Per-pair residuals: relative for nonzero modes, the absolute criterion of
    /// [`SolveStats::max_zero_mode_residual`] for zero modes.
    pub fn residuals(&self) -> &[f64] {
        &self.residuals
    }

    /// How the solve went.
    pub fn stats(&self) -> &SolveStats {
        &self.stats
    }

    /// Mutable statistics (so callers can add their own timings).
    pub(crate) fn stats_mut(&mut self) -> &mut SolveStats {
        &mut self.stats
    }

    /// All eigenvectors, column-major `n` by `len()`.
    pub fn eigenvectors_col_major(&self) -> &[f64] {
        &self.vectors
    }
}

/// The reference's shift: `-1e-3 * max(trace(W) / trace(M) / N, 1e-12)`.
pub fn default_sigma(w: &SparseColMat<usize, f64>, mass: &[f64]) -> f64 {
    let n = w.nrows().max(1);
    let (cp, ri, val) = (w.symbolic().col_ptr(), w.symbolic().row_idx(), w.val());
    let mut tw = 0.0;
    for c in 0..w.ncols() {
        for idx in cp[c]..cp[c + 1] {
            if ri[idx] == c {
                tw += val[idx];
            }
        }
    }
    let tm: f64 = mass.iter().sum();
    -1e-3 * (tw / tm / n as f64).max(1e-12)
}

/// The `k` smallest eigenpairs of `W phi = lambda M phi` for a symmetric positive
/// semi-definite `W` (as [`cotan_laplacian`]) and a positive lumped mass `mass` (the diagonal
/// of `M`). Eigenvalues ascending, eigenvectors `M`-orthonormal, every pair with relative
/// residual at most `cfg.tol`.
///
/// The constant vector of every connected component of `W`'s graph on which `W 1 = 0` holds
/// is an exact zero mode: it is returned as is (eigenvalue 0) and deflated from the
/// iteration, so one zero eigenvalue per component comes out. Deterministic: the same input
/// and seed give bitwise the same output, whatever the thread count.
///
/// # Errors
/// Mismatched sizes, non-positive mass, `k > n`, a dense problem too large for the fallback,
/// a failed factorization, or [`SpectralError::NotConverged`]; never panics on bad input.
pub fn generalized_eigen(
    w: &SparseColMat<usize, f64>,
    mass: &[f64],
    cfg: &EigenConfig,
) -> Result<Spectrum, SpectralError> {
    let t_total = Instant::now();
    let n = w.nrows();
    validate(w, mass, cfg)?;
    let k = cfg.k;
    // Exact zero modes: components with W 1_c = 0 (relative to the diagonal's scale).
    let defl = zero_modes(w, mass);
    let c = defl.count;
    let sigma = cfg.sigma.unwrap_or_else(|| default_sigma(w, mass));
    if !(sigma < 0.0) || !sigma.is_finite() {
        return Err(SpectralError::InvalidParameter {
            name: "sigma",
            reason: format!("the shift must be negative and finite, got {sigma}"),
        });
    }
    let nev = k.saturating_sub(c);
    let b = cfg.block_size.unwrap_or_else(|| auto_block(k)).max(1);
    let m_max = cfg.max_basis.unwrap_or(2 * nev + 2 * b).max(nev + 2 * b);
    let dense = n <= cfg.dense_below || (nev > 0 && (m_max + b) * 5 / 4 >= n.saturating_sub(c));

    let mut stats = SolveStats {
        method: if dense { SolveMethod::Dense } else { SolveMethod::ShiftInvertBlockKrylov },
        n,
        k,
        sigma: if dense { 0.0 } else { sigma },
        zero_modes: c.min(k),
        block_size: 0,
        max_basis: 0,
        restarts: 0,
        block_solves: 0,
        column_solves: 0,
        factor_nnz: 0,
        max_rel_residual: 0.0,
        max_zero_mode_residual: 0.0,
        max_orthogonality_error: 0.0,
        factorize_s: 0.0,
        iterate_s: 0.0,
        op_s: 0.0,
        orth_s: 0.0,
        rayleigh_ritz_s: 0.0,
        restart_s: 0.0,
        verify_s: 0.0,
        total_s: 0.0,
        assemble_s: 0.0,
        verify_history: Vec::new(),
    };

    // Zero-mode vectors in y-space (y = M^{1/2} phi), first min(c, k) of them; allocated
    // after the iteration so the Krylov basis and the result never coexist.
    let zero_block = |k: usize| {
        let mut y = Mat::<f64>::zeros(n, k);
        for v in 0..n {
            let l = defl.label[v];
            if l != usize::MAX && l < k {
                y[(v, l)] = defl.value[v];
            }
        }
        y
    };
    let mut y_all;
    // The residual checks of the returned nonzero modes, when already computed.
    let mut known: Option<Vec<PairCheck>> = None;
    if nev > 0 && dense {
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
        let inv_sqrt: Vec<f64> = mass.iter().map(|m| 1.0 / m.sqrt()).collect();
        let mut a = Mat::<f64>::zeros(n, n);
        let (cp, ri, val) = (w.symbolic().col_ptr(), w.symbolic().row_idx(), w.val());
        for col in 0..n {
            for idx in cp[col]..cp[col + 1] {
                let r = ri[idx];
                a[(r, col)] += val[idx] * inv_sqrt[r] * inv_sqrt[col];
            }
        }
        // Symmetrise exactly.
        for col in 0..n {
            for r in col + 1..n {
                let s = 0.5 * (a[(r, col)] + a[(col, r)]);
                a[(r, col)] = s;
                a[(col, r)] = s;
            }
        }
        let (_vals, vecs) = sym_eigen(a.as_ref())?;
        // The c smallest are the null space (returned exactly instead); keep the next nev.
        let chosen: Vec<usize> = (c..c + nev).collect();
        let mut ydense = Mat::<f64>::zeros(n, nev);
        for (i, &src) in chosen.iter().enumerate() {
            ydense.as_mut().col_mut(i).copy_from(vecs.as_ref().col(src));
        }
        // Make them exactly orthogonal to the exact zero modes.
        defl.apply(ydense.as_mut());
        for i in 0..nev {
            let nrm = blas::norm2(col_slice(ydense.as_ref(), i));
            for v in 0..n {
                ydense[(v, i)] /= nrm;
            }
        }
        y_all = zero_block(k);
        for i in 0..nev {
            y_all.as_mut().col_mut(c + i).copy_from(ydense.as_ref().col(i));
        }
        stats.iterate_s = t0.elapsed().as_secs_f64();
    } else if nev > 0 {
        let needed = 8 * (n * (m_max + 2 * b) + 2 * n * k) + 8 * w.compute_nnz() * 12;
        if needed > cfg.max_memory_bytes {
            return Err(SpectralError::TooLarge {
                needed_bytes: needed,
                limit_bytes: cfg.max_memory_bytes,
            });
        }
        let t0 = Instant::now();
        let op = ShiftInvert::new(w, mass, sigma)?;
        stats.factorize_s = t0.elapsed().as_secs_f64();
        stats.factor_nnz = op.factor_nnz;
        let t1 = Instant::now();
        let params = KrylovParams {
            nev,
            block: b,
            max_block: cfg.max_block_size.max(b),
            m_max,
            keep: nev + (m_max - nev) / 3,
            max_restarts: cfg.max_restarts,
            seed: cfg.seed,
            parallel: cfg.parallel,
        };
        let mut solver = BlockKrylov::new(n, &defl, params);
        let apply = |x: faer::MatMut<'_, f64>| op.apply(x, cfg.parallel);
        // Operator tolerance: start near the aim and tighten until the pencil residuals
        // (checked exactly) reach it, or stop improving (the solver's attainable floor);
        // then the hard bound (cfg.tol, or cfg.accept_tol at the floor) must hold.
        let aim = cfg.tol * AIM_FACTOR;
        let bound = cfg.accept_tol.map_or(cfg.tol, |a| a.max(cfg.tol));
        let mut tol_op = aim;
        let mut verify_s = 0.0;
        // The best verified Ritz vectors so far, copied only when the iteration continues.
        let mut best: Option<(f64, Mat<f64>, Vec<PairCheck>)> = None;
        let mut last_checks: Option<Vec<PairCheck>> = None;
        let inv_sqrt: Vec<f64> = mass.iter().map(|m| 1.0 / m.sqrt()).collect();
        let mut last_worst = f64::INFINITY;
        let mut final_worst = f64::INFINITY;
        let mut from_solver = false;
        loop {
            match solver.run(&apply, tol_op) {
                Ok(_theta) => {}
                Err(SpectralError::NotConverged { converged, wanted, restarts, .. }) => {
                    // The solver leaves its current Ritz vectors in place: check them exactly
                    // (the residual reported is the one reached, never a placeholder).
                    let (checks, reached) =
                        check_y(w, mass, &inv_sqrt, solver.ritz_vectors(), cfg.parallel);
                    let best_seen = best.as_ref().map_or(f64::INFINITY, |b| b.0);
                    if reached <= bound && reached <= best_seen {
                        best = None;
                        final_worst = reached;
                        from_solver = true;
                        last_checks = Some(checks);
                        break;
                    }
                    if best_seen <= bound {
                        break;
                    }
                    return Err(SpectralError::NotConverged {
                        converged,
                        wanted,
                        restarts,
                        max_rel_residual: reached.min(best_seen).min(last_worst),
                    });
                }
                Err(e) => return Err(e),
            }
            let tv = Instant::now();
            let (checks, worst) = check_y(w, mass, &inv_sqrt, solver.ritz_vectors(), cfg.parallel);
            verify_s += tv.elapsed().as_secs_f64();
            stats.verify_history.push((tol_op, worst));
            let stagnated = worst > 0.5 * last_worst;
            last_worst = worst;
            let best_worst = best.as_ref().map_or(f64::INFINITY, |b| b.0);
            let done = worst <= aim || stagnated || tol_op < 1e-15;
            if worst <= best_worst {
                // Drop the older copy first: at most one copy coexists with the basis.
                best = None;
                if done {
                    final_worst = worst;
                    from_solver = true;
                    last_checks = Some(checks);
                    break;
                }
                if worst <= bound {
                    best = Some((worst, solver.ritz_vectors().to_owned(), checks));
                }
            } else if done {
                break;
            }
            tol_op = (tol_op * 0.1 * aim / worst).clamp(tol_op * 1e-3, tol_op * 0.1);
        }
        stats.block_size = solver.block_size();
        stats.max_basis = solver.max_basis();
        if !from_solver {
            solver.release();
            match &best {
                Some((w, _, _)) => final_worst = *w,
                None => final_worst = last_worst,
            }
        }
        if final_worst > bound || !final_worst.is_finite() {
            return Err(SpectralError::NotConverged {
                converged: 0,
                wanted: nev,
                restarts: solver.restarts,
                max_rel_residual: final_worst,
            });
        }
        y_all = zero_block(k);
        {
            let src = match &best {
                Some((_, yb, _)) => yb.as_ref(),
                None => solver.ritz_vectors(),
            };
            for i in 0..nev {
                y_all.as_mut().col_mut(c + i).copy_from(src.col(i));
            }
        }
        known = match best {
            Some((_, _, checks)) => Some(checks),
            None => last_checks,
        };
        solver.release();
        stats.iterate_s = t1.elapsed().as_secs_f64() - verify_s;
        stats.verify_s = verify_s;
        stats.restarts = solver.restarts;
        stats.block_solves = solver.block_applies;
        stats.column_solves = solver.column_applies;
        stats.op_s = solver.op_seconds;
        stats.orth_s = solver.orth_seconds;
        stats.rayleigh_ritz_s = solver.rr_seconds;
        stats.restart_s = solver.restart_seconds;
    } else {
        y_all = zero_block(k);
    }
    let tv = Instant::now();
    let spectrum = finish(w, mass, y_all, c.min(k), known, stats, cfg.parallel)?;
    let mut spectrum = spectrum;
    spectrum.stats.verify_s += tv.elapsed().as_secs_f64();
    spectrum.stats.total_s = t_total.elapsed().as_secs_f64();
    Ok(spectrum)
}

/// Assembles `W` and the Voronoi mass of `mesh` and solves with `cfg`.
pub fn laplace_beltrami_spectrum(
    mesh: &TriMesh,
    cfg: &EigenConfig,
) -> Result<Spectrum, SpectralError> {
    let t0 = Instant::now();
    if mesh.n_vertices() == 0 {
        return Err(SpectralError::Empty);
    }
    let w = cotan_laplacian(mesh);
    let m = vertex_lumped_mass(mesh, MassKind::Voronoi);
    let assemble = t0.elapsed().as_secs_f64();
    let mut s = generalized_eigen(&w, &m, cfg)?;
    s.stats_mut().assemble_s = assemble;
    Ok(s)
}

fn auto_block(k: usize) -> usize {
    let r = (k as f64).sqrt().ceil() as usize;
    r.clamp(8, 16)
}

fn validate(
    w: &SparseColMat<usize, f64>,
    mass: &[f64],
    cfg: &EigenConfig,
) -> Result<(), SpectralError> {
    let n = w.nrows();
    if n == 0 {
        return Err(SpectralError::Empty);
    }
    if w.ncols() != n || mass.len() != n {
        return Err(SpectralError::DimensionMismatch(format!(
            "W is {}x{} and the mass has {} entries",
            w.nrows(),
            w.ncols(),
            mass.len()
        )));
    }
    if let Some((v, &m)) = mass.iter().enumerate().find(|(_, m)| !(**m > 0.0) || !m.is_finite()) {
        return Err(SpectralError::NonPositiveMass { vertex: v, mass: m });
    }
    let cp = w.symbolic().col_ptr();
    for c in 0..n {
        if w.val()[cp[c]..cp[c + 1]].iter().any(|v| !v.is_finite()) {
            return Err(SpectralError::NonFiniteMatrix { column: c });
        }
    }
    if cfg.k == 0 {
        return Err(SpectralError::InvalidParameter {
            name: "k",
            reason: "at least one eigenpair".into(),
        });
    }
    if cfg.k > n {
        return Err(SpectralError::TooManyEigenpairs {
            k: cfg.k,
            reason: format!("the problem has only {n} vertices"),
        });
    }
    if let Some(a) = cfg.accept_tol {
        if !(a > 0.0) || !(a < 1.0) {
            return Err(SpectralError::InvalidParameter {
                name: "accept_tol",
                reason: format!("must be in (0, 1), got {a}"),
            });
        }
    }
    if !(cfg.tol > 0.0) || !(cfg.tol < 1.0) {
        return Err(SpectralError::InvalidParameter {
            name: "tol",
            reason: format!("must be in (0, 1), got {}", cfg.tol),
        });
    }
    if let Some(b) = cfg.block_size {
        if b == 0 || b > 512 {
            return Err(SpectralError::InvalidParameter {
                name: "block_size",
                reason: format!("must be in 1..=512, got {b}"),
            });
        }
    }
    Ok(())
}

/// The deflatable zero modes: components `c` of W's graph with `|W 1_c|_inf <= 1e-10 max|W_ii|`,
/// as y-space vectors `sqrt(m_v) / sqrt(sum_c m)`.
fn zero_modes(w: &SparseColMat<usize, f64>, mass: &[f64]) -> Deflation {
    let n = w.nrows();
    let (labels, count) = matrix_components(w);
    let (cp, ri, val) = (w.symbolic().col_ptr(), w.symbolic().row_idx(), w.val());
    let mut row_sum = vec![0.0f64; n];
    let mut row_abs = vec![0.0f64; n];
    for c in 0..n {
        for idx in cp[c]..cp[c + 1] {
            row_sum[ri[idx]] += val[idx];
            row_abs[ri[idx]] += val[idx].abs();
        }
    }
    let scale = row_abs.iter().copied().fold(0.0f64, f64::max).max(f64::MIN_POSITIVE);
    let mut ok = vec![true; count];
    for v in 0..n {
        if row_sum[v].abs() > 1e-10 * scale {
            ok[labels[v]] = false;
        }
    }
    // Renumber the deflatable components 0..count in order of first vertex.
    let mut new_id = vec![usize::MAX; count];
    let mut next = 0;
    for v in 0..n {
        let l = labels[v];
        if ok[l] && new_id[l] == usize::MAX {
            new_id[l] = next;
            next += 1;
        }
    }
    let mut comp_mass = vec![0.0f64; next];
    let label: Vec<usize> = labels.iter().map(|&l| new_id[l]).collect();
    for v in 0..n {
        if label[v] != usize::MAX {
            comp_mass[label[v]] += mass[v];
        }
    }
    let value = (0..n)
        .map(|v| if label[v] == usize::MAX { 0.0 } else { (mass[v] / comp_mass[label[v]]).sqrt() })
        .collect();
    Deflation { label, value, count: next }
}

fn col_slice(m: MatRef<'_, f64>, c: usize) -> &[f64] {
    m.col(c).try_as_col_major().expect("contiguous column").as_slice()
}

/// Columns per chunk when residuals are computed (bounds the temporary memory).
const CHUNK_COLS: usize = 32;

/// Per column of `phi` (`M`-normalised or not): the Rayleigh quotient, the relative residual
/// `|W phi - lambda M phi| / |W phi|` and `|W phi|`.
type PairCheck = (f64, f64, f64);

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
                    out.push((lam[c], r2[c].sqrt() / wn.max(f64::MIN_POSITIVE), wn));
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
fn check_y(
    w: &SparseColMat<usize, f64>,
    mass: &[f64],
    inv_sqrt_m: &[f64],
    y: MatRef<'_, f64>,
    parallel: bool,
) -> (Vec<PairCheck>, f64) {
    let checks = pencil_residuals(w, mass, y, Some(inv_sqrt_m), parallel);
    let worst = checks.iter().fold(0.0f64, |a, c| a.max(c.1));
    (checks, worst)
}

fn col_slice_mut(m: MatMut<'_, f64>, c: usize) -> &mut [f64] {
    m.col_mut(c).try_as_col_major_mut().expect("contiguous column").as_slice_mut()
}

/// From y-space vectors (zero modes first) to the final spectrum: phi = M^{-1/2} y, Rayleigh
/// quotients, residuals, a sign convention, ascending order. `known` holds the checks of the
/// nonzero modes (columns `n_zero..`) when the caller already computed them on these very
/// vectors (they are then not recomputed: the scaling to `phi` is the same operation).
fn finish(
    w: &SparseColMat<usize, f64>,
    mass: &[f64],
    y: Mat<f64>,
    n_zero: usize,
    known: Option<Vec<PairCheck>>,
    mut stats: SolveStats,
    parallel: bool,
) -> Result<Spectrum, SpectralError> {
    let (n, k) = (y.nrows(), y.ncols());
    let inv_sqrt: Vec<f64> = mass.iter().map(|m| 1.0 / m.sqrt()).collect();
    let mut phi = y;
    for c in 0..k {
        for (x, f) in col_slice_mut(phi.as_mut(), c).iter_mut().zip(&inv_sqrt) {
            *x *= f;
        }
    }
    let diag_max = {
        let (cp, ri, val) = (w.symbolic().col_ptr(), w.symbolic().row_idx(), w.val());
        let mut d = 0.0f64;
        for c in 0..n {
            for idx in cp[c]..cp[c + 1] {
                if ri[idx] == c {
                    d = d.max(val[idx].abs());
                }
            }
        }
        d.max(f64::MIN_POSITIVE)
    };
    let res = match known {
        Some(nonzero) if nonzero.len() == k - n_zero => {
            let mut r = pencil_residuals(w, mass, phi.as_ref().subcols(0, n_zero), None, parallel);
            r.extend(nonzero);
            r
        }
        _ => pencil_residuals(w, mass, phi.as_ref(), None, parallel),
    };
    let mut pairs: Vec<(f64, usize, f64)> = Vec::with_capacity(k);
    for (c, &(lam, rel, wn)) in res.iter().enumerate() {
        if c < n_zero {
            let pn = blas::norm2(col_slice(phi.as_ref(), c)).max(f64::MIN_POSITIVE);
            pairs.push((0.0, c, wn / (diag_max * pn)));
        } else {
            pairs.push((lam.max(0.0), c, rel));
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
    // M-orthonormality check, G = Phi^T M Phi by chunks of columns.
    let all = MatRef::from_column_major_slice(&vectors, n, k);
    let mut orth: f64 = 0.0;
    let mut c0 = 0;
    while c0 < k {
        let cols = (2 * CHUNK_COLS).min(k - c0);
        let mut mphi = Mat::<f64>::zeros(n, cols);
        for c in 0..cols {
            let src = &vectors[(c0 + c) * n..(c0 + c + 1) * n];
            for ((d, &x), &m) in col_slice_mut(mphi.as_mut(), c).iter_mut().zip(src).zip(mass) {
                *d = x * m;
            }
        }
        // G is symmetric: the rows up to the end of this chunk cover the upper triangle.
        let rows = c0 + cols;
        let mut g = Mat::<f64>::zeros(rows, cols);
        blas::qt_z(g.as_mut(), all.subcols(0, rows), mphi.as_ref(), parallel);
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
