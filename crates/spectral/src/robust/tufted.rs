//! The intrinsic Delaunay Laplacian of the tufted cover, with intrinsic mollification
//! (Sharp & Crane, "A Laplacian for Nonmanifold Triangle Meshes", SGP 2020).
//!
//! The steps follow geometry-central's `buildTuftedLaplacian` (what `robust_laplacian` 1.1.0
//! calls), written here over a flat array of cover halfedges:
//!
//! 1. Edge lengths of the input, one per distinct vertex pair, then mollification: every
//!    length grows by the same `eps >= 0`, the smallest that makes every triangle satisfy
//!    the triangle inequality with a margin of `delta = mollify_factor * mean edge length`.
//! 2. The tufted cover: two copies (sheets) of every triangle, the back one reversed; around
//!    each input edge the sheets are glued in the angular order of the triangles around it,
//!    so the cover is a closed, oriented, edge-manifold triangulation with the same vertices,
//!    even when the input has boundary, non-manifold edges or no orientation.
//! 3. Intrinsic edge flips until every cover edge is Delaunay (cotan weight `>= -1e-6`).
//! 4. The cotan stiffness and barycentric lumped mass of the cover from its edge lengths,
//!    both halved (the cover counts every triangle twice).

use faer::sparse::SparseColMat;

use crate::error::SpectralError;
use crate::laplacian::stiffness_from_edge_weights;

/// The cotan weight below which a cover edge is flipped (geometry-central's `delaunayEPS`).
const DELAUNAY_EPS: f64 = 1e-6;

/// `W_ii` of a vertex no triangle uses: decoupled from the rest, with an eigenvalue
/// `1 / m_i` far above the spectrum of interest instead of a spurious zero mode (as the
/// package does).
const ISOLATED_DIAGONAL: f64 = 1.0;

/// The mass of a vertex no triangle uses, relative to the smallest positive mass.
const ISOLATED_MASS_FACTOR: f64 = 1e-3;

/// The robust Laplacian of a triangle soup: `(W, mass)` for `positions` (`#V` by 3) and
/// `faces` (`#F` by 3, any orientation, non-manifold allowed). Faces with a repeated index are
/// ignored. `W` and the mass of the used vertices are multiplied by `scale` (1/3 for point
/// clouds) before the unused vertices get theirs. See [`crate::robust_laplacian`] for the
/// contract.
pub(crate) fn tufted_laplacian(
    positions: &[[f64; 3]],
    faces: &[[u32; 3]],
    mollify_factor: f64,
    scale: f64,
) -> Result<(SparseColMat<usize, f64>, Vec<f64>), SpectralError> {
    let n = positions.len();
    if n == 0 {
        return Err(SpectralError::Empty);
    }
    if !(mollify_factor >= 0.0) || !mollify_factor.is_finite() {
        return Err(SpectralError::InvalidParameter {
            name: "mollify_factor",
            reason: format!("must be finite and >= 0, got {mollify_factor}"),
        });
    }
    if n > u32::MAX as usize {
        return Err(SpectralError::InvalidParameter {
            name: "positions",
            reason: format!("{n} vertices is more than 32-bit indices can address"),
        });
    }
    let faces: Vec<[u32; 3]> = faces
        .iter()
        .copied()
        .filter(|f| {
            f.iter().all(|&i| (i as usize) < n) && f[0] != f[1] && f[1] != f[2] && f[0] != f[2]
        })
        .collect();
    let mut cover = Cover::build(positions, &faces, mollify_factor);
    cover.flip_to_delaunay();
    let (mut edges, mut mass) = cover.weights_and_mass(n);
    if scale != 1.0 {
        for e in &mut edges {
            e.2 *= scale;
        }
        for m in &mut mass {
            *m *= scale;
        }
    }

    // Vertices no triangle uses.
    let min_mass = mass.iter().copied().filter(|m| *m > 0.0).fold(f64::INFINITY, f64::min);
    let mut extra = vec![0.0; n];
    let mut used = vec![false; n];
    for f in &faces {
        for &i in f {
            used[i as usize] = true;
        }
    }
    let mut any_isolated = false;
    for v in 0..n {
        if !used[v] {
            any_isolated = true;
            extra[v] = ISOLATED_DIAGONAL;
            mass[v] = if min_mass.is_finite() { ISOLATED_MASS_FACTOR * min_mass } else { 1.0 };
        }
    }
    if let Some((v, &m)) = mass.iter().enumerate().find(|(_, m)| !(**m > 0.0) || !m.is_finite()) {
        return Err(SpectralError::NonPositiveMass { vertex: v, mass: m });
    }
    let w = stiffness_from_edge_weights(n, edges, any_isolated.then_some(&extra[..]));
    Ok((w, mass))
}

/// Area of a triangle from its edge lengths (Heron, clamped at 0).
fn triangle_area(a: f64, b: f64, c: f64) -> f64 {
    let s = 0.5 * (a + b + c);
    let arg = s * (s - a) * (s - b) * (s - c);
    if arg > 0.0 {
        arg.sqrt()
    } else {
        0.0
    }
}

/// Half the cotangent of the corner opposite the edge of length `l_ij` in the triangle with
/// lengths `(l_ij, l_jk, l_ki)`: the weight this triangle gives that edge. Zero for a
/// triangle of zero area.
fn half_cot(l_ij: f64, l_jk: f64, l_ki: f64) -> f64 {
    let area = triangle_area(l_ij, l_jk, l_ki);
    if !(area > 0.0) {
        return 0.0;
    }
    let v = (-l_ij * l_ij + l_jk * l_jk + l_ki * l_ki) / (8.0 * area);
    if v.is_finite() {
        v
    } else {
        0.0
    }
}

#[inline]
fn next(h: usize) -> usize {
    if h % 3 == 2 {
        h - 2
    } else {
        h + 1
    }
}

/// The tufted cover as flat halfedge arrays: cover face `f` owns halfedges `3f, 3f+1, 3f+2`
/// in order, each running from `tail[h]` to the tail of `next(h)`.
struct Cover {
    /// Tail vertex of each halfedge.
    tail: Vec<u32>,
    /// The halfedge glued to each halfedge (opposite direction, another face).
    twin: Vec<usize>,
    /// The cover edge of each halfedge.
    edge: Vec<usize>,
    /// One halfedge of each cover edge.
    edge_he: Vec<usize>,
    /// Intrinsic length of each cover edge.
    len: Vec<f64>,
}

impl Cover {
    fn build(p: &[[f64; 3]], faces: &[[u32; 3]], mollify_factor: f64) -> Cover {
        let nf = faces.len();
        // Input edges, numbered by first appearance in face order; the first halfedge that
        // names an edge fixes its canonical direction.
        let mut keyed: Vec<((u32, u32), usize)> = Vec::with_capacity(3 * nf);
        for (fi, f) in faces.iter().enumerate() {
            for s in 0..3 {
                let (a, b) = (f[s], f[(s + 1) % 3]);
                keyed.push(((a.min(b), a.max(b)), 3 * fi + s));
            }
        }
        keyed.sort_unstable();
        // he_edge[front halfedge] = input edge id; edge_first[id] = its first halfedge.
        let mut he_input_edge = vec![0usize; 3 * nf];
        let mut groups: Vec<(usize, usize)> = Vec::new(); // (start, end) into `keyed`
        let mut start = 0;
        while start < keyed.len() {
            let mut end = start + 1;
            while end < keyed.len() && keyed[end].0 == keyed[start].0 {
                end += 1;
            }
            groups.push((start, end));
            start = end;
        }
        // Order groups by their first halfedge (first appearance).
        groups.sort_unstable_by_key(|&(s, _)| keyed[s].1);
        let n_input_edges = groups.len();
        let mut input_len = vec![0.0f64; n_input_edges];
        let dist = |a: u32, b: u32| {
            let (x, y) = (p[a as usize], p[b as usize]);
            ((x[0] - y[0]).powi(2) + (x[1] - y[1]).powi(2) + (x[2] - y[2]).powi(2)).sqrt()
        };
        for (e, &(s, t)) in groups.iter().enumerate() {
            let (a, b) = keyed[s].0;
            input_len[e] = dist(a, b);
            for &(_, h) in &keyed[s..t] {
                he_input_edge[h] = e;
            }
        }
        // 1. Mollification.
        if mollify_factor > 0.0 && n_input_edges > 0 {
            let mean = input_len.iter().sum::<f64>() / n_input_edges as f64;
            let delta = mean * mollify_factor;
            let mut eps = 0.0f64;
            for fi in 0..nf {
                for s in 0..3 {
                    let la = input_len[he_input_edge[3 * fi + s]];
                    let lb = input_len[he_input_edge[3 * fi + (s + 1) % 3]];
                    let lc = input_len[he_input_edge[3 * fi + (s + 2) % 3]];
                    eps = eps.max(lc - la - lb + delta);
                }
            }
            for l in &mut input_len {
                *l += eps;
            }
        }
        // 2. The cover. Front face 2f = (a, b, c), back face 2f + 1 = (b, a, c); the
        // halfedge in front slot s has its copy in back slot SHEET[s].
        const SHEET: [usize; 3] = [0, 2, 1];
        let mut tail = vec![0u32; 6 * nf];
        for (fi, f) in faces.iter().enumerate() {
            let [a, b, c] = *f;
            tail[6 * fi..6 * fi + 6].copy_from_slice(&[a, b, c, b, a, c]);
        }
        let front = |h: usize| 6 * (h / 3) + h % 3; // input halfedge -> front cover halfedge
        let other_sheet = |ch: usize| {
            let (cf, s) = (ch / 3, ch % 3);
            let fi = cf / 2;
            if cf % 2 == 0 {
                6 * fi + 3 + SHEET[s]
            } else {
                6 * fi + SHEET[s]
            }
        };
        let mut twin = vec![usize::MAX; 6 * nf];
        let mut edge = vec![0usize; 6 * nf];
        let mut edge_he = Vec::with_capacity(3 * nf);
        let mut len = Vec::with_capacity(3 * nf);
        let mut fan: Vec<(f64, usize)> = Vec::new();
        for (e, &(s, t)) in groups.iter().enumerate() {
            // Canonical direction: that of the edge's first halfedge.
            let first = keyed[s].1;
            let f0 = faces[first / 3];
            let (ta, tb) = (f0[first % 3], f0[(first + 1) % 3]);
            let oriented = |ch: usize| tail[ch] == ta;
            fan.clear();
            fan.extend(keyed[s..t].iter().map(|&(_, h)| (0.0, front(h))));
            fan.sort_unstable_by_key(|&(_, ch)| ch); // natural order: face order
            if fan.len() > 2 {
                let (pa, pb) = (p[ta as usize], p[tb as usize]);
                let ev = [pb[0] - pa[0], pb[1] - pa[1], pb[2] - pa[2]];
                let (bx, by) = tangent_basis(ev);
                for item in fan.iter_mut() {
                    let opp = p[tail[next(next(item.1))] as usize];
                    let out = [opp[0] - pa[0], opp[1] - pa[1], opp[2] - pa[2]];
                    item.0 = dot(by, out).atan2(dot(bx, out));
                }
                // Descending angle, as geometry-central.
                fan.sort_by(|x, y| y.0.total_cmp(&x.0));
            }
            let m = fan.len();
            let mut curr = fan[0].1;
            if !oriented(curr) {
                curr = other_sheet(curr);
            }
            for i in 0..m {
                let mut nxt = fan[(i + 1) % m].1;
                if oriented(curr) == oriented(nxt) {
                    nxt = other_sheet(nxt);
                }
                twin[curr] = nxt;
                twin[nxt] = curr;
                let id = edge_he.len();
                edge[curr] = id;
                edge[nxt] = id;
                edge_he.push(curr);
                len.push(input_len[e]);
                curr = other_sheet(nxt);
            }
        }
        debug_assert!(twin.iter().all(|&t| t != usize::MAX));
        Cover { tail, twin, edge, edge_he, len }
    }

    /// Flips non-Delaunay cover edges until none is left (or a generous flip budget is
    /// spent, so the time is bounded even where rounding would make flips cycle).
    fn flip_to_delaunay(&mut self) {
        let ne = self.len.len();
        let mut queue: std::collections::VecDeque<usize> = (0..ne).collect();
        let mut in_queue = vec![true; ne];
        let budget = 50 * ne + 1000;
        let mut flips = 0usize;
        while let Some(e) = queue.pop_front() {
            in_queue[e] = false;
            if flips >= budget {
                break;
            }
            if let Some(neigh) = self.flip_if_not_delaunay(e) {
                flips += 1;
                for ne in neigh {
                    if !in_queue[ne] {
                        in_queue[ne] = true;
                        queue.push_back(ne);
                    }
                }
            }
        }
    }

    /// The cotan weight of a cover edge (both triangles).
    fn edge_weight(&self, e: usize) -> f64 {
        let h = self.edge_he[e];
        self.halfedge_weight(h) + self.halfedge_weight(self.twin[h])
    }

    fn halfedge_weight(&self, h: usize) -> f64 {
        let h1 = next(h);
        let h2 = next(h1);
        half_cot(self.len[self.edge[h]], self.len[self.edge[h1]], self.len[self.edge[h2]])
    }

    /// Flips edge `e` if its cotan weight is below `-DELAUNAY_EPS`; returns the four edges
    /// around it when it did.
    fn flip_if_not_delaunay(&mut self, e: usize) -> Option<[usize; 4]> {
        if !(self.edge_weight(e) < -DELAUNAY_EPS) {
            return None;
        }
        let h = self.edge_he[e];
        let t = self.twin[h];
        if h / 3 == t / 3 {
            return None;
        }
        let (h1, t1) = (next(h), next(t));
        let (h2, t2) = (next(h1), next(t1));
        let (i, j, k, l) = (self.tail[h], self.tail[h1], self.tail[h2], self.tail[t2]);
        let l_ij = self.len[e];
        let (l_jk, l_ki) = (self.len[self.edge[h1]], self.len[self.edge[h2]]);
        let (l_il, l_lj) = (self.len[self.edge[t1]], self.len[self.edge[t2]]);
        // Lay the two triangles out in the plane: i at 0, j on the x axis, k above, l below.
        let xk = (l_ij * l_ij + l_ki * l_ki - l_jk * l_jk) / (2.0 * l_ij);
        let yk = (l_ki * l_ki - xk * xk).max(0.0).sqrt();
        let xl = (l_ij * l_ij + l_il * l_il - l_lj * l_lj) / (2.0 * l_ij);
        let yl = (l_il * l_il - xl * xl).max(0.0).sqrt();
        let new_len = (xk - xl).hypot(yk + yl);
        if !new_len.is_finite() || !(new_len > 0.0) {
            return None;
        }
        // New faces: A = (k->l, l->j, j->k), B = (l->k, k->i, i->l). The halfedges that
        // were in slots t2, h1, h2, t1 move to slots h1, h2, t1, t2.
        let moved_from = [t2, h1, h2, t1];
        let moved_to = [h1, h2, t1, t2];
        let perm = |x: usize| moved_from.iter().position(|&m| m == x).map_or(x, |p| moved_to[p]);
        let old_twin = moved_from.map(|m| self.twin[m]);
        let old_edge = moved_from.map(|m| self.edge[m]);
        for p in 0..4 {
            let s = moved_to[p];
            self.edge[s] = old_edge[p];
            self.edge_he[old_edge[p]] = s;
            self.twin[s] = perm(old_twin[p]);
        }
        for &s in &moved_to {
            let tw = self.twin[s];
            self.twin[tw] = s;
        }
        self.tail[h] = k;
        self.tail[h1] = l;
        self.tail[h2] = j;
        self.tail[t] = l;
        self.tail[t1] = k;
        self.tail[t2] = i;
        self.len[e] = new_len;
        Some(old_edge)
    }

    /// Per cover edge `(lo, hi, w)` with the weight clamped at 0 and halved, loops dropped;
    /// and the halved barycentric mass.
    fn weights_and_mass(&self, n: usize) -> (Vec<(u32, u32, f64)>, Vec<f64>) {
        let mut edges = Vec::with_capacity(self.len.len());
        for e in 0..self.len.len() {
            let h = self.edge_he[e];
            let (a, b) = (self.tail[h], self.tail[self.twin[h]]);
            if a == b {
                continue;
            }
            let w = 0.5 * self.edge_weight(e).max(0.0);
            edges.push((a.min(b), a.max(b), w));
        }
        let mut mass = vec![0.0f64; n];
        for f in 0..self.tail.len() / 3 {
            let h = 3 * f;
            let area = triangle_area(
                self.len[self.edge[h]],
                self.len[self.edge[h + 1]],
                self.len[self.edge[h + 2]],
            );
            for s in 0..3 {
                mass[self.tail[h + s] as usize] += 0.5 * area / 3.0;
            }
        }
        (edges, mass)
    }
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn normalize(a: [f64; 3]) -> [f64; 3] {
    let r = 1.0 / dot(a, a).sqrt();
    [a[0] * r, a[1] * r, a[2] * r]
}

/// geometry-central's `Vector3::buildTangentBasis`: two unit vectors orthogonal to `v`.
pub(crate) fn tangent_basis(v: [f64; 3]) -> ([f64; 3], [f64; 3]) {
    let u = normalize(v);
    let test = if dot([1.0, 0.0, 0.0], u).abs() > 0.9 { [0.0, 1.0, 0.0] } else { [1.0, 0.0, 0.0] };
    let bx = normalize(cross(test, u));
    let by = normalize(cross(u, bx));
    (bx, by)
}
