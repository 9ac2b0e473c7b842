//! Regression tests for reported failures: a UV sphere whose eigenvalue clusters and thin
//! pole triangles broke the Krylov solver, and a flat unit square whose lumped mass came out 0.

use std::f64::consts::PI;

use tdsearch_mesh::TriMesh;
use tdsearch_spectral::{
    cotan_laplacian, default_sigma, generalized_eigen, laplace_beltrami_spectrum,
    vertex_lumped_mass, EigenConfig, MassKind, SolveMethod, SparseColMat, SpectralError,
    DESCRIPTOR_ACCEPT_TOL,
};

/// `scripts/reliability/harness.py`'s `uv_sphere(n_lat, n_lon, radius)`: two poles and
/// `n_lat - 1` rings of `n_lon` vertices.
fn uv_sphere(n_lat: u32, n_lon: u32, radius: f64) -> TriMesh {
    let mut p = vec![[0.0, 0.0, radius]];
    for i in 1..n_lat {
        let th = PI * f64::from(i) / f64::from(n_lat);
        for j in 0..n_lon {
            let ph = 2.0 * PI * f64::from(j) / f64::from(n_lon);
            p.push([radius * th.sin() * ph.cos(), radius * th.sin() * ph.sin(), radius * th.cos()]);
        }
    }
    p.push([0.0, 0.0, -radius]);
    let south = (p.len() - 1) as u32;
    let ring = |i: u32, j: u32| 1 + (i - 1) * n_lon + (j % n_lon);
    let mut f = Vec::new();
    for j in 0..n_lon {
        f.push([0, ring(1, j), ring(1, j + 1)]);
    }
    for i in 1..n_lat - 1 {
        for j in 0..n_lon {
            let (a, b, c, d) = (ring(i, j), ring(i, j + 1), ring(i + 1, j), ring(i + 1, j + 1));
            f.push([a, c, d]);
            f.push([a, d, b]);
        }
    }
    for j in 0..n_lon {
        f.push([south, ring(n_lat - 1, j + 1), ring(n_lat - 1, j)]);
    }
    TriMesh::from_raw(p, f).expect("valid uv sphere")
}

fn unit_square() -> TriMesh {
    let p = vec![[0., 0., 0.], [1., 0., 0.], [1., 1., 0.], [0., 1., 0.]];
    TriMesh::from_raw(p, vec![[0, 1, 2], [0, 2, 3]]).expect("valid square")
}

#[test]
fn unit_square_masses_are_positive_and_sum_to_one() {
    // Triangle [0,1,2] has its right angle at 1, [0,2,3] at 3. Meyer's Voronoi area of a
    // right triangle (non-obtuse): each 45-degree corner gets (1 * cot 45 + 2 * cot 90) / 8
    // = 1/8, the right corner (1 + 1) / 8 = 1/4 (its circumcentre is the hypotenuse's
    // midpoint). So m0 = m2 = 1/8 + 1/8 = 1/4, m1 = m3 = 1/4; total 1.
    let m = vertex_lumped_mass(&unit_square(), MassKind::Voronoi);
    for (v, &mv) in m.iter().enumerate() {
        assert!((mv - 0.25).abs() < 1e-15, "vertex {v}: {mv}");
    }
    let b = vertex_lumped_mass(&unit_square(), MassKind::Barycentric);
    let want = [1.0 / 3.0, 1.0 / 6.0, 1.0 / 3.0, 1.0 / 6.0];
    for v in 0..4 {
        assert!((b[v] - want[v]).abs() < 1e-15, "barycentric vertex {v}: {}", b[v]);
    }
}

#[test]
fn unit_square_dense_spectrum_at_k_equal_n() {
    let sp = laplace_beltrami_spectrum(&unit_square(), &EigenConfig::with_k(4)).unwrap();
    assert_eq!(sp.stats().method, SolveMethod::Dense);
    assert_eq!(sp.len(), 4);
    let ev = sp.eigenvalues();
    assert_eq!(ev[0], 0.0);
    for i in 1..4 {
        assert!(ev[i].is_finite() && ev[i] > 0.0 && ev[i] >= ev[i - 1], "{ev:?}");
    }
    assert!(sp.max_rel_residual() <= 1e-8, "{}", sp.max_rel_residual());
    assert!(sp.stats().max_orthogonality_error <= 1e-10);
}

#[test]
fn uv_sphere_clusters_converge() {
    // Thin pole triangles and the sphere's (2l + 1)-fold clusters (split slightly by the
    // UV discretisation) made the solver spin until its restart budget and report NaN.
    let mesh = uv_sphere(30, 40, 1.0);
    let k = 120;
    let t = std::time::Instant::now();
    let sp = laplace_beltrami_spectrum(&mesh, &EigenConfig::with_k(k)).unwrap();
    eprintln!("uv 30x40 k={k}: {:.2} s, {:?}", t.elapsed().as_secs_f64(), sp.stats());
    assert_eq!(sp.stats().method, SolveMethod::ShiftInvertBlockKrylov);
    assert_eq!(sp.len(), k);
    assert!(sp.max_rel_residual() <= 1e-8);
    assert!(sp.eigenvalues().iter().all(|x| x.is_finite()));
    // Compare with the dense solve of the same pencil.
    let mut full = EigenConfig::with_k(k);
    full.dense_below = 2000;
    let dense = laplace_beltrami_spectrum(&mesh, &full).unwrap();
    for (a, b) in sp.eigenvalues().iter().zip(dense.eigenvalues()).skip(1) {
        assert!((a - b).abs() <= 1e-8 * b, "{a} vs {b}");
    }
}

#[test]
fn tolerance_below_the_floor_fails_promptly_with_a_finite_residual() {
    // The reported failure (`62 of 199 eigenpairs after 200 restarts (largest relative
    // residual NaN)`, about 100 s on the 6,902-vertex UV sphere) came from a tolerance the
    // solver cannot reach: the operator tolerance was tightened below rounding, the
    // iteration spun through its whole restart budget, and the error carried a NaN
    // placeholder. It must now stop within a few restarts and say how far it got.
    let mesh = uv_sphere(30, 40, 1.0).normalized_to_unit_area().0;
    for tol in [1e-12, 1e-14] {
        let mut cfg = EigenConfig::with_k(120);
        cfg.tol = tol;
        // No Krylov retry: this is about how the first run stops.
        cfg.krylov_retries = 0;
        match laplace_beltrami_spectrum(&mesh, &cfg) {
            Ok(sp) => assert!(sp.max_rel_residual() <= tol, "{}", sp.max_rel_residual()),
            Err(SpectralError::NotConverged { restarts, max_rel_residual, .. }) => {
                assert!(max_rel_residual.is_finite(), "tol {tol}: residual {max_rel_residual}");
                assert!(max_rel_residual > tol && max_rel_residual < 1e-8, "{max_rel_residual}");
                assert!(restarts <= 40, "tol {tol}: {restarts} restarts");
            }
            Err(e) => panic!("tol {tol}: unexpected error {e}"),
        }
    }
}

/// A 1 x 1e-3 plane of 1000:1 triangles: the attainable residual (about 2e-6, ARPACK's 7e-7)
/// is far above the strict 1e-8, so the strict solve must fail with the residual reached,
/// and `accept_tol` must return the spectrum, the residual reported, the eigenvalues right
/// (Neumann rectangle: lambda_1 = pi^2 / a^2 with a = 1), and the TD pipeline must work.
#[test]
fn long_thin_triangles_are_accepted_at_their_floor_when_asked() {
    let mesh = tdsearch_mesh::primitives::grid_rect_sized(119, 119, 1.0, 1e-3);
    let strict = EigenConfig::with_k(30);
    match laplace_beltrami_spectrum(&mesh, &strict) {
        Err(SpectralError::NotConverged { max_rel_residual, .. }) => {
            assert!(max_rel_residual.is_finite() && max_rel_residual > 1e-8, "{max_rel_residual}");
        }
        other => {
            panic!("expected NotConverged at 1e-8, got {:?}", other.map(|s| s.max_rel_residual()))
        }
    }
    let relaxed = EigenConfig { accept_tol: Some(1e-5), ..EigenConfig::with_k(30) };
    let s = laplace_beltrami_spectrum(&mesh, &relaxed).expect("accepted at the floor");
    assert!(s.max_rel_residual() <= 1e-5 && s.max_rel_residual() > 1e-8);
    assert!(s.residuals().iter().all(|&r| r <= 1e-5));
    let l1 = s.eigenvalues()[1];
    assert!((l1 - PI * PI).abs() < 5e-3 * PI * PI, "lambda_1 = {l1}");
    // The pipeline solves at unit area (lambda scales by the area, 1e-3) and accepts the floor.
    let td =
        tdsearch_spectral::temperature_distribution(&mesh, &tdsearch_spectral::TdParams::default())
            .expect("the TD pipeline accepts the floor");
    let r = td.stats.max_rel_residual;
    assert!(r <= 1e-5 && r > 1e-8, "pipeline residual {r}");
    let l1 = td.eigenvalues[1] / 1e-3;
    assert!((l1 - PI * PI).abs() < 5e-3 * PI * PI, "unit-area lambda_1 / area = {l1}");
}

/// The claim behind [`tdsearch_spectral::DESCRIPTOR_ACCEPT_TOL`]: eigenpairs at a relative
/// residual up to 1e-5 give the TD histogram of the tight (1e-8) solve to within a vertex
/// moved between bins. Loose tolerances stop the iteration early; every such solve whose
/// residual is at most 1e-5 is compared bin by bin with the tight one, and at least one of
/// them must really be relaxed (residual above 1e-8; 6.6e-6 when written), so the comparison
/// cannot pass on tight-in-disguise solves.
#[test]
fn td_histogram_at_the_descriptor_residual_matches_the_tight_one() {
    let mesh = tdsearch_mesh::primitives::torus(48, 24).normalized_to_unit_area().0;
    let n = mesh.n_vertices() as f64;
    let p = tdsearch_spectral::TdParams::default();
    let solve = |tol: f64| {
        // Block 6 (the default before session 13): its loose solves stop in (1e-8, 1e-5];
        // with the default 4 they jump from 3.1e-9 (tol 1e-3) to 2.9e-5 (tol 1e-2).
        let cfg = EigenConfig { tol, block_size: Some(6), ..EigenConfig::with_k(p.k) };
        laplace_beltrami_spectrum(&mesh, &cfg).expect("solves")
    };
    let hist = |s: &tdsearch_spectral::Spectrum| {
        tdsearch_spectral::td_histogram(&tdsearch_spectral::avg_temperature(s, p.t), p.bins)
    };
    let tight = solve(1e-8);
    assert!(tight.max_rel_residual() <= 1e-8, "{}", tight.max_rel_residual());
    let ht = hist(&tight);
    let mut relaxed = 0;
    for tol in [1e-5, 1e-4, 1e-3] {
        let s = solve(tol);
        let r = s.max_rel_residual();
        let hr = hist(&s);
        let l2 = ht.iter().zip(&hr).map(|(a, b)| (a - b) * (a - b)).sum::<f64>().sqrt();
        let moved = ht.iter().zip(&hr).map(|(a, b)| (a - b).abs()).sum::<f64>() * n / 2.0;
        eprintln!("tol {tol:.0e}: residual {r:.1e}, L2 {l2:.2e}, {moved:.1} vertices moved");
        if r > DESCRIPTOR_ACCEPT_TOL {
            continue;
        }
        relaxed += usize::from(r > 1e-8);
        // One vertex moved between two bins is an L2 distance of sqrt(2) / n.
        assert!(l2 <= std::f64::consts::SQRT_2 / n + 1e-15, "tol {tol}: L2 {l2:e}, {moved} moved");
    }
    assert!(relaxed >= 1, "no solve had a residual in (1e-8, 1e-5]");
}

/// `W` with one slightly negative eigenvalue (sliver triangles make such stiffness matrices):
/// at the reference's tiny shift `W - sigma M` is indefinite and its Cholesky factorization
/// meets a non-positive pivot. The solver must retry at a larger `|sigma|`, say so, and
/// return the spectrum the dense decomposition of the same pencil gives.
#[test]
fn indefinite_w_minus_sigma_m_is_retried_at_a_larger_shift() {
    let mesh = tdsearch_mesh::primitives::grid_rect(34, 17); // 630 vertices: Krylov path
    let w = cotan_laplacian(&mesh);
    let m = vertex_lumped_mass(&mesh, MassKind::Voronoi);
    // W - 0.05 e_0 e_0^T: the constant vector's Rayleigh quotient is -0.05 / area < 0.
    let mut trip = Vec::new();
    let (cp, ri, val) = (w.symbolic().col_ptr(), w.symbolic().row_idx(), w.val());
    for c in 0..w.ncols() {
        for idx in cp[c]..cp[c + 1] {
            let shift = if ri[idx] == 0 && c == 0 { 0.05 } else { 0.0 };
            trip.push(faer::sparse::Triplet::new(ri[idx], c, val[idx] - shift));
        }
    }
    let w2 = SparseColMat::<usize, f64>::try_new_from_triplets(w.nrows(), w.ncols(), &trip)
        .expect("same pattern");
    let sigma0 = default_sigma(&w2, &m);
    let cfg = EigenConfig::with_k(20);
    let sp = generalized_eigen(&w2, &m, &cfg).expect("a larger shift factorizes");
    let st = sp.stats();
    assert_eq!(st.method, SolveMethod::ShiftInvertBlockKrylov);
    assert!(st.sigma < 10.0 * sigma0, "sigma {} vs the default {sigma0}", st.sigma);
    assert!(
        st.fallbacks.iter().any(|f| f.contains("NonPositivePivot")),
        "fallbacks: {:?}",
        st.fallbacks
    );
    assert!(sp.max_rel_residual() <= 1e-8, "{}", sp.max_rel_residual());
    let dense = generalized_eigen(&w2, &m, &EigenConfig { dense_below: 1000, ..cfg }).unwrap();
    assert_eq!(dense.stats().method, SolveMethod::Dense);
    for (a, b) in sp.eigenvalues().iter().zip(dense.eigenvalues()) {
        assert!((a - b).abs() <= 1e-8 * b.abs().max(1.0), "{a} vs {b}");
    }
}

/// Two 21 x 11 grids joined by one long thin triangle: near-disconnected (lambda_1 is tiny)
/// and small. When the Krylov run fails (here: one restart allowed, no retry) the dense path
/// must answer, bitwise as the planned dense solve of the same problem.
#[test]
fn near_disconnected_small_mesh_falls_back_to_dense_when_krylov_fails() {
    let a = tdsearch_mesh::primitives::grid_rect(20, 10);
    let na = a.n_vertices() as u32;
    let mut p: Vec<[f64; 3]> = a.positions().to_vec();
    p.extend(a.positions().iter().map(|&[x, y, z]| [x + 3.0, y, z]));
    let mut f: Vec<[u32; 3]> = a.faces().to_vec();
    f.extend(a.faces().iter().map(|t| [t[0] + na, t[1] + na, t[2] + na]));
    // Grid vertex (i, j) is i * 11 + j: A's corner (20, 10) and its neighbour (20, 9), B's
    // corner (0, 10), three units away.
    let (a0, a1, b0) = (20 * 11 + 10, 20 * 11 + 9, na + 10);
    f.push([a1, b0, a0]);
    let mesh = TriMesh::from_raw(p, f).expect("valid mesh");
    assert_eq!(mesh.n_vertices(), 462);
    let base = EigenConfig { dense_below: 100, ..EigenConfig::with_k(12) };
    let starved = EigenConfig { max_restarts: 1, krylov_retries: 0, ..base.clone() };
    let sp = laplace_beltrami_spectrum(&mesh, &starved).expect("the dense path answers");
    assert_eq!(sp.stats().method, SolveMethod::Dense);
    assert!(
        sp.stats().fallbacks.iter().any(|f| f.starts_with("dense decomposition after")),
        "{:?}",
        sp.stats().fallbacks
    );
    let planned = EigenConfig { dense_below: 1000, ..base.clone() };
    let dense = laplace_beltrami_spectrum(&mesh, &planned).unwrap();
    assert_eq!(sp.eigenvalues(), dense.eigenvalues());
    let ev = sp.eigenvalues();
    assert_eq!(ev[0], 0.0);
    assert!(ev[1] > 0.0 && ev[1] < 1e-2 * ev[2], "lambda_1 {} lambda_2 {}", ev[1], ev[2]);
    // With the default budget the Krylov path itself converges to the same spectrum.
    let krylov = laplace_beltrami_spectrum(&mesh, &base).unwrap();
    assert_eq!(krylov.stats().method, SolveMethod::ShiftInvertBlockKrylov);
    for (x, y) in krylov.eigenvalues().iter().zip(ev).skip(1) {
        assert!((x - y).abs() <= 1e-8 * y, "{x} vs {y}");
    }
}

/// Above the dense limit a Krylov run that does not converge is repeated with twice the block
/// and a larger restart budget before giving up.
#[test]
fn a_failed_krylov_run_is_repeated_with_a_larger_block() {
    let mesh = tdsearch_mesh::primitives::grid_rect(100, 62); // 6,363 vertices
    assert!(mesh.n_vertices() > tdsearch_spectral::DENSE_MAX_VERTICES);
    let starved = EigenConfig { max_restarts: 1, ..EigenConfig::with_k(30) };
    let sp = laplace_beltrami_spectrum(&mesh, &starved).expect("the retry converges");
    let st = sp.stats();
    assert_eq!(st.method, SolveMethod::ShiftInvertBlockKrylov);
    assert!(st.fallbacks.iter().any(|f| f.starts_with("Krylov run 1 failed")), "{st:?}");
    assert!(sp.max_rel_residual() <= 1e-8);
    let normal = laplace_beltrami_spectrum(&mesh, &EigenConfig::with_k(30)).unwrap();
    assert!(normal.stats().fallbacks.is_empty(), "{:?}", normal.stats().fallbacks);
    let first = normal.stats().block_size;
    assert!(st.block_size >= 2 * first, "block {} after a first run with {first}", st.block_size);
    for (x, y) in sp.eigenvalues().iter().zip(normal.eigenvalues()).skip(1) {
        assert!((x - y).abs() <= 1e-9 * y, "{x} vs {y}");
    }
}
