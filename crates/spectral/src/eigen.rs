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
use faer::{Mat, MatRef};
use tdsearch_mesh::TriMesh;

use crate::error::SpectralError;
use crate::kernels::{simd_level, SimdLevel};
use crate::krylov::Deflation;
use crate::laplacian::{cotan_laplacian, matrix_components, vertex_lumped_mass, MassKind};
use crate::sparse;

mod dense_path;
mod krylov_path;
mod verify;

use verify::finish;

/// The solver aims this factor below [`EigenConfig::tol`].
pub const AIM_FACTOR: f64 = 1e-1;

/// [`EigenConfig::accept_tol`] for descriptors: a residual of 1e-5 moves no vertex of a TD
/// histogram by a measurable amount, and every mesh with long thin triangles stays
/// describable (their floor is above the strict 1e-8 for any double-precision solver).
pub const DESCRIPTOR_ACCEPT_TOL: f64 = 1e-5;

/// [`EigenConfig::tol`] for descriptors: the residual every pair of a descriptor's spectrum
/// must reach (the solver still aims [`AIM_FACTOR`] below it, and reports what it reached).
/// A relative residual `r` moves an eigenvalue by about `r^2` (relative) and an eigenvector
/// by about `r / gap`; at 1e-6 both stay below the float32 precision of the stored vector on
/// the shared sets (FT equal to the 1e-8 solve on every set), and the solve takes about a
/// quarter less time than at the strict 1e-8 (docs/EVALUATION.md, "The hybrid descriptor").
pub const DESCRIPTOR_TOL: f64 = 1e-6;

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
    /// Initial block size of the Krylov solver; `None` chooses `ceil(0.5 sqrt(k))` clamped
    /// to `[4, 16]` (small blocks converge in fewer solves, and each solve costs a pass of
    /// orthogonalisation over the basis: 4 at k = 32 and 64, 5 at k = 100, 8 at k = 200). The block grows when a converged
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
    /// Further Krylov runs after one that did not converge, each with twice the block size
    /// (up to `max_block_size`), a fresh seed and `max(2 max_restarts, 50)` restarts, before
    /// the dense fallback (problems of at most [`DENSE_MAX_VERTICES`] vertices) or
    /// [`SpectralError::NotConverged`]. Default 1.
    pub krylov_retries: usize,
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
            krylov_retries: 1,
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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SolveMethod {
    /// Dense symmetric eigendecomposition of `M^{-1/2} W M^{-1/2}`.
    Dense,
    /// Shift-invert block Krylov-Schur over a sparse Cholesky factorization (the default).
    #[default]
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

/// What a solve cost and how it went. Times are wall-clock seconds; every field of
/// [`SolveStats::default`] is zero (or empty).
#[derive(Debug, Clone, PartialEq, Default)]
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
    /// Convergence checks (Rayleigh-Ritz) made before the basis was full: near convergence
    /// a cycle stops as soon as the wanted pairs have converged.
    pub early_checks: usize,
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
    /// The vector level of the orthogonalisation kernels ([`crate::simd_level`]).
    pub simd_level: SimdLevel,
    /// Every fallback taken, in order, and why (a factorization retried at a larger
    /// `|sigma|`, a Krylov run repeated with another block size, the dense path after a
    /// Krylov failure); empty for a solve that went as planned.
    pub fallbacks: Vec<String>,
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
    let tw = sparse::diagonal(w).fold(0.0, |t, e| t + e.val);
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
    // Called from outside rayon's pool, every two-thread split (8-10 a Krylov block: the
    // two sweeps of the block solve, the orthogonalisation's products, ...) would be sent
    // to the pool as a cold job while this thread sleeps until it ends: two wake-ups
    // across threads per split. On a worker, a split is a push onto its own deque that the
    // other worker steals. The splits depend on the shapes only, so the result is the
    // same bits either way (session 15: cat0 k = 64 0.097 s against 0.105 s, median 0.102
    // against 0.118 s over 5 interleaved runs).
    if cfg.parallel && rayon::current_thread_index().is_none() && rayon::current_num_threads() > 1 {
        return rayon::scope(|_| solve_pencil(w, mass, cfg));
    }
    solve_pencil(w, mass, cfg)
}

/// [`generalized_eigen`] on the calling thread.
fn solve_pencil(
    w: &SparseColMat<usize, f64>,
    mass: &[f64],
    cfg: &EigenConfig,
) -> Result<Spectrum, SpectralError> {
    let t_total = Instant::now();
    validate(w, mass, cfg)?;
    // Exact zero modes: components with W 1_c = 0 (relative to the diagonal's scale).
    let defl = zero_modes(w, mass);
    let sigma = cfg.sigma.unwrap_or_else(|| default_sigma(w, mass));
    if !(sigma < 0.0) || !sigma.is_finite() {
        return Err(SpectralError::InvalidParameter {
            name: "sigma",
            reason: format!("the shift must be negative and finite, got {sigma}"),
        });
    }
    let plan = Plan::new(w.nrows(), defl.count, sigma, cfg);
    let mut stats = SolveStats {
        method: if plan.dense { SolveMethod::Dense } else { SolveMethod::ShiftInvertBlockKrylov },
        n: plan.n,
        k: plan.k,
        sigma: if plan.dense { 0.0 } else { sigma },
        zero_modes: plan.zero_modes.min(plan.k),
        simd_level: simd_level(),
        ..SolveStats::default()
    };
    let inv_sqrt: Vec<f64> = mass.iter().map(|m| 1.0 / m.sqrt()).collect();
    let pencil = Pencil { w, mass, inv_sqrt: &inv_sqrt, defl: &defl };
    let mut fell_back = false;
    let (y_all, known) = if plan.nev == 0 {
        (zero_block(&defl, plan.n, plan.k), None)
    } else if plan.dense {
        (dense_path::solve(&pencil, &plan, &mut stats)?, None)
    } else {
        match krylov_path::solve(&pencil, &plan, cfg, &mut stats) {
            Ok(solved) => (solved.y, solved.known),
            // Whatever passed validation gets a spectrum: small problems go dense.
            Err(e @ (SpectralError::NotConverged { .. } | SpectralError::Factorization(_)))
                if plan.n <= DENSE_MAX_VERTICES =>
            {
                stats
                    .fallbacks
                    .push(format!("dense decomposition after the Krylov path failed: {e}"));
                stats.method = SolveMethod::Dense;
                stats.sigma = 0.0;
                fell_back = true;
                (dense_path::solve(&pencil, &plan, &mut stats)?, None)
            }
            Err(e) => return Err(e),
        }
    };
    let tv = Instant::now();
    let n_zero = plan.zero_modes.min(plan.k);
    let mut spectrum = finish(&pencil, y_all, n_zero, known, stats, cfg.parallel)?;
    spectrum.stats.verify_s += tv.elapsed().as_secs_f64();
    spectrum.stats.total_s = t_total.elapsed().as_secs_f64();
    // A fallback answers to the same bound as the Krylov path it replaces.
    let bound = cfg.accept_tol.map_or(cfg.tol, |a| a.max(cfg.tol));
    let reached = spectrum.stats.max_rel_residual;
    if fell_back && !(reached <= bound) {
        return Err(SpectralError::NotConverged {
            converged: spectrum.residuals[n_zero..].iter().filter(|&&r| r <= bound).count(),
            wanted: plan.nev,
            restarts: spectrum.stats.restarts,
            max_rel_residual: reached,
        });
    }
    Ok(spectrum)
}

/// The problem every phase reads: `W`, the mass, `M^{-1/2}` and the deflation space.
struct Pencil<'a> {
    w: &'a SparseColMat<usize, f64>,
    mass: &'a [f64],
    inv_sqrt: &'a [f64],
    defl: &'a Deflation,
}

/// The sizes of one solve, fixed before any work: how many pairs the iteration must find,
/// the Krylov block and basis, the shift, and whether the dense path runs instead.
#[derive(Debug, Clone)]
struct Plan {
    /// Matrix size.
    n: usize,
    /// Eigenpairs wanted, zero modes included.
    k: usize,
    /// Deflated exact zero modes (may exceed `k`).
    zero_modes: usize,
    /// Nonzero modes to compute: `k - zero_modes`, or 0.
    nev: usize,
    /// Initial Krylov block size.
    block: usize,
    /// Krylov basis size at restart.
    m_max: usize,
    /// The shift (negative).
    sigma: f64,
    /// Whether the dense path runs.
    dense: bool,
}

impl Plan {
    fn new(n: usize, zero_modes: usize, sigma: f64, cfg: &EigenConfig) -> Self {
        let k = cfg.k;
        let nev = k.saturating_sub(zero_modes);
        let b = cfg.block_size.unwrap_or_else(|| auto_block(k)).max(1);
        let m_max = cfg.max_basis.unwrap_or(2 * nev + 2 * b).max(nev + 2 * b);
        let dense = n <= cfg.dense_below
            || (nev > 0 && (m_max + b) * 5 / 4 >= n.saturating_sub(zero_modes));
        Self { n, k, zero_modes, nev, block: b, m_max, sigma, dense }
    }
}

/// The first `min(count, k)` zero-mode vectors in y-space (`y = M^{1/2} phi`) as the
/// leading columns of an `n` by `k` matrix, the rest zero.
fn zero_block(defl: &Deflation, n: usize, k: usize) -> Mat<f64> {
    let mut y = Mat::<f64>::zeros(n, k);
    for v in 0..n {
        let l = defl.label[v];
        if l != usize::MAX && l < k {
            y[(v, l)] = defl.value[v];
        }
    }
    y
}

/// [`zero_block`] followed by the columns of `nonzero` (the nonzero modes). Allocated only
/// after the iteration, so the Krylov basis and the result never coexist with a copy.
fn with_zero_modes(defl: &Deflation, n: usize, k: usize, nonzero: MatRef<'_, f64>) -> Mat<f64> {
    let mut y = zero_block(defl, n, k);
    for i in 0..nonzero.ncols() {
        y.as_mut().col_mut(defl.count + i).copy_from(nonzero.col(i));
    }
    y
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

/// The default block size, `ceil(0.5 sqrt(k))` in `[4, 16]`. Measured (AMD EPYC, AVX2;
/// crates/spectral/README.md): session 10 moved it from `ceil(sqrt(k))` in `[8, 16]` to
/// `ceil(0.7 sqrt(k))` (40 % fewer column solves at k = 32, 8-21 % less time at k = 64);
/// session 14, with the cheaper block solve, to `0.5`: at k = 64 block 4 instead of 6 solves
/// 220-228 columns instead of 258-282 (cat0, horse6, cat1; 7-19 % less time), at k = 100
/// block 5 beat 7 (centaur4, 0.96 s against 0.99 s), at k = 200 block 8 ties 10 (michael11).
fn auto_block(k: usize) -> usize {
    let r = (0.5 * (k as f64).sqrt()).ceil() as usize;
    r.clamp(4, 16)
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
    if let Some(e) = sparse::entries(w).find(|e| !e.val.is_finite()) {
        return Err(SpectralError::NonFiniteMatrix { column: e.col });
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
    let mut row_sum = vec![0.0f64; n];
    let mut row_abs = vec![0.0f64; n];
    for e in sparse::entries(w) {
        row_sum[e.row] += e.val;
        row_abs[e.row] += e.val.abs();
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
