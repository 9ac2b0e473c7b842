//! From upload bytes to the canonical, hashed geometry that is stored.

use tdsearch_mesh::{Format, Geometry, Limits};
use tdsearch_store::ContentHash;

use crate::EngineError;

/// A parsed, cleaned upload ready to be stored: a mesh or a point cloud.
#[derive(Debug, Clone)]
pub struct PreparedMesh {
    /// The cleaned mesh or point cloud.
    pub geometry: Geometry,
    /// The format it was read as.
    pub format: Format,
    /// The canonical bytes ([`tdsearch_mesh::write_canonical_off`], or
    /// [`tdsearch_mesh::write_canonical_points_off`] for a point cloud) that are stored and
    /// hashed.
    pub canonical: Vec<u8>,
    /// blake3 of `canonical`.
    pub hash: ContentHash,
}

impl PreparedMesh {
    /// Number of vertices (points of a point cloud).
    pub fn n_vertices(&self) -> usize {
        self.geometry.n_vertices()
    }

    /// Number of triangles (0 for a point cloud).
    pub fn n_faces(&self) -> usize {
        self.geometry.n_faces()
    }
}

/// Parses and cleans an upload (CPU work: call from a worker thread or `spawn_blocking`). A
/// file with vertices and no faces is a point cloud (`tdsearch_mesh::read_geometry`).
///
/// # Errors
/// [`EngineError::Mesh`] with the reader's error (unknown format, malformed, over `limits`);
/// [`EngineError::Undescribable`] for geometry that parses but has nothing a descriptor can be
/// computed on (a mesh whose triangles are all flat, a point cloud on one line), so the upload
/// is refused at once instead of failing later in a worker.
pub fn prepare_mesh(
    bytes: &[u8],
    hint: Option<Format>,
    limits: &Limits,
) -> Result<PreparedMesh, EngineError> {
    let loaded = tdsearch_mesh::read_geometry(bytes, hint, limits)?;
    check_describable(&loaded.geometry)?;
    let canonical = match &loaded.geometry {
        Geometry::Mesh(m) => tdsearch_mesh::write_canonical_off(m),
        Geometry::Points(p) => tdsearch_mesh::write_canonical_points_off(p),
    };
    let hash = ContentHash::of(&canonical);
    Ok(PreparedMesh { geometry: loaded.geometry, format: loaded.format, canonical, hash })
}

/// Refuses geometry without a surface: a mesh of zero (or non-finite) area, a point cloud
/// whose points all lie on one line.
fn check_describable(g: &Geometry) -> Result<(), EngineError> {
    match g {
        Geometry::Mesh(m) => {
            let area = m.surface_area();
            if !(area > 0.0 && area.is_finite()) {
                return Err(EngineError::Undescribable(format!(
                    "the mesh has no surface area ({} triangles, all flat): there is nothing to describe",
                    m.n_faces()
                )));
            }
        }
        Geometry::Points(p) => {
            if collinear(p.positions()) {
                return Err(EngineError::Undescribable(format!(
                    "the {} points lie on one line: a point cloud needs a surface to describe",
                    p.n_points()
                )));
            }
        }
    }
    Ok(())
}

/// True when every point lies within a relative 1e-9 of the bounding-box diagonal of the line
/// through the first point and the point farthest from it.
fn collinear(points: &[[f64; 3]]) -> bool {
    let Some(&a) = points.first() else { return true };
    let sub = |p: [f64; 3], q: [f64; 3]| [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
    let norm2 = |v: [f64; 3]| v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    let b = points.iter().copied().max_by(|p, q| norm2(sub(*p, a)).total_cmp(&norm2(sub(*q, a))));
    let Some(b) = b else { return true };
    let d = sub(b, a);
    let len2 = norm2(d);
    if len2.is_nan() || len2 <= 0.0 {
        return true;
    }
    points.iter().all(|&p| {
        let v = sub(p, a);
        let c = [v[1] * d[2] - v[2] * d[1], v[2] * d[0] - v[0] * d[2], v[0] * d[1] - v[1] * d[0]];
        // |v x d| / |d| is the distance to the line.
        norm2(c) / len2 <= 1e-18 * len2
    })
}

/// Reads stored canonical geometry. Stored files were checked against the byte limit on
/// upload, so only the vertex and face limits apply.
pub fn read_canonical(bytes: &[u8], limits: &Limits) -> Result<Geometry, tdsearch_mesh::MeshError> {
    let limits = Limits { max_bytes: usize::MAX, ..*limits };
    tdsearch_mesh::read_geometry_as(bytes, Format::Off, &limits).map(|l| l.geometry)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn collinear_points_are_detected() {
        let line: Vec<[f64; 3]> =
            (0..40).map(|i| [f64::from(i), 2.0 * f64::from(i), 0.5]).collect();
        assert!(collinear(&line));
        let mut bent = line.clone();
        bent[17][2] += 0.01;
        assert!(!collinear(&bent));
        assert!(collinear(&[[1.0, 1.0, 1.0]; 3]));
    }

    #[test]
    fn flat_meshes_and_line_clouds_are_undescribable() {
        let limits = Limits::default();
        let flat = b"OFF\n3 1 0\n0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n";
        match prepare_mesh(flat, None, &limits) {
            Err(EngineError::Undescribable(m)) => assert!(m.contains("no surface area"), "{m}"),
            Err(EngineError::Mesh(_)) => {} // the reader may already drop the flat face
            other => panic!("{other:?}"),
        }
        let mut off = String::from("OFF\n40 0 0\n");
        for i in 0..40 {
            off.push_str(&format!("{i} {} 0\n", 2 * i));
        }
        match prepare_mesh(off.as_bytes(), None, &limits) {
            Err(EngineError::Undescribable(m)) => assert!(m.contains("one line"), "{m}"),
            other => panic!("{other:?}"),
        }
        let mut cloud = String::from("OFF\n40 0 0\n");
        for i in 0..40 {
            cloud.push_str(&format!("{} {} {}\n", i % 7, i / 7, (i * i) % 5));
        }
        let p = prepare_mesh(cloud.as_bytes(), None, &limits).expect("a point cloud");
        assert_eq!((p.n_vertices(), p.n_faces()), (40, 0));
        assert!(matches!(read_canonical(&p.canonical, &limits), Ok(Geometry::Points(_))));
    }
}
