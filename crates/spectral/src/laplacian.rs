//! The cotangent stiffness matrix `W` and the lumped mass `M` of a triangle mesh.

use faer::sparse::{SparseColMat, SymbolicSparseColMat};
use tdsearch_mesh::TriMesh;

/// How the lumped (diagonal) mass matrix distributes each triangle's area to its corners.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MassKind {
    /// Mixed Voronoi areas of Meyer et al. 2003, as `igl::massmatrix(.., VORONOI)`: a
    /// non-obtuse triangle gives each corner its Voronoi area; an obtuse triangle gives half
    /// its area to the obtuse corner and a quarter to each other corner. The reference.
    #[default]
    Voronoi,
    /// A third of each triangle's area to each corner.
    Barycentric,
}

/// Per-face corner cotangents `[cot at corner 0, cot at corner 1, cot at corner 2]` and the
/// doubled area, or `None` for a triangle of zero area (it contributes nothing).
fn face_geometry(p: &[[f64; 3]], f: &[u32; 3]) -> Option<([f64; 3], [f64; 3], f64)> {
    let [a, b, c] = f.map(|i| p[i as usize]);
    let sub = |x: [f64; 3], y: [f64; 3]| [x[0] - y[0], x[1] - y[1], x[2] - y[2]];
    let dot = |x: [f64; 3], y: [f64; 3]| x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    let cross_norm = |x: [f64; 3], y: [f64; 3]| {
        let n = [x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]];
        dot(n, n).sqrt()
    };
    // Same expression as ref_td.cotan_laplacian_numpy: cot(a; b, c) = (u.v) / |u x v|
    // with u = b - a, v = c - a, each corner with its own cross product.
    let cot = |a: [f64; 3], b: [f64; 3], c: [f64; 3]| {
        let u = sub(b, a);
        let v = sub(c, a);
        dot(u, v) / cross_norm(u, v)
    };
    let dbl_area = cross_norm(sub(b, a), sub(c, a));
    if !(dbl_area > 0.0) || !dbl_area.is_finite() {
        return None;
    }
    let cots = [cot(a, b, c), cot(b, c, a), cot(c, a, b)];
    if cots.iter().any(|x| !x.is_finite()) {
        return None;
    }
    // Squared length of the edge opposite each corner.
    let l2 = [dot(sub(b, c), sub(b, c)), dot(sub(c, a), sub(c, a)), dot(sub(a, b), sub(a, b))];
    Some((cots, l2, dbl_area))
}

/// The cotangent stiffness matrix `W`, `#V` by `#V`, symmetric positive semi-definite, equal
/// to `-igl::cotmatrix(V, F)` (and to `ref_td.cotan_laplacian_numpy`).
///
/// Off-diagonal `W[i][j] = -(cot a_ij + cot b_ij) / 2` summed over the triangles sharing the
/// edge `ij` (one triangle on a boundary edge, several on a non-manifold edge); the diagonal is
/// minus the sum of its row, so `W 1 = 0`. It is the weak (integrated) Laplacian: no mass is
/// divided out. The pattern holds exactly the diagonal plus both directions of every edge
/// (`nnz = V + 2E`), with rows sorted in every column, and is exactly symmetric (each edge's
/// weight is summed once). Triangles of zero area (or with an infinite cotangent) contribute
/// nothing, not even pattern.
pub fn cotan_laplacian(mesh: &TriMesh) -> SparseColMat<usize, f64> {
    let p = mesh.positions();
    let n = p.len();
    // (lo, hi, weight) per triangle edge, in face order.
    let mut edges: Vec<(u32, u32, f64)> = Vec::with_capacity(3 * mesh.faces().len());
    for f in mesh.faces() {
        // A zero-area triangle contributes neither weights nor pattern, so the pattern's
        // connected components are exactly the null space of W.
        let Some((cots, _, _)) = face_geometry(p, f) else {
            continue;
        };
        // Edge opposite corner c joins the other two corners.
        for c in 0..3 {
            let (i, j) = (f[(c + 1) % 3], f[(c + 2) % 3]);
            edges.push((i.min(j), i.max(j), 0.5 * cots[c]));
        }
    }
    stiffness_from_edge_weights(n, edges, None)
}

/// Assembles the symmetric stiffness `W` (`n` by `n`) from per-edge weights `(lo, hi, w)`,
/// `lo < hi`, one entry per triangle (or cover) edge in a fixed order: `W[lo][hi] = W[hi][lo]`
/// is minus the sum of that pair's weights (summed in the given order, once for both
/// directions, so `W` is exactly symmetric), and the diagonal is minus its column's
/// off-diagonal sum, plus `extra_diag[c]` when given. The pattern is the diagonal plus both
/// directions of every distinct pair, rows sorted in every column.
pub(crate) fn stiffness_from_edge_weights(
    n: usize,
    mut edges: Vec<(u32, u32, f64)>,
    extra_diag: Option<&[f64]>,
) -> SparseColMat<usize, f64> {
    // Stable sort: contributions to one edge are summed in face order, once for both
    // directions, so the matrix is exactly symmetric.
    edges.sort_by_key(|e| (e.0, e.1));
    let mut merged: Vec<(u32, u32, f64)> = Vec::with_capacity(edges.len() / 2 + 1);
    for (lo, hi, w) in edges {
        match merged.last_mut() {
            Some(last) if last.0 == lo && last.1 == hi => last.2 += w,
            _ => merged.push((lo, hi, w)),
        }
    }
    let mut n_lower = vec![0usize; n]; // entries above the diagonal in column c (rows < c)
    let mut n_upper = vec![0usize; n]; // entries below the diagonal (rows > c)
    for &(lo, hi, _) in &merged {
        n_lower[hi as usize] += 1;
        n_upper[lo as usize] += 1;
    }
    let mut col_ptr = Vec::with_capacity(n + 1);
    col_ptr.push(0usize);
    for c in 0..n {
        col_ptr.push(col_ptr[c] + n_lower[c] + 1 + n_upper[c]);
    }
    let nnz = col_ptr[n];
    let mut row_idx = vec![0usize; nnz];
    let mut val = vec![0.0f64; nnz];
    // Rows above the diagonal: edges sorted by (lo, hi) visit each column hi with lo ascending.
    let mut cursor: Vec<usize> = col_ptr[..n].to_vec();
    for &(lo, hi, w) in &merged {
        let c = hi as usize;
        row_idx[cursor[c]] = lo as usize;
        val[cursor[c]] = -w;
        cursor[c] += 1;
    }
    // The diagonal slot of each column, then rows below it (ascending hi for each lo).
    let diag_pos: Vec<usize> = cursor.clone();
    for c in 0..n {
        row_idx[diag_pos[c]] = c;
        cursor[c] = diag_pos[c] + 1;
    }
    for &(lo, hi, w) in &merged {
        let c = lo as usize;
        row_idx[cursor[c]] = hi as usize;
        val[cursor[c]] = -w;
        cursor[c] += 1;
    }
    // Diagonal = minus the off-diagonal column sum, summed in row order.
    for c in 0..n {
        let mut s = 0.0;
        for idx in col_ptr[c]..col_ptr[c + 1] {
            if idx != diag_pos[c] {
                s += val[idx];
            }
        }
        val[diag_pos[c]] = -s + extra_diag.map_or(0.0, |d| d[c]);
    }
    let symbolic = SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
    SparseColMat::new(symbolic, val)
}

/// The diagonal of the lumped mass matrix `M`, `#V`, with the chosen corner areas. Its sum is
/// the surface area. A vertex whose triangles all have zero area gets mass 0.
pub fn vertex_lumped_mass(mesh: &TriMesh, kind: MassKind) -> Vec<f64> {
    let p = mesh.positions();
    let mut m = vec![0.0f64; p.len()];
    for f in mesh.faces() {
        let Some((cots, l2, dbl_area)) = face_geometry(p, f) else {
            continue;
        };
        let area = 0.5 * dbl_area;
        let quad = match kind {
            MassKind::Barycentric => [area / 3.0; 3],
            MassKind::Voronoi => {
                if let Some(ob) = (0..3).find(|&c| cots[c] < 0.0) {
                    let mut q = [area / 4.0; 3];
                    q[ob] = area / 2.0;
                    q
                } else {
                    [
                        (l2[2] * cots[2] + l2[1] * cots[1]) / 8.0,
                        (l2[0] * cots[0] + l2[2] * cots[2]) / 8.0,
                        (l2[1] * cots[1] + l2[0] * cots[0]) / 8.0,
                    ]
                }
            }
        };
        for c in 0..3 {
            m[f[c] as usize] += quad[c];
        }
    }
    m
}

/// Connected components of the sparsity graph of a square matrix: `(labels, count)`, labels
/// numbered by first vertex.
pub(crate) fn matrix_components(w: &SparseColMat<usize, f64>) -> (Vec<usize>, usize) {
    let n = w.nrows();
    let col_ptr = w.symbolic().col_ptr();
    let row_idx = w.symbolic().row_idx();
    let mut label = vec![usize::MAX; n];
    let mut count = 0;
    let mut stack = Vec::new();
    for s in 0..n {
        if label[s] != usize::MAX {
            continue;
        }
        label[s] = count;
        stack.push(s);
        while let Some(v) = stack.pop() {
            for &r in &row_idx[col_ptr[v]..col_ptr[v + 1]] {
                if r < n && label[r] == usize::MAX {
                    label[r] = count;
                    stack.push(r);
                }
            }
        }
        count += 1;
    }
    (label, count)
}
