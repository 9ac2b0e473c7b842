//! Triangle meshes and point clouds for tdsearch: a validated [`TriMesh`], a validated
//! [`PointCloud`], and readers for PLY, OFF, OBJ, STL and glTF 2.0 (`.gltf` with embedded
//! `data:` buffers, and `.glb`).
//!
//! The main entry points are [`read_mesh`] and [`read_geometry`]. Both detect the [`Format`]
//! of a byte slice (the hint is a fallback), check it against [`Limits`], parse it, weld
//! exactly equal positions, and validate and clean the result. [`read_mesh`] returns a
//! [`LoadedMesh`] (a [`TriMesh`] and its [`CleanupReport`]) and refuses a file whose vertices
//! have no faces; [`read_geometry`] returns a [`LoadedGeometry`] whose [`Geometry`] is a mesh,
//! or, for such a file (a PLY without faces, an OFF declaring 0 faces, an OBJ of `v` lines, a
//! glTF of `POINTS` primitives), a [`PointCloud`]. Every failure is a [`MeshError`] whose
//! [`MeshErrorKind`] says what class of problem it is and whose message says where.
//!
//! Writers: [`write_canonical_off`] and [`write_canonical_points_off`] produce the frozen
//! canonical bytes whose hash identifies a stored shape; [`write_off`], [`write_ply`],
//! [`write_obj`] and [`write_stl`] write meshes for people and tools. [`primitives`] builds
//! the analytic reference meshes (geodesic sphere, grid, cylinder, torus) exactly as
//! `shared/reference/make_meshes.py` does.
//!
//! This crate does no I/O beyond parsing the bytes it is given, and knows nothing of HTTP,
//! JSON or storage.
//!
//! # Example
//! ```
//! use tdsearch_mesh::{read_geometry, read_mesh, Format, Limits, PointCloud};
//!
//! let off = b"OFF\n4 1 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n4 0 1 2 3\n";
//! let loaded = read_mesh(off, None, &Limits::default()).unwrap();
//! assert_eq!(loaded.format, Format::Off);
//! assert_eq!(loaded.mesh.n_faces(), 2); // the quad was fan-triangulated
//! assert_eq!(loaded.report.triangulated_polygons, 1);
//!
//! let err = read_mesh(b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n", None, &Limits::default())
//!     .unwrap_err();
//! assert_eq!(err.to_string(), "line 6: face 0 references vertex 7 but the mesh has 3 vertices");
//!
//! // Vertices without faces: a point cloud for read_geometry, an error for read_mesh.
//! let mut points = String::from("OFF\n40 0 0\n");
//! for i in 0..40 {
//!     points.push_str(&format!("{i} {} 0\n", i * i));
//! }
//! let loaded = read_geometry(points.as_bytes(), None, &Limits::default()).unwrap();
//! assert_eq!(loaded.geometry.as_points().map(PointCloud::n_points), Some(40));
//! assert!(read_mesh(points.as_bytes(), None, &Limits::default()).is_err());
//! ```

mod error;
mod format;
mod nprandom;
mod points;
pub mod primitives;
mod read;
mod sample;
mod simplify;
mod topology;
mod trimesh;
mod write;

pub use crate::{
    error::{MeshError, MeshErrorKind},
    format::Format,
    points::{Geometry, PointCloud},
    read::{
        read_geometry, read_geometry_as, read_mesh, read_mesh_as, Limits, LoadedGeometry,
        LoadedMesh,
    },
    sample::{sample_surface, thin_points, AreaSampler},
    simplify::{
        simplify_to_budget, vertex_transfer, SimplifyMethod, SimplifyReport, MIN_VERTEX_BUDGET,
        PRECLUSTER_FACTOR,
    },
    topology::Components,
    trimesh::{CleanupReport, TriMesh},
    write::{
        write_canonical_off, write_canonical_points_off, write_obj, write_off, write_ply, write_stl,
    },
};
