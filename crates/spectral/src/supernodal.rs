//! A supernodal triangular solve `L L^T x = y` for a block of right-hand sides, over faer's
//! numeric supernodal Cholesky factor, with the block stored **row-major**.
//!
//! faer's own solve (`SupernodalLltRef::solve_in_place_with_conj`) works column-major: per
//! supernode a small dense triangular solve and a small GEMM on `b` columns, then a
//! scatter. On the cotangent Laplacians of 5k-50k-vertex meshes most supernodes are a few
//! columns wide, so those calls are dominated by their overhead (0.8-1.6 GFLOP/s on the AVX2
//! EPYC at 3-6 columns). Here the right-hand sides of one row are one contiguous vector of
//! `width` lanes (`width` = `b` rounded up to whole SIMD registers, the padding lanes zero),
//! so every factor entry multiplies a register-resident row with one FMA per register, and
//! the gathered rows of a supernode's off-diagonal pattern are single loads.
//!
//! Layout read from faer 0.24 (`sparse::linalg::cholesky::supernodal`): supernode `s` owns
//! the factor's columns `begin[s]..begin[s + 1]` (`w` of them) and its values are a
//! column-major `(w + p) x w` block at `col_ptr_for_val[s]`, whose top `w x w` is the dense
//! lower triangle (diagonal included) and whose bottom `p` rows belong to the factor rows
//! `supernode(s).pattern()` (all past the supernode's last column), in that order.
//!
//! Determinism: every operation is lane-wise (a multiply, a fused multiply-add, a
//! subtraction) in an order fixed by the factor's structure alone, so the result of a column
//! does not depend on which other columns share its block, on its lane, or on how a block is
//! split between threads; it is the same at AVX2 and AVX-512 (both fuse the multiply-add).
//! Compared with faer's solve it rounds differently (about 1e-15 relative).

use std::ops::Range;

use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;
use pulp::{Simd, WithSimd};

use crate::kernels::Kernel;

/// Most columns one solve takes at once (4 AVX2 or 2 AVX-512 registers a row, so a 4 x 2 or
/// 2 x 4 register tile of accumulators plus the loaded rows fit in 16 registers).
pub(crate) const MAX_COLS: usize = 16;

/// The factor of one supernodal Cholesky `L` (`n x n`, in faer's permuted order), ready for
/// [`solve`].
pub(crate) struct BlockFactor<'a> {
    symbolic: &'a SymbolicSupernodalCholesky<usize>,
    values: &'a [f64],
    /// `1 / L[j, j]`, one per column of `L`.
    rdiag: &'a [f64],
}

impl<'a> BlockFactor<'a> {
    /// `values` and `rdiag` as [`reciprocal_diagonal`] computed them, for this `symbolic`.
    pub(crate) fn new(
        symbolic: &'a SymbolicSupernodalCholesky<usize>,
        values: &'a [f64],
        rdiag: &'a [f64],
    ) -> Self {
        assert_eq!(values.len(), symbolic.len_val());
        assert_eq!(rdiag.len(), symbolic.nrows());
        Self { symbolic, values, rdiag }
    }
}

/// `1 / L[j, j]` for every column `j` of the factor.
pub(crate) fn reciprocal_diagonal(
    symbolic: &SymbolicSupernodalCholesky<usize>,
    values: &[f64],
) -> Vec<f64> {
    let mut rdiag = vec![0.0; symbolic.nrows()];
    for s in 0..symbolic.n_supernodes() {
        let (c0, w, ld, l) = supernode(symbolic, values, s);
        for k in 0..w {
            rdiag[c0 + k] = 1.0 / l[k * ld + k];
        }
    }
    rdiag
}

/// Supernode `s`: its first column, width, leading dimension and column-major values.
#[inline(always)]
fn supernode<'v>(
    symbolic: &SymbolicSupernodalCholesky<usize>,
    values: &'v [f64],
    s: usize,
) -> (usize, usize, usize, &'v [f64]) {
    let c0 = symbolic.supernode_begin()[s];
    let w = symbolic.supernode_end()[s] - c0;
    let ptr = symbolic.col_ptr_for_val();
    let l = &values[ptr[s]..ptr[s + 1]];
    (c0, w, l.len() / w, l)
}

/// The lanes of a row of a block of `ncols` right-hand sides at this kernel's level: `ncols`
/// rounded up to whole registers.
pub(crate) fn padded_width(kernel: Kernel, ncols: usize) -> usize {
    let lanes = match kernel {
        #[cfg(target_arch = "x86_64")]
        Kernel::V4(_) => 8,
        #[cfg(target_arch = "x86_64")]
        Kernel::V3(_) => 4,
    };
    ncols.div_ceil(lanes) * lanes
}

/// `x <- L^{-T} L^{-1} x` for `x` row-major `n x width` (`width` from [`padded_width`], at
/// most [`MAX_COLS`] rounded up), in place, on the calling thread.
pub(crate) fn solve(kernel: Kernel, factor: &BlockFactor<'_>, x: &mut [f64], width: usize) {
    let all = 0..factor.symbolic.n_supernodes();
    sweep(kernel, factor, x, width, Sweep::Forward, std::slice::from_ref(&all));
    sweep(kernel, factor, x, width, Sweep::Backward, std::slice::from_ref(&all));
}

/// One direction of the substitution.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(crate) enum Sweep {
    /// `L y = x`: supernodes in increasing order.
    Forward,
    /// `L^T x = y`: supernodes in decreasing order.
    Backward,
}

/// One direction of the substitution restricted to the supernodes of `ranges` (increasing,
/// disjoint): forward visits them in increasing order, backward in decreasing order. With
/// every supernode, in one call per direction, this is the whole solve; [`TreeSplit`]
/// splits it into independent subtrees.
pub(crate) fn sweep(
    kernel: Kernel,
    factor: &BlockFactor<'_>,
    x: &mut [f64],
    width: usize,
    dir: Sweep,
    ranges: &[Range<usize>],
) {
    assert_eq!(x.len(), factor.symbolic.nrows() * width);
    let op = SweepOp { factor, x, width, dir, ranges };
    match kernel {
        #[cfg(target_arch = "x86_64")]
        Kernel::V4(simd) => Simd::vectorize(simd, op),
        #[cfg(target_arch = "x86_64")]
        Kernel::V3(simd) => Simd::vectorize(simd, op),
    }
}

struct SweepOp<'a, 'f> {
    factor: &'a BlockFactor<'f>,
    x: &'a mut [f64],
    width: usize,
    dir: Sweep,
    ranges: &'a [Range<usize>],
}

impl WithSimd for SweepOp<'_, '_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: Simd>(self, simd: S) {
        let SweepOp { factor, x, width, dir, ranges } = self;
        let (xs, tail) = S::as_mut_simd_f64s(x);
        assert!(tail.is_empty() && width % S::F64_LANES == 0);
        // Registers a row, and rows (forward) or columns (backward) of a register tile:
        // `R * NV` independent accumulators (6 to 8) cover the FMA latency (5 cycles on Zen 1,
        // 4 on later cores) and fit in 16 registers with the loaded row and a broadcast.
        match (width / S::F64_LANES, dir) {
            (1, Sweep::Forward) => forward::<S, 1, 8>(simd, factor, xs, ranges),
            (2, Sweep::Forward) => forward::<S, 2, 4>(simd, factor, xs, ranges),
            (3, Sweep::Forward) => forward::<S, 3, 2>(simd, factor, xs, ranges),
            (4, Sweep::Forward) => forward::<S, 4, 2>(simd, factor, xs, ranges),
            (1, Sweep::Backward) => backward::<S, 1, 8>(simd, factor, xs, ranges),
            (2, Sweep::Backward) => backward::<S, 2, 4>(simd, factor, xs, ranges),
            (3, Sweep::Backward) => backward::<S, 3, 2>(simd, factor, xs, ranges),
            (4, Sweep::Backward) => backward::<S, 4, 2>(simd, factor, xs, ranges),
            (nv, _) => panic!("a block of {nv} registers a row is wider than MAX_COLS"),
        }
    }
}

/// A split of the supernodal elimination tree into two sets of whole subtrees (`parts`, of
/// about equal stored nonzeros) and the rest (`top`: their ancestors), so two threads can
/// sweep the parts at once, each streaming half of the factor.
///
/// A part's supernodes update only rows of their own subtree and of `top` (a supernode's
/// pattern rows are its ancestors), so the forward sweep runs the parts on two buffers, the
/// second accumulating its updates of `top`'s rows from zero; the two are added (first +
/// second, in that order) and `top` is swept last. Backward, `top` goes first and the parts
/// then read only final `top` rows. The arithmetic depends on the tree alone, so one thread
/// running both parts in turn gets the same bits as two.
#[derive(Debug)]
pub(crate) struct TreeSplit {
    /// Supernode ranges of the two parts (increasing, disjoint, whole subtrees).
    pub(crate) parts: [Vec<Range<usize>>; 2],
    /// The remaining supernodes, as increasing ranges.
    pub(crate) top: Vec<Range<usize>>,
    /// The factor's rows (columns) of `top`'s supernodes and of the second part, as ranges.
    top_rows: Vec<Range<usize>>,
    second_rows: Vec<Range<usize>>,
}

impl TreeSplit {
    /// The split of `symbolic`'s supernodal tree, or `None` when the supernodes are not in a
    /// postorder (each subtree a contiguous range ending at its root) or no split leaves
    /// `top` below a quarter of the factor.
    pub(crate) fn new(symbolic: &SymbolicSupernodalCholesky<usize>) -> Option<TreeSplit> {
        let ns = symbolic.n_supernodes();
        let begin = symbolic.supernode_begin();
        let end = symbolic.supernode_end();
        let ptr = symbolic.col_ptr_for_val();
        let mut col_sn = vec![0usize; symbolic.nrows()];
        for s in 0..ns {
            col_sn[begin[s]..end[s]].fill(s);
        }
        // Parent: the supernode of the first (smallest) pattern row.
        let parent: Vec<Option<usize>> = (0..ns)
            .map(|s| symbolic.supernode(s).pattern().iter().min().map(|&r| col_sn[r]))
            .collect();
        let mut weight: Vec<usize> = (0..ns).map(|s| ptr[s + 1] - ptr[s]).collect();
        let mut first: Vec<usize> = (0..ns).collect();
        let mut count = vec![1usize; ns];
        let mut children = vec![Vec::new(); ns];
        let mut roots = Vec::new();
        for s in 0..ns {
            match parent[s] {
                Some(p) if p > s => {
                    weight[p] += weight[s];
                    first[p] = first[p].min(first[s]);
                    count[p] += count[s];
                    children[p].push(s);
                }
                Some(_) => return None,
                None => roots.push(s),
            }
        }
        if (0..ns).any(|s| s + 1 - first[s] != count[s]) {
            return None;
        }
        let total: usize = roots.iter().map(|&r| weight[r]).sum();
        // Expand the heaviest subtree into its children while it outweighs all the others.
        let mut cands = roots;
        let mut top = Vec::new();
        let mut top_weight = 0;
        loop {
            let sum: usize = cands.iter().map(|&c| weight[c]).sum();
            let (i, &h) = cands.iter().enumerate().max_by_key(|&(_, &c)| (weight[c], c))?;
            if 2 * weight[h] <= sum + sum / 10 || children[h].is_empty() {
                break;
            }
            cands.swap_remove(i);
            cands.extend_from_slice(&children[h]);
            top.push(h);
            top_weight += weight[h] - children[h].iter().map(|&c| weight[c]).sum::<usize>();
            if 4 * top_weight > total {
                return None;
            }
        }
        // Largest first into the lighter part (ties: the first part).
        cands.sort_by_key(|&c| (std::cmp::Reverse(weight[c]), c));
        let mut parts: [Vec<usize>; 2] = [Vec::new(), Vec::new()];
        let mut load = [0usize; 2];
        for c in cands {
            let p = usize::from(load[1] < load[0]);
            parts[p].push(c);
            load[p] += weight[c];
        }
        if parts[1].is_empty() {
            return None;
        }
        let ranges = |roots: &[usize]| {
            let mut r: Vec<Range<usize>> = roots.iter().map(|&c| first[c]..c + 1).collect();
            r.sort_by_key(|r| r.start);
            r
        };
        top.sort_unstable();
        let top: Vec<Range<usize>> = top.iter().map(|&s| s..s + 1).collect();
        let rows = |sn: &[Range<usize>]| -> Vec<Range<usize>> {
            sn.iter().map(|r| begin[r.start]..end[r.end - 1]).collect()
        };
        let parts = [ranges(&parts[0]), ranges(&parts[1])];
        Some(TreeSplit { top_rows: rows(&top), second_rows: rows(&parts[1]), parts, top })
    }

    /// The fraction of the factor's stored values in `top` (swept by one thread).
    #[cfg(test)]
    pub(crate) fn top_fraction(&self, symbolic: &SymbolicSupernodalCholesky<usize>) -> f64 {
        let ptr = symbolic.col_ptr_for_val();
        let top: usize = self.top.iter().map(|r| ptr[r.end] - ptr[r.start]).sum();
        top as f64 / ptr[symbolic.n_supernodes()].max(1) as f64
    }
}

/// [`solve`] through `split`: the two parts on two threads when `parallel` (in turn
/// otherwise, with the same result). `spare` is a second `n x width` buffer (any contents).
pub(crate) fn solve_split(
    kernel: Kernel,
    factor: &BlockFactor<'_>,
    split: &TreeSplit,
    x: &mut [f64],
    spare: &mut [f64],
    width: usize,
    parallel: bool,
) {
    let rows = |r: &Range<usize>| r.start * width..r.end * width;
    // The second part starts from its own rows of the input and zero in `top`'s rows.
    for r in &split.second_rows {
        spare[rows(r)].copy_from_slice(&x[rows(r)]);
    }
    for r in &split.top_rows {
        spare[rows(r)].fill(0.0);
    }
    let both = |x: &mut [f64], spare: &mut [f64], dir: Sweep| {
        let [a, b] = &split.parts;
        if parallel {
            rayon::join(
                || sweep(kernel, factor, x, width, dir, a),
                || sweep(kernel, factor, spare, width, dir, b),
            );
        } else {
            sweep(kernel, factor, x, width, dir, a);
            sweep(kernel, factor, spare, width, dir, b);
        }
    };
    both(x, spare, Sweep::Forward);
    for r in &split.top_rows {
        for (v, u) in x[rows(r)].iter_mut().zip(&spare[rows(r)]) {
            *v += u;
        }
    }
    for r in &split.second_rows {
        x[rows(r)].copy_from_slice(&spare[rows(r)]);
    }
    sweep(kernel, factor, x, width, Sweep::Forward, &split.top);
    sweep(kernel, factor, x, width, Sweep::Backward, &split.top);
    for r in &split.top_rows {
        spare[rows(r)].copy_from_slice(&x[rows(r)]);
    }
    both(x, spare, Sweep::Backward);
    for r in &split.second_rows {
        x[rows(r)].copy_from_slice(&spare[rows(r)]);
    }
}

/// Row `i` of the block (`NV` registers).
#[inline(always)]
fn row<S: Simd, const NV: usize>(xs: &[S::f64s], i: usize) -> [S::f64s; NV] {
    let r: &[S::f64s; NV] = xs[i * NV..i * NV + NV].try_into().expect("NV registers");
    *r
}

#[inline(always)]
fn row_mut<S: Simd, const NV: usize>(xs: &mut [S::f64s], i: usize) -> &mut [S::f64s; NV] {
    (&mut xs[i * NV..i * NV + NV]).try_into().expect("NV registers")
}

/// Forward substitution over the supernodes of `ranges`, `NV` registers a row, tiles of `R`
/// rows: per supernode, the diagonal triangle, then its off-diagonal rows.
#[inline(always)]
fn forward<S: Simd, const NV: usize, const R: usize>(
    simd: S,
    factor: &BlockFactor<'_>,
    xs: &mut [S::f64s],
    ranges: &[Range<usize>],
) {
    let sym = factor.symbolic;
    for s in ranges.iter().flat_map(|r| r.clone()) {
        let (c0, w, ld, l) = supernode(sym, factor.values, s);
        let pattern = sym.supernode(s).pattern();
        for k in 0..w {
            let col = &l[k * ld..k * ld + w];
            let d = simd.splat_f64s(factor.rdiag[c0 + k]);
            let xk = row_mut::<S, NV>(xs, c0 + k);
            for v in xk.iter_mut() {
                *v = simd.mul_f64s(*v, d);
            }
            let xk = *xk;
            for r in k + 1..w {
                let m = simd.splat_f64s(-col[r]);
                let xr = row_mut::<S, NV>(xs, c0 + r);
                for v in 0..NV {
                    xr[v] = simd.mul_add_e_f64s(m, xk[v], xr[v]);
                }
            }
        }
        // Tiles of R rows, then of 4, 2 and 1 (at most R) for the last few.
        let p = pattern.len();
        let mut i = 0;
        while i + R <= p {
            forward_rows::<S, NV, R>(simd, xs, l, ld, c0, w, i, &pattern[i..i + R]);
            i += R;
        }
        if R > 4 && i + 4 <= p {
            forward_rows::<S, NV, 4>(simd, xs, l, ld, c0, w, i, &pattern[i..i + 4]);
            i += 4;
        }
        if R > 2 && i + 2 <= p {
            forward_rows::<S, NV, 2>(simd, xs, l, ld, c0, w, i, &pattern[i..i + 2]);
            i += 2;
        }
        while i < p {
            forward_rows::<S, NV, 1>(simd, xs, l, ld, c0, w, i, &pattern[i..i + 1]);
            i += 1;
        }
    }
}

/// Backward substitution over the supernodes of `ranges`, last first, `NV` registers a row,
/// tiles of `R` columns: per supernode, the off-diagonal rows, then the triangle.
#[inline(always)]
fn backward<S: Simd, const NV: usize, const R: usize>(
    simd: S,
    factor: &BlockFactor<'_>,
    xs: &mut [S::f64s],
    ranges: &[Range<usize>],
) {
    let sym = factor.symbolic;
    for s in ranges.iter().rev().flat_map(|r| r.clone().rev()) {
        let (c0, w, ld, l) = supernode(sym, factor.values, s);
        let pattern = sym.supernode(s).pattern();
        if !pattern.is_empty() {
            // Tiles of R columns, then of 4, 2 and 1 (at most R) for the last few. Every
            // column's sum runs over the pattern in order whatever its tile, so a column
            // rounds the same at every width.
            let mut k = 0;
            while k + R <= w {
                backward_cols::<S, NV, R>(simd, xs, l, ld, c0, w, k, pattern);
                k += R;
            }
            if R > 4 && k + 4 <= w {
                backward_cols::<S, NV, 4>(simd, xs, l, ld, c0, w, k, pattern);
                k += 4;
            }
            if R > 2 && k + 2 <= w {
                backward_cols::<S, NV, 2>(simd, xs, l, ld, c0, w, k, pattern);
                k += 2;
            }
            while k < w {
                backward_cols::<S, NV, 1>(simd, xs, l, ld, c0, w, k, pattern);
                k += 1;
            }
        }
        // The triangle by columns from the last: x_j is final once scaled, then removed from
        // every earlier row (independent updates, where a dot product per row would be one
        // chain of dependent FMAs).
        for j in (0..w).rev() {
            let d = simd.splat_f64s(factor.rdiag[c0 + j]);
            let xj = row_mut::<S, NV>(xs, c0 + j);
            for v in xj.iter_mut() {
                *v = simd.mul_f64s(*v, d);
            }
            let xj = *xj;
            for k in 0..j {
                let m = simd.splat_f64s(-l[k * ld + j]);
                let xk = row_mut::<S, NV>(xs, c0 + k);
                for v in 0..NV {
                    xk[v] = simd.mul_add_e_f64s(m, xj[v], xk[v]);
                }
            }
        }
    }
}

/// Forward step for the `R` off-diagonal rows `i..i + R` of a supernode (factor rows
/// `rows`): `x[rows] -= L[w + i.., 0..w] x[c0..c0 + w]`, the sum over the supernode's
/// columns in order.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn forward_rows<S: Simd, const NV: usize, const R: usize>(
    simd: S,
    xs: &mut [S::f64s],
    l: &[f64],
    ld: usize,
    c0: usize,
    w: usize,
    i: usize,
    rows: &[usize],
) {
    let mut acc = [[simd.splat_f64s(0.0); NV]; R];
    for k in 0..w {
        let xk = row::<S, NV>(xs, c0 + k);
        let lk: &[f64; R] = l[k * ld + w + i..k * ld + w + i + R].try_into().expect("R rows");
        for r in 0..R {
            let m = simd.splat_f64s(lk[r]);
            for v in 0..NV {
                acc[r][v] = simd.mul_add_e_f64s(m, xk[v], acc[r][v]);
            }
        }
    }
    for r in 0..R {
        let xr = row_mut::<S, NV>(xs, rows[r]);
        for v in 0..NV {
            xr[v] = simd.sub_f64s(xr[v], acc[r][v]);
        }
    }
}

/// Backward step for the `R` columns `k..k + R` of a supernode:
/// `x[c0 + k..] -= L[w.., k..k + R]^T x[pattern]`, the sum over the pattern in order.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn backward_cols<S: Simd, const NV: usize, const R: usize>(
    simd: S,
    xs: &mut [S::f64s],
    l: &[f64],
    ld: usize,
    c0: usize,
    w: usize,
    k: usize,
    pattern: &[usize],
) {
    let p = pattern.len();
    let cols: [&[f64]; R] = core::array::from_fn(|r| &l[(k + r) * ld + w..(k + r) * ld + w + p]);
    let mut acc = [[simd.splat_f64s(0.0); NV]; R];
    for (idx, &i) in pattern.iter().enumerate() {
        let xi = row::<S, NV>(xs, i);
        for r in 0..R {
            let m = simd.splat_f64s(cols[r][idx]);
            for v in 0..NV {
                acc[r][v] = simd.mul_add_e_f64s(m, xi[v], acc[r][v]);
            }
        }
    }
    for r in 0..R {
        let xr = row_mut::<S, NV>(xs, c0 + k + r);
        for v in 0..NV {
            xr[v] = simd.sub_f64s(xr[v], acc[r][v]);
        }
    }
}

#[cfg(test)]
mod tests {
    use faer::Mat;
    use tdsearch_mesh::primitives::{geodesic_sphere, torus};

    use crate::kernels::{Kernel, SimdLevel};
    use crate::laplacian::{cotan_laplacian, vertex_lumped_mass, MassKind};
    use crate::shift_invert::ShiftInvert;

    fn operator(mesh: &tdsearch_mesh::TriMesh) -> ShiftInvert {
        let w = cotan_laplacian(mesh);
        let m = vertex_lumped_mass(mesh, MassKind::Voronoi);
        ShiftInvert::new(&w, &m, -1e-3).expect("positive definite")
    }

    fn block(n: usize, b: usize) -> Mat<f64> {
        Mat::from_fn(n, b, |i, j| ((i * 7919 + j * 104_729) % 1000) as f64 / 500.0 - 1.0)
    }

    /// Our block solve, through the tree split and without it, equals faer's to rounding, at
    /// every kernel level this CPU has and every width from 1 to past one chunk; each
    /// column's bits do not depend on the other columns of its block (solved alone), nor on
    /// whether the two parts of the tree (or, without the split, the two halves of the
    /// columns) ran on two threads.
    #[test]
    fn block_solve_matches_faer_and_rounds_each_column_alone() {
        // A torus (no boundary) and a sphere large enough for supernodes of many widths.
        for (mesh, split) in
            [(torus(64, 40), true), (geodesic_sphere(24), true), (geodesic_sphere(24), false)]
        {
            let mut op = operator(&mesh);
            let tree = op.tree_split().expect("faer's supernodes are postordered");
            assert!(tree.top_fraction(op.block_factor().unwrap().symbolic) < 0.25);
            if !split {
                op.drop_tree_split();
            }
            let factor = op.block_factor().expect("supernodal from 2000 vertices");
            let n = mesh.positions().len();
            for level in [SimdLevel::Avx2, SimdLevel::Avx512] {
                let Some(kernel) = Kernel::new(level) else { continue };
                for b in [1, 3, 4, 5, 6, 8, 11, 16, 17, 23, 40] {
                    let x0 = block(n, b);
                    let mut want = x0.clone();
                    op.apply_in_place(want.as_mut());
                    let mut got = x0.clone();
                    op.apply_block(kernel, &factor, got.as_mut(), false);
                    let scale = want.norm_max();
                    let diff = (&got - &want).norm_max();
                    assert!(diff <= 1e-13 * scale, "{level:?} b {b}: {diff:e} of {scale:e}");
                    for j in 0..b {
                        let mut one = x0.subcols(j, 1).to_owned();
                        op.apply_block(kernel, &factor, one.as_mut(), true);
                        for i in 0..n {
                            assert_eq!(
                                one[(i, 0)].to_bits(),
                                got[(i, j)].to_bits(),
                                "b {b} col {j}"
                            );
                        }
                    }
                    let mut par = x0.clone();
                    op.apply(par.as_mut(), true);
                    let mut seq = x0.clone();
                    op.apply(seq.as_mut(), false);
                    assert!(par == seq, "{level:?} b {b}: the two-thread split changed a bit");
                }
            }
        }
    }
}

#[cfg(test)]
mod timing {
    use tdsearch_mesh::primitives::geodesic_sphere;

    use crate::kernels::{Kernel, SimdLevel};
    use crate::laplacian::{cotan_laplacian, vertex_lumped_mass, MassKind};
    use crate::shift_invert::ShiftInvert;

    /// Times one block solve per width (`cargo test --profile ci -p tdsearch-spectral --lib
    /// -- --ignored --nocapture solve_widths`).
    #[test]
    #[ignore]
    fn solve_widths() {
        let sub: usize = std::env::var("SPHERE").ok().and_then(|v| v.parse().ok()).unwrap_or(50);
        let mesh = geodesic_sphere(sub);
        let w = cotan_laplacian(&mesh);
        let m = vertex_lumped_mass(&mesh, MassKind::Voronoi);
        let op = ShiftInvert::new(&w, &m, -1e-3).unwrap();
        let f = op.block_factor().unwrap();
        let n = m.len();
        let kernel = Kernel::new(SimdLevel::Avx2).unwrap();
        let mut best = f64::MAX;
        let mut sum = 0.0;
        for _ in 0..15 {
            let t = std::time::Instant::now();
            sum += f.values.iter().map(|v| v.abs()).sum::<f64>();
            best = best.min(t.elapsed().as_secs_f64());
        }
        eprintln!("one read of the values: {:.2} ms ({sum:e})", best * 1e3);
        for width in [4, 8, 12, 16] {
            let mut x = vec![1.0; n * width];
            let mut best = f64::MAX;
            for _ in 0..15 {
                let t = std::time::Instant::now();
                super::solve(kernel, &f, &mut x, width);
                best = best.min(t.elapsed().as_secs_f64());
                x.iter_mut().for_each(|v| *v = v.clamp(-1.0, 1.0));
            }
            eprintln!("n {n} nnz {} width {width}: {:.2} ms", op.factor_nnz, best * 1e3);
            let split = super::TreeSplit::new(f.symbolic).unwrap();
            let mut spare = vec![0.0; n * width];
            for parallel in [false, true] {
                let mut best = f64::MAX;
                for _ in 0..15 {
                    let t = std::time::Instant::now();
                    super::solve_split(kernel, &f, &split, &mut x, &mut spare, width, parallel);
                    best = best.min(t.elapsed().as_secs_f64());
                    x.iter_mut().for_each(|v| *v = v.clamp(-1.0, 1.0));
                }
                eprintln!(
                    "  split (top {:.3}), parallel {parallel}: {:.2} ms",
                    split.top_fraction(f.symbolic),
                    best * 1e3
                );
            }
        }
    }
}
