//! Adaptive Taubin smoothing: the denoising step of `td-ms`.
//!
//! Taubin's lambda|mu smoothing (1995) with uniform (umbrella) weights, `lambda = 0.5`,
//! `mu = -0.53`: a low-pass filter of the vertex positions that barely shrinks the shape.
//! Smoothing starts only if the first pair removes at least `start` of the surface area (the
//! surface is rough), then continues while a pair removes at least `stop`. On the TOSCA
//! meshes a first pair removes at most 1.1% of a clean mesh (2.5% of one decimated to 1,250
//! vertices) and at least 13% of one with the paper's mildest noise (NR 0.001), so with
//! `start = 5%` clean meshes come back exactly as given and noisy ones are smoothed until
//! their area stops falling. Connectivity is unchanged.

use tdsearch_mesh::TriMesh;

use crate::adjacency::neighbours;
use crate::spec::Denoise;

const LAMBDA: f64 = 0.5;
const MU: f64 = -0.53;

fn step(p: &[[f64; 3]], start: &[usize], nbr: &[u32], w: f64) -> Vec<[f64; 3]> {
    (0..p.len())
        .map(|v| {
            let (s, e) = (start[v], start[v + 1]);
            if s == e {
                return p[v];
            }
            let mut avg = [0.0; 3];
            for &u in &nbr[s..e] {
                for d in 0..3 {
                    avg[d] += p[u as usize][d];
                }
            }
            let k = (e - s) as f64;
            std::array::from_fn(|d| p[v][d] + w * (avg[d] / k - p[v][d]))
        })
        .collect()
}

fn area(p: &[[f64; 3]], faces: &[[u32; 3]]) -> f64 {
    faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|i| p[i as usize]);
            let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
            let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
            let n =
                [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
            0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
        })
        .sum()
}

/// Smoothing never takes the surface below this fraction of its input area. Taubin pairs
/// shrink open boundaries and tiny closed components geometrically (a flat square or a lone
/// tetrahedron loses a fixed share of its area every pair), so without a floor they collapse
/// to a point and the mass matrix degenerates. The descriptors are scale invariant, so a
/// uniformly shrunk copy is harmless; a point is not. The paper's strongest noise (NR 0.008)
/// multiplies the area by at most about 8, i.e. its clean surface is >= 12% of the noisy one,
/// well above the floor.
const MIN_AREA_FRACTION: f64 = 0.02;

/// The 25th percentile, weighted by edge length, of the angle in degrees (0 to 90, the
/// orientation of the faces ignored) between the normals of the two faces at each edge: how
/// much even the flattest quarter of the surface bends from face to face. An edge of more
/// than two faces counts each consecutive pair (in the faces' order); boundary edges and
/// zero-area faces do not count. 0 when no edge counts.
pub(crate) fn bend_p25_degrees(mesh: &TriMesh) -> f64 {
    let p = mesh.positions();
    let normals = mesh.face_normals();
    let mut edges: Vec<(u32, u32, u32)> = Vec::with_capacity(3 * mesh.n_faces());
    for (fi, f) in mesh.faces().iter().enumerate() {
        for k in 0..3 {
            let (a, b) = (f[k], f[(k + 1) % 3]);
            edges.push((a.min(b), a.max(b), fi as u32));
        }
    }
    edges.sort_unstable();
    let mut bends: Vec<(f64, f64)> = Vec::new();
    for w in edges.windows(2) {
        let ((a, b, f), (c, d, g)) = (w[0], w[1]);
        if (a, b) != (c, d) {
            continue;
        }
        if let (Some(n), Some(m)) = (normals[f as usize], normals[g as usize]) {
            let cos = (n[0] * m[0] + n[1] * m[1] + n[2] * m[2]).abs().min(1.0);
            let (pa, pb) = (p[a as usize], p[b as usize]);
            let len = ((pa[0] - pb[0]).powi(2) + (pa[1] - pb[1]).powi(2) + (pa[2] - pb[2]).powi(2))
                .sqrt();
            bends.push((cos.acos().to_degrees(), len));
        }
    }
    bends.sort_unstable_by(|x, y| x.0.total_cmp(&y.0));
    let total: f64 = bends.iter().map(|b| b.1).sum();
    let mut acc = 0.0;
    for &(angle, len) in &bends {
        acc += len;
        if acc >= 0.25 * total {
            return angle;
        }
    }
    0.0
}

/// The smoothed mesh and the number of lambda|mu pairs applied (at most `max_pairs`): none
/// unless the first pair removes at least `d.start` of the area and the surface bends at
/// least `d.gate_degrees` ([`bend_p25_degrees`]); then pairs while each removes `d.stop`.
pub(crate) fn denoise(mesh: &TriMesh, d: &Denoise, max_pairs: usize) -> (TriMesh, usize) {
    let (start, stop) = (d.start, d.stop);
    let (row, nbr) = neighbours(mesh);
    let faces = mesh.faces();
    let mut p = mesh.positions().to_vec();
    let mut a = area(&p, faces);
    let floor = MIN_AREA_FRACTION * a;
    let mut used = 0;
    while used < max_pairs {
        let q = step(&step(&p, &row, &nbr, LAMBDA), &row, &nbr, MU);
        let b = area(&q, faces);
        let eps = if used == 0 { start } else { stop };
        if !(b.is_finite() && b < (1.0 - eps) * a) || b < floor {
            break;
        }
        // The gate is asked only of a surface the area test would smooth (most are not).
        if used == 0 && d.gate_degrees > 0.0 && bend_p25_degrees(mesh) < d.gate_degrees {
            break;
        }
        p = q;
        a = b;
        used += 1;
    }
    if used == 0 {
        return (mesh.clone(), 0);
    }
    // Averages of finite coordinates are finite; fall back to the input if not.
    match mesh.with_positions(p) {
        Some(m) => (m, used),
        None => (mesh.clone(), 0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TD_MS: Denoise = Denoise { start: 0.05, stop: 0.005, gate_degrees: 0.0 };

    #[test]
    fn open_and_tiny_meshes_do_not_collapse_to_a_point() {
        // RELIABILITY.md F5: a flat unit square (all vertices on the boundary) and disjoint
        // tetrahedra used to shrink every pair until the mass matrix was zero.
        let square = TriMesh::from_raw(
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
            vec![[0, 1, 2], [0, 2, 3]],
        )
        .unwrap();
        let mut p = Vec::new();
        let mut f = Vec::new();
        for i in 0..50u32 {
            let o = f64::from(i) * 3.0;
            p.extend([[o, 0.0, 0.0], [o + 1.0, 0.0, 0.0], [o, 1.0, 0.0], [o, 0.0, 1.0]]);
            let b = 4 * i;
            f.extend([
                [b, b + 2, b + 1],
                [b, b + 1, b + 3],
                [b, b + 3, b + 2],
                [b + 1, b + 2, b + 3],
            ]);
        }
        let tets = TriMesh::from_raw(p, f).unwrap();
        for mesh in [square, tets] {
            let a0 = mesh.surface_area();
            let (m, _) = denoise(&mesh, &TD_MS, 100);
            let a = m.surface_area();
            assert!(a >= MIN_AREA_FRACTION * a0 * 0.999, "area {a} of {a0}");
            assert!(m.face_areas().iter().all(|&x| x > 0.0), "a face collapsed");
        }
    }
    use rand::{Rng, SeedableRng};
    use tdsearch_mesh::primitives::geodesic_sphere;

    #[test]
    fn smooth_meshes_are_left_alone_and_rough_ones_smoothed() {
        let s = geodesic_sphere(12);
        let (same, used) = denoise(&s, &TD_MS, 100);
        assert_eq!(used, 0);
        assert_eq!(same, s);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let rough: Vec<[f64; 3]> =
            s.positions().iter().map(|p| p.map(|x| x + rng.random_range(-0.05..0.05))).collect();
        let rough = s.with_positions(rough).unwrap();
        let (smooth, used) = denoise(&rough, &TD_MS, 100);
        assert!(used > 0 && used < 100, "{used} pairs");
        // Closer to the unit sphere than the noisy input (radius error).
        let err = |m: &TriMesh| {
            m.positions()
                .iter()
                .map(|p| ((p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt() - 1.0).abs())
                .sum::<f64>()
        };
        assert!(err(&smooth) < 0.5 * err(&rough), "{} vs {}", err(&smooth), err(&rough));
        assert!(smooth.surface_area() < rough.surface_area());
    }

    #[test]
    fn the_gate_tells_noise_from_flat_and_coarse_surfaces() {
        // A cube: its six face diagonals are flat (0 degrees) and outweigh a quarter of the
        // edge length, so it does not count as rough, however much smoothing would shrink it.
        let cube = TriMesh::from_raw(
            (0..8)
                .map(|i| [f64::from(i & 1), f64::from((i >> 1) & 1), f64::from(i >> 2)])
                .collect(),
            vec![
                [0, 2, 1],
                [1, 2, 3],
                [4, 5, 6],
                [5, 7, 6],
                [0, 1, 4],
                [1, 5, 4],
                [2, 6, 3],
                [3, 6, 7],
                [0, 4, 2],
                [2, 4, 6],
                [1, 3, 5],
                [3, 7, 5],
            ],
        )
        .unwrap();
        assert_eq!(bend_p25_degrees(&cube), 0.0);
        let gated = Denoise { gate_degrees: 12.0, ..TD_MS };
        let (same, used) = denoise(&cube, &gated, 100);
        assert_eq!((used, &same), (0, &cube));
        assert!(denoise(&cube, &TD_MS, 100).1 > 0, "without the gate the cube is smoothed");
        // A fine sphere bends a few degrees per edge; the same sphere with noise of a tenth
        // of its edge length bends far more, and is smoothed through the gate.
        let s = geodesic_sphere(12);
        let smooth_bend = bend_p25_degrees(&s);
        assert!(smooth_bend > 0.0 && smooth_bend < 12.0, "{smooth_bend}");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let rough: Vec<[f64; 3]> =
            s.positions().iter().map(|p| p.map(|x| x + rng.random_range(-0.05..0.05))).collect();
        let rough = s.with_positions(rough).unwrap();
        assert!(bend_p25_degrees(&rough) > 12.0, "{}", bend_p25_degrees(&rough));
        assert!(denoise(&rough, &gated, 100).1 > 0);
        // Flat: nothing bends.
        assert_eq!(bend_p25_degrees(&tdsearch_mesh::primitives::grid_rect(5, 5)), 0.0);
    }
}
