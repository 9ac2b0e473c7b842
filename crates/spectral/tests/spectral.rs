//! Tests of the operators, the eigensolver and the descriptors against hand derivations,
//! analytic spectra and the Python reference's numbers (copied into `tests/data/`).

#![allow(clippy::needless_range_loop)]

use tdsearch_mesh::primitives::{geodesic_sphere, grid_rect, torus};
use tdsearch_mesh::TriMesh;
use tdsearch_spectral::{
    avg_temperature, cotan_laplacian, generalized_eigen, heat_kernel_signature,
    heat_truncation_error, k_for_t, laplace_beltrami_spectrum, shape_dna, td_histogram,
    temperature_distribution, vertex_lumped_mass, EigenConfig, MassKind, Scaling, SolveMethod,
    SparseColMat, SpectralError, TdParams,
};

fn golden(name: &str) -> serde_json::Value {
    let path = format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(path).expect("test data")).expect("json")
}

fn floats(v: &serde_json::Value) -> Vec<f64> {
    v.as_array().expect("array").iter().map(|x| x.as_f64().expect("number")).collect()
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

fn n_edges(mesh: &TriMesh) -> usize {
    let mut e: Vec<(u32, u32)> = mesh
        .faces()
        .iter()
        .flat_map(|f| (0..3).map(move |c| (f[c].min(f[(c + 1) % 3]), f[c].max(f[(c + 1) % 3]))))
        .collect();
    e.sort_unstable();
    e.dedup();
    e.len()
}

fn unit_cube() -> TriMesh {
    let p = vec![
        [0., 0., 0.],
        [1., 0., 0.],
        [1., 1., 0.],
        [0., 1., 0.],
        [0., 0., 1.],
        [1., 0., 1.],
        [1., 1., 1.],
        [0., 1., 1.],
    ];
    let f = vec![
        [0, 2, 1],
        [0, 3, 2],
        [4, 5, 6],
        [4, 6, 7],
        [0, 1, 5],
        [0, 5, 4],
        [1, 2, 6],
        [1, 6, 5],
        [2, 3, 7],
        [2, 7, 6],
        [3, 0, 4],
        [3, 4, 7],
    ];
    TriMesh::from_raw(p, f).expect("valid cube")
}

fn transformed(mesh: &TriMesh, f: impl Fn([f64; 3]) -> [f64; 3]) -> TriMesh {
    mesh.with_positions(mesh.positions().iter().map(|&p| f(p)).collect()).expect("finite")
}

#[test]
fn constant_in_null_space_symmetric_and_nnz_is_v_plus_2e() {
    for mesh in [geodesic_sphere(8), grid_rect(12, 6), torus(16, 8), unit_cube()] {
        let w = cotan_laplacian(&mesh);
        let d = dense(&w);
        let n = mesh.n_vertices();
        let scale = (0..n).map(|i| d[i][i].abs()).fold(0.0, f64::max);
        for i in 0..n {
            let row: f64 = d[i].iter().sum();
            assert!(row.abs() <= 1e-12 * scale, "row {i} sums to {row}");
            for j in 0..n {
                assert_eq!(d[i][j], d[j][i], "W[{i}][{j}] is not exactly symmetric");
            }
            assert!(d[i][i] >= 0.0);
        }
        assert_eq!(w.compute_nnz(), n + 2 * n_edges(&mesh));
    }
}

#[test]
fn hand_derived_cube_at_three_scales() {
    // Every cube edge is opposite two 45 degree angles (weight 2 * cot(45) / 2 = 1), every
    // face diagonal is opposite two right angles (weight 0): W_ii = 3, W_ij = -1 on edges.
    let cube = unit_cube();
    for s in [1.0, 1e8, 1e-8] {
        let mesh = transformed(&cube, |p| p.map(|c| c * s));
        let d = dense(&cotan_laplacian(&mesh));
        for i in 0..8 {
            assert!((d[i][i] - 3.0).abs() < 1e-12, "diagonal {} at scale {s}", d[i][i]);
            for j in 0..8 {
                if i != j {
                    let p = cube.positions();
                    let dist: f64 = (0..3).map(|c| (p[i][c] - p[j][c]).abs()).sum();
                    let expect = if dist == 1.0 { -1.0 } else { 0.0 };
                    assert!((d[i][j] - expect).abs() < 1e-12, "W[{i}][{j}] = {}", d[i][j]);
                }
            }
        }
        let m = vertex_lumped_mass(&mesh, MassKind::Voronoi);
        let area = mesh.surface_area();
        assert!((m.iter().sum::<f64>() - area).abs() <= 1e-12 * area);
    }
}

#[test]
fn matches_reference_numpy_laplacian_to_1e12() {
    let g = golden("numpy_laplacian_small.json");
    let positions: Vec<[f64; 3]> = g["positions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let v = floats(p);
            [v[0], v[1], v[2]]
        })
        .collect();
    let faces: Vec<[u32; 3]> = g["faces"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let v: Vec<u32> =
                f.as_array().unwrap().iter().map(|x| x.as_u64().unwrap() as u32).collect();
            [v[0], v[1], v[2]]
        })
        .collect();
    let mesh = TriMesh::from_raw(positions, faces).unwrap();
    let d = dense(&cotan_laplacian(&mesh));
    let want: Vec<Vec<f64>> = g["w_dense"].as_array().unwrap().iter().map(floats).collect();
    let n = mesh.n_vertices();
    for i in 0..n {
        for j in 0..n {
            assert!(
                (d[i][j] - want[i][j]).abs() <= 1e-12,
                "W[{i}][{j}] {} vs {}",
                d[i][j],
                want[i][j]
            );
        }
    }
    let m = vertex_lumped_mass(&mesh, MassKind::Voronoi);
    let mw = floats(&g["mass"]);
    for i in 0..n {
        assert!((m[i] - mw[i]).abs() <= 1e-12, "M[{i}] {} vs {}", m[i], mw[i]);
    }
    // The mesh was made with obtuse triangles, so Meyer's mixed branch is exercised: the
    // barycentric and Voronoi masses differ.
    let mb = vertex_lumped_mass(&mesh, MassKind::Barycentric);
    assert!(m.iter().zip(&mb).any(|(a, b)| (a - b).abs() > 1e-6));
    assert!((mb.iter().sum::<f64>() - mesh.surface_area()).abs() < 1e-12);
}

#[test]
fn scaling_leaves_w_scales_m_by_s2_and_lambda_by_inverse_s2() {
    let mesh = geodesic_sphere(8);
    let s = 3.7;
    let big = transformed(&mesh, |p| p.map(|c| c * s));
    let (w0, w1) = (cotan_laplacian(&mesh), cotan_laplacian(&big));
    for (a, b) in w0.val().iter().zip(w1.val()) {
        assert!((a - b).abs() <= 1e-12 * a.abs().max(1.0));
    }
    let (m0, m1) =
        (vertex_lumped_mass(&mesh, MassKind::Voronoi), vertex_lumped_mass(&big, MassKind::Voronoi));
    for (a, b) in m0.iter().zip(&m1) {
        assert!((b - a * s * s).abs() <= 1e-12 * b);
    }
    let cfg = EigenConfig::with_k(30);
    let (l0, l1) = (
        laplace_beltrami_spectrum(&mesh, &cfg).unwrap(),
        laplace_beltrami_spectrum(&big, &cfg).unwrap(),
    );
    for (a, b) in l0.eigenvalues().iter().zip(l1.eigenvalues()).skip(1) {
        assert!((b * s * s - a).abs() <= 1e-9 * a, "{a} vs {}", b * s * s);
    }
}

#[test]
fn rigid_motion_and_vertex_permutation_invariance() {
    let mesh = torus(24, 12);
    let cfg = EigenConfig::with_k(40);
    let base = laplace_beltrami_spectrum(&mesh, &cfg).unwrap();
    let (c, s) = (0.3f64.cos(), 0.3f64.sin());
    let moved =
        transformed(&mesh, |p| [c * p[0] - s * p[1] + 5.0, s * p[0] + c * p[1] - 2.0, p[2] + 1.5]);
    // Reverse the vertex order.
    let n = mesh.n_vertices();
    let perm: Vec<u32> = (0..n as u32).rev().collect();
    let positions: Vec<[f64; 3]> = (0..n).map(|i| mesh.positions()[n - 1 - i]).collect();
    let faces: Vec<[u32; 3]> = mesh.faces().iter().map(|f| f.map(|v| perm[v as usize])).collect();
    let permuted = TriMesh::from_raw(positions, faces).unwrap();
    for other in [moved, permuted] {
        let sp = laplace_beltrami_spectrum(&other, &cfg).unwrap();
        for (a, b) in base.eigenvalues().iter().zip(sp.eigenvalues()).skip(1) {
            assert!((a - b).abs() <= 1e-9 * a, "{a} vs {b}");
        }
        let p = TdParams::unit_area(0.01);
        let (h0, h1) = (
            temperature_distribution(&mesh, &p).unwrap(),
            temperature_distribution(&other, &p).unwrap(),
        );
        let diff: f64 = h0.histogram.iter().zip(&h1.histogram).map(|(a, b)| (a - b).abs()).sum();
        assert!(diff * n as f64 <= 4.0 + 1e-9, "TD changed by {diff}");
    }
}

/// Relative agreement with the reference's eigenvalues (k = 100, unit-area meshes).
fn check_golden_eigenvalues(mesh: &TriMesh, name: &str) {
    let g = golden(name);
    let want = floats(&g["eigenvalues"]);
    let unit = mesh.normalized_to_unit_area().0;
    let sp = laplace_beltrami_spectrum(&unit, &EigenConfig::with_k(want.len())).unwrap();
    assert_eq!(sp.len(), want.len());
    assert!(sp.eigenvalues()[0].abs() < 1e-9);
    for i in 1..want.len() {
        let rel = (sp.eigenvalues()[i] - want[i]).abs() / want[i];
        assert!(
            rel <= 1e-6,
            "{name}: lambda_{i} {} vs {} (rel {rel:e})",
            sp.eigenvalues()[i],
            want[i]
        );
    }
    assert!(sp.max_rel_residual() <= 1e-8, "residual {}", sp.max_rel_residual());
    assert!(sp.stats().max_orthogonality_error < 1e-10);
    // TD histograms: equal up to vertices on a bin edge.
    for (t, h) in g["td"].as_object().unwrap() {
        let t: f64 = t.parse().unwrap();
        let want_h = floats(&h["histogram"]);
        let avg = avg_temperature(&sp, t);
        let ours = td_histogram(&avg, 128);
        let n = mesh.n_vertices() as f64;
        let moved: f64 =
            ours.iter().zip(&want_h).map(|(a, b)| (a - b).abs() * n).sum::<f64>() / 2.0;
        assert!(moved <= 2.0 + 1e-9, "{name} t={t}: {moved} vertices in other bins");
        let (lo, hi) = (h["avg_min"].as_f64().unwrap(), h["avg_max"].as_f64().unwrap());
        let (olo, ohi) =
            avg.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
        assert!((olo - lo).abs() <= 1e-6 * lo.abs() && (ohi - hi).abs() <= 1e-6 * hi.abs());
    }
    // ShapeDNA as the reference: nonzero eigenvalues times the area (1 here).
    let dna = shape_dna(&sp, unit.surface_area(), 99);
    let want_dna = floats(&g["shapedna"]);
    for (a, b) in dna.iter().zip(&want_dna) {
        assert!((a - b).abs() <= 1e-6 * b);
    }
}

#[test]
fn sphere_f16_matches_reference_golden() {
    check_golden_eigenvalues(&geodesic_sphere(16), "sphere_f16.json");
}

#[test]
fn torus_64x32_matches_reference_golden() {
    check_golden_eigenvalues(&torus(64, 32), "torus_64x32.json");
}

#[test]
fn sphere_has_l_l_plus_1_with_multiplicity_2l_plus_1() {
    // Unit sphere, K = 100 (l = 0..9): oracle.md gives max relative error 4.04e-2 for
    // sphere_f16 at K = 100 and lambda_1 within 5.4e-8.
    let sp = laplace_beltrami_spectrum(&geodesic_sphere(16), &EigenConfig::with_k(100)).unwrap();
    let ev = sp.eigenvalues();
    assert_eq!(ev[0], 0.0);
    for l in 1..10usize {
        let exact = (l * (l + 1)) as f64;
        let band = &ev[l * l..(l + 1) * (l + 1)];
        assert_eq!(band.len(), 2 * l + 1);
        for &x in band {
            assert!((x - exact).abs() / exact <= 4.05e-2, "l={l}: {x}");
        }
        // The bands are separated: the next band starts above this one.
        if (l + 1) * (l + 1) < ev.len() {
            assert!(ev[(l + 1) * (l + 1)] > band[band.len() - 1]);
        }
    }
    assert!((ev[1] - 2.0).abs() / 2.0 <= 1e-7);
    // Exact icosahedral copies: l = 1 is exactly threefold.
    assert!((ev[3] - ev[1]).abs() <= 1e-10 * ev[1]);
}

#[test]
fn sphere_at_k_200_keeps_every_copy() {
    // l = 13 has 27 copies, more than the initial block: the block must grow.
    let sp = laplace_beltrami_spectrum(&geodesic_sphere(16), &EigenConfig::with_k(196)).unwrap();
    let ev = sp.eigenvalues();
    for l in 1..14usize {
        let exact = (l * (l + 1)) as f64;
        for &x in &ev[l * l..(l + 1) * (l + 1)] {
            assert!((x - exact).abs() / exact <= 0.1, "l={l}: {x}");
        }
    }
    // Against the dense solution of the same pencil.
    let mesh = geodesic_sphere(10); // 1002 vertices
    let w = cotan_laplacian(&mesh);
    let m = vertex_lumped_mass(&mesh, MassKind::Voronoi);
    let mut cfg = EigenConfig::with_k(121);
    let krylov = generalized_eigen(&w, &m, &cfg).unwrap();
    assert_eq!(krylov.stats().method, SolveMethod::ShiftInvertBlockKrylov);
    cfg.dense_below = 2000;
    let dense = generalized_eigen(&w, &m, &cfg).unwrap();
    assert_eq!(dense.stats().method, SolveMethod::Dense);
    for (a, b) in krylov.eigenvalues().iter().zip(dense.eigenvalues()).skip(1) {
        assert!((a - b).abs() <= 1e-9 * b, "{a} vs {b}");
    }
}

#[test]
fn two_components_give_two_zero_eigenvalues() {
    let a = geodesic_sphere(6);
    let n = a.n_vertices() as u32;
    let mut p = a.positions().to_vec();
    p.extend(a.positions().iter().map(|q| [q[0] + 5.0, q[1], q[2]]));
    let mut f = a.faces().to_vec();
    f.extend(a.faces().iter().map(|t| t.map(|v| v + n)));
    let mesh = TriMesh::from_raw(p, f).unwrap();
    for dense_below in [0, 10_000] {
        let w = cotan_laplacian(&mesh);
        let m = vertex_lumped_mass(&mesh, MassKind::Voronoi);
        let mut cfg = EigenConfig::with_k(12);
        cfg.dense_below = dense_below;
        let sp = generalized_eigen(&w, &m, &cfg).unwrap();
        let ev = sp.eigenvalues();
        assert_eq!(ev[0], 0.0);
        assert_eq!(ev[1], 0.0);
        assert!(ev[2] > 1.0, "{ev:?}");
        // Each copy of a sphere eigenvalue comes twice.
        assert!((ev[2] - ev[3]).abs() < 1e-9 * ev[2]);
        assert_eq!(sp.stats().zero_modes, 2);
        assert!(sp.stats().max_zero_mode_residual < 1e-12);
    }
}

#[test]
fn k_at_or_above_n_is_handled() {
    let mesh = geodesic_sphere(2); // 42 vertices
    let n = mesh.n_vertices();
    let sp = laplace_beltrami_spectrum(&mesh, &EigenConfig::with_k(n)).unwrap();
    assert_eq!(sp.len(), n);
    assert_eq!(sp.stats().method, SolveMethod::Dense);
    let err = laplace_beltrami_spectrum(&mesh, &EigenConfig::with_k(n + 1)).unwrap_err();
    assert!(matches!(err, SpectralError::TooManyEigenpairs { .. }), "{err}");
    // The TD pipeline clamps k to the vertex count instead.
    let td = temperature_distribution(&mesh, &TdParams { k: 500, ..TdParams::default() }).unwrap();
    assert_eq!(td.k_used, n);
}

#[test]
fn bad_inputs_are_typed_errors() {
    let mesh = geodesic_sphere(4);
    let w = cotan_laplacian(&mesh);
    let mut m = vertex_lumped_mass(&mesh, MassKind::Voronoi);
    assert!(matches!(
        generalized_eigen(&w, &m[..10], &EigenConfig::with_k(5)),
        Err(SpectralError::DimensionMismatch(_))
    ));
    assert!(matches!(
        generalized_eigen(&w, &m, &EigenConfig::with_k(0)),
        Err(SpectralError::InvalidParameter { .. })
    ));
    m[3] = 0.0;
    assert!(matches!(
        generalized_eigen(&w, &m, &EigenConfig::with_k(5)),
        Err(SpectralError::NonPositiveMass { vertex: 3, .. })
    ));
    let bad_t = TdParams { t: -1.0, ..TdParams::default() };
    assert!(temperature_distribution(&mesh, &bad_t).is_err());
}

#[test]
fn output_is_deterministic_and_independent_of_threads() {
    let mesh = torus(40, 20);
    let mut cfg = EigenConfig::with_k(60);
    let a = laplace_beltrami_spectrum(&mesh, &cfg).unwrap();
    let b = laplace_beltrami_spectrum(&mesh, &cfg).unwrap();
    cfg.parallel = false;
    let c = laplace_beltrami_spectrum(&mesh, &cfg).unwrap();
    for s in [&b, &c] {
        assert_eq!(a.eigenvalues(), s.eigenvalues());
        assert_eq!(a.eigenvectors_col_major(), s.eigenvectors_col_major());
    }
    // Eigenvectors are M-orthonormal and carry the stated residuals.
    assert!(a.max_rel_residual() <= 1e-8);
    assert!(a.stats().max_orthogonality_error <= 1e-10);
}

#[test]
fn td_histogram_is_numpy_histogram() {
    // numpy.histogram([0, .5, 1], bins=2, range=(0, 1)) == [1, 2]: the last bin is closed.
    assert_eq!(td_histogram(&[0.0, 0.5, 1.0], 2), vec![1.0 / 3.0, 2.0 / 3.0]);
    // Min-max normalisation first; a constant input lands in the first bin.
    assert_eq!(td_histogram(&[5.0, 5.0], 4), vec![1.0, 0.0, 0.0, 0.0]);
    let h = td_histogram(&[3.0, 4.0, 5.0, 6.0, 7.0], 4);
    assert_eq!(h, vec![0.2, 0.2, 0.2, 0.4]);
    assert!(td_histogram(&[], 8).iter().all(|&x| x == 0.0));
}

#[test]
fn heat_quantities_are_consistent() {
    let mesh = geodesic_sphere(8).normalized_to_unit_area().0;
    let sp = laplace_beltrami_spectrum(&mesh, &EigenConfig::with_k(60)).unwrap();
    let hks = heat_kernel_signature(&sp, &[0.001, 0.01]);
    assert_eq!(hks.len(), 2);
    assert!(hks[0].iter().zip(&hks[1]).all(|(a, b)| a > b && *b > 0.0));
    // On a sphere every vertex is nearly alike, so AVG_t is nearly constant, about 1/N
    // (the plain vertex sum of a kernel of unit area-mass).
    let avg = avg_temperature(&sp, 0.01);
    let n = mesh.n_vertices() as f64;
    let mean = avg.iter().sum::<f64>() / n;
    assert!(avg.iter().all(|a| (a - mean).abs() < 0.05 * mean));
    // Truncation estimates fall with t and grow with fewer eigenvalues.
    let ev = sp.eigenvalues();
    assert!(heat_truncation_error(ev, 0.01) < heat_truncation_error(ev, 0.001));
    assert!(heat_truncation_error(&ev[..30], 0.01) > heat_truncation_error(ev, 0.01));
    assert!(heat_truncation_error(ev, 0.1) < 1e-12);
    // Weyl: k = ln(1/eps) / (4 pi t) + 1.
    assert_eq!(k_for_t(0.01, 1e-4), 75);
    assert_eq!(TdParams::default().k, 75);
    assert_eq!(TdParams::default().id(), "td/v1/unit/t=0.01/k=75/bins=128");
    assert_eq!(TdParams::paper().id(), "td/v1/orig/t=0.8/k=200/bins=128");
    assert_eq!(TdParams::paper().scaling, Scaling::Original);
}

/// The TOSCA cat0 golden needs the academic-use mesh, which is never copied into the
/// repository: it is read in place from `<workspace root>/../shared/data`, and a missing or
/// unreadable file is a failure.
#[test]
#[ignore = "reads ../shared/data (academic-use meshes); scripts/test.sh runs it"]
fn shared_data_tosca5k_cat0_matches_reference() {
    let path =
        format!("{}/../../../shared/data/tosca5k/meshes/cat0.off", env!("CARGO_MANIFEST_DIR"));
    let bytes = std::fs::read(&path).unwrap_or_else(|e| {
        panic!("{path}: {e} (this test needs the shared academic data next to the repository)")
    });
    let mesh =
        tdsearch_mesh::read_mesh(&bytes, None, &tdsearch_mesh::Limits::default()).unwrap().mesh;
    for (file, scaling, t) in [
        ("tosca5k_cat0.json", Scaling::UnitArea, 0.01),
        ("tosca5k_cat0_raw_t0.8.json", Scaling::Original, 0.8),
    ] {
        let g = golden(file);
        let want = floats(&g["eigenvalues"]);
        let p = TdParams { k: want.len(), t, bins: 128, scaling };
        let td = temperature_distribution(&mesh, &p).unwrap();
        for i in 1..want.len() {
            let rel = (td.eigenvalues[i] - want[i]).abs() / want[i];
            assert!(rel <= 1e-6, "{file}: lambda_{i} rel {rel:e}");
        }
        let key = format!("{t}");
        let want_h = floats(&g["td"][key.as_str()]["histogram"]);
        let n = mesh.n_vertices() as f64;
        let moved: f64 =
            td.histogram.iter().zip(&want_h).map(|(a, b)| (a - b).abs() * n).sum::<f64>() / 2.0;
        assert!(moved <= 2.0 + 1e-9, "{file}: {moved} vertices in other bins");
    }
}

#[test]
fn block_grows_when_a_cluster_fills_it() {
    // Start with a block of 2: the sphere's exactly threefold l = 1 and fivefold l = 2
    // eigenvalues cannot all be in a block-2 Krylov space; the solver must grow the block.
    let mesh = geodesic_sphere(8); // 642 vertices, Krylov path
    let mut cfg = EigenConfig::with_k(25);
    cfg.block_size = Some(2);
    let sp = laplace_beltrami_spectrum(&mesh, &cfg).unwrap();
    assert_eq!(sp.stats().method, SolveMethod::ShiftInvertBlockKrylov);
    assert!(sp.stats().block_size > 2, "block stayed {}", sp.stats().block_size);
    let mut full = EigenConfig::with_k(25);
    full.dense_below = 1000;
    let dense = laplace_beltrami_spectrum(&mesh, &full).unwrap();
    for (a, b) in sp.eigenvalues().iter().zip(dense.eigenvalues()).skip(1) {
        assert!((a - b).abs() <= 1e-9 * b, "{a} vs {b}");
    }
}
