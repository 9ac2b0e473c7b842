//! The validated triangle mesh type and the clean-up every reader goes through.

use crate::error::{err, MeshError};

/// A triangle mesh whose invariants have been checked: every coordinate is finite and every
/// face index is in range. (Further clean-up — degenerate and duplicate faces, unreferenced
/// vertices — is done by the constructors in this crate before a `TriMesh` is built.)
///
/// `positions` is `#V` by 3, `faces` is `#F` by 3 with counter-clockwise corners as given.
#[derive(Debug, Clone, PartialEq)]
pub struct TriMesh {
    positions: Vec<[f64; 3]>,
    faces: Vec<[u32; 3]>,
}

/// What [`TriMesh::new`] (and the readers) changed on the way from the input to the mesh.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
#[non_exhaustive]
pub struct CleanupReport {
    /// Vertices in the input, after welding equal coordinates.
    pub input_vertices: usize,
    /// Triangles in the input (after triangulating polygons).
    pub input_faces: usize,
    /// Faces dropped because a vertex repeats or the three corners are collinear (zero area).
    pub degenerate_faces: usize,
    /// Faces dropped because an earlier face has the same three vertices (in any order).
    pub duplicate_faces: usize,
    /// Vertices dropped because no remaining face uses them.
    pub unreferenced_vertices: usize,
    /// Polygons with more than three corners that were fan-triangulated (corner 0 with each
    /// following pair), before validation.
    pub triangulated_polygons: usize,
    /// Vertices merged because they had exactly equal coordinates (any format: STL is a
    /// triangle soup, and PLY/OBJ/OFF exporters write soups and seam-split meshes too).
    pub welded_vertices: usize,
}

impl CleanupReport {
    /// True if the input was used exactly as given.
    pub fn is_clean(&self) -> bool {
        self.degenerate_faces == 0
            && self.duplicate_faces == 0
            && self.unreferenced_vertices == 0
            && self.triangulated_polygons == 0
            && self.welded_vertices == 0
    }
}

impl TriMesh {
    /// Validates and cleans raw arrays into a mesh; every reader ends here.
    ///
    /// In order: every coordinate must be finite ([`NonFinite`](crate::MeshErrorKind::NonFinite),
    /// naming the vertex) and every index in range
    /// ([`IndexOutOfRange`](crate::MeshErrorKind::IndexOutOfRange), naming the face); then
    /// degenerate faces (a repeated vertex, or collinear corners: `|u x v| <= 4 eps |u| |v|` for
    /// the two edges at the first corner) and duplicate faces (the same vertex set as an earlier
    /// face, in any order or orientation) are dropped, and vertices no face uses are removed
    /// (the others keep their relative order). An empty result is an
    /// [`Empty`](crate::MeshErrorKind::Empty) error. Non-manifold edges and open boundaries are
    /// kept. A mesh that is already clean comes back unchanged.
    pub fn new(
        positions: Vec<[f64; 3]>,
        faces: Vec<[u32; 3]>,
    ) -> Result<(TriMesh, CleanupReport), MeshError> {
        let nv = positions.len();
        let mut report =
            CleanupReport { input_vertices: nv, input_faces: faces.len(), ..Default::default() };
        if let Some((v, p)) =
            positions.iter().enumerate().find(|(_, p)| !p.iter().all(|c| c.is_finite()))
        {
            return Err(err!(
                NonFinite,
                "vertex {v} has a non-finite coordinate ({} {} {})",
                p[0],
                p[1],
                p[2]
            ));
        }
        if nv > u32::MAX as usize {
            return Err(err!(
                LimitExceeded,
                "{nv} vertices is more than a mesh can index (2^32 - 1)"
            ));
        }
        for (k, f) in faces.iter().enumerate() {
            if let Some(&i) = f.iter().find(|&&i| i as usize >= nv) {
                return Err(err!(
                    IndexOutOfRange,
                    "face {k} references vertex {i} but the mesh has {nv} vertices"
                ));
            }
        }
        if faces.is_empty() {
            return Err(err!(Empty, "the mesh has no faces ({nv} vertices)"));
        }
        // Degenerate faces.
        let mut keep: Vec<bool> = faces.iter().map(|f| !is_degenerate(&positions, f)).collect();
        report.degenerate_faces = keep.iter().filter(|k| !**k).count();
        // Duplicate faces: sort (sorted corners, face number) and keep the first of each run.
        let mut keyed: Vec<([u32; 3], u32)> = faces
            .iter()
            .enumerate()
            .filter(|(k, _)| keep[*k])
            .map(|(k, f)| {
                let mut s = *f;
                s.sort_unstable();
                (s, k as u32)
            })
            .collect();
        keyed.sort_unstable();
        for w in keyed.windows(2) {
            if w[0].0 == w[1].0 {
                keep[w[1].1 as usize] = false;
                report.duplicate_faces += 1;
            }
        }
        drop(keyed);
        let kept = faces.len() - report.degenerate_faces - report.duplicate_faces;
        if kept == 0 {
            return Err(err!(
                Empty,
                "all {} faces are degenerate or duplicates ({} degenerate, {} duplicate)",
                faces.len(),
                report.degenerate_faces,
                report.duplicate_faces
            ));
        }
        // Unreferenced vertices.
        let mut used = vec![false; nv];
        for (f, _) in faces.iter().zip(&keep).filter(|(_, k)| **k) {
            for &i in f {
                used[i as usize] = true;
            }
        }
        let n_used = used.iter().filter(|u| **u).count();
        report.unreferenced_vertices = nv - n_used;
        let (positions, remap) = if n_used == nv {
            (positions, None)
        } else {
            let mut remap = vec![u32::MAX; nv];
            let mut out = Vec::with_capacity(n_used);
            for (i, p) in positions.into_iter().enumerate() {
                if used[i] {
                    remap[i] = out.len() as u32;
                    out.push(p);
                }
            }
            (out, Some(remap))
        };
        let faces: Vec<[u32; 3]> = if kept == faces.len() && remap.is_none() {
            faces
        } else {
            faces
                .iter()
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(f, _)| match &remap {
                    Some(r) => f.map(|i| r[i as usize]),
                    None => *f,
                })
                .collect()
        };
        Ok((TriMesh { positions, faces }, report))
    }

    /// Builds a mesh from raw arrays without any clean-up. Intended for generated meshes.
    ///
    /// # Panics
    /// Never; out-of-range indices or non-finite coordinates are reported as `None`.
    pub fn from_raw(positions: Vec<[f64; 3]>, faces: Vec<[u32; 3]>) -> Option<Self> {
        let n = positions.len();
        let finite = positions.iter().flatten().all(|c| c.is_finite());
        let in_range = faces.iter().flatten().all(|&i| (i as usize) < n);
        (finite && in_range).then_some(Self { positions, faces })
    }

    /// Vertex positions, `#V` by 3.
    pub fn positions(&self) -> &[[f64; 3]] {
        &self.positions
    }

    /// Triangles as vertex indices, `#F` by 3.
    pub fn faces(&self) -> &[[u32; 3]] {
        &self.faces
    }

    /// Number of vertices.
    pub fn n_vertices(&self) -> usize {
        self.positions.len()
    }

    /// Number of faces.
    pub fn n_faces(&self) -> usize {
        self.faces.len()
    }

    /// Area of each face, `#F`.
    pub fn face_areas(&self) -> Vec<f64> {
        self.faces.iter().map(|f| triangle_area(&self.positions, f)).collect()
    }

    /// Unit normal of each face (right-handed in the face's vertex order), `#F`; `None` for a
    /// face whose normal has no direction (zero area).
    pub fn face_normals(&self) -> Vec<Option<[f64; 3]>> {
        let p = &self.positions;
        self.faces
            .iter()
            .map(|f| {
                let [a, b, c] = f.map(|i| p[i as usize]);
                let n = cross(
                    [b[0] - a[0], b[1] - a[1], b[2] - a[2]],
                    [c[0] - a[0], c[1] - a[1], c[2] - a[2]],
                );
                let l = dot(n, n).sqrt();
                (l > 0.0 && l.is_finite()).then(|| n.map(|x| x / l))
            })
            .collect()
    }

    /// Total surface area.
    pub fn surface_area(&self) -> f64 {
        self.faces.iter().map(|f| triangle_area(&self.positions, f)).sum()
    }

    /// The mean of the vertex positions.
    pub fn vertex_centroid(&self) -> [f64; 3] {
        crate::topology::centroid_of(&self.positions)
    }

    /// A copy translated so the vertex centroid is at the origin and scaled so the total
    /// surface area is 1 (as `ref_td.normalize_area`). Returns the copy and the original area.
    /// A mesh with zero area is returned unscaled.
    pub fn normalized_to_unit_area(&self) -> (TriMesh, f64) {
        let area = self.surface_area();
        let c = self.vertex_centroid();
        let s = if area > 0.0 { 1.0 / area.sqrt() } else { 1.0 };
        let positions = self
            .positions
            .iter()
            .map(|p| [(p[0] - c[0]) * s, (p[1] - c[1]) * s, (p[2] - c[2]) * s])
            .collect();
        (TriMesh { positions, faces: self.faces.clone() }, area)
    }

    /// The same connectivity with new positions (same length; all finite), e.g. a noisy copy.
    pub fn with_positions(&self, positions: Vec<[f64; 3]>) -> Option<TriMesh> {
        (positions.len() == self.positions.len()
            && positions.iter().flatten().all(|c| c.is_finite()))
        .then(|| TriMesh { positions, faces: self.faces.clone() })
    }
}

/// A repeated corner, or corners collinear to rounding: `|u x v| <= 4 eps |u| |v|`.
pub(crate) fn is_degenerate(positions: &[[f64; 3]], f: &[u32; 3]) -> bool {
    if f[0] == f[1] || f[1] == f[2] || f[0] == f[2] {
        return true;
    }
    let [a, b, c] = f.map(|i| positions[i as usize]);
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let n = cross(u, v);
    let nn = dot(n, n).sqrt();
    let uv = dot(u, u).sqrt() * dot(v, v).sqrt();
    // Not "greater": also catches overflow to infinity/NaN on huge coordinates.
    let big_enough = nn > 4.0 * f64::EPSILON * uv;
    !big_enough
}

pub(crate) fn cross(u: [f64; 3], v: [f64; 3]) -> [f64; 3] {
    [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
}

pub(crate) fn dot(u: [f64; 3], v: [f64; 3]) -> f64 {
    u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
}

/// Area of triangle `f` of `positions`.
pub(crate) fn triangle_area(positions: &[[f64; 3]], f: &[u32; 3]) -> f64 {
    let [a, b, c] = f.map(|i| positions[i as usize]);
    let u = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let v = [c[0] - a[0], c[1] - a[1], c[2] - a[2]];
    let n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
    0.5 * (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::MeshErrorKind;

    fn square() -> Vec<[f64; 3]> {
        vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]]
    }

    #[test]
    fn drops_degenerate_and_duplicate_faces_and_unused_vertices() {
        let mut p = square();
        p.insert(1, [5.0, 5.0, 5.0]); // unused, between used ones
        p.push([2.0, 0.0, 0.0]); // collinear with 0 and 2 (index 5)
                                 // Indices: 0 -> (0,0), 2 -> (1,0), 3 -> (1,1), 4 -> (0,1), 5 -> (2,0).
        let faces = vec![
            [0, 2, 3],
            [0, 3, 4],
            [3, 2, 0], // duplicate of the first, other orientation
            [0, 0, 3], // repeated index
            [0, 2, 5], // collinear
            [4, 3, 0], // duplicate of the second
        ];
        let (m, r) = TriMesh::new(p, faces).unwrap();
        assert_eq!(
            (r.degenerate_faces, r.duplicate_faces, r.unreferenced_vertices),
            (2, 2, 2),
            "{r:?}"
        );
        assert_eq!(m.positions(), &square()[..]);
        assert_eq!(m.faces(), &[[0, 1, 2], [0, 2, 3]]);
        assert!(!r.is_clean());
        assert!((m.surface_area() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn errors_name_the_vertex_or_face() {
        let e = TriMesh::new(square(), vec![[0, 1, 2], [0, 2, 9]]).unwrap_err();
        assert_eq!(e.kind(), MeshErrorKind::IndexOutOfRange);
        assert_eq!(e.to_string(), "face 1 references vertex 9 but the mesh has 4 vertices");
        let mut p = square();
        p[2][1] = f64::INFINITY;
        let e = TriMesh::new(p, vec![[0, 1, 2]]).unwrap_err();
        assert_eq!(e.kind(), MeshErrorKind::NonFinite);
        assert!(e.to_string().starts_with("vertex 2 "), "{e}");
        assert_eq!(TriMesh::new(square(), vec![]).unwrap_err().kind(), MeshErrorKind::Empty);
        let e = TriMesh::new(square(), vec![[0, 1, 1], [2, 2, 2]]).unwrap_err();
        assert_eq!(e.kind(), MeshErrorKind::Empty);
    }

    #[test]
    fn needle_but_not_degenerate_triangles_are_kept() {
        let p = vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, 1e-9, 0.0]];
        let (m, r) = TriMesh::new(p, vec![[0, 1, 2]]).unwrap();
        assert!(r.is_clean());
        assert_eq!(m.n_faces(), 1);
    }
}
