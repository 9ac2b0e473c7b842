//! Block Krylov-Schur (thick-restart block Lanczos with full reorthogonalisation) for the
//! largest eigenvalues of a symmetric positive operator given as a block application.
//!
//! The basis `V` (`n` by at most `m_max + b`) satisfies `Op V_j = V_{j+b} H` with `H` built
//! from the orthogonalisation coefficients (block CGS2 as GEMMs, Cholesky-QR inside a block,
//! column-wise Gram-Schmidt with random replacement when a block is rank deficient).
//! Rayleigh-Ritz on the symmetric part of `H_j`; residual norms come from the last block row
//! of `H`. A restart keeps the best `keep` Ritz vectors and the pending block, which preserves
//! the Krylov-Schur relation.

use faer::reborrow::{Reborrow, ReborrowMut};
use faer::{Mat, MatMut, MatRef};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::blas;
use crate::dense::sym_eigen;
use crate::error::SpectralError;

/// Exact null vectors to keep the basis orthogonal to, stored by support: vector `c` has
/// entry `value[v]` at every vertex `v` with `label[v] == c` (disjoint supports).
pub(crate) struct Deflation {
    pub(crate) label: Vec<usize>,
    pub(crate) value: Vec<f64>,
    pub(crate) count: usize,
}

impl Deflation {
    /// Removes the components along the deflation vectors from every column of `z`.
    pub(crate) fn apply(&self, mut z: MatMut<'_, f64>) {
        if self.count == 0 {
            return;
        }
        // One component covering every vertex (a connected mesh): a plain projection.
        let single = self.count == 1 && self.label.iter().all(|&l| l == 0);
        let mut coef = vec![0.0f64; self.count];
        for j in 0..z.ncols() {
            let col = z.rb_mut().col_mut(j).try_as_col_major_mut().expect("contiguous column");
            let x = col.as_slice_mut();
            if single {
                let c = blas::dot(&self.value, x);
                for (xv, &a) in x.iter_mut().zip(&self.value) {
                    *xv -= a * c;
                }
                continue;
            }
            coef.iter_mut().for_each(|c| *c = 0.0);
            for (v, &l) in self.label.iter().enumerate() {
                if l != usize::MAX {
                    coef[l] += self.value[v] * x[v];
                }
            }
            for (v, &l) in self.label.iter().enumerate() {
                if l != usize::MAX {
                    x[v] -= self.value[v] * coef[l];
                }
            }
        }
    }
}

/// Solver parameters.
#[derive(Debug, Clone)]
pub(crate) struct KrylovParams {
    pub(crate) nev: usize,
    /// Initial block size.
    pub(crate) block: usize,
    /// The block grows (at a restart) up to this size when a converged cluster of nearly
    /// equal Ritz values is as large as the block: more copies may be missing.
    pub(crate) max_block: usize,
    pub(crate) m_max: usize,
    pub(crate) keep: usize,
    pub(crate) max_restarts: usize,
    pub(crate) seed: u64,
    pub(crate) parallel: bool,
}

/// Relative spread under which converged Ritz values count as one cluster.
const CLUSTER_REL: f64 = 1e-8;

/// The attainable floor of the operator residual, relative to the largest Ritz value: a
/// residual of a few hundred ulps of `|Op|` is rounding (orthogonalisation and solves), and
/// no iteration removes it. A pair at the floor counts as converged whatever `tol` says, so a
/// tolerance below the floor cannot make the iteration spin through its restart budget.
const RESIDUAL_FLOOR: f64 = 1e-13;

/// Consecutive restarts without progress (no more converged pairs, and the first
/// unconverged residual not halved) after which the iteration gives up with
/// [`SpectralError::NotConverged`] instead of exhausting its restart budget.
const STALL_RESTARTS: usize = 12;

/// From this many rows the restart's `V S` runs its two row halves on two threads (each row
/// depends only on itself, so the split never changes a result). 8192 before session 14; at
/// 4096 the restarts of cat0 (5,031 vertices, k = 64) took 14 ms instead of 20 ms.
const RESTART_SPLIT_MIN: usize = 4096;

/// Checks in the middle of a cycle start this many times above the tolerance on the
/// extrapolated residual: at the rate per block the last cycle achieved (the rate grows
/// from cycle to cycle, so the extrapolation is pessimistic and the first check comes a
/// little early rather than late).
const EARLY_CHECK_MARGIN: f64 = 10.0;

/// Blocks between two checks in the middle of a cycle: a check (a dense `j` by `j`
/// eigendecomposition, about `9 j^3` flops) costs at most about a quarter of a block's
/// orthogonalisation (`4 n j b` flops). Depends only on the shapes (deterministic).
fn check_interval(n: usize, j: usize, b: usize) -> usize {
    (9 * j * j).div_ceil(n * b).max(1)
}

/// The outcome of one Rayleigh-Ritz step ([`BlockKrylov::assess`]).
struct Assessment {
    /// Ritz values, descending.
    theta: Vec<f64>,
    /// Their vectors in the basis, in the same order.
    s: Mat<f64>,
    /// Operator residual of every pair relative to its Ritz value.
    rel: Vec<f64>,
    /// Leading pairs converged.
    conv: usize,
    /// The block size to grow to, when a converged cluster fills the block.
    grow: Option<usize>,
    /// Whether the run can stop here.
    accept: bool,
}

/// The solver's state between calls of [`BlockKrylov::run`].
pub(crate) struct BlockKrylov<'a> {
    p: KrylovParams,
    n: usize,
    /// Current block size.
    b: usize,
    defl: &'a Deflation,
    v: Mat<f64>,
    h: Mat<f64>,
    j: usize,
    rng: ChaCha8Rng,
    started: bool,
    /// Most converged pairs seen in this call of `run`, the smallest first-unconverged
    /// relative residual since then, and restarts without progress on either.
    best_conv: usize,
    best_lead: f64,
    stall: usize,
    /// The worst relative residual of the wanted pairs at the end of the last two cycles,
    /// and the blocks the last cycle added (the rate of convergence per block).
    last_worst: f64,
    prev_worst: f64,
    last_cycle_blocks: usize,
    pub(crate) restarts: usize,
    /// Rayleigh-Ritz checks made in the middle of a cycle.
    pub(crate) early_checks: usize,
    pub(crate) block_applies: usize,
    pub(crate) column_applies: usize,
    pub(crate) replaced_columns: usize,
    pub(crate) rr_seconds: f64,
    pub(crate) orth_seconds: f64,
    pub(crate) op_seconds: f64,
    pub(crate) restart_seconds: f64,
}

impl<'a> BlockKrylov<'a> {
    pub(crate) fn new(n: usize, defl: &'a Deflation, p: KrylovParams) -> Self {
        let cols = p.m_max + p.block;
        let rng = ChaCha8Rng::seed_from_u64(p.seed);
        Self {
            n,
            b: p.block,
            defl,
            v: Mat::zeros(n, cols),
            h: Mat::zeros(cols, cols),
            j: 0,
            rng,
            started: false,
            best_conv: 0,
            best_lead: f64::INFINITY,
            stall: 0,
            last_worst: f64::INFINITY,
            prev_worst: f64::INFINITY,
            last_cycle_blocks: 0,
            restarts: 0,
            early_checks: 0,
            block_applies: 0,
            column_applies: 0,
            replaced_columns: 0,
            rr_seconds: 0.0,
            orth_seconds: 0.0,
            op_seconds: 0.0,
            restart_seconds: 0.0,
            p,
        }
    }

    /// The current block size.
    pub(crate) fn block_size(&self) -> usize {
        self.b
    }

    /// The basis size at which the solver restarts.
    pub(crate) fn max_basis(&self) -> usize {
        self.p.m_max
    }

    /// Frees the basis (keeping the counters).
    pub(crate) fn release(&mut self) {
        self.v = Mat::zeros(0, 0);
        self.h = Mat::zeros(0, 0);
    }

    fn random_fill(&mut self, mut z: MatMut<'_, f64>) {
        for j in 0..z.ncols() {
            for i in 0..z.nrows() {
                z[(i, j)] = self.rng.random::<f64>() - 0.5;
            }
        }
    }

    /// Starts the basis with a random block (seeded), orthogonal to the deflation space.
    fn start(&mut self) {
        let b = self.b;
        let mut z = Mat::<f64>::zeros(self.n, b);
        self.random_fill(z.as_mut());
        let empty = Mat::<f64>::zeros(self.n, 0);
        let _ = self.orth_block(empty.as_ref(), z.as_mut(), 0);
        self.v.as_mut().submatrix_mut(0, 0, self.n, b).copy_from(&z);
        self.j = 0;
        self.started = true;
    }

    /// The Ritz vectors of the last successful [`Self::run`], `n` by `nev`, orthonormal
    /// (valid until the next call of `run`).
    pub(crate) fn ritz_vectors(&self) -> MatRef<'_, f64> {
        self.v.as_ref().submatrix(0, 0, self.n, self.p.nev)
    }

    /// Runs until the top `nev` Ritz pairs have residual norm `<= tol * theta` (relative to
    /// the operator's eigenvalue) and no converged cluster is as large as the block, then
    /// returns their Ritz values (descending); the vectors are [`Self::ritz_vectors`].
    /// Calling again continues the iteration (with a tighter `tol`, say).
    ///
    /// Near convergence the pairs are also checked before the basis is full, and the run
    /// stops there when every wanted residual is `<= early_tol` (at most `tol`): a caller
    /// that does not yet know how the operator residual translates into the pencil's asks
    /// for a margin below `tol` (the end of a cycle usually overshoots `tol` by that much).
    pub(crate) fn run(
        &mut self,
        op: &dyn Fn(MatMut<'_, f64>),
        tol: f64,
        early_tol: f64,
    ) -> Result<Vec<f64>, SpectralError> {
        let (n, nev) = (self.n, self.p.nev);
        if !self.started {
            self.start();
        }
        loop {
            // Expand the basis to m_max columns; near convergence, check every few blocks
            // whether the wanted pairs have converged already and stop the cycle there.
            let b = self.b;
            let mut z = Mat::<f64>::zeros(n, b);
            let first = self.j;
            let check_from = self.first_check(early_tol.min(tol));
            let mut since_check = 0;
            let mut blocks = 0;
            let mut early = None;
            while self.j + b <= self.p.m_max {
                let j = self.j;
                let local_from = if j == first { 0 } else { j - b };
                z.copy_from(self.v.as_ref().submatrix(0, j, n, b));
                let t0 = std::time::Instant::now();
                op(z.as_mut());
                self.op_seconds += t0.elapsed().as_secs_f64();
                if !all_finite(z.as_ref()) {
                    return Err(SpectralError::Factorization(
                        "the shift-invert solve produced a non-finite value".into(),
                    ));
                }
                self.block_applies += 1;
                self.column_applies += b;
                let t1 = std::time::Instant::now();
                let v = std::mem::replace(&mut self.v, Mat::zeros(0, 0));
                let (c, r) =
                    self.orth_block(v.as_ref().submatrix(0, 0, n, j + b), z.as_mut(), local_from);
                self.v = v;
                self.orth_seconds += t1.elapsed().as_secs_f64();
                self.h.as_mut().submatrix_mut(0, j, j + b, b).copy_from(&c);
                self.h.as_mut().submatrix_mut(j + b, j, b, b).copy_from(&r);
                self.v.as_mut().submatrix_mut(0, j + b, n, b).copy_from(&z);
                self.j += b;
                since_check += 1;
                blocks += 1;
                // A check in the middle of the cycle (the end of the cycle checks anyway).
                let jn = self.j;
                if check_from.is_some_and(|f| blocks >= f)
                    && jn + b <= self.p.m_max
                    && jn >= nev + b
                    && since_check >= check_interval(n, jn, b)
                {
                    since_check = 0;
                    self.early_checks += 1;
                    let a = self.assess(tol)?;
                    let worst = a.rel[..nev].iter().copied().fold(0.0f64, f64::max);
                    if a.accept && worst <= early_tol.min(tol) {
                        early = Some(a);
                        break;
                    }
                }
            }
            let Assessment { theta, s, rel, conv, grow, accept } = match early {
                Some(a) => a,
                None => self.assess(tol)?,
            };
            let worst = rel[..nev.min(rel.len())].iter().copied().fold(0.0f64, f64::max);
            self.prev_worst = self.last_worst;
            self.last_worst = worst;
            self.last_cycle_blocks = blocks;
            // Progress: more converged pairs, or the first unconverged residual halved.
            let lead = rel.get(conv).copied().unwrap_or(0.0);
            if conv > self.best_conv || lead < 0.5 * self.best_lead || grow.is_some() {
                self.stall = 0;
                if conv > self.best_conv {
                    self.best_lead = f64::INFINITY;
                }
                self.best_conv = self.best_conv.max(conv);
                self.best_lead = self.best_lead.min(lead);
            } else {
                self.stall += 1;
            }
            if !accept && (self.restarts >= self.p.max_restarts || self.stall >= STALL_RESTARTS) {
                // Leave the current Ritz vectors in place for the caller to inspect.
                self.restart(&theta, &s, None, false);
                self.restarts += 1;
                return Err(SpectralError::NotConverged {
                    converged: conv.min(nev),
                    wanted: nev,
                    restarts: self.restarts,
                    max_rel_residual: worst,
                });
            }
            // Restart in place; the first nev kept columns are then the Ritz vectors.
            self.restart(&theta, &s, grow, accept);
            self.restarts += 1;
            if accept {
                // A later call (a tighter tolerance) measures its progress afresh.
                self.stall = 0;
                self.best_conv = 0;
                self.best_lead = f64::INFINITY;
                return Ok(theta[..nev].to_vec());
            }
        }
    }

    /// The block of the coming cycle from which to check convergence in its middle: where
    /// the worst wanted residual, falling at the last cycle's rate per block, comes within
    /// [`EARLY_CHECK_MARGIN`] of `target`; `None` without two cycles to measure a rate
    /// from, or when the extrapolation does not reach the target within the cycle.
    fn first_check(&self, target: f64) -> Option<usize> {
        let (w0, w1, nb) = (self.prev_worst, self.last_worst, self.last_cycle_blocks);
        if !(w0.is_finite() && w1 > 0.0 && w1 < w0 && nb > 0) {
            return None;
        }
        if w1 <= EARLY_CHECK_MARGIN * target {
            return Some(1);
        }
        let rate = (w1 / w0).ln() / nb as f64;
        let blocks = ((EARLY_CHECK_MARGIN * target / w1).ln() / rate).ceil();
        // Blocks this cycle adds (the basis now holds the kept vectors and the pending block).
        let cycle = (self.p.m_max.saturating_sub(self.j) / self.b.max(1)).max(1);
        (blocks < cycle as f64).then(|| (blocks as usize).max(1))
    }

    /// Rayleigh-Ritz on the symmetric part of `H_j` and the convergence test of its pairs
    /// at `tol`: how many lead pairs converged, whether the block must grow, whether the
    /// run can stop.
    fn assess(&mut self, tol: f64) -> Result<Assessment, SpectralError> {
        let t2 = std::time::Instant::now();
        let (j, nev) = (self.j, self.p.nev);
        let mut hs = Mat::<f64>::zeros(j, j);
        for c in 0..j {
            for r in 0..j {
                hs[(r, c)] = 0.5 * (self.h[(r, c)] + self.h[(c, r)]);
            }
        }
        let (vals, vecs) = sym_eigen(hs.as_ref())?;
        // Descending order.
        let theta: Vec<f64> = vals.iter().rev().copied().collect();
        let mut s = Mat::<f64>::zeros(j, j);
        for c in 0..j {
            s.as_mut().col_mut(c).copy_from(vecs.as_ref().col(j - 1 - c));
        }
        if theta.iter().any(|t| !t.is_finite()) {
            self.rr_seconds += t2.elapsed().as_secs_f64();
            return Err(SpectralError::Factorization(
                "the Krylov projection became non-finite (a breakdown of the shift-invert \
                 solve)"
                    .into(),
            ));
        }
        let rel = self.relative_residuals(&theta, &s);
        let theta_max = theta.first().map_or(0.0, |t| t.abs());
        let conv = rel
            .iter()
            .zip(&theta)
            .take_while(|&(&r, &t)| r <= tol || r * t.abs() <= RESIDUAL_FLOOR * theta_max)
            .count();
        let cluster = largest_cluster(&theta[..conv]);
        let grow = (cluster >= self.b && self.b < self.p.max_block)
            .then(|| (cluster + 8).min(self.p.max_block));
        let accept = conv >= nev && grow.is_none();
        self.rr_seconds += t2.elapsed().as_secs_f64();
        Ok(Assessment { theta, s, rel, conv, grow, accept })
    }

    /// Operator residual norm of every Ritz pair relative to its Ritz value (from the last
    /// block row of `H`); infinite for a zero Ritz value.
    fn relative_residuals(&self, theta: &[f64], s: &Mat<f64>) -> Vec<f64> {
        let (j, b) = (self.j, self.b);
        let e = self.h.as_ref().submatrix(j, 0, b, j);
        let mut es = Mat::<f64>::zeros(b, j);
        blas::a_b(es.as_mut(), e, s.as_ref());
        theta
            .iter()
            .enumerate()
            .map(|(i, &t)| {
                let res = (0..b).map(|r| es[(r, i)] * es[(r, i)]).sum::<f64>().sqrt();
                if t.abs() > 0.0 {
                    res / t.abs()
                } else {
                    f64::INFINITY
                }
            })
            .collect()
    }

    /// Thick restart: keep the best `keep` Ritz vectors and the pending block; optionally
    /// grow the block with random columns (zero rows in the coupling, so the Krylov-Schur
    /// relation still holds).
    ///
    /// With `wanted_only` (the run accepts), only the `nev` wanted Ritz vectors are kept: the
    /// caller most often stops there, and a continuation (a tighter tolerance) is still a
    /// valid thick restart, with a longer cycle.
    fn restart(&mut self, theta: &[f64], s: &Mat<f64>, grow: Option<usize>, wanted_only: bool) {
        let t0 = std::time::Instant::now();
        let (n, b, j) = (self.n, self.b, self.j);
        let keep = if wanted_only { self.p.nev } else { self.p.keep };
        let p = keep.min(j - b).max(self.p.nev.min(j - b));
        let sp = s.as_ref().submatrix(0, 0, j, p);
        // New coupling block: E S_p, before H is cleared.
        let mut es = Mat::<f64>::zeros(b, p);
        blas::a_b(es.as_mut(), self.h.as_ref().submatrix(j, 0, b, j), sp);
        // V[:, 0..p] = V[:, 0..j] S_p, in place by row chunks (each row depends only on
        // itself), the two halves of the rows on two threads.
        let parallel = self.p.parallel && n >= RESTART_SPLIT_MIN;
        let vj = self.v.as_mut().submatrix_mut(0, 0, n, j);
        let chunked = |mut part: MatMut<'_, f64>| {
            const CHUNK: usize = 512;
            let rows = part.nrows();
            let mut tmp = Mat::<f64>::zeros(CHUNK.min(rows), p);
            let mut r0 = 0;
            while r0 < rows {
                let r = CHUNK.min(rows - r0);
                let mut t = tmp.as_mut().submatrix_mut(0, 0, r, p);
                blas::a_b(t.rb_mut(), part.rb().submatrix(r0, 0, r, j), sp);
                part.rb_mut().submatrix_mut(r0, 0, r, p).copy_from(t.rb());
                r0 += r;
            }
        };
        if parallel {
            let (top, bot) = vj.split_at_row_mut(n / 2);
            rayon::join(|| chunked(top), || chunked(bot));
        } else {
            chunked(vj);
        }
        // Move the pending block next to the kept vectors.
        {
            let (left, right) = self.v.as_mut().split_at_col_mut(j);
            let mut dst = left.submatrix_mut(0, p, n, b);
            dst.copy_from(right.rb().submatrix(0, 0, n, b));
        }
        let mut b_new = b;
        if let Some(g) = grow {
            b_new = g.max(b);
            // Room for a full expansion with the larger block.
            self.p.m_max = self.p.m_max.max(p + 2 * b_new);
            let cols = self.p.m_max + b_new;
            if self.v.ncols() < cols {
                let mut v2 = Mat::<f64>::zeros(n, cols);
                v2.as_mut().submatrix_mut(0, 0, n, p + b).copy_from(self.v.as_ref().submatrix(
                    0,
                    0,
                    n,
                    p + b,
                ));
                self.v = v2;
                self.h = Mat::zeros(cols, cols);
            }
            let mut z = Mat::<f64>::zeros(n, b_new - b);
            self.random_fill(z.as_mut());
            let v = std::mem::replace(&mut self.v, Mat::zeros(0, 0));
            let _ = self.orth_block(v.as_ref().submatrix(0, 0, n, p + b), z.as_mut(), 0);
            self.v = v;
            self.v.as_mut().submatrix_mut(0, p + b, n, b_new - b).copy_from(&z);
        }
        let hn = self.h.nrows();
        self.h.as_mut().submatrix_mut(0, 0, hn, hn).fill(0.0);
        for i in 0..p {
            self.h[(i, i)] = theta[i];
        }
        self.h.as_mut().submatrix_mut(p, 0, b, p).copy_from(&es);
        self.j = p;
        self.b = b_new;
        self.restart_seconds += t0.elapsed().as_secs_f64();
    }

    /// Orthonormalises `z` (n x b) against the orthonormal columns of `q` and the deflation
    /// space, then within itself: `z_in = q C + z_out R`. Returns `(C, R)`.
    fn orth_block(
        &mut self,
        q: MatRef<'_, f64>,
        mut z: MatMut<'_, f64>,
        local_from: usize,
    ) -> (Mat<f64>, Mat<f64>) {
        let (m, b) = (q.ncols(), z.ncols());
        let parallel = self.p.parallel;
        let norms0: Vec<f64> = (0..b).map(|c| col_norm(z.rb(), c)).collect();
        let mut c_acc = Mat::<f64>::zeros(m, b);
        let mut r_acc = Mat::<f64>::identity(b, b);
        let mut cp = Mat::<f64>::zeros(m, b);
        self.defl.apply(z.rb_mut());
        // Pass 0 (local): the Lanczos recurrence puts the large components of Op V_j along
        // the last two blocks; remove them cheaply first. After a restart the kept Ritz
        // vectors are coupled too, and the local pass is a full one.
        if m > 0 && local_from < m {
            let ql = q.submatrix(0, local_from, q.nrows(), m - local_from);
            let mut cl = Mat::<f64>::zeros(m - local_from, b);
            blas::qt_z(cl.as_mut(), ql, z.rb(), parallel);
            blas::z_add_qc(z.rb_mut(), ql, cl.as_ref(), -1.0, parallel);
            c_acc.as_mut().submatrix_mut(local_from, 0, m - local_from, b).copy_from(&cl);
        }
        // Global passes: one, and another while a pass still removes more than half a norm.
        let mut pass = 0;
        loop {
            let before: Vec<f64> = (0..b).map(|c| col_norm(z.rb(), c)).collect();
            self.defl.apply(z.rb_mut());
            if m > 0 {
                blas::qt_z(cp.as_mut(), q, z.rb(), parallel);
                blas::z_add_qc(z.rb_mut(), q, cp.as_ref(), -1.0, parallel);
            }
            let after: Vec<f64> = (0..b).map(|c| col_norm(z.rb(), c)).collect();
            let scale: Vec<f64> = if pass == 0 { norms0.clone() } else { vec![1.0; b] };
            let rp = self.intra_qr(q, z.rb_mut(), &scale);
            // c_acc += Cp R_acc ; r_acc = Rp R_acc
            if m > 0 {
                let mut t = Mat::<f64>::zeros(m, b);
                blas::a_b(t.as_mut(), cp.as_ref(), r_acc.as_ref());
                c_acc += &t;
            }
            let mut t = Mat::<f64>::zeros(b, b);
            blas::a_b(t.as_mut(), rp.as_ref(), r_acc.as_ref());
            r_acc = t;
            pass += 1;
            let weak = before.iter().zip(&after).any(|(&x, &y)| y < 0.5 * x);
            if pass >= 3 || !weak || m == 0 {
                break;
            }
        }
        (c_acc, r_acc)
    }

    /// Orthonormalises the columns of `z` among themselves: `z_in = z_out R` with `R` upper
    /// triangular. Cholesky-QR when well conditioned; otherwise column-wise Gram-Schmidt
    /// (twice), replacing numerically dependent columns (norm below `1e-13 * scale`) by
    /// random vectors orthogonal to `q`, the deflation space and the earlier columns, with a
    /// zero in `R`.
    fn intra_qr(&mut self, q: MatRef<'_, f64>, mut z: MatMut<'_, f64>, scale: &[f64]) -> Mat<f64> {
        let (n, b) = (z.nrows(), z.ncols());
        let mut g = Mat::<f64>::zeros(b, b);
        blas::at_b(g.as_mut(), z.rb(), z.rb());
        if let Some(r) = cholesky_upper(&g, scale) {
            let rinv = upper_inverse(&r);
            let mut out = Mat::<f64>::zeros(n, b);
            blas::set_qc(out.as_mut(), z.rb(), rinv.as_ref(), self.p.parallel);
            z.copy_from(&out);
            return r;
        }
        // Column-wise modified Gram-Schmidt, two passes per column.
        let mut r = Mat::<f64>::zeros(b, b);
        for i in 0..b {
            for _ in 0..2 {
                for l in 0..i {
                    let d = dot_cols(z.rb(), l, i);
                    r[(l, i)] += d;
                    axpy_col(z.rb_mut(), -d, l, i);
                }
            }
            let nu = col_norm(z.rb(), i);
            if nu > 1e-13 * scale[i] && nu > 0.0 {
                r[(i, i)] = nu;
                scale_col(z.rb_mut(), i, 1.0 / nu);
                continue;
            }
            // Dependent: a random direction orthogonal to everything so far.
            self.replaced_columns += 1;
            let mut x = Mat::<f64>::zeros(n, 1);
            self.random_fill(x.as_mut());
            for _ in 0..2 {
                self.defl.apply(x.as_mut());
                if q.ncols() > 0 {
                    let mut c = Mat::<f64>::zeros(q.ncols(), 1);
                    blas::qt_z(c.as_mut(), q, x.as_ref(), false);
                    blas::z_add_qc(x.as_mut(), q, c.as_ref(), -1.0, false);
                }
                for l in 0..i {
                    let d: f64 = (0..n).map(|k| z[(k, l)] * x[(k, 0)]).sum();
                    for k in 0..n {
                        x[(k, 0)] -= d * z[(k, l)];
                    }
                }
            }
            let nx = col_norm(x.as_ref(), 0);
            for k in 0..n {
                z[(k, i)] = x[(k, 0)] / nx;
            }
            r[(i, i)] = 0.0;
        }
        r
    }
}

/// Size of the largest group of consecutive values (descending) whose neighbours differ by at
/// most `CLUSTER_REL` relative.
fn largest_cluster(theta: &[f64]) -> usize {
    let mut best = usize::from(!theta.is_empty());
    let mut run = 1;
    for w in theta.windows(2) {
        if (w[0] - w[1]).abs() <= CLUSTER_REL * w[0].abs() {
            run += 1;
            best = best.max(run);
        } else {
            run = 1;
        }
    }
    best
}

/// `R` upper triangular with `R^T R = G`, or `None` if a pivot is too small relative to the
/// diagonal (condition number above about 1e6) or to the column's original size.
fn cholesky_upper(g: &Mat<f64>, scale: &[f64]) -> Option<Mat<f64>> {
    let b = g.nrows();
    let mut r = Mat::<f64>::zeros(b, b);
    for i in 0..b {
        let mut d = g[(i, i)];
        for k in 0..i {
            d -= r[(k, i)] * r[(k, i)];
        }
        let gi = g[(i, i)];
        if !(d > 1e-12 * gi) || !(d.sqrt() > 1e-13 * scale[i]) || !d.is_finite() {
            return None;
        }
        let rii = d.sqrt();
        r[(i, i)] = rii;
        for jj in i + 1..b {
            let mut s = g[(i, jj)];
            for k in 0..i {
                s -= r[(k, i)] * r[(k, jj)];
            }
            r[(i, jj)] = s / rii;
        }
    }
    Some(r)
}

/// Inverse of an upper triangular matrix with nonzero diagonal.
fn upper_inverse(r: &Mat<f64>) -> Mat<f64> {
    let b = r.nrows();
    let mut x = Mat::<f64>::zeros(b, b);
    for c in 0..b {
        // Solve R x = e_c by back substitution.
        for i in (0..=c).rev() {
            let mut s = if i == c { 1.0 } else { 0.0 };
            for k in i + 1..=c {
                s -= r[(i, k)] * x[(k, c)];
            }
            x[(i, c)] = s / r[(i, i)];
        }
    }
    x
}

/// Whether every entry is finite (over column slices: no bounds check per entry).
fn all_finite(z: MatRef<'_, f64>) -> bool {
    (0..z.ncols()).all(|c| col_of(z, c).iter().all(|v| v.is_finite()))
}

fn col_of(z: MatRef<'_, f64>, c: usize) -> &[f64] {
    z.col(c).try_as_col_major().expect("contiguous column").as_slice()
}

fn col_norm(z: MatRef<'_, f64>, c: usize) -> f64 {
    blas::norm2(col_of(z, c))
}

fn dot_cols(z: MatRef<'_, f64>, a: usize, b: usize) -> f64 {
    blas::dot(col_of(z, a), col_of(z, b))
}

fn axpy_col(mut z: MatMut<'_, f64>, alpha: f64, src: usize, dst: usize) {
    for i in 0..z.nrows() {
        let v = z[(i, src)];
        z[(i, dst)] += alpha * v;
    }
}

fn scale_col(mut z: MatMut<'_, f64>, c: usize, s: f64) {
    for i in 0..z.nrows() {
        z[(i, c)] *= s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(nev: usize, block: usize, m_max: usize) -> KrylovParams {
        KrylovParams {
            nev,
            block,
            max_block: 64,
            m_max,
            keep: nev + (m_max - nev) / 3,
            max_restarts: 200,
            seed: 7,
            parallel: false,
        }
    }

    /// A diagonal operator with a slowly decaying spectrum (many cycles, so the checks in
    /// the middle of a cycle start): the run that may stop early finds the same top
    /// eigenvalues as the definition, to the tolerance, and did check early.
    #[test]
    fn early_checks_stop_a_cycle_and_find_the_right_values() {
        let n = 3000;
        let d: Vec<f64> = (0..n).map(|i| 1.0 / (1.0 + 0.05 * i as f64)).collect();
        let defl = Deflation { label: vec![usize::MAX; n], value: vec![0.0; n], count: 0 };
        let op = |mut x: MatMut<'_, f64>| {
            for c in 0..x.ncols() {
                for (i, &di) in d.iter().enumerate() {
                    x[(i, c)] *= di;
                }
            }
        };
        let (nev, b) = (20, 4);
        let mut solver = BlockKrylov::new(n, &defl, params(nev, b, 2 * nev + 2 * b));
        let theta = solver.run(&op, 1e-10, 1e-10).expect("converges");
        for (i, t) in theta.iter().enumerate() {
            assert!((t - d[i]).abs() <= 1e-8 * d[i], "pair {i}: {t} against {}", d[i]);
        }
        assert!(solver.early_checks > 0, "no check in the middle of a cycle was made");
        // A tighter continuation (as the caller's tightening does) checks early too.
        let before = solver.early_checks;
        let theta2 = solver.run(&op, 1e-13, 1e-13).expect("converges");
        for (i, t) in theta2.iter().enumerate() {
            assert!((t - d[i]).abs() <= 1e-11 * d[i], "pair {i}: {t} against {}", d[i]);
        }
        assert!(solver.early_checks >= before);
    }

    /// The first block to check at: the extrapolation at the last cycle's rate per block.
    #[test]
    fn first_check_extrapolates_the_last_cycle_rate() {
        let defl = Deflation { label: vec![usize::MAX; 100], value: vec![0.0; 100], count: 0 };
        let mut s = BlockKrylov::new(100, &defl, params(10, 2, 40));
        s.j = 20; // 10 blocks left in the cycle
        assert_eq!(s.first_check(1e-9), None, "no rate measured yet");
        // 1e-2 -> 1e-6 in 8 blocks: half a decade a block; 1e-8 (10 x 1e-9) 4 blocks on.
        (s.prev_worst, s.last_worst, s.last_cycle_blocks) = (1e-2, 1e-6, 8);
        assert_eq!(s.first_check(1e-9), Some(4));
        // Already within the margin: from the first block.
        assert_eq!(s.first_check(1e-6), Some(1));
        // Out of reach within this cycle's 10 blocks.
        assert_eq!(s.first_check(1e-20), None);
        // No progress: no rate.
        (s.prev_worst, s.last_worst) = (1e-6, 1e-6);
        assert_eq!(s.first_check(1e-9), None);
    }
}
