//! Triangle meshes for tdsearch: a validated [`TriMesh`] and readers for PLY, OFF, OBJ and STL.
//!
//! The main entry point is [`read_mesh`], which detects the [`Format`] of a byte slice, checks
//! it against [`Limits`], parses it, and validates and cleans it into a [`TriMesh`] (via
//! [`TriMesh::new`]), returning a [`LoadedMesh`] with a [`CleanupReport`]. Every failure is a
//! [`MeshError`] whose [`MeshErrorKind`] says what class of problem it is and whose message
//! says where. [`write_off`], [`write_ply`], [`write_obj`] and [`write_stl`] write meshes
//! back. [`primitives`] builds the analytic reference meshes (geodesic sphere, grid,
//! cylinder, torus) exactly as `shared/reference/make_meshes.py` does.
//!
//! This crate does no I/O beyond parsing the bytes it is given, and knows nothing of HTTP,
//! JSON or storage.
//!
//! # Example
//! ```
//! use tdsearch_mesh::{read_mesh, Format, Limits};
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
//! ```

mod error;
mod format;
mod nprandom;
pub mod primitives;
mod read;
mod simplify;
mod topology;
mod trimesh;
mod write;

pub use crate::{
    error::{MeshError, MeshErrorKind},
    format::Format,
    read::{read_mesh, read_mesh_as, Limits, LoadedMesh},
    simplify::{
        simplify_to_budget, vertex_transfer, SimplifyMethod, SimplifyReport, MIN_VERTEX_BUDGET,
    },
    topology::Components,
    trimesh::{CleanupReport, TriMesh},
    write::{write_obj, write_off, write_ply, write_stl},
};
