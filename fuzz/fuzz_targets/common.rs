//! Shared checks for the mesh fuzz targets: reading must never panic, and whatever is accepted
//! must be a valid mesh (or point cloud) that survives an exact OFF round trip.

use tdsearch_mesh::{
    read_geometry, read_mesh, read_mesh_as, write_canonical_off, write_canonical_points_off,
    write_off, Format, Geometry, LoadedGeometry, LoadedMesh, Limits, MeshError, PointCloud,
};

/// The limits the service uses by default.
pub fn limits() -> Limits {
    Limits::default()
}

/// Asserts the invariants of an accepted mesh.
pub fn check(result: Result<LoadedMesh, MeshError>) {
    let Ok(loaded) = result else { return };
    let m = &loaded.mesh;
    assert!(m.n_faces() > 0 && m.n_vertices() > 0);
    assert!(m.positions().iter().flatten().all(|c| c.is_finite()));
    let mut used = vec![false; m.n_vertices()];
    for f in m.faces() {
        assert!(f[0] != f[1] && f[1] != f[2] && f[0] != f[2]);
        for &i in f {
            used[i as usize] = true;
        }
    }
    assert!(used.iter().all(|u| *u), "an unreferenced vertex survived clean-up");
    let again = read_mesh(&write_off(m), None, &Limits::unlimited()).expect("OFF re-read");
    assert!(again.report.is_clean());
    assert_eq!(&again.mesh, m, "OFF round trip changed the mesh");
}

/// Reads `data` as `format` and checks the result.
#[allow(dead_code)] // not used by read_any
pub fn run_as(data: &[u8], format: Format) {
    check(read_mesh_as(data, format, &limits()));
}

/// Asserts the invariants of accepted geometry: a mesh as [`check`] does (plus the canonical
/// OFF round trip), a point cloud finite, without duplicates, large enough, and read back
/// exactly from its canonical OFF.
#[allow(dead_code)] // used by the geometry targets only
pub fn check_geometry(result: Result<LoadedGeometry, MeshError>) {
    let Ok(loaded) = result else { return };
    match &loaded.geometry {
        Geometry::Mesh(m) => {
            let again = read_mesh(&write_canonical_off(m), None, &Limits::unlimited())
                .expect("canonical OFF re-read");
            assert_eq!(&again.mesh, m, "canonical OFF round trip changed the mesh");
            check(loaded.into_mesh());
        }
        Geometry::Points(c) => {
            assert!(c.n_points() >= PointCloud::MIN_POINTS);
            assert!(c.positions().iter().flatten().all(|x| x.is_finite()));
            let mut seen = std::collections::HashSet::new();
            for p in c.positions() {
                assert!(seen.insert(p.map(|x| (x + 0.0).to_bits())), "a duplicate point survived");
            }
            let again = read_geometry(&write_canonical_points_off(c), None, &Limits::unlimited())
                .expect("canonical point OFF re-read");
            assert_eq!(again.geometry.as_points(), Some(c), "point OFF round trip changed the cloud");
            assert!(again.report.is_clean());
        }
    }
}
