//! The point-cloud Laplacian of Sharp & Crane 2020: local Delaunay triangles at each point,
//! their union as a triangle soup, then the tufted Laplacian of that soup, divided by 3.
//!
//! Per point, as `robust_laplacian` 1.1.0 (`point_cloud_utilities.cpp`): its `k` nearest
//! neighbours (a kd-tree), the normal of the neighbourhood by PCA (the smallest principal
//! direction about the neighbours' centroid), the neighbourhood projected onto the tangent
//! plane, and the (nearly) Delaunay triangles of that projection at the point, found by an
//! angular sweep with an empty-circumcircle test. Each triangle is usually found by its
//! three corners, hence the division by 3. Time `O(N k^3)` at worst (`O(N k^2)` typical),
//! memory `O(N k)`.

use std::collections::BinaryHeap;

/// A kd-tree over 3D points (indices into the caller's slice), for k nearest neighbours.
pub struct KdTree<'a> {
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
    /// The tree of `points` (`O(N log N)`); coordinates are assumed finite.
    pub fn new(points: &'a [[f64; 3]]) -> Self {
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
    pub fn k_nearest(&self, q: usize, k: usize) -> Vec<u32> {
        self.k_nearest_to(self.points[q], Some(q as u32), k)
    }

    /// The point nearest to `p` (ties by index); `None` for an empty tree.
    pub fn nearest_to(&self, p: [f64; 3]) -> Option<u32> {
        self.k_nearest_to(p, None, 1).first().copied()
    }

    fn k_nearest_to(&self, p: [f64; 3], skip: Option<u32>, k: usize) -> Vec<u32> {
        let mut heap: BinaryHeap<Cand> = BinaryHeap::with_capacity(k + 1);
        if k > 0 && !self.nodes.is_empty() {
            self.search(0, p, skip, k, &mut heap);
        }
        let mut v = heap.into_vec();
        v.sort();
        v.into_iter().map(|c| c.1).collect()
    }

    fn search(
        &self,
        node: usize,
        p: [f64; 3],
        skip: Option<u32>,
        k: usize,
        heap: &mut BinaryHeap<Cand>,
    ) {
        let n = &self.nodes[node];
        match n.children {
            None => {
                for &i in &self.idx[n.start..n.end] {
                    if Some(i) == skip {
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
                self.search(near, p, skip, k, heap);
                let worst =
                    if heap.len() < k { f64::INFINITY } else { heap.peek().map_or(0.0, |c| c.0) };
                if diff * diff <= worst {
                    self.search(far, p, skip, k, heap);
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

fn cross2(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn norm2(a: [f64; 2]) -> f64 {
    (a[0] * a[0] + a[1] * a[1]).sqrt()
}

/// `a` over its norm (non-finite for the zero vector).
fn unit2(a: [f64; 2]) -> [f64; 2] {
    let n = norm2(a);
    [a[0] / n, a[1] / n]
}

/// The package's local triangulation: the triangles `(centre, a, b)` of the projected
/// neighbours `q` (the centre is the origin and not in `q`), as `(a, b)` index pairs,
/// counter-clockwise. The neighbours are sorted by angle (starting after the largest
/// angular gap when it is at least pi, the boundary, else at the closest point) and walked
/// around: from each start leg, the first later leg whose triangle has a (nearly) empty
/// circumcircle closes a triangle and becomes the next start. Not exactly Delaunay in
/// degenerate cases, but always some sane fan; `O(k^2)` tests of `O(k)` each.
fn centre_triangles(coords: &[[f64; 2]], out: &mut Vec<(usize, usize)>) {
    const PERTURB_THRESH: f64 = 1e-7;
    const ANGLE_COLLINEAR_THRESH: f64 = 1e-5;
    const OUTSIDE_EPS: f64 = 1e-4;
    out.clear();
    let n = coords.len();
    let Some(&last) = coords.last() else {
        return;
    };
    let len_scale = norm2(last);
    if !len_scale.is_finite() || !(len_scale > 0.0) {
        return;
    }
    // Neighbours (nearly) on top of the centre are pushed off it.
    let mut q = coords.to_vec();
    for (i, p) in q.iter_mut().enumerate() {
        if norm2(*p) < len_scale * PERTURB_THRESH {
            let mut dir = unit2(*p);
            if !dir.iter().all(|x| x.is_finite()) {
                let theta = 2.0 * std::f64::consts::PI * i as f64 / n as f64;
                dir = [theta.cos(), theta.sin()];
            }
            let len = (1.0 + i as f64 / n as f64) * len_scale * PERTURB_THRESH * 10.0;
            *p = [len * dir[0], len * dir[1]];
        }
    }
    let mut closest = 0;
    let mut closest_dist = f64::INFINITY;
    for (i, p) in q.iter().enumerate() {
        let d = norm2(*p);
        if d < closest_dist {
            closest_dist = d;
            closest = i;
        }
    }
    let angle: Vec<f64> = q.iter().map(|p| p[1].atan2(p[0])).collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| angle[a].total_cmp(&angle[b]));
    let mut largest_gap = -1.0;
    let mut largest_gap_end = 0;
    for i in 0..n {
        let j = (i + 1) % n;
        let (ai, aj) = (angle[order[i]], angle[order[j]]);
        let gap = if i + 1 == n { aj - (ai + 2.0 * std::f64::consts::PI) } else { aj - ai };
        if gap > largest_gap {
            largest_gap = gap;
            largest_gap_end = j;
        }
    }
    let has_boundary = largest_gap > std::f64::consts::PI - ANGLE_COLLINEAR_THRESH;
    let first = if has_boundary {
        largest_gap_end
    } else {
        order.iter().position(|&i| i == closest).unwrap_or(0)
    };
    order.rotate_left(first);
    let search_end = n + usize::from(!has_boundary);
    let rot90 = |v: [f64; 2]| [-v[1], v[0]];
    let mut start = 0;
    while start < n {
        let i_start = order[start];
        let sp = q[i_start];
        let mut found = false;
        for end in start + 1..search_end {
            let i_end = order[end % n];
            let ep = q[i_end];
            let (sd, ed) = (unit2(sp), unit2(ep));
            if !(cross2(sd, ed).abs() >= ANGLE_COLLINEAR_THRESH) {
                continue;
            }
            // Circumcentre: the bisectors of the two legs meet there.
            let (o1, d1) = ([0.5 * sp[0], 0.5 * sp[1]], rot90(sd));
            let (o2, d2) = ([0.5 * ep[0], 0.5 * ep[1]], {
                let r = rot90(ed);
                [-r[0], -r[1]]
            });
            let t1 = cross2([o2[0] - o1[0], o2[1] - o1[1]], d2) / cross2(d1, d2);
            let cc = [o1[0] + t1 * d1[0], o1[1] + t1 * d1[1]];
            let radius = norm2(cc);
            let conservative = (radius - len_scale * OUTSIDE_EPS).powi(2);
            let mut nearest_sq = f64::INFINITY;
            for (t, p) in q.iter().enumerate() {
                if t == i_start || t == i_end {
                    continue;
                }
                let d = (cc[0] - p[0]).powi(2) + (cc[1] - p[1]).powi(2);
                nearest_sq = nearest_sq.min(d);
                if nearest_sq < conservative {
                    break;
                }
            }
            if nearest_sq.sqrt() + len_scale * OUTSIDE_EPS > radius {
                out.push((i_start, i_end));
                start = end;
                found = true;
                break;
            }
        }
        if !found {
            start += 1;
        }
    }
}

/// The triangle soup of the point-cloud Laplacian: every point's local triangles, in
/// global indices, point by point.
pub(crate) fn local_triangles(points: &[[f64; 3]], n_neighbors: usize) -> Vec<[u32; 3]> {
    let n = points.len();
    let k = n_neighbors.min(n.saturating_sub(1));
    let tree = KdTree::new(points);
    let mut faces = Vec::with_capacity(n * 6);
    let mut coords: Vec<[f64; 2]> = Vec::with_capacity(k);
    let mut tris = Vec::new();
    for i in 0..n {
        let neigh = tree.k_nearest(i, k);
        if neigh.is_empty() {
            continue;
        }
        // The normal: smallest principal direction of the neighbours about their centroid
        // (the package divides their sum by k + 1).
        let mut centroid = [0.0f64; 3];
        for &j in &neigh {
            let p = points[j as usize];
            for d in 0..3 {
                centroid[d] += p[d];
            }
        }
        let centroid = centroid.map(|x| x / (neigh.len() + 1) as f64);
        let mut cov = [[0.0f64; 3]; 3];
        for &j in &neigh {
            let p = points[j as usize];
            let v = [p[0] - centroid[0], p[1] - centroid[1], p[2] - centroid[2]];
            for r in 0..3 {
                for s in 0..3 {
                    cov[r][s] += v[r] * v[s];
                }
            }
        }
        let normal = smallest_eigenvector(cov);
        let (bx, by) = super::tufted::tangent_basis(normal);
        let c = points[i];
        coords.clear();
        for &j in &neigh {
            let p = points[j as usize];
            let v = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
            let dn = v[0] * normal[0] + v[1] * normal[1] + v[2] * normal[2];
            let t = [v[0] - dn * normal[0], v[1] - dn * normal[1], v[2] - dn * normal[2]];
            coords.push([
                t[0] * bx[0] + t[1] * bx[1] + t[2] * bx[2],
                t[0] * by[0] + t[1] * by[1] + t[2] * by[2],
            ]);
        }
        if !coords.iter().flatten().all(|x| x.is_finite()) {
            continue;
        }
        centre_triangles(&coords, &mut tris);
        for &(a, b) in &tris {
            faces.push([i as u32, neigh[a], neigh[b]]);
        }
    }
    faces
}
