//! Invariances every descriptor must have, on meshes we make ourselves: rotated, rescaled and
//! re-triangulated copies of a shape find each other before a different shape.

use tdsearch_descriptor::{
    compute, compute_many, distance, ComputeOptions, DescriptorKind, DescriptorSpec, DIM,
};
use tdsearch_mesh::primitives::{cylinder_sized, geodesic_sphere, torus_sized};
use tdsearch_mesh::TriMesh;

fn transformed(m: &TriMesh, scale: f64) -> TriMesh {
    // rotation about (1, 1, 1)/sqrt(3) by 1 radian, then scale and shift
    let (s, c) = 1f64.sin_cos();
    let u = [1.0 / 3f64.sqrt(); 3];
    let rot = |p: [f64; 3]| -> [f64; 3] {
        let dot = u[0] * p[0] + u[1] * p[1] + u[2] * p[2];
        let cross =
            [u[1] * p[2] - u[2] * p[1], u[2] * p[0] - u[0] * p[2], u[0] * p[1] - u[1] * p[0]];
        std::array::from_fn(|i| p[i] * c + cross[i] * s + u[i] * dot * (1.0 - c))
    };
    let pos = m.positions().iter().map(|&p| rot(p).map(|x| x * scale + 7.0)).collect();
    m.with_positions(pos).unwrap()
}

fn specs() -> Vec<DescriptorSpec> {
    let mut v: Vec<DescriptorSpec> = [
        DescriptorKind::Td,
        DescriptorKind::TdMs,
        DescriptorKind::ShapeDna,
        DescriptorKind::Evd,
        DescriptorKind::Hybrid,
    ]
    .into_iter()
    .map(DescriptorSpec::default_for)
    .collect();
    v.push(DescriptorSpec::parse("d2/pairs=200000").unwrap());
    v.push(DescriptorSpec::parse("td-ms/k=60").unwrap());
    v
}

#[test]
fn every_descriptor_has_dim_entries_and_td_has_a_field() {
    let m = torus_sized(32, 16, 1.0, 0.4);
    let specs = specs();
    let out = compute_many(&m, &specs, &ComputeOptions::default()).unwrap();
    for (s, d) in specs.iter().zip(&out) {
        assert_eq!(d.values.len(), DIM, "{}", s.id());
        assert!(d.values.iter().all(|x| x.is_finite()), "{}", s.id());
        let is_td = matches!(
            s.kind(),
            DescriptorKind::Td
                | DescriptorKind::TdPaper
                | DescriptorKind::TdMs
                | DescriptorKind::Hybrid
        );
        assert_eq!(d.field.is_some(), is_td, "{}", s.id());
        if let Some(f) = &d.field {
            assert_eq!(f.len(), m.n_vertices());
            assert!(f.iter().all(|x| (0.0..=1.0).contains(x)));
        }
    }
    // compute() of one spec equals compute_many's entry for it.
    let one = compute(&m, &specs[0]).unwrap();
    assert!(distance(&one.values, &out[0].values) < 1e-5);
}

/// Scale-invariant descriptors: a rotated, 3.7 times larger, shifted torus is the same shape;
/// a re-triangulated torus is nearer than a cylinder or a torus with another aspect ratio.
#[test]
fn copies_find_each_other() {
    let base = torus_sized(40, 20, 1.0, 0.4);
    let copy = transformed(&base, 3.7);
    let finer = torus_sized(56, 28, 1.0, 0.4);
    let fatter = torus_sized(40, 20, 1.0, 0.6);
    let cylinder = cylinder_sized(40, 20, 0.5, 2.0);
    for spec in specs() {
        let d = |m: &TriMesh| compute(m, &spec).unwrap().values;
        let (b, c, f, a, y) = (d(&base), d(&copy), d(&finer), d(&fatter), d(&cylinder));
        let id = spec.id();
        assert!(distance(&b, &c) < 1e-3 * (1.0 + distance(&b, &a)), "{id}: rigid+scale copy moved");
        let near = distance(&b, &f);
        assert!(
            near < distance(&b, &a) && near < distance(&b, &y),
            "{id}: resampled {near} vs fatter {} cylinder {}",
            distance(&b, &a),
            distance(&b, &y)
        );
    }
}

#[test]
fn td_paper_is_not_scale_invariant_but_td_is() {
    let s = geodesic_sphere(8);
    let big = transformed(&s, 10.0);
    let paper = DescriptorSpec::default_for(DescriptorKind::TdPaper);
    let td = DescriptorSpec::default_for(DescriptorKind::Td);
    let d = |m: &TriMesh, sp: &DescriptorSpec| compute(m, sp).unwrap().values;
    assert!(distance(&d(&s, &td), &d(&big, &td)) < 1e-3);
    // At t = 0.8 on a unit sphere heat has spread; on a 10x sphere it has not: different.
    assert!(distance(&d(&s, &paper), &d(&big, &paper)) > 1e-2);
}

#[test]
fn unsuitable_meshes_are_errors_not_panics() {
    let tiny = TriMesh::from_raw(vec![[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], vec![[0, 1, 2]])
        .unwrap();
    let flat = TriMesh::from_raw(vec![[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], vec![[0, 1, 2]])
        .unwrap();
    for spec in specs() {
        let _ = compute(&tiny, &spec); // any outcome but a panic
        assert!(compute(&flat, &spec).is_err(), "{} on a zero-area mesh", spec.id());
    }
}

/// The default descriptor denoises: a torus with vertex noise of about an edge length stays
/// nearer its clean self than a torus of another aspect ratio, and relatively nearer than
/// without the denoising.
#[test]
fn default_descriptor_survives_vertex_noise() {
    use rand::{Rng, SeedableRng};
    let base = torus_sized(60, 30, 1.0, 0.4);
    let fatter = torus_sized(60, 30, 1.0, 0.55);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let noisy: Vec<[f64; 3]> =
        base.positions().iter().map(|p| p.map(|x| x + rng.random_range(-0.1..0.1))).collect();
    let noisy = base.with_positions(noisy).unwrap();
    let with = DescriptorSpec::default();
    let without = DescriptorSpec::parse(&format!("{}/dn=none", with.id())).unwrap();
    assert!(!without.id().contains("dn="));
    let ratio = |spec: &DescriptorSpec| {
        let d = |m: &TriMesh| compute(m, spec).unwrap().values;
        let (b, n, f) = (d(&base), d(&noisy), d(&fatter));
        distance(&b, &n) / distance(&b, &f)
    };
    let (rw, ro) = (ratio(&with), ratio(&without));
    assert!(rw < 1.0, "denoised noisy copy is farther than another shape: {rw}");
    assert!(rw < ro, "denoising did not help: {rw} vs {ro} without");
}

/// The hybrid default on the round sphere, against its analytic spectrum: eigenvalues
/// `l (l + 1) / R^2` with multiplicity `2l + 1`, `R^2 = 1 / (4 pi)` at unit area. The TD block
/// is constant (every point is alike) at `log10(4 pi t (H_t(x,x) - 1))`,
/// `H_t(x,x) = sum_{l >= 1} (2l + 1) exp(-4 pi l (l + 1) t)` (the terms past the k = 32
/// eigenpairs, `l >= 5`, are below 1e-16), over `sqrt(DIM - dna)`; the spectrum block is
/// `wdna log(l (l + 1) / i) / sqrt(dna)` for the i-th nonzero eigenvalue.
#[test]
fn hybrid_matches_the_analytic_sphere() {
    use std::f64::consts::PI;
    use tdsearch_descriptor::DescriptorParams;
    let spec = DescriptorSpec::default();
    assert_eq!(spec.kind(), DescriptorKind::Hybrid);
    let DescriptorParams::Hybrid(p) = spec.params() else { panic!("not hybrid") };
    assert_eq!((p.td.k, p.td.times.as_slice()), (32, &[0.1][..]));
    let d = compute(&geodesic_sphere(16), &spec).unwrap();
    let n_td = DIM - p.dna;
    let t = p.td.times[0];
    let h: f64 = (1..=7)
        .map(|l: i32| f64::from(2 * l + 1) * (-4.0 * PI * f64::from(l * (l + 1)) * t).exp())
        .sum();
    let td_expected = (4.0 * PI * t * h).log10() / (n_td as f64).sqrt();
    for (j, &v) in d.values[..n_td].iter().enumerate() {
        assert!((f64::from(v) - td_expected).abs() < 2e-3, "TD entry {j}: {v} vs {td_expected}");
    }
    let mut l = 1;
    for i in 1..=p.dna {
        if i > l * (l + 2) {
            l += 1; // the nonzero eigenvalues of degree l are the indices l^2 .. l^2 + 2l
        }
        let expected =
            p.dna_weight * ((l * (l + 1)) as f64 / i as f64).ln() / (p.dna as f64).sqrt();
        let got = f64::from(d.values[n_td + i - 1]);
        // The mesh's eigenvalues approach the sphere's from below, by < 1% up to l = 4.
        assert!(
            (got - expected).abs() < 0.01 * p.dna_weight,
            "eigenvalue {i} (l = {l}): {got} vs {expected}"
        );
    }
}
