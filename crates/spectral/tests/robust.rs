//! Tests of the robust (tufted intrinsic Delaunay) Laplacian and the point-cloud Laplacian:
//! against `robust_laplacian` 1.1.0's L and M (goldens made by
//! `scripts/goldens/make_robust_goldens.py`), against the cotan Laplacian on a Delaunay
//! manifold mesh, against the analytic sphere spectrum, and invariants on hostile soups.

#![allow(clippy::needless_range_loop)]

use proptest::prelude::*;
use tdsearch_mesh::primitives::{geodesic_sphere, grid_rect};
use tdsearch_mesh::TriMesh;
use tdsearch_spectral::{
    cotan_laplacian, generalized_eigen, laplace_beltrami_spectrum, laplacian_spectrum,
    point_cloud_laplacian, robust_laplacian, vertex_lumped_mass, EigenConfig, LaplacianKind,
    MassKind, SparseColMat, SpectralError, DEFAULT_MOLLIFY_FACTOR,
};

fn golden(name: &str) -> serde_json::Value {
    let path = format!("{}/tests/data/robust/{name}.json", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(&path).expect(&path)).expect("json")
}

fn points(v: &serde_json::Value) -> Vec<[f64; 3]> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|p| {
            let p = p.as_array().expect("point");
            [0, 1, 2].map(|d| p[d].as_f64().expect("number"))
        })
        .collect()
}

fn faces(v: &serde_json::Value) -> Vec<[u32; 3]> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|f| {
            let f = f.as_array().expect("face");
            [0, 1, 2].map(|d| f[d].as_u64().expect("index") as u32)
        })
        .collect()
}

fn dense(w: &SparseColMat<usize, f64>) -> Vec<Vec<f64>> {
    let n = w.nrows();
    let mut d = vec![vec![0.0; n]; n];
    let (cp, ri, val) = (w.symbolic().col_ptr(), w.symbolic().row_idx(), w.val());
    for c in 0..n {
        for idx in cp[c]..cp[c + 1] {
            d[ri[idx]][c] += val[idx];
        }
    }
    d
}

/// The package's L (stored as its upper triangle) as a dense symmetric matrix.
fn golden_dense(g: &serde_json::Value, n: usize) -> Vec<Vec<f64>> {
    let mut d = vec![vec![0.0; n]; n];
    for t in g["L"].as_array().expect("L") {
        let t = t.as_array().expect("triplet");
        let (i, j, v) = (
            t[0].as_u64().unwrap() as usize,
            t[1].as_u64().unwrap() as usize,
            t[2].as_f64().unwrap(),
        );
        d[i][j] += v;
        if i != j {
            d[j][i] += v;
        }
    }
    d
}

/// Largest entry difference relative to the largest entry of the golden.
fn max_rel_diff(a: &[Vec<f64>], b: &[Vec<f64>]) -> f64 {
    let scale = b.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
    let diff =
        a.iter().flatten().zip(b.iter().flatten()).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    diff / scale
}

fn check_mesh_golden(name: &str, tol: f64) {
    let g = golden(name);
    let p = points(&g["V"]);
    let f = faces(&g["F"]);
    let n = p.len();
    // from_raw: no clean-up, the package sees the zero-area and sliver triangles too.
    let mesh = TriMesh::from_raw(p, f).expect("valid arrays");
    let (w, m) = robust_laplacian(&mesh, g["mollify_factor"].as_f64().unwrap()).unwrap();
    let (ours, theirs) = (dense(&w), golden_dense(&g, n));
    let d = max_rel_diff(&ours, &theirs);
    assert!(d <= tol, "{name}: W differs from the package's L by {d:.3e} (relative)");
    let gm: Vec<f64> = g["M"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    let mscale = gm.iter().fold(0.0f64, |a, b| a.max(*b));
    for v in 0..n {
        assert!((m[v] - gm[v]).abs() <= tol * mscale, "{name}: mass {v}: {} vs {}", m[v], gm[v]);
    }
}

#[test]
fn jittered_sphere_matches_robust_laplacian_package() {
    check_mesh_golden("sphere_jitter", 1e-9);
}

#[test]
fn book_of_three_triangles_matches_package() {
    check_mesh_golden("book3", 1e-9);
}

#[test]
fn book_of_grid_pages_matches_package() {
    check_mesh_golden("book_pages", 1e-9);
}

#[test]
fn slivers_and_zero_area_triangle_match_package() {
    check_mesh_golden("slivers", 1e-6);
}

#[test]
fn two_pieces_match_package_and_give_two_zero_eigenvalues() {
    check_mesh_golden("two_pieces", 1e-9);
    let g = golden("two_pieces");
    let mesh = TriMesh::from_raw(points(&g["V"]), faces(&g["F"])).unwrap();
    let (w, m) = robust_laplacian(&mesh, DEFAULT_MOLLIFY_FACTOR).unwrap();
    let sp = generalized_eigen(&w, &m, &EigenConfig::with_k(6)).unwrap();
    let ev = sp.eigenvalues();
    assert_eq!(&ev[..2], &[0.0, 0.0]);
    assert!(ev[2] > 1e-3, "{ev:?}");
}

/// The package's L as a sparse matrix.
fn golden_sparse(g: &serde_json::Value, n: usize) -> SparseColMat<usize, f64> {
    let d = golden_dense(g, n);
    let mut t = Vec::new();
    for i in 0..n {
        for j in 0..n {
            if d[i][j] != 0.0 || i == j {
                t.push(faer::sparse::Triplet::new(i, j, d[i][j]));
            }
        }
    }
    SparseColMat::try_new_from_triplets(n, n, &t).unwrap()
}

#[test]
fn point_cloud_matches_package_pattern_mass_total_and_spectrum() {
    // The local triangles are the package's (same pattern, same total area), but each
    // triangle comes up to three times and the package glues such coincident copies in the
    // tufted cover in an order set by its halfedge lists, so entries differ (up to 0.33 of
    // the largest) while the spectrum agrees to 0.22 %.
    let g = golden("cloud_ellipsoid");
    let p = points(&g["V"]);
    let n = p.len();
    let (w, m) = point_cloud_laplacian(
        &p,
        g["n_neighbors"].as_u64().unwrap() as usize,
        g["mollify_factor"].as_f64().unwrap(),
    )
    .unwrap();
    let (ours, theirs) = (dense(&w), golden_dense(&g, n));
    for i in 0..n {
        for j in 0..n {
            assert_eq!(ours[i][j] != 0.0, theirs[i][j] != 0.0, "pattern differs at ({i}, {j})");
        }
    }
    let gm: Vec<f64> = g["M"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
    let (a, b) = (m.iter().sum::<f64>(), gm.iter().sum::<f64>());
    assert!((a - b).abs() <= 1e-12 * b, "total mass {a} vs {b}");
    let cfg = EigenConfig::with_k(20);
    let ev = generalized_eigen(&w, &m, &cfg).unwrap();
    let gev = generalized_eigen(&golden_sparse(&g, n), &gm, &cfg).unwrap();
    assert_eq!(ev.eigenvalues()[0], 0.0);
    for i in 1..20 {
        let (x, y) = (ev.eigenvalues()[i], gev.eigenvalues()[i]);
        assert!((x - y).abs() <= 5e-3 * y, "eigenvalue {i}: {x} vs the package's {y}");
    }
}

#[test]
fn equals_cotan_on_a_delaunay_manifold_mesh() {
    // A geodesic sphere is Delaunay: no flip happens, no mollification is needed.
    for mesh in [geodesic_sphere(6), grid_rect(7, 5)] {
        let (w, m) = robust_laplacian(&mesh, DEFAULT_MOLLIFY_FACTOR).unwrap();
        let c = cotan_laplacian(&mesh);
        let d = max_rel_diff(&dense(&w), &dense(&c));
        assert!(d <= 1e-12, "robust vs cotan: {d:.3e}");
        let bary = vertex_lumped_mass(&mesh, MassKind::Barycentric);
        for v in 0..m.len() {
            assert!((m[v] - bary[v]).abs() <= 1e-14 * bary[v].max(1e-300) + 1e-16);
        }
    }
}

#[test]
fn cotan_kind_is_laplace_beltrami_spectrum() {
    let mesh = geodesic_sphere(5);
    let cfg = EigenConfig::with_k(10);
    let a = laplacian_spectrum(&mesh, LaplacianKind::Cotan, &cfg).unwrap();
    let b = laplace_beltrami_spectrum(&mesh, &cfg).unwrap();
    assert_eq!(a.eigenvalues(), b.eigenvalues());
    assert_eq!(a.eigenvectors_col_major(), b.eigenvectors_col_major());
}

#[test]
fn sphere_spectrum_is_l_l_plus_1_with_multiplicity_2l_plus_1() {
    // Unit sphere, 2,562 vertices, l = 0..6 (49 eigenpairs), through the Krylov solver.
    let sp =
        laplacian_spectrum(&geodesic_sphere(16), LaplacianKind::Robust, &EigenConfig::with_k(49))
            .unwrap();
    let ev = sp.eigenvalues();
    assert_eq!(ev[0], 0.0);
    for l in 1..7usize {
        let exact = (l * (l + 1)) as f64;
        let band = &ev[l * l..(l + 1) * (l + 1)];
        assert_eq!(band.len(), 2 * l + 1);
        for &x in band {
            assert!((x - exact).abs() / exact <= 2e-2, "l={l}: {x}");
        }
        if (l + 1) * (l + 1) < ev.len() {
            assert!(ev[(l + 1) * (l + 1)] > band[band.len() - 1] + 0.5, "bands overlap at l={l}");
        }
    }
}

#[test]
fn isolated_vertex_and_repeated_index_face_are_handled() {
    // Vertex 3 is used by no face; the face [0, 0, 1] repeats an index and is ignored.
    let p = vec![[0., 0., 0.], [1., 0., 0.], [0., 1., 0.], [5., 5., 5.]];
    let mesh = TriMesh::from_raw(p, vec![[0, 1, 2], [0, 0, 1]]).unwrap();
    let (w, m) = robust_laplacian(&mesh, DEFAULT_MOLLIFY_FACTOR).unwrap();
    let d = dense(&w);
    assert_eq!(d[3], vec![0.0, 0.0, 0.0, 1.0]);
    // The package's value: 1e-3 times the smallest positive mass.
    assert!((m[3] - 1e-3 * m[0].min(m[1]).min(m[2])).abs() <= 1e-18);
    assert!((d[0][1] + 0.5).abs() < 1e-9 && (d[0][0] - 1.0).abs() < 1e-9);
}

#[test]
fn bad_parameters_are_typed_errors() {
    let mesh = grid_rect(2, 2);
    for bad in [-1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            robust_laplacian(&mesh, bad),
            Err(SpectralError::InvalidParameter { name: "mollify_factor", .. })
        ));
    }
    assert!(matches!(point_cloud_laplacian(&[], 30, 1e-5), Err(SpectralError::Empty)));
    assert!(matches!(
        point_cloud_laplacian(&[[0.0; 3]; 5], 1, 1e-5),
        Err(SpectralError::InvalidParameter { name: "n_neighbors", .. })
    ));
    assert!(matches!(
        point_cloud_laplacian(&[[0.0, f64::NAN, 0.0]; 5], 5, 1e-5),
        Err(SpectralError::InvalidParameter { name: "points", .. })
    ));
}

/// Every off-diagonal `<= 0` (edge weights `>= 0`), exact symmetry, rows summing to 0 (or
/// to 1 for a vertex no face uses), finite entries, mass `> 0`.
fn check_invariants(w: &SparseColMat<usize, f64>, m: &[f64], isolated: &[bool]) {
    let d = dense(w);
    let n = d.len();
    assert_eq!(m.len(), n);
    for i in 0..n {
        assert!(m[i] > 0.0 && m[i].is_finite(), "mass {i} = {}", m[i]);
        let mut row = 0.0;
        let mut abs = 0.0;
        for j in 0..n {
            assert!(d[i][j].is_finite());
            assert_eq!(d[i][j], d[j][i], "asymmetric at ({i}, {j})");
            if i != j {
                assert!(d[i][j] <= 0.0, "negative edge weight at ({i}, {j}): {}", -d[i][j]);
            }
            row += d[i][j];
            abs += d[i][j].abs();
        }
        let want = if isolated[i] { 1.0 } else { 0.0 };
        assert!((row - want).abs() <= 1e-9 * abs.max(1.0), "row {i} sums to {row}");
    }
}

fn soup() -> impl Strategy<Value = (Vec<[f64; 3]>, Vec<[u32; 3]>)> {
    (3usize..24).prop_flat_map(|n| {
        // Coordinates on a coarse lattice: duplicates, collinear and coplanar points and
        // zero-area triangles are common.
        let pts = prop::collection::vec(prop::array::uniform3((-2i32..3).prop_map(f64::from)), n);
        let tris = prop::collection::vec(prop::array::uniform3(0..n as u32), 1..40);
        (pts, tris)
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn hostile_soups_give_nonnegative_weights_and_positive_mass((p, f) in soup()) {
        let n = p.len();
        let mut used = vec![false; n];
        for t in &f {
            if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
                for &i in t {
                    used[i as usize] = true;
                }
            }
        }
        let isolated: Vec<bool> = used.iter().map(|u| !u).collect();
        let mesh = TriMesh::from_raw(p, f).unwrap();
        let (w, m) = robust_laplacian(&mesh, DEFAULT_MOLLIFY_FACTOR).unwrap();
        check_invariants(&w, &m, &isolated);
    }

    #[test]
    fn hostile_point_clouds_do_not_panic(
        p in prop::collection::vec(prop::array::uniform3((-2i32..3).prop_map(f64::from)), 1..60),
        k in 2usize..12,
    ) {
        let (w, m) = point_cloud_laplacian(&p, k, DEFAULT_MOLLIFY_FACTOR).unwrap();
        assert_eq!(w.nrows(), p.len());
        for (i, x) in m.iter().enumerate() {
            assert!(*x > 0.0 && x.is_finite(), "mass {i} = {x}");
        }
        let d = dense(&w);
        for i in 0..d.len() {
            for j in 0..d.len() {
                assert!(d[i][j].is_finite());
                assert_eq!(d[i][j], d[j][i]);
                if i != j {
                    assert!(d[i][j] <= 0.0);
                }
            }
        }
    }
}
