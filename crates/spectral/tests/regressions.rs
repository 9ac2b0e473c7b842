//! Regression tests for reported failures: a UV sphere whose eigenvalue clusters and thin
//! pole triangles broke the Krylov solver, and a flat unit square whose lumped mass came out 0.

use std::f64::consts::PI;

use tdsearch_mesh::TriMesh;
use tdsearch_spectral::{
    laplace_beltrami_spectrum, vertex_lumped_mass, EigenConfig, MassKind, SolveMethod,
    SpectralError,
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
        let t = std::time::Instant::now();
        let r = laplace_beltrami_spectrum(&mesh, &cfg);
        let secs = t.elapsed().as_secs_f64();
        match r {
            Ok(sp) => assert!(sp.max_rel_residual() <= tol, "{}", sp.max_rel_residual()),
            Err(SpectralError::NotConverged { restarts, max_rel_residual, .. }) => {
                assert!(max_rel_residual.is_finite(), "tol {tol}: residual {max_rel_residual}");
                assert!(max_rel_residual > tol && max_rel_residual < 1e-8, "{max_rel_residual}");
                assert!(restarts <= 40, "tol {tol}: {restarts} restarts");
            }
            Err(e) => panic!("tol {tol}: unexpected error {e}"),
        }
        assert!(secs < 3.0, "tol {tol}: {secs:.1} s");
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
    let td =
        tdsearch_spectral::temperature_distribution(&mesh, &tdsearch_spectral::TdParams::default())
            .expect("the TD pipeline accepts the floor");
    assert!((td.histogram.iter().sum::<f64>() - 1.0).abs() < 1e-9);
}
