//! The point-cloud Laplacian of Sharp & Crane 2020: local Delaunay triangles at each point,
//! their union as a triangle soup, then the tufted Laplacian of that soup, divided by 3.
//!
//! Per point: its `k` nearest neighbours (a kd-tree), the normal of the neighbourhood by PCA
//! (the smallest principal direction of the neighbours relative to the point), the
//! neighbourhood projected onto the tangent plane, and the 2D Delaunay triangles of that
//! projection that contain the point, found as the point's Voronoi cell (half-plane
//! clipping of the neighbourhood's bounding box): two consecutive cell edges owned by
//! neighbours `a` and `b` meet at the circumcentre of the Delaunay triangle `(point, a, b)`.
//! Each triangle is found by up to three of its corners, hence the division by 3 (as the
//! package does). Time `O(N k^2)`, memory `O(N k)`.

use std::collections::BinaryHeap;

/// A kd-tree over 3D points (indices into the caller's slice), for k nearest neighbours.
pub(crate) struct KdTree<'a> {
    points: &'a [[f64; 3]],
    /// Point indices, permuted so every node's points are a contiguous range.
    idx: Vec<u32>,
    /// Nodes: `(start, end, split axis, split value, left child, right child)`; a leaf has
    /// no children.
    nodes: Vec<Node>,
}

struct Node {
    start: usize,
    end: usize,
    axis: usize,
    split: f64,
    children: Option<(usize, usize)>,
}

const LEAF_SIZE: usize = 16;

/// A candidate neighbour: squared distance, then index (max-heap on distance).
struct Cand(f64, u32);
impl PartialEq for Cand {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == std::cmp::Ordering::Equal
    }
}
impl Eq for Cand {}
impl PartialOrd for Cand {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Cand {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0).then(self.1.cmp(&other.1))
    }
}

impl<'a> KdTree<'a> {
    pub(crate) fn new(points: &'a [[f64; 3]]) -> Self {
        let mut t = KdTree { points, idx: (0..points.len() as u32).collect(), nodes: Vec::new() };
        if !points.is_empty() {
            t.build(0, points.len());
        }
        t
    }

    fn build(&mut self, start: usize, end: usize) -> usize {
        let id = self.nodes.len();
        self.nodes.push(Node { start, end, axis: 0, split: 0.0, children: None });
        if end - start <= LEAF_SIZE {
            return id;
        }
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for &i in &self.idx[start..end] {
            let p = self.points[i as usize];
            for d in 0..3 {
                lo[d] = lo[d].min(p[d]);
                hi[d] = hi[d].max(p[d]);
            }
        }
        let axis = (0..3).max_by(|&a, &b| (hi[a] - lo[a]).total_cmp(&(hi[b] - lo[b]))).unwrap_or(0);
        if !(hi[axis] > lo[axis]) {
            return id; // all points equal: a leaf, however large
        }
        let mid = (start + end) / 2;
        let pts = self.points;
        self.idx[start..end].select_nth_unstable_by(mid - start, |&a, &b| {
            pts[a as usize][axis].total_cmp(&pts[b as usize][axis])
        });
        let split = pts[self.idx[mid] as usize][axis];
        let left = self.build(start, mid);
        let right = self.build(mid, end);
        let node = &mut self.nodes[id];
        node.axis = axis;
        node.split = split;
        node.children = Some((left, right));
        id
    }

    /// The `k` nearest points to point `q` other than `q` itself, nearest first (ties by
    /// index).
    pub(crate) fn k_nearest(&self, q: usize, k: usize) -> Vec<u32> {
        let mut heap: BinaryHeap<Cand> = BinaryHeap::with_capacity(k + 1);
        if k > 0 && !self.nodes.is_empty() {
            self.search(0, q, k, &mut heap);
        }
        let mut v = heap.into_vec();
        v.sort();
        v.into_iter().map(|c| c.1).collect()
    }

    fn search(&self, node: usize, q: usize, k: usize, heap: &mut BinaryHeap<Cand>) {
        let p = self.points[q];
        let n = &self.nodes[node];
        match n.children {
            None => {
                for &i in &self.idx[n.start..n.end] {
                    if i as usize == q {
                        continue;
                    }
                    let x = self.points[i as usize];
                    let d = (x[0] - p[0]).powi(2) + (x[1] - p[1]).powi(2) + (x[2] - p[2]).powi(2);
                    let c = Cand(d, i);
                    if heap.len() < k {
                        heap.push(c);
                    } else if heap.peek().is_some_and(|top| c < *top) {
                        heap.pop();
                        heap.push(c);
                    }
                }
            }
            Some((l, r)) => {
                let diff = p[n.axis] - n.split;
                let (near, far) = if diff < 0.0 { (l, r) } else { (r, l) };
                self.search(near, q, k, heap);
                let worst =
                    if heap.len() < k { f64::INFINITY } else { heap.peek().map_or(0.0, |c| c.0) };
                if diff * diff <= worst {
                    self.search(far, q, k, heap);
                }
            }
        }
    }
}

/// The smallest-eigenvalue eigenvector of a symmetric 3x3 matrix (cyclic Jacobi).
fn smallest_eigenvector(mut a: [[f64; 3]; 3]) -> [f64; 3] {
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _sweep in 0..50 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        let scale = a[0][0].abs() + a[1][1].abs() + a[2][2].abs();
        if !(off > 1e-15 * scale) {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q] == 0.0 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            for r in 0..3 {
                let (arp, arq) = (a[r][p], a[r][q]);
                a[r][p] = c * arp - s * arq;
                a[r][q] = s * arp + c * arq;
            }
            for r in 0..3 {
                let (apr, aqr) = (a[p][r], a[q][r]);
                a[p][r] = c * apr - s * aqr;
                a[q][r] = s * apr + c * aqr;
            }
            for r in 0..3 {
                let (vrp, vrq) = (v[r][p], v[r][q]);
                v[r][p] = c * vrp - s * vrq;
                v[r][q] = s * vrp + c * vrq;
            }
        }
    }
    let m = (0..3).min_by(|&x, &y| a[x][x].total_cmp(&a[y][y])).unwrap_or(2);
    let e = [v[0][m], v[1][m], v[2][m]];
    if e.iter().all(|x| x.is_finite()) {
        e
    } else {
        [0.0, 0.0, 1.0]
    }
}

/// The Delaunay triangles of the 2D points `q` (`q[0]` the centre, at the origin) that
/// contain the centre, as `(a, b)` pairs of neighbour indices, counter-clockwise.
fn centre_triangles(q: &[[f64; 2]], out: &mut Vec<(usize, usize)>) {
    out.clear();
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in q {
        for d in 0..2 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    if !(hi[0] > lo[0]) || !(hi[1] > lo[1]) {
        return; // collinear (or coincident) neighbourhood: no triangle
    }
    // The cell as a polygon: (vertex, owner of the edge from it to the next vertex);
    // usize::MAX marks the bounding box.
    let box_edge = usize::MAX;
    let mut poly: Vec<([f64; 2], usize)> = vec![
        ([lo[0], lo[1]], box_edge),
        ([hi[0], lo[1]], box_edge),
        ([hi[0], hi[1]], box_edge),
        ([lo[0], hi[1]], box_edge),
    ];
    let mut next_poly = Vec::with_capacity(q.len() + 4);
    for (s, p) in q.iter().enumerate().skip(1) {
        let r2 = 0.5 * (p[0] * p[0] + p[1] * p[1]);
        if !(r2 > 0.0) {
            continue;
        }
        let f = |x: [f64; 2]| x[0] * p[0] + x[1] * p[1] - r2; // <= 0 inside
        next_poly.clear();
        let m = poly.len();
        for i in 0..m {
            let (a, ea) = poly[i];
            let (b, _) = poly[(i + 1) % m];
            let (fa, fb) = (f(a), f(b));
            let cut = |fa: f64, fb: f64| {
                let t = fa / (fa - fb);
                [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
            };
            match (fa <= 0.0, fb <= 0.0) {
                (true, true) => next_poly.push((a, ea)),
                (true, false) => {
                    next_poly.push((a, ea));
                    next_poly.push((cut(fa, fb), s));
                }
                (false, true) => next_poly.push((cut(fa, fb), ea)),
                (false, false) => {}
            }
        }
        std::mem::swap(&mut poly, &mut next_poly);
        if poly.len() < 3 {
            return;
        }
    }
    let m = poly.len();
    for i in 0..m {
        let (ea, eb) = (poly[i].1, poly[(i + 1) % m].1);
        if ea == box_edge || eb == box_edge || ea == eb {
            continue;
        }
        let (pa, pb) = (q[ea], q[eb]);
        let cross = pa[0] * pb[1] - pa[1] * pb[0];
        let pair = if cross < 0.0 { (eb, ea) } else { (ea, eb) };
        if !out.contains(&pair) {
            out.push(pair);
        }
    }
}

/// The triangle soup of the point-cloud Laplacian: every point's local Delaunay triangles,
/// in global indices, point by point.
pub(crate) fn local_triangles(points: &[[f64; 3]], n_neighbors: usize) -> Vec<[u32; 3]> {
    let n = points.len();
    let k = n_neighbors.min(n.saturating_sub(1));
    let tree = KdTree::new(points);
    let mut faces = Vec::with_capacity(n * 6);
    let mut coords: Vec<[f64; 2]> = Vec::with_capacity(k + 1);
    let mut tris = Vec::new();
    for i in 0..n {
        let neigh = tree.k_nearest(i, k);
        if neigh.len() < 2 {
            continue;
        }
        let c = points[i];
        let rel = |j: u32| {
            let p = points[j as usize];
            [p[0] - c[0], p[1] - c[1], p[2] - c[2]]
        };
        let mut cov = [[0.0f64; 3]; 3];
        for &j in &neigh {
            let v = rel(j);
            for r in 0..3 {
                for s in 0..3 {
                    cov[r][s] += v[r] * v[s];
                }
            }
        }
        let normal = smallest_eigenvector(cov);
        let (bx, by) = super::tufted::tangent_basis(normal);
        coords.clear();
        coords.push([0.0, 0.0]);
        for &j in &neigh {
            let v = rel(j);
            let dn = v[0] * normal[0] + v[1] * normal[1] + v[2] * normal[2];
            let t = [v[0] - dn * normal[0], v[1] - dn * normal[1], v[2] - dn * normal[2]];
            coords.push([
                t[0] * bx[0] + t[1] * bx[1] + t[2] * bx[2],
                t[0] * by[0] + t[1] * by[1] + t[2] * by[2],
            ]);
        }
        // As the package: a neighbour on top of the centre is nudged off it.
        let last = coords[coords.len() - 1];
        let len_scale = (last[0] * last[0] + last[1] * last[1]).sqrt();
        for p in coords.iter_mut().skip(1) {
            if (p[0] * p[0] + p[1] * p[1]).sqrt() < 1e-6 * len_scale {
                p[0] += 1e-6 * len_scale;
            }
        }
        if !coords.iter().flatten().all(|x| x.is_finite()) {
            continue;
        }
        centre_triangles(&coords, &mut tris);
        for &(a, b) in &tris {
            faces.push([i as u32, neigh[a - 1], neigh[b - 1]]);
        }
    }
    faces
}
