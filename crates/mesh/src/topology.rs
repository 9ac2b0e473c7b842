//! Connectivity and extent queries on a [`TriMesh`]: components, boundary and non-manifold
//! edges, bounding box.

use crate::trimesh::TriMesh;

/// The connected components of a mesh (vertices joined by face edges).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Components {
    /// Number of components (an isolated vertex counts as one).
    pub count: usize,
    /// Component of each vertex, `#V`, numbered `0..count` in order of each component's
    /// lowest vertex index.
    pub vertex_labels: Vec<u32>,
}

impl Components {
    /// Number of vertices in each component, `count` long.
    pub fn sizes(&self) -> Vec<usize> {
        let mut s = vec![0; self.count];
        for &l in &self.vertex_labels {
            s[l as usize] += 1;
        }
        s
    }
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        parent[x as usize] = parent[p as usize];
        x = p;
    }
    x
}

impl TriMesh {
    /// The connected components (union-find over face corners). The Laplacian has one zero
    /// eigenvalue per component.
    pub fn connected_components(&self) -> Components {
        let n = self.n_vertices();
        let mut parent: Vec<u32> = (0..n as u32).collect();
        for f in self.faces() {
            for (a, b) in [(f[0], f[1]), (f[1], f[2])] {
                let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
                if ra != rb {
                    // The smaller index becomes the root, so roots are each component's minimum.
                    let (lo, hi) = if ra < rb { (ra, rb) } else { (rb, ra) };
                    parent[hi as usize] = lo;
                }
            }
        }
        let mut label = vec![u32::MAX; n];
        let mut count = 0u32;
        let mut vertex_labels = vec![0u32; n];
        for v in 0..n as u32 {
            let r = find(&mut parent, v);
            if label[r as usize] == u32::MAX {
                label[r as usize] = count;
                count += 1;
            }
            vertex_labels[v as usize] = label[r as usize];
        }
        Components { count: count as usize, vertex_labels }
    }

    /// Undirected edges with their number of incident faces, sorted by `(min, max)` vertex.
    fn edge_face_counts(&self) -> Vec<((u32, u32), u32)> {
        let mut edges: Vec<(u32, u32)> = self
            .faces()
            .iter()
            .flat_map(|f| [(f[0], f[1]), (f[1], f[2]), (f[2], f[0])])
            .map(|(a, b)| (a.min(b), a.max(b)))
            .collect();
        edges.sort_unstable();
        let mut out: Vec<((u32, u32), u32)> = Vec::new();
        for e in edges {
            match out.last_mut() {
                Some((last, c)) if *last == e => *c += 1,
                _ => out.push((e, 1)),
            }
        }
        out
    }

    /// Number of distinct undirected edges.
    pub fn edge_count(&self) -> usize {
        self.edge_face_counts().len()
    }

    /// Number of edges with exactly one incident face (0 for a closed surface).
    pub fn boundary_edge_count(&self) -> usize {
        self.edge_face_counts().iter().filter(|(_, c)| *c == 1).count()
    }

    /// Number of edges with three or more incident faces.
    pub fn nonmanifold_edge_count(&self) -> usize {
        self.edge_face_counts().iter().filter(|(_, c)| *c > 2).count()
    }

    /// The axis-aligned bounding box as `(min, max)` corners (zeros for an empty mesh).
    pub fn bounding_box(&self) -> ([f64; 3], [f64; 3]) {
        bounding_box_of(self.positions())
    }

    /// Length of the bounding box's diagonal (a scale for tolerances).
    pub fn bounding_box_diagonal(&self) -> f64 {
        diagonal(self.bounding_box())
    }
}

/// The axis-aligned bounding box of `positions` as `(min, max)` (zeros if empty).
pub(crate) fn bounding_box_of(positions: &[[f64; 3]]) -> ([f64; 3], [f64; 3]) {
    let mut it = positions.iter();
    let Some(first) = it.next() else { return ([0.0; 3], [0.0; 3]) };
    let (mut lo, mut hi) = (*first, *first);
    for p in it {
        for d in 0..3 {
            lo[d] = lo[d].min(p[d]);
            hi[d] = hi[d].max(p[d]);
        }
    }
    (lo, hi)
}

/// The mean of `positions` (zeros if empty).
pub(crate) fn centroid_of(positions: &[[f64; 3]]) -> [f64; 3] {
    let n = positions.len().max(1) as f64;
    let mut c = [0.0; 3];
    for p in positions {
        for d in 0..3 {
            c[d] += p[d];
        }
    }
    c.map(|x| x / n)
}

/// The length of a box's diagonal.
pub(crate) fn diagonal((lo, hi): ([f64; 3], [f64; 3])) -> f64 {
    let d = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use crate::primitives::{geodesic_sphere, grid_rect};
    use crate::TriMesh;

    #[test]
    fn two_triangles_sharing_a_vertex_are_one_component() {
        let p = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [2.0, 0.0, 0.0],
            [2.0, 1.0, 0.0],
            [9.0, 9.0, 9.0],
        ];
        let m = TriMesh::from_raw(p, vec![[0, 1, 2], [1, 3, 4]]).unwrap();
        let c = m.connected_components();
        assert_eq!(c.count, 2);
        assert_eq!(c.vertex_labels, vec![0, 0, 0, 0, 0, 1]);
        assert_eq!(c.sizes(), vec![5, 1]);
        assert_eq!(m.boundary_edge_count(), 6);
        assert_eq!(m.nonmanifold_edge_count(), 0);
    }

    #[test]
    fn closed_open_and_nonmanifold_edges() {
        assert_eq!(geodesic_sphere(3).boundary_edge_count(), 0);
        assert_eq!(geodesic_sphere(3).connected_components().count, 1);
        // A 4x2 grid has 2 (4 + 2) boundary edges.
        assert_eq!(grid_rect(4, 2).boundary_edge_count(), 12);
        // Three triangles on one edge (a "book" with three pages).
        let p = vec![
            [0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [-1.0, 0.0, 0.0],
        ];
        let m = TriMesh::from_raw(p, vec![[0, 1, 2], [0, 1, 3], [1, 0, 4]]).unwrap();
        assert_eq!(m.nonmanifold_edge_count(), 1);
        assert_eq!(m.boundary_edge_count(), 6);
        assert!((grid_rect(4, 2).bounding_box_diagonal() - 1.25f64.sqrt()).abs() < 1e-15);
    }
}
