//! The Krylov path: factorize `W - sigma M`, run block Krylov-Schur on the shift-invert
//! operator, and tighten the operator tolerance until the exact pencil residuals reach the
//! aim (or stop improving at the solver's attainable floor).

use std::time::Instant;

use faer::sparse::SparseColMat;
use faer::{Mat, MatMut};

use super::verify::{check_y, PairCheck};
use super::{with_zero_modes, EigenConfig, Pencil, Plan, SolveStats, AIM_FACTOR};
use crate::error::SpectralError;
use crate::krylov::{BlockKrylov, KrylovParams};
use crate::shift_invert::ShiftInvert;

/// What the Krylov path hands to [`super::verify::finish`].
pub(super) struct Solved {
    /// y-space vectors, zero modes first (`n` by `k`).
    pub(super) y: Mat<f64>,
    /// The checks of the nonzero modes when already computed on exactly these vectors.
    pub(super) known: Option<Vec<PairCheck>>,
}

/// Factorizes (at a larger `|sigma|` when a pivot is not positive), iterates and verifies,
/// and runs the iteration again with a larger block and more restarts when it does not
/// converge (`cfg.krylov_retries` times); fills the Krylov fields of `stats`.
pub(super) fn solve(
    p: &Pencil<'_>,
    plan: &Plan,
    cfg: &EigenConfig,
    stats: &mut SolveStats,
) -> Result<Solved, SpectralError> {
    check_memory(p.w, plan, cfg)?;
    let t0 = Instant::now();
    let (op, sigma) = factorize(p, plan.sigma, stats)?;
    stats.factorize_s = t0.elapsed().as_secs_f64();
    stats.factor_nnz = op.factor_nnz;
    stats.sigma = sigma;
    let t1 = Instant::now();
    let apply = |x: MatMut<'_, f64>| op.apply(x, cfg.parallel);
    let mut params = krylov_params(plan, cfg);
    let mut retries = 0;
    loop {
        let mut solver = BlockKrylov::new(plan.n, p.defl, params.clone());
        let outcome = iterate(p, plan, cfg, &mut solver, &apply, stats);
        stats.block_size = solver.block_size();
        stats.max_basis = solver.max_basis();
        let result = outcome.map(|o| collect(p, plan, &solver, o));
        solver.release();
        stats.iterate_s = t1.elapsed().as_secs_f64() - stats.verify_s;
        stats.restarts += solver.restarts;
        stats.early_checks += solver.early_checks;
        stats.block_solves += solver.block_applies;
        stats.column_solves += solver.column_applies;
        stats.op_s += solver.op_seconds;
        stats.orth_s += solver.orth_seconds;
        stats.rayleigh_ritz_s += solver.rr_seconds;
        stats.restart_s += solver.restart_seconds;
        match result {
            Err(e @ SpectralError::NotConverged { .. }) if retries < cfg.krylov_retries => {
                retries += 1;
                params = retry_params(&params, plan, cfg, retries);
                stats.fallbacks.push(format!(
                    "Krylov run {retries} failed ({e}); again with block {}, basis {}, {} \
                     restarts",
                    params.block, params.m_max, params.max_restarts
                ));
            }
            other => return other,
        }
    }
}

/// The shifts tried in turn: `sigma`, `100 sigma`, `1e4 sigma`, and last one at which
/// `W - sigma M` is strictly diagonally dominant (positive definite whatever the rounding).
fn shifts(p: &Pencil<'_>, sigma: f64) -> [f64; 4] {
    // Gershgorin: W - s M is strictly diagonally dominant for s < min_i (W_ii - R_i) / m_i,
    // R_i the off-diagonal absolute row sum.
    let n = p.w.nrows();
    let (mut diag, mut off) = (vec![0.0f64; n], vec![0.0f64; n]);
    for e in crate::sparse::entries(p.w) {
        if e.row == e.col {
            diag[e.row] += e.val;
        } else {
            off[e.row] += e.val.abs();
        }
    }
    let bound = (0..n).map(|i| (diag[i] - off[i]) / p.mass[i]).fold(f64::INFINITY, f64::min);
    let dominant = (1e6 * sigma).min(2.0 * bound.min(0.0));
    [sigma, 1e2 * sigma, 1e4 * sigma, dominant]
}

/// Factorizes `W - sigma M` at the first of [`shifts`] whose Cholesky factorization has only
/// positive pivots (an indefinite or numerically singular `W - sigma M`, from sliver
/// triangles, fails at the reference's tiny shift); returns the operator and its shift.
fn factorize(
    p: &Pencil<'_>,
    sigma: f64,
    stats: &mut SolveStats,
) -> Result<(ShiftInvert, f64), SpectralError> {
    let mut last = None;
    for s in shifts(p, sigma) {
        match ShiftInvert::new(p.w, p.mass, s) {
            Ok(op) => return Ok((op, s)),
            Err(e @ SpectralError::Factorization(_)) => {
                stats.fallbacks.push(format!("{e} at sigma = {s:e}; a larger |sigma| next"));
                last = Some(e);
            }
            Err(e) => return Err(e),
        }
    }
    Err(last.unwrap_or_else(|| SpectralError::Factorization("no shift tried".into())))
}

/// The parameters of retry `attempt` (1, 2, ...): twice the block (up to the largest block,
/// and only while the basis stays well below `n`), a basis to match, a fresh seed and
/// `max(2 max_restarts, 50)` restarts.
fn retry_params(
    prev: &KrylovParams,
    plan: &Plan,
    cfg: &EigenConfig,
    attempt: usize,
) -> KrylovParams {
    let nev = plan.nev;
    let room = plan.n.saturating_sub(plan.zero_modes);
    let mut block = (2 * prev.block).min(prev.max_block.max(prev.block));
    let basis = |b: usize| cfg.max_basis.unwrap_or(2 * nev + 2 * b).max(nev + 2 * b);
    if (basis(block) + block) * 5 / 4 >= room {
        block = prev.block;
    }
    let m_max = basis(block).max(prev.m_max);
    KrylovParams {
        nev,
        block,
        max_block: prev.max_block.max(block),
        m_max,
        keep: nev + (m_max - nev) / 3,
        max_restarts: (2 * prev.max_restarts).max(50),
        seed: cfg.seed ^ (0x9e37_79b9_7f4a_7c15u64.wrapping_mul(attempt as u64)),
        parallel: prev.parallel,
    }
}

/// Refuses problems whose basis and factor would exceed `cfg.max_memory_bytes`.
fn check_memory(
    w: &SparseColMat<usize, f64>,
    plan: &Plan,
    cfg: &EigenConfig,
) -> Result<(), SpectralError> {
    let (n, b) = (plan.n, plan.block);
    let needed = 8 * (n * (plan.m_max + 2 * b) + 2 * n * plan.k) + 8 * w.compute_nnz() * 12;
    if needed > cfg.max_memory_bytes {
        return Err(SpectralError::TooLarge {
            needed_bytes: needed,
            limit_bytes: cfg.max_memory_bytes,
        });
    }
    Ok(())
}

fn krylov_params(plan: &Plan, cfg: &EigenConfig) -> KrylovParams {
    let (nev, b, m_max) = (plan.nev, plan.block, plan.m_max);
    KrylovParams {
        nev,
        block: b,
        max_block: cfg.max_block_size.max(b),
        m_max,
        keep: nev + (m_max - nev) / 3,
        max_restarts: cfg.max_restarts,
        seed: cfg.seed,
        parallel: cfg.parallel,
    }
}

/// Before the first exact verification, a cycle of the iteration stops early (before its
/// basis is full) only with every wanted operator residual this factor below the operator
/// tolerance: what a full cycle usually reaches, and where the pencil residuals are at
/// their floor (a pencil residual is up to a few hundred times the operator's on the
/// TOSCA meshes).
const EARLY_MARGIN: f64 = 1e-3;

/// Where the accepted vectors are when [`iterate`] stops.
enum Outcome {
    /// The solver's current Ritz vectors, with their checks.
    InSolver { checks: Vec<PairCheck> },
    /// A copy taken at an earlier tolerance (the later ones did worse).
    Copy { y: Mat<f64>, checks: Vec<PairCheck> },
}

/// Runs the solver at a shrinking operator tolerance: start at the aim and tighten until
/// the pencil residuals (checked exactly) reach it, or stop improving (the solver's
/// attainable floor); then the hard bound (`cfg.tol`, or `cfg.accept_tol` at the floor)
/// must hold.
fn iterate(
    p: &Pencil<'_>,
    plan: &Plan,
    cfg: &EigenConfig,
    solver: &mut BlockKrylov<'_>,
    apply: &dyn Fn(MatMut<'_, f64>),
    stats: &mut SolveStats,
) -> Result<Outcome, SpectralError> {
    let aim = cfg.tol * AIM_FACTOR;
    let bound = cfg.accept_tol.map_or(cfg.tol, |a| a.max(cfg.tol));
    let check =
        |s: &BlockKrylov<'_>| check_y(p.w, p.mass, p.inv_sqrt, s.ritz_vectors(), cfg.parallel);
    let mut tol_op = aim;
    // The best verified Ritz vectors so far, copied only when the iteration continues.
    let mut best: Option<(f64, Mat<f64>, Vec<PairCheck>)> = None;
    let mut last_worst = f64::INFINITY;
    let not_converged = |restarts: usize, reached: f64| SpectralError::NotConverged {
        converged: 0,
        wanted: plan.nev,
        restarts,
        max_rel_residual: reached,
    };
    loop {
        // Before the first exact check, a cycle stops early only with every operator
        // residual far below `tol_op` (the pencil residual is often a few hundred times the
        // operator's); after one, the tightened `tol_op` already accounts for that.
        let early_tol =
            if stats.verify_history.is_empty() { tol_op * EARLY_MARGIN } else { tol_op };
        match solver.run(apply, tol_op, early_tol) {
            Ok(_theta) => {}
            Err(SpectralError::NotConverged { converged, wanted, restarts, .. }) => {
                // The solver leaves its current Ritz vectors in place: check them exactly
                // (the residual reported is the one reached, never a placeholder).
                let (checks, reached) = check(solver);
                let best_seen = best.as_ref().map_or(f64::INFINITY, |b| b.0);
                if reached <= bound && reached <= best_seen {
                    return Ok(Outcome::InSolver { checks });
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
        let (checks, worst) = check(solver);
        stats.verify_s += tv.elapsed().as_secs_f64();
        stats.verify_history.push((tol_op, worst));
        let stagnated = worst > 0.5 * last_worst;
        last_worst = worst;
        let best_worst = best.as_ref().map_or(f64::INFINITY, |b| b.0);
        let done = worst <= aim || stagnated || tol_op < 1e-15;
        if worst <= best_worst {
            // Drop the older copy first: at most one copy coexists with the basis.
            best = None;
            if done {
                if worst > bound || !worst.is_finite() {
                    return Err(not_converged(solver.restarts, worst));
                }
                return Ok(Outcome::InSolver { checks });
            }
            if worst <= bound {
                best = Some((worst, solver.ritz_vectors().to_owned(), checks));
            }
        } else if done {
            break;
        }
        tol_op = (tol_op * 0.1 * aim / worst).clamp(tol_op * 1e-3, tol_op * 0.1);
    }
    // The loop left with an earlier, better copy (or none at all).
    solver.release();
    match best {
        Some((worst, y, checks)) if worst <= bound && worst.is_finite() => {
            Ok(Outcome::Copy { y, checks })
        }
        Some((worst, _, _)) => Err(not_converged(solver.restarts, worst)),
        None => Err(not_converged(solver.restarts, last_worst)),
    }
}

/// The accepted vectors with the zero modes in front, and their checks.
fn collect(p: &Pencil<'_>, plan: &Plan, solver: &BlockKrylov<'_>, outcome: Outcome) -> Solved {
    let (y, checks) = match outcome {
        Outcome::InSolver { checks } => {
            (with_zero_modes(p.defl, plan.n, plan.k, solver.ritz_vectors()), checks)
        }
        Outcome::Copy { y, checks } => {
            (with_zero_modes(p.defl, plan.n, plan.k, y.as_ref()), checks)
        }
    };
    Solved { y, known: Some(checks) }
}
