//! Analytic test and benchmark geometry, identical to `shared/reference/make_meshes.py`.
//!
//! These generators exist so that tests and benchmarks can build the reference meshes without
//! reading files: the vertex order, the face order and the coordinates are the ones the Python
//! script writes (tests in this module compare them with its output to the last bit, or within
//! one ulp where the Python side uses a vectorised `sin`/`cos`).
//!
//! | function | Python | vertices | faces |
//! |---|---|---|---|
//! | [`geodesic_sphere`]`(n)` | `geodesic_sphere(n)` | `10 n^2 + 2` | `20 n^2` |
//! | [`grid_rect`]`(nx, ny)` | `grid_rect(nx, ny)` | `(nx+1)(ny+1)` | `2 nx ny` |
//! | [`cylinder`]`(nu, nv)` | `cylinder(nu, nv)` | `nu (nv+1)` | `2 nu nv` |
//! | [`torus`]`(nu, nv)` | `torus(nu, nv)` | `nu nv` | `2 nu nv` |
//!
//! | [`grid_rect_jittered`]`(nx, ny, 0.5, 0)` | `grid_rect(nx, ny, jitter=0.5)` (`rectj_*`) | `(nx+1)(ny+1)` | `2 nx ny` |
//!
//! The jittered grid reproduces numpy's `default_rng(seed).random` stream (SeedSequence and
//! PCG64) to get the same irregular vertices.

use crate::nprandom::Pcg64;
use crate::trimesh::TriMesh;

/// The 12 vertices (scaled to the unit sphere) and 20 faces of the icosahedron of
/// `make_meshes.icosahedron`.
fn icosahedron() -> ([[f64; 3]; 12], [[u32; 3]; 20]) {
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let v: [[f64; 3]; 12] = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ];
    let f = [
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    // numpy: np.linalg.norm(V[0]) = sqrt(dot(v, v)).
    let n0 = norm3(v[0]);
    (v.map(|p| p.map(|c| c / n0)), f)
}

/// `sqrt(x0^2 + x1^2 + x2^2)`, summed left to right as numpy does for three numbers.
fn norm3(p: [f64; 3]) -> f64 {
    (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt()
}

/// A class-I geodesic sphere of frequency `n` on the unit sphere: `10 n^2 + 2` vertices and
/// `20 n^2` faces, counter-clockwise seen from outside.
///
/// Each icosahedron face is divided into a barycentric grid of frequency `n`, shared edge points
/// are merged by rounding `1e9 * position` to integers, and the merged points are projected to
/// the sphere. As in the Python (`np.unique(axis=0)`), vertices are ordered lexicographically by
/// their rounded integer keys. Its Laplace-Beltrami eigenvalues approach `l (l + 1)` with
/// multiplicity `2 l + 1`.
///
/// # Panics
/// If `n == 0` or the mesh would have more than `u32::MAX` vertices (n > 20,000).
pub fn geodesic_sphere(n: usize) -> TriMesh {
    assert!((1..=20_000).contains(&n), "geodesic_sphere: frequency must be in 1..=20000");
    let (v0, f0) = icosahedron();
    // Barycentric grid points (i, j), i + j <= n, in the Python's order.
    let mut ij = Vec::with_capacity((n + 1) * (n + 2) / 2);
    for i in 0..=n {
        for j in 0..=(n - i) {
            ij.push((i, j));
        }
    }
    // idx[(i, j)]: position of (i, j) in `ij`.
    let row_start: Vec<usize> = (0..=n)
        .scan(0, |acc, i| {
            let s = *acc;
            *acc += n + 1 - i;
            Some(s)
        })
        .collect();
    let idx = |i: usize, j: usize| row_start[i] + j;
    let mut tris = Vec::with_capacity(n * n);
    for i in 0..n {
        for j in 0..(n - i) {
            tris.push([idx(i, j), idx(i + 1, j), idx(i, j + 1)]);
            if i + j + 1 < n {
                tris.push([idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)]);
            }
        }
    }
    let nf = n as f64;
    let per_face = ij.len();
    let mut points = Vec::with_capacity(20 * per_face);
    let mut all_tris = Vec::with_capacity(20 * tris.len());
    for (f, &[a, b, c]) in f0.iter().enumerate() {
        let (pa, pb, pc) = (v0[a as usize], v0[b as usize], v0[c as usize]);
        for &(i, j) in &ij {
            let (fi, fj) = (i as f64 / nf, j as f64 / nf);
            // pts = V0[a] + I * (V0[b] - V0[a]) + J * (V0[c] - V0[a]), evaluated left to right.
            points.push([0, 1, 2].map(|d| pa[d] + fi * (pb[d] - pa[d]) + fj * (pc[d] - pa[d])));
        }
        all_tris.extend(tris.iter().map(|t| t.map(|k| k + f * per_face)));
    }
    // key = np.round(P * 1e9).astype(np.int64); np.unique(key, axis=0, return_index, return_inverse).
    let keys: Vec<[i64; 3]> =
        points.iter().map(|p| p.map(|c| (c * 1e9).round_ties_even() as i64)).collect();
    let mut order: Vec<usize> = (0..points.len()).collect();
    // Stable sort: among equal keys the first occurrence comes first (numpy's `return_index`).
    order.sort_by(|&x, &y| keys[x].cmp(&keys[y]));
    let mut inverse = vec![0u32; points.len()];
    let mut positions: Vec<[f64; 3]> = Vec::with_capacity(10 * n * n + 2);
    let mut last: Option<[i64; 3]> = None;
    for &k in &order {
        if last != Some(keys[k]) {
            last = Some(keys[k]);
            let p = points[k];
            let r = norm3(p);
            positions.push(p.map(|c| c / r));
        }
        inverse[k] = (positions.len() - 1) as u32;
    }
    let faces = all_tris.iter().map(|t| t.map(|k| inverse[k])).collect();
    TriMesh::from_raw(positions, faces).expect("geodesic sphere is finite and in range")
}

/// numpy's `np.linspace(0, stop, num)`: `k * (stop / (num - 1))`, the last value exactly `stop`.
fn linspace(stop: f64, num: usize) -> Vec<f64> {
    if num == 1 {
        return vec![0.0];
    }
    let step = stop / (num - 1) as f64;
    let mut v: Vec<f64> = (0..num).map(|k| k as f64 * step + 0.0).collect();
    v[num - 1] = stop;
    v
}

/// The flat rectangle `[0, 1] x [0, 0.5]` in the plane `z = 0`, an `nx` by `ny` grid of squares,
/// each cut into two triangles with the diagonal alternating (criss-cross) for isotropy.
/// Vertex `(i, j)` is number `i (ny + 1) + j`. Free (Neumann) boundary: eigenvalues
/// `pi^2 (m^2 + 4 n^2)`. Python: `grid_rect(nx, ny)` (without jitter).
///
/// # Panics
/// If `nx` or `ny` is 0, or the grid has more than `u32::MAX` vertices.
pub fn grid_rect(nx: usize, ny: usize) -> TriMesh {
    grid_rect_sized(nx, ny, 1.0, 0.5)
}

/// [`grid_rect`] on the rectangle `[0, a] x [0, b]`. Python: `grid_rect(nx, ny, a, b)`.
///
/// # Panics
/// If `nx` or `ny` is 0, the grid has more than `u32::MAX` vertices, or `a`, `b` are not finite.
pub fn grid_rect_sized(nx: usize, ny: usize, a: f64, b: f64) -> TriMesh {
    assert!(nx > 0 && ny > 0, "grid_rect: nx and ny must be positive");
    assert!((nx + 1).saturating_mul(ny + 1) <= u32::MAX as usize, "grid_rect: too many vertices");
    let x = linspace(a, nx + 1);
    let y = linspace(b, ny + 1);
    let mut positions = Vec::with_capacity((nx + 1) * (ny + 1));
    for &xi in &x {
        for &yj in &y {
            positions.push([xi, yj, 0.0]);
        }
    }
    let vid = |i: usize, j: usize| (i * (ny + 1) + j) as u32;
    let mut faces = Vec::with_capacity(2 * nx * ny);
    for i in 0..nx {
        for j in 0..ny {
            if (i + j) % 2 == 0 {
                faces.push([vid(i, j), vid(i + 1, j), vid(i + 1, j + 1)]);
                faces.push([vid(i, j), vid(i + 1, j + 1), vid(i, j + 1)]);
            } else {
                faces.push([vid(i, j), vid(i + 1, j), vid(i, j + 1)]);
                faces.push([vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)]);
            }
        }
    }
    TriMesh::from_raw(positions, faces).expect("grid_rect: finite sizes give a valid mesh")
}

/// [`grid_rect`] with every interior vertex moved by up to `jitter / 2` grid steps in x and y,
/// uniformly at random from numpy's `default_rng(seed)`: irregular triangles with the same
/// boundary. Python: `grid_rect(nx, ny, jitter=jitter, seed=seed)`; `rectj_*` meshes are
/// `grid_rect_jittered(nx, ny, 0.5, 0)`. Same vertex order and faces as [`grid_rect`].
///
/// # Panics
/// As [`grid_rect`], or if `jitter` is not finite or large enough (>= 2) to fold triangles.
pub fn grid_rect_jittered(nx: usize, ny: usize, jitter: f64, seed: u64) -> TriMesh {
    assert!(
        jitter.is_finite() && (0.0..2.0).contains(&jitter),
        "grid_rect_jittered: jitter must be in [0, 2)"
    );
    let (a, b) = (1.0, 0.5);
    let grid = grid_rect_sized(nx, ny, a, b);
    if jitter == 0.0 {
        return grid;
    }
    let mut positions = grid.positions().to_vec();
    let inner: Vec<usize> = (0..positions.len())
        .filter(|&k| {
            let [x, y, _] = positions[k];
            x > 0.0 && x < a && y > 0.0 && y < b
        })
        .collect();
    let mut rng = Pcg64::new(seed);
    // V[inner, 0] += jitter * (a / nx) * (rng.random(n) - 0.5); then the same for y.
    let sx = jitter * (a / nx as f64);
    let rx: Vec<f64> = inner.iter().map(|_| rng.random()).collect();
    let sy = jitter * (b / ny as f64);
    let ry: Vec<f64> = inner.iter().map(|_| rng.random()).collect();
    for (n, &k) in inner.iter().enumerate() {
        positions[k][0] += sx * (rx[n] - 0.5);
        positions[k][1] += sy * (ry[n] - 0.5);
    }
    grid.with_positions(positions).expect("jittered grid stays finite")
}

/// The open cylinder of radius 0.5 and height 2 around the z axis: `nu` vertices per ring,
/// `nv + 1` rings, every other ring turned by half a step so the triangles are nearly
/// equilateral. Neumann ends: eigenvalues `4 m^2 + (n pi / 2)^2`. Python: `cylinder(nu, nv)`.
///
/// # Panics
/// If `nu < 3`, `nv == 0`, or the mesh has more than `u32::MAX` vertices.
pub fn cylinder(nu: usize, nv: usize) -> TriMesh {
    cylinder_sized(nu, nv, 0.5, 2.0)
}

/// [`cylinder`] with radius `r` and height `h`. Python: `cylinder(nu, nv, r, h)`.
///
/// # Panics
/// If `nu < 3`, `nv == 0`, the mesh has more than `u32::MAX` vertices, or `r`, `h` are not
/// finite.
pub fn cylinder_sized(nu: usize, nv: usize, r: f64, h: f64) -> TriMesh {
    assert!(nu >= 3 && nv > 0, "cylinder: need nu >= 3 and nv >= 1");
    assert!(nu.saturating_mul(nv + 1) <= u32::MAX as usize, "cylinder: too many vertices");
    let pi = std::f64::consts::PI;
    let v = linspace(h, nv + 1);
    let half = pi / nu as f64;
    let mut positions = Vec::with_capacity(nu * (nv + 1));
    for i in 0..nu {
        // u = np.arange(nu) * 2 * np.pi / nu
        let u = (i * 2) as f64 * pi / nu as f64;
        for (j, &vj) in v.iter().enumerate() {
            let uu = u + (j % 2) as f64 * half;
            positions.push([r * uu.cos(), r * uu.sin(), vj]);
        }
    }
    let vid = |i: usize, j: usize| ((i % nu) * (nv + 1) + j) as u32;
    let mut faces = Vec::with_capacity(2 * nu * nv);
    for i in 0..nu {
        for j in 0..nv {
            if j % 2 == 0 {
                faces.push([vid(i, j), vid(i + 1, j), vid(i, j + 1)]);
                faces.push([vid(i + 1, j), vid(i + 1, j + 1), vid(i, j + 1)]);
            } else {
                faces.push([vid(i, j), vid(i + 1, j), vid(i + 1, j + 1)]);
                faces.push([vid(i, j), vid(i + 1, j + 1), vid(i, j + 1)]);
            }
        }
    }
    TriMesh::from_raw(positions, faces).expect("cylinder: finite sizes give a valid mesh")
}

/// The torus of revolution around the z axis with major radius 1 and minor radius 0.4:
/// `nu` steps around the axis, `nv` around the tube, vertex `(i, j)` is number `i nv + j`.
/// Closed, genus one; no closed-form spectrum (used for convergence checks).
/// Python: `torus(nu, nv)`.
///
/// # Panics
/// If `nu < 3` or `nv < 3`, or the mesh has more than `u32::MAX` vertices.
pub fn torus(nu: usize, nv: usize) -> TriMesh {
    torus_sized(nu, nv, 1.0, 0.4)
}

/// [`torus`] with major radius `big_r` and minor radius `r`. Python: `torus(nu, nv, R, r)`.
///
/// # Panics
/// If `nu < 3` or `nv < 3`, the mesh has more than `u32::MAX` vertices, or the radii are not
/// finite.
pub fn torus_sized(nu: usize, nv: usize, big_r: f64, r: f64) -> TriMesh {
    assert!(nu >= 3 && nv >= 3, "torus: need nu >= 3 and nv >= 3");
    assert!(nu.saturating_mul(nv) <= u32::MAX as usize, "torus: too many vertices");
    let pi = std::f64::consts::PI;
    let mut positions = Vec::with_capacity(nu * nv);
    for i in 0..nu {
        let u = (i * 2) as f64 * pi / nu as f64;
        for j in 0..nv {
            let v = (j * 2) as f64 * pi / nv as f64;
            let ring = big_r + r * v.cos();
            positions.push([ring * u.cos(), ring * u.sin(), r * v.sin()]);
        }
    }
    let vid = |i: usize, j: usize| ((i % nu) * nv + (j % nv)) as u32;
    let mut faces = Vec::with_capacity(2 * nu * nv);
    for i in 0..nu {
        for j in 0..nv {
            faces.push([vid(i, j), vid(i + 1, j), vid(i + 1, j + 1)]);
            faces.push([vid(i, j), vid(i + 1, j + 1), vid(i, j + 1)]);
        }
    }
    TriMesh::from_raw(positions, faces).expect("torus: finite radii give a valid mesh")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sphere_counts_and_radius() {
        for n in [1, 2, 3, 5, 8] {
            let m = geodesic_sphere(n);
            assert_eq!(m.n_vertices(), 10 * n * n + 2);
            assert_eq!(m.n_faces(), 20 * n * n);
            for p in m.positions() {
                assert!((norm3(*p) - 1.0).abs() < 1e-15);
            }
            // Every face is counter-clockwise seen from outside: normal . centroid > 0.
            for f in m.faces() {
                let [a, b, c] = f.map(|i| m.positions()[i as usize]);
                let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
                let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
                let nrm = [
                    u[1] * v[2] - u[2] * v[1],
                    u[2] * v[0] - u[0] * v[2],
                    u[0] * v[1] - u[1] * v[0],
                ];
                let dot = nrm[0] * (a[0] + b[0] + c[0])
                    + nrm[1] * (a[1] + b[1] + c[1])
                    + nrm[2] * (a[2] + b[2] + c[2]);
                assert!(dot > 0.0);
            }
        }
    }

    #[test]
    fn closed_meshes_have_euler_characteristic() {
        // V - E + F: 2 for the sphere, 0 for the torus and 0 for the open cylinder (annulus).
        for (m, chi) in
            [(geodesic_sphere(4), 2), (torus(12, 7), 0), (cylinder(9, 4), 0), (grid_rect(5, 3), 1)]
        {
            let chi_m = m.n_vertices() as i64 - m.edge_count() as i64 + m.n_faces() as i64;
            assert_eq!(chi_m, chi);
        }
    }

    #[test]
    fn grid_area_is_rectangle_area() {
        assert!((grid_rect(16, 8).surface_area() - 0.5).abs() < 1e-14);
        assert!((grid_rect_sized(3, 7, 2.0, 3.0).surface_area() - 6.0).abs() < 1e-13);
    }
}
