//! Point clouds: the validated [`PointCloud`], and [`Geometry`], what a file holds (a mesh or
//! a point cloud).

use std::collections::HashSet;

use crate::error::{err, MeshError};
use crate::read::weld_key;
use crate::topology::{bounding_box_of, centroid_of, diagonal};
use crate::trimesh::{CleanupReport, TriMesh};

/// A set of points whose invariants have been checked: every coordinate is finite, no two
/// points are exactly equal, and there are at least [`PointCloud::MIN_POINTS`] of them.
///
/// `positions` is `#P` by 3, in the order of first appearance in the input. A file whose
/// vertices have no faces (a PLY without a `face` element, an OFF declaring 0 faces, an OBJ
/// with `v` lines only, a glTF whose primitives are all `POINTS`) is read as one.
#[derive(Debug, Clone, PartialEq)]
pub struct PointCloud {
    positions: Vec<[f64; 3]>,
}

impl PointCloud {
    /// The fewest distinct points accepted: 32. A point-cloud Laplacian builds each point's
    /// neighbourhood from its nearest neighbours (30 in `robust_laplacian`'s default, Sharp &
    /// Crane 2020), so fewer points than a neighbourhood plus the point itself describe no
    /// surface; such a cloud is an [`Empty`](crate::MeshErrorKind::Empty) error.
    pub const MIN_POINTS: usize = 32;

    /// Validates raw points: every coordinate must be finite
    /// ([`NonFinite`](crate::MeshErrorKind::NonFinite), naming the point); exactly equal
    /// points (`-0.0 == 0.0`) are merged into the first (counted in
    /// [`CleanupReport::welded_vertices`]); fewer than [`Self::MIN_POINTS`] distinct points
    /// is an [`Empty`](crate::MeshErrorKind::Empty) error. The report's `input_vertices` is
    /// the number of points given; its face counts are 0.
    pub fn new(positions: Vec<[f64; 3]>) -> Result<(PointCloud, CleanupReport), MeshError> {
        if let Some((v, p)) =
            positions.iter().enumerate().find(|(_, p)| !p.iter().all(|c| c.is_finite()))
        {
            return Err(err!(
                NonFinite,
                "point {v} has a non-finite coordinate ({} {} {})",
                p[0],
                p[1],
                p[2]
            ));
        }
        let n = positions.len();
        let mut seen: HashSet<[u64; 3]> = HashSet::with_capacity(n);
        let mut kept = Vec::with_capacity(n);
        for p in positions {
            if seen.insert(weld_key(p)) {
                kept.push(p);
            }
        }
        if kept.len() < Self::MIN_POINTS {
            return Err(err!(
                Empty,
                "the point cloud has {} distinct points ({n} given, no faces); at least {} are needed",
                kept.len(),
                Self::MIN_POINTS
            ));
        }
        let report = CleanupReport {
            input_vertices: n,
            welded_vertices: n - kept.len(),
            ..Default::default()
        };
        Ok((PointCloud { positions: kept }, report))
    }

    /// Point positions, `#P` by 3.
    pub fn positions(&self) -> &[[f64; 3]] {
        &self.positions
    }

    /// Number of points.
    pub fn n_points(&self) -> usize {
        self.positions.len()
    }

    /// The mean of the points.
    pub fn centroid(&self) -> [f64; 3] {
        centroid_of(&self.positions)
    }

    /// The axis-aligned bounding box as `(min, max)` corners.
    pub fn bounding_box(&self) -> ([f64; 3], [f64; 3]) {
        bounding_box_of(&self.positions)
    }

    /// Length of the bounding box's diagonal (a scale for tolerances and neighbourhoods).
    pub fn bounding_box_diagonal(&self) -> f64 {
        diagonal(self.bounding_box())
    }
}

/// What a file describes: a triangle mesh, or a point cloud (vertices and no faces).
#[derive(Debug, Clone, PartialEq)]
pub enum Geometry {
    /// A validated triangle mesh.
    Mesh(TriMesh),
    /// A validated point cloud.
    Points(PointCloud),
}

impl Geometry {
    /// The vertex (or point) positions, `#V` by 3.
    pub fn positions(&self) -> &[[f64; 3]] {
        match self {
            Geometry::Mesh(m) => m.positions(),
            Geometry::Points(p) => p.positions(),
        }
    }

    /// The triangles: the mesh's, none for a point cloud.
    pub fn faces(&self) -> &[[u32; 3]] {
        match self {
            Geometry::Mesh(m) => m.faces(),
            Geometry::Points(_) => &[],
        }
    }

    /// Number of vertices (points of a point cloud).
    pub fn n_vertices(&self) -> usize {
        self.positions().len()
    }

    /// Number of triangles (0 for a point cloud).
    pub fn n_faces(&self) -> usize {
        self.faces().len()
    }

    /// The mesh, if this is one.
    pub fn as_mesh(&self) -> Option<&TriMesh> {
        match self {
            Geometry::Mesh(m) => Some(m),
            Geometry::Points(_) => None,
        }
    }

    /// The point cloud, if this is one.
    pub fn as_points(&self) -> Option<&PointCloud> {
        match self {
            Geometry::Mesh(_) => None,
            Geometry::Points(p) => Some(p),
        }
    }

    /// `"mesh"` or `"points"` (for logs and API fields).
    pub fn kind_str(&self) -> &'static str {
        match self {
            Geometry::Mesh(_) => "mesh",
            Geometry::Points(_) => "points",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MeshErrorKind;

    fn cube_lattice(n: usize) -> Vec<[f64; 3]> {
        let mut p = Vec::new();
        for i in 0..n {
            for j in 0..n {
                for k in 0..n {
                    p.push([i as f64, j as f64, k as f64]);
                }
            }
        }
        p
    }

    #[test]
    fn merges_exact_duplicates_and_keeps_first_order() {
        let mut p = cube_lattice(4); // 64 points
        p.push([0.0, 0.0, 0.0]);
        p.push([-0.0, 1.0, 0.0]); // equals (0, 1, 0)
        let (c, r) = PointCloud::new(p.clone()).unwrap();
        assert_eq!(c.positions(), &p[..64]);
        assert_eq!((r.input_vertices, r.welded_vertices, r.input_faces), (66, 2, 0));
        assert_eq!(c.bounding_box(), ([0.0; 3], [3.0; 3]));
        assert_eq!(c.centroid(), [1.5; 3]);
    }

    #[test]
    fn rejects_non_finite_and_too_few_points() {
        let mut p = cube_lattice(4);
        p[7][2] = f64::NAN;
        let e = PointCloud::new(p).unwrap_err();
        assert_eq!(e.kind(), MeshErrorKind::NonFinite);
        assert!(e.to_string().starts_with("point 7 "), "{e}");
        let p = cube_lattice(3); // 27 < 32
        let e = PointCloud::new(p).unwrap_err();
        assert_eq!(e.kind(), MeshErrorKind::Empty);
        assert!(e.to_string().contains("27 distinct points"), "{e}");
        // 40 copies of one point are one point.
        let e = PointCloud::new(vec![[1.0, 2.0, 3.0]; 40]).unwrap_err();
        assert_eq!(e.kind(), MeshErrorKind::Empty);
        let (c, _) = PointCloud::new(cube_lattice(4)[..32].to_vec()).unwrap();
        assert_eq!(c.n_points(), PointCloud::MIN_POINTS);
    }
}
