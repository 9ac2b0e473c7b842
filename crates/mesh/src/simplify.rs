//! Simplifying a huge mesh to a vertex budget before its spectrum is computed.
//!
//! [`simplify_to_budget`] reduces a [`TriMesh`] with more than `max_vertices` vertices by
//! quadric edge collapse (meshoptimizer's `meshopt_simplify`, Garland and Heckbert 1997), and
//! falls back to vertex clustering (`meshopt_simplifySloppy`) when the collapses stall above
//! the budget (locked topology: many small components, non-manifold fans). The result is a
//! valid [`TriMesh`] whose vertices are a subset of the input's (positions are not moved), so
//! [`SimplifyReport::source_vertices`] and [`vertex_transfer`] carry per-vertex quantities
//! back to the input mesh.

use meshopt::{SimplifyOptions, VertexDataAdapter};

use crate::trimesh::{cross, dot, is_degenerate, TriMesh};

/// Which algorithm produced the simplified mesh.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum SimplifyMethod {
    /// The mesh was within the budget (or could not be simplified) and came back unchanged.
    Unchanged,
    /// Quadric edge collapse (`meshopt_simplify`), topology preserved.
    EdgeCollapse,
    /// Vertex clustering (`meshopt_simplifySloppy`) after the edge collapses stalled above the
    /// budget; topology is not preserved (holes may close, nearby parts may merge).
    Sloppy,
}

impl SimplifyMethod {
    /// A short name for reports: `unchanged`, `edge-collapse` or `sloppy`.
    pub fn as_str(self) -> &'static str {
        match self {
            SimplifyMethod::Unchanged => "unchanged",
            SimplifyMethod::EdgeCollapse => "edge-collapse",
            SimplifyMethod::Sloppy => "sloppy",
        }
    }
}

/// What [`simplify_to_budget`] did.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct SimplifyReport {
    /// Vertices of the input mesh.
    pub input_vertices: usize,
    /// Faces of the input mesh.
    pub input_faces: usize,
    /// Vertices of the result (at most the budget unless `method` is `Unchanged`).
    pub vertices: usize,
    /// Faces of the result.
    pub faces: usize,
    /// The algorithm that produced the result.
    pub method: SimplifyMethod,
    /// Calls to meshoptimizer (each edge-collapse or clustering attempt counts one).
    pub passes: usize,
    /// Input vertices merged before simplification because their single-precision positions
    /// (what meshoptimizer sees) are equal; welding lets collapses cross what would
    /// otherwise be seams.
    pub welded_vertices: usize,
    /// The geometric error meshoptimizer reports, relative to the mesh extent (the largest
    /// side of the bounding box): 0.01 is a 1% deformation. 0 when unchanged.
    pub relative_error: f64,
    /// Vertices left by the clustering pre-pass of a huge input (see [`PRECLUSTER_FACTOR`]);
    /// 0 when there was none.
    pub preclustered_vertices: usize,
    /// For each vertex of the result, the index of the input vertex it is (positions are
    /// copied, never moved). Empty when `method` is `Unchanged` (the identity).
    pub source_vertices: Vec<u32>,
}

/// Options of the edge collapses: `Regularize` trades a little geometric error for rounder
/// triangles, which the cotangent Laplacian needs (on the 840k-vertex michael11 subdivided
/// twice, simplified to 20k: 2 faces with a corner under 0.1 degree instead of 61).
const EDGE_COLLAPSE_OPTIONS: SimplifyOptions = SimplifyOptions::Regularize;

/// Smallest budget [`simplify_to_budget`] accepts; smaller budgets are raised to it (a
/// tetrahedron has 4 vertices).
pub const MIN_VERTEX_BUDGET: usize = 4;

/// Attempts per algorithm: each retargets the index count from the vertex count it got.
const MAX_PASSES: usize = 4;

/// Aim this much below the budget so one pass usually suffices (vertices per face vary).
const TARGET_SLACK: f64 = 0.97;

/// Inputs with more than this many times the budget's vertices are first reduced to about that
/// many by vertex clustering (`meshopt_simplifySloppy`, one grid pass, tens of millions of
/// triangles a second), and the quadric edge collapses start from there: on the 840k-vertex
/// scan of `docs/HUGE_MESHES.md` this cuts the simplification from 4.1 s to a fraction of a
/// second, while the edge collapses, which keep the shape, still do the last factor of four.
pub const PRECLUSTER_FACTOR: usize = 4;

/// A mesh with at most `max_vertices` vertices approximating `mesh`.
///
/// A mesh with at most `max_vertices` (raised to [`MIN_VERTEX_BUDGET`]) vertices comes back
/// unchanged (a clone), with [`SimplifyMethod::Unchanged`]. Otherwise, in order:
/// 1. vertices with equal single-precision positions are welded;
/// 2. an input with more than [`PRECLUSTER_FACTOR`] times the budget's vertices is first
///    clustered to about that many (one vertex-clustering pass), and the edge collapses
///    start from the clustered faces;
/// 3. quadric edge collapse (meshoptimizer, no error limit: the budget is the only goal)
///    (with meshoptimizer's `Regularize`, for rounder triangles) aims at `3 F max_vertices / V` indices and is retried from the input with a retargeted
///    index count while the vertex count is above the budget, up to four times;
/// 4. if it stalls above the budget (the index count it reaches is well above its target),
///    vertex clustering is tried the same way, from the input;
/// 5. degenerate faces (a repeated vertex, or collinear corners, as [`TriMesh::new`] defines
///    them), slivers (a corner angle under about 0.06 degrees, whose cotangent weight breaks
///    the Laplacian's factorisation) and duplicate faces are dropped and the unused vertices removed, so the result is
///    a valid `TriMesh` that [`TriMesh::new`] would leave as it is.
///
/// Vertex positions are copied from the input (never moved), in the input's order. If every
/// attempt stays above the budget, the smallest result is returned (its vertex count says
/// so); if none gives a non-empty mesh, the input comes back unchanged.
pub fn simplify_to_budget(mesh: &TriMesh, max_vertices: usize) -> (TriMesh, SimplifyReport) {
    simplify_with(mesh, max_vertices, &[SimplifyMethod::EdgeCollapse, SimplifyMethod::Sloppy])
}

/// [`simplify_to_budget`] trying `methods` in order.
fn simplify_with(
    mesh: &TriMesh,
    max_vertices: usize,
    methods: &[SimplifyMethod],
) -> (TriMesh, SimplifyReport) {
    let budget = max_vertices.max(MIN_VERTEX_BUDGET);
    let nv = mesh.n_vertices();
    let mut report = SimplifyReport {
        input_vertices: nv,
        input_faces: mesh.n_faces(),
        vertices: nv,
        faces: mesh.n_faces(),
        method: SimplifyMethod::Unchanged,
        passes: 0,
        welded_vertices: 0,
        relative_error: 0.0,
        preclustered_vertices: 0,
        source_vertices: Vec::new(),
    };
    if nv <= budget {
        return (mesh.clone(), report);
    }
    let positions32 = positions_f32(mesh);
    let weld = weld_f32(&positions32);
    report.welded_vertices = nv - weld.representatives;
    // meshoptimizer sees only the representatives (unused vertices at equal positions would
    // make it treat the used ones as seams and stop collapsing them).
    let mut compact_of = vec![u32::MAX; nv];
    let mut input_of: Vec<u32> = Vec::with_capacity(weld.representatives);
    for (v, &r) in weld.remap.iter().enumerate() {
        if r as usize == v {
            compact_of[v] = input_of.len() as u32;
            input_of.push(v as u32);
        }
    }
    let compact32: Vec<[f32; 3]> = input_of.iter().map(|&v| positions32[v as usize]).collect();
    drop(positions32);
    let indices: Vec<u32> = mesh
        .faces()
        .iter()
        .map(|f| f.map(|i| compact_of[weld.remap[i as usize] as usize]))
        .filter(|f| f[0] != f[1] && f[1] != f[2] && f[0] != f[2])
        .flatten()
        .collect();
    drop(compact_of);
    let bytes = meshopt::typed_to_bytes(&compact32);
    let Ok(adapter) = VertexDataAdapter::new(bytes, 12, 0) else {
        return (mesh.clone(), report);
    };
    let mut best: Option<(Vec<u32>, usize, f32, SimplifyMethod)> = None;
    let mut seen = vec![false; compact32.len()];
    // The clustering pre-pass of huge inputs (kept only if it stays above the budget, so the
    // edge collapses still have the last word).
    let mut preclustered: Option<(Vec<u32>, usize, f32)> = None;
    if methods.contains(&SimplifyMethod::EdgeCollapse)
        && weld.representatives > PRECLUSTER_FACTOR * budget
    {
        let target = retarget(indices.len(), weld.representatives, PRECLUSTER_FACTOR * budget);
        let mut err = 0.0f32;
        let out = meshopt::simplify_sloppy(&indices, &adapter, target, 1.0, Some(&mut err));
        report.passes += 1;
        let got = count_used(&out, &mut seen);
        if got > budget {
            report.preclustered_vertices = got;
            preclustered = Some((out, got, err));
        }
    }
    'methods: for &method in methods {
        let (base, base_vertices, base_err) = match (&preclustered, method) {
            (Some((pre, got, e)), SimplifyMethod::EdgeCollapse) => (pre.as_slice(), *got, *e),
            _ => (indices.as_slice(), weld.representatives, 0.0),
        };
        let mut target = retarget(base.len(), base_vertices, budget);
        for _ in 0..MAX_PASSES {
            let mut err = 0.0f32;
            let out = match method {
                SimplifyMethod::EdgeCollapse => meshopt::simplify(
                    base,
                    &adapter,
                    target,
                    1.0,
                    EDGE_COLLAPSE_OPTIONS,
                    Some(&mut err),
                ),
                _ => meshopt::simplify_sloppy(base, &adapter, target, 1.0, Some(&mut err)),
            };
            report.passes += 1;
            let got = count_used(&out, &mut seen);
            if got == 0 {
                break;
            }
            let stalled = out.len() as f64 > 1.1 * target as f64;
            if best.as_ref().is_none_or(|b| got < b.1) {
                // The two passes' errors add at most (a bound, as meshoptimizer's is).
                best = Some((out.clone(), got, err + base_err, method));
            }
            if got <= budget {
                break 'methods;
            }
            if stalled || target == 3 {
                break;
            }
            // The index target was met but vertices per face were more than assumed.
            target = retarget(out.len(), got, budget).min(target.saturating_sub(3)).max(3);
        }
    }
    let Some((mut out, _, err, method)) = best else {
        return (mesh.clone(), report);
    };
    for i in &mut out {
        *i = input_of[*i as usize];
    }
    match compact(mesh, &out) {
        Some((simplified, source)) => {
            report.vertices = simplified.n_vertices();
            report.faces = simplified.n_faces();
            report.method = method;
            report.relative_error = f64::from(err);
            report.source_vertices = source;
            (simplified, report)
        }
        None => (mesh.clone(), report),
    }
}

/// For every vertex of `input`, the vertex of `simplified` (the result of
/// [`simplify_to_budget`] with `report`) nearest to it along the input's edges (fewest edges;
/// ties go to the earlier source), e.g. to show a per-vertex field computed on the simplified
/// mesh on the input mesh: `input_field[v] = field[map[v]]`. Vertices with equal
/// single-precision positions count as joined. A vertex whose component kept no vertex (vertex
/// clustering can drop small parts) maps to the simplified vertex nearest in space. An
/// unchanged mesh maps to itself.
pub fn vertex_transfer(input: &TriMesh, report: &SimplifyReport) -> Vec<u32> {
    let nv = input.n_vertices();
    if report.source_vertices.is_empty() {
        return (0..nv as u32).collect();
    }
    let weld = weld_f32(&positions_f32(input));
    // Vertex adjacency (CSR) of the welded input.
    let mut deg = vec![0u32; nv + 1];
    for f in input.faces() {
        let w = f.map(|i| weld.remap[i as usize]);
        for k in 0..3 {
            deg[w[k] as usize + 1] += 2;
        }
    }
    for i in 0..nv {
        deg[i + 1] += deg[i];
    }
    let mut fill = deg.clone();
    let mut adj = vec![0u32; deg[nv] as usize];
    for f in input.faces() {
        let w = f.map(|i| weld.remap[i as usize]);
        for k in 0..3 {
            let (a, b, c) = (w[k], w[(k + 1) % 3], w[(k + 2) % 3]);
            for n in [b, c] {
                adj[fill[a as usize] as usize] = n;
                fill[a as usize] += 1;
            }
        }
    }
    // Multi-source breadth-first search from the kept vertices (on welded representatives).
    let mut map = vec![u32::MAX; nv];
    let mut queue = std::collections::VecDeque::with_capacity(nv);
    for (j, &s) in report.source_vertices.iter().enumerate() {
        let r = weld.remap[s as usize] as usize;
        if map[r] == u32::MAX {
            map[r] = j as u32;
            queue.push_back(r);
        }
    }
    while let Some(v) = queue.pop_front() {
        for &n in &adj[deg[v] as usize..deg[v + 1] as usize] {
            if map[n as usize] == u32::MAX {
                map[n as usize] = map[v];
                queue.push_back(n as usize);
            }
        }
    }
    let p = input.positions();
    let mut out: Vec<u32> = (0..nv).map(|v| map[weld.remap[v] as usize]).collect();
    for v in 0..nv {
        if out[v] == u32::MAX {
            let d2 = |s: u32| {
                let q = p[s as usize];
                (0..3).map(|d| (p[v][d] - q[d]).powi(2)).sum::<f64>()
            };
            out[v] = (0..report.source_vertices.len() as u32)
                .min_by(|&a, &b| {
                    d2(report.source_vertices[a as usize])
                        .total_cmp(&d2(report.source_vertices[b as usize]))
                })
                .unwrap_or(0);
        }
    }
    out
}

/// Positions relative to the bounding-box minimum, in single precision (what meshoptimizer
/// reads; relative so large offsets keep their precision).
fn positions_f32(mesh: &TriMesh) -> Vec<[f32; 3]> {
    let mut lo = [f64::INFINITY; 3];
    for p in mesh.positions() {
        for d in 0..3 {
            lo[d] = lo[d].min(p[d]);
        }
    }
    mesh.positions().iter().map(|p| [0, 1, 2].map(|d| (p[d] - lo[d]) as f32)).collect()
}

/// Vertices with equal positions merged onto the first of them.
struct Weld {
    /// For each vertex, its representative (the smallest index with the same position).
    remap: Vec<u32>,
    /// Number of distinct positions.
    representatives: usize,
}

fn weld_f32(p: &[[f32; 3]]) -> Weld {
    let key = |i: u32| p[i as usize].map(f32::to_bits);
    let mut order: Vec<u32> = (0..p.len() as u32).collect();
    order.sort_unstable_by_key(|&i| (key(i), i));
    let mut remap: Vec<u32> = (0..p.len() as u32).collect();
    let mut representatives = 0;
    let mut k = 0;
    while k < order.len() {
        let first = order[k];
        representatives += 1;
        let mut j = k + 1;
        while j < order.len() && key(order[j]) == key(first) {
            remap[order[j] as usize] = first;
            j += 1;
        }
        k = j;
    }
    Weld { remap, representatives }
}

/// Retargets the index count: `indices` indices used `vertices` vertices; aim at the budget.
fn retarget(indices: usize, vertices: usize, budget: usize) -> usize {
    let t = indices as f64 * budget as f64 / vertices.max(1) as f64 * TARGET_SLACK;
    ((t as usize) / 3 * 3).clamp(3, indices / 3 * 3)
}

/// Distinct vertices referenced by `indices` (`seen` is scratch of the vertex count).
fn count_used(indices: &[u32], seen: &mut [bool]) -> usize {
    seen.fill(false);
    let mut n = 0;
    for &i in indices {
        if !std::mem::replace(&mut seen[i as usize], true) {
            n += 1;
        }
    }
    n
}

/// The valid mesh made of the triangles `indices` (into `mesh`'s vertices): degenerate and
/// duplicate faces dropped, unused vertices removed (the others keep their order). Returns it
/// and the input index of each of its vertices; `None` if nothing is left.
fn compact(mesh: &TriMesh, indices: &[u32]) -> Option<(TriMesh, Vec<u32>)> {
    let p = mesh.positions();
    let mut faces: Vec<[u32; 3]> = indices
        .chunks_exact(3)
        .map(|c| [c[0], c[1], c[2]])
        .filter(|f| !is_degenerate(p, f) && !is_sliver(p, f))
        .collect();
    let mut keyed: Vec<([u32; 3], usize)> = faces
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let mut s = *f;
            s.sort_unstable();
            (s, k)
        })
        .collect();
    keyed.sort_unstable();
    let mut keep = vec![true; faces.len()];
    for w in keyed.windows(2) {
        if w[0].0 == w[1].0 {
            keep[w[1].1] = false;
        }
    }
    let mut k = 0;
    faces.retain(|_| {
        k += 1;
        keep[k - 1]
    });
    if faces.is_empty() {
        return None;
    }
    let mut new_index = vec![u32::MAX; p.len()];
    for f in &faces {
        for &i in f {
            new_index[i as usize] = 0;
        }
    }
    let mut source = Vec::new();
    for (i, slot) in new_index.iter_mut().enumerate() {
        if *slot == 0 {
            *slot = source.len() as u32;
            source.push(i as u32);
        }
    }
    let positions = source.iter().map(|&i| p[i as usize]).collect();
    let faces = faces.into_iter().map(|f| f.map(|i| new_index[i as usize])).collect();
    TriMesh::from_raw(positions, faces).map(|m| (m, source))
}

/// Smallest sine of a corner angle kept in a simplified mesh (about 0.06 degrees).
const MIN_CORNER_SINE: f64 = 1e-3;

/// A triangle with a corner angle whose sine is below [`MIN_CORNER_SINE`]: nearly collinear
/// corners that edge collapse can create (between vertices that were collinear in the input,
/// e.g. edge midpoints). Its cotangent weight is huge and the Laplacian's factorisation fails.
fn is_sliver(p: &[[f64; 3]], f: &[u32; 3]) -> bool {
    let [a, b, c] = f.map(|i| p[i as usize]);
    let sub = |x: [f64; 3], y: [f64; 3]| [x[0] - y[0], x[1] - y[1], x[2] - y[2]];
    let norm = |x: [f64; 3]| dot(x, x).sqrt();
    let n = norm(cross(sub(b, a), sub(c, a)));
    let (ab, bc, ca) = (norm(sub(b, a)), norm(sub(c, b)), norm(sub(a, c)));
    // |cross| = |e1| |e2| sin(corner) for the two edges at each corner.
    [ab * ca, ab * bc, bc * ca].iter().any(|&l| n <= MIN_CORNER_SINE * l)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::primitives::{geodesic_sphere, grid_rect, torus};

    fn summary(r: &SimplifyReport) -> String {
        format!(
            "{:?} {} -> {} vertices in {} passes, {} welded, error {}",
            r.method, r.input_vertices, r.vertices, r.passes, r.welded_vertices, r.relative_error
        )
    }

    fn bbox(m: &TriMesh) -> ([f64; 3], [f64; 3]) {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in m.positions() {
            for d in 0..3 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        (lo, hi)
    }

    /// The result is what `TriMesh::new` would leave unchanged, its vertices are input
    /// vertices, and the report counts it.
    fn assert_valid(input: &TriMesh, out: &TriMesh, r: &SimplifyReport) {
        let (again, clean) = TriMesh::new(out.positions().to_vec(), out.faces().to_vec()).unwrap();
        assert!(clean.is_clean(), "{clean:?}");
        assert_eq!(&again, out);
        assert_eq!((r.vertices, r.faces), (out.n_vertices(), out.n_faces()));
        assert_eq!(r.source_vertices.len(), out.n_vertices());
        for (j, &s) in r.source_vertices.iter().enumerate() {
            assert_eq!(out.positions()[j], input.positions()[s as usize]);
        }
        assert!(r.source_vertices.windows(2).all(|w| w[0] < w[1]), "input order kept");
    }

    #[test]
    fn subdivided_sphere_goes_below_the_budget_keeping_area_and_box() {
        let sphere = geodesic_sphere(32); // 10,242 vertices, unit radius
        assert_eq!(sphere.n_vertices(), 10_242);
        for budget in [5_000, 1_000, 200] {
            let (s, r) = simplify_to_budget(&sphere, budget);
            assert_eq!(r.method, SimplifyMethod::EdgeCollapse, "{}", summary(&r));
            assert!(s.n_vertices() <= budget && s.n_vertices() > budget / 2, "{}", summary(&r));
            assert_valid(&sphere, &s, &r);
            // A closed genus-0 surface stays one: V - E + F = 2 with E = 3F/2.
            assert_eq!(2 * s.n_vertices() as i64 - s.n_faces() as i64, 4, "{}", summary(&r));
            // Inscribed polyhedra lose area as O(h^2): at 200 vertices (h ~ 0.25) under 3%.
            let rel_area = (s.surface_area() - sphere.surface_area()).abs() / sphere.surface_area();
            assert!(rel_area < 0.03, "budget {budget}: area off by {rel_area}");
            let ((lo0, hi0), (lo1, hi1)) = (bbox(&sphere), bbox(&s));
            for d in 0..3 {
                assert!((lo0[d] - lo1[d]).abs() < 0.05 && (hi0[d] - hi1[d]).abs() < 0.05);
            }
            assert!(r.relative_error < 0.05, "{}", summary(&r));
        }
    }

    #[test]
    fn huge_inputs_are_clustered_first_then_collapsed_to_the_budget() {
        let sphere = geodesic_sphere(64); // 40,962 vertices
        let budget = 2_000;
        let (s, r) = simplify_to_budget(&sphere, budget);
        assert_eq!(r.method, SimplifyMethod::EdgeCollapse, "{}", summary(&r));
        // The pre-pass left between the budget and about PRECLUSTER_FACTOR times it.
        let pre = r.preclustered_vertices;
        assert!(pre > budget && pre as f64 <= 1.2 * (PRECLUSTER_FACTOR * budget) as f64, "{pre}");
        assert!(s.n_vertices() <= budget && s.n_vertices() > budget / 2, "{}", summary(&r));
        assert_valid(&sphere, &s, &r);
        let rel_area = (s.surface_area() - sphere.surface_area()).abs() / sphere.surface_area();
        assert!(rel_area < 0.01, "area off by {rel_area}");
        // Every kept vertex is still on the unit sphere (positions are copied, never moved).
        assert!(s
            .positions()
            .iter()
            .all(|p| ((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 1.0).abs() < 1e-9));
        // Within the factor, no pre-pass.
        let (_, r) = simplify_to_budget(&sphere, sphere.n_vertices() / 2);
        assert_eq!(r.preclustered_vertices, 0);
    }

    #[test]
    fn meshes_under_the_budget_come_back_unchanged() {
        let t = torus(24, 12);
        for budget in [t.n_vertices(), t.n_vertices() + 1, 1 << 30] {
            let (s, r) = simplify_to_budget(&t, budget);
            assert_eq!(s, t);
            assert_eq!(r.method, SimplifyMethod::Unchanged);
            assert_eq!((r.passes, r.vertices), (0, t.n_vertices()));
            assert!(r.source_vertices.is_empty());
            assert_eq!(vertex_transfer(&t, &r), (0..t.n_vertices() as u32).collect::<Vec<_>>());
        }
        // One vertex over the budget is simplified.
        let (s, r) = simplify_to_budget(&t, t.n_vertices() - 1);
        assert!(s.n_vertices() < t.n_vertices(), "{}", summary(&r));
    }

    #[test]
    fn open_grid_keeps_its_outline() {
        let g = grid_rect(100, 100); // flat, open boundary, 10,201 vertices
        let (s, r) = simplify_to_budget(&g, 500);
        assert!(s.n_vertices() <= 500, "{}", summary(&r));
        assert_valid(&g, &s, &r);
        // A flat square simplifies without loss: same area and box.
        assert!((s.surface_area() - g.surface_area()).abs() < 1e-9 * g.surface_area());
        assert_eq!(bbox(&s), bbox(&g));
    }

    /// Many small components (a soup of separate triangles) still go below the budget.
    #[test]
    fn many_components_go_below_the_budget() {
        let mut positions = Vec::new();
        let mut faces = Vec::new();
        for i in 0..2_000u32 {
            let x = f64::from(i % 50) * 2.0;
            let y = f64::from(i / 50) * 2.0;
            let b = positions.len() as u32;
            positions.extend([[x, y, 0.0], [x + 1.0, y, 0.0], [x, y + 1.0, 0.0]]);
            faces.push([b, b + 1, b + 2]);
        }
        let soup = TriMesh::from_raw(positions, faces).unwrap(); // 6,000 vertices
        let (s, r) = simplify_to_budget(&soup, 1_000);
        assert_ne!(r.method, SimplifyMethod::Unchanged, "{}", summary(&r));
        assert!(s.n_vertices() <= 1_000, "{}", summary(&r));
        assert_valid(&soup, &s, &r);
        // Every input vertex maps to some output vertex, close by.
        let map = vertex_transfer(&soup, &r);
        assert_eq!(map.len(), soup.n_vertices());
        assert!(map.iter().all(|&j| (j as usize) < s.n_vertices()));
    }

    /// The fallback on its own: vertex clustering of a sphere is valid and within the budget.
    #[test]
    fn clustering_alone_is_valid_and_within_the_budget() {
        let sphere = geodesic_sphere(32);
        let (s, r) = simplify_with(&sphere, 800, &[SimplifyMethod::Sloppy]);
        assert_eq!(r.method, SimplifyMethod::Sloppy, "{}", summary(&r));
        assert!(s.n_vertices() <= 800 && s.n_vertices() > 200, "{}", summary(&r));
        assert_valid(&sphere, &s, &r);
        let rel_area = (s.surface_area() - sphere.surface_area()).abs() / sphere.surface_area();
        assert!(rel_area < 0.05, "area off by {rel_area}");
        let map = vertex_transfer(&sphere, &r);
        assert!(map.iter().all(|&j| (j as usize) < s.n_vertices()));
    }

    #[test]
    fn duplicated_vertices_are_welded_first() {
        // The sphere as a triangle soup: every face has its own three vertices.
        let sphere = geodesic_sphere(16);
        let mut positions = Vec::new();
        let mut faces = Vec::new();
        for f in sphere.faces() {
            let b = positions.len() as u32;
            positions.extend(f.map(|i| sphere.positions()[i as usize]));
            faces.push([b, b + 1, b + 2]);
        }
        let soup = TriMesh::from_raw(positions, faces).unwrap();
        let (s, r) = simplify_to_budget(&soup, 600);
        assert_eq!(r.welded_vertices, soup.n_vertices() - sphere.n_vertices(), "{}", summary(&r));
        assert_eq!(r.method, SimplifyMethod::EdgeCollapse, "{}", summary(&r));
        assert!(s.n_vertices() <= 600, "{}", summary(&r));
        assert_valid(&soup, &s, &r);
        assert_eq!(2 * s.n_vertices() as i64 - s.n_faces() as i64, 4, "still one closed sphere");
    }

    #[test]
    fn vertex_transfer_maps_to_a_nearby_kept_vertex() {
        let sphere = geodesic_sphere(16); // 2,562 vertices, edge length ~0.08
        let (s, r) = simplify_to_budget(&sphere, 300);
        let map = vertex_transfer(&sphere, &r);
        assert_eq!(map.len(), sphere.n_vertices());
        for (v, &j) in map.iter().enumerate() {
            let (a, b) = (sphere.positions()[v], s.positions()[j as usize]);
            let d = (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt();
            assert!(d < 0.5, "vertex {v} maps {d} away");
        }
        // Kept vertices map to themselves.
        for (j, &src) in r.source_vertices.iter().enumerate() {
            assert_eq!(map[src as usize], j as u32);
        }
    }
}
