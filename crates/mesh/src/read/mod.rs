//! Reading mesh files: [`read_mesh`], [`read_geometry`], [`Limits`], [`LoadedMesh`],
//! [`LoadedGeometry`].

mod gltf;
mod obj;
mod off;
mod ply;
mod stl;
mod text;

use crate::error::{err, MeshError};
use crate::format::Format;
use crate::points::{Geometry, PointCloud};
use crate::trimesh::{CleanupReport, TriMesh};

/// Upper bounds on what [`read_mesh`] and [`read_geometry`] accept. Counts declared in headers
/// (PLY elements, OFF counts, the binary STL triangle count, glTF accessor counts) are checked
/// against them before anything is allocated; formats without declared counts (OBJ, ASCII
/// STL) are checked as they are read. `max_vertices` bounds a point cloud's points too.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Largest input accepted, in bytes. Default 256 MiB.
    pub max_bytes: usize,
    /// Most vertices (or points of a point cloud) accepted, as declared or read, before
    /// clean-up; for glTF, summed over every primitive of every node that draws it. Default
    /// 5,000,000; values above `u32::MAX` act as `u32::MAX`.
    pub max_vertices: usize,
    /// Most triangles accepted (after fan-triangulation of polygons, or of glTF strips and
    /// fans, before clean-up). Default 10,000,000.
    pub max_faces: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Limits { max_bytes: 256 << 20, max_vertices: 5_000_000, max_faces: 10_000_000 }
    }
}

impl Limits {
    /// No limits beyond what a `u32` index can address (for trusted files).
    pub fn unlimited() -> Self {
        Limits { max_bytes: usize::MAX, max_vertices: u32::MAX as usize, max_faces: usize::MAX }
    }

    pub(crate) fn vertex_cap(&self) -> usize {
        self.max_vertices.min(u32::MAX as usize)
    }

    pub(crate) fn check_vertices(&self, declared: u64) -> Result<(), MeshError> {
        if declared > self.vertex_cap() as u64 {
            return Err(err!(
                LimitExceeded,
                "the file declares {declared} vertices; the limit is {}",
                self.vertex_cap()
            ));
        }
        Ok(())
    }

    pub(crate) fn check_faces(&self, declared: u64) -> Result<(), MeshError> {
        if declared > self.max_faces as u64 {
            return Err(err!(
                LimitExceeded,
                "the file declares {declared} faces; the limit is {}",
                self.max_faces
            ));
        }
        Ok(())
    }
}

/// A mesh read from a file: the validated mesh, the format it was read as, and what clean-up
/// changed.
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedMesh {
    /// The validated, cleaned mesh.
    pub mesh: TriMesh,
    /// The format the bytes were parsed as.
    pub format: Format,
    /// What was dropped, merged or triangulated on the way.
    pub report: CleanupReport,
}

/// A mesh or a point cloud read from a file, the format it was read as, and what clean-up
/// changed (for a point cloud only `input_vertices` and `welded_vertices` are non-zero).
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedGeometry {
    /// The validated mesh or point cloud.
    pub geometry: Geometry,
    /// The format the bytes were parsed as.
    pub format: Format,
    /// What was dropped, merged or triangulated on the way.
    pub report: CleanupReport,
}

impl LoadedGeometry {
    /// The mesh, or for a point cloud the [`Empty`](crate::MeshErrorKind::Empty) error
    /// [`read_mesh`] gives for it.
    pub fn into_mesh(self) -> Result<LoadedMesh, MeshError> {
        match self.geometry {
            Geometry::Mesh(mesh) => {
                Ok(LoadedMesh { mesh, format: self.format, report: self.report })
            }
            Geometry::Points(p) => Err(point_cloud_is_not_a_mesh(p.n_points())),
        }
    }
}

fn point_cloud_is_not_a_mesh(n: usize) -> MeshError {
    err!(
        Empty,
        "the file has {n} vertices and no faces: a point cloud, not a mesh (read_geometry reads point clouds)"
    )
}

/// Parses `bytes` as a mesh file and validates it into a [`TriMesh`].
///
/// The format is detected from the content ([`Format::detect`]); `hint` (for example from a
/// file extension or a Content-Type) is used only when the content is not recognised. Polygons
/// are fan-triangulated (corner 0 with each following pair of corners). Vertices with
/// exactly equal coordinates are welded (every format: triangle soups and seam-split meshes
/// are common). Then [`TriMesh::new`] validates and cleans the result. A file with vertices
/// and no faces (a point cloud) is an [`Empty`](crate::MeshErrorKind::Empty) error here:
/// [`read_geometry`] reads those.
///
/// Never panics, and allocates no more than a small multiple of `bytes.len()` whatever the
/// header declares (glTF: a mesh drawn by many nodes is copied once per node, so there the
/// bound is `limits`, which count every copy).
pub fn read_mesh(
    bytes: &[u8],
    hint: Option<Format>,
    limits: &Limits,
) -> Result<LoadedMesh, MeshError> {
    let format = detect(bytes, hint, limits)?;
    read_as(bytes, format, limits)
}

/// Parses `bytes` as a mesh or a point cloud: like [`read_mesh`], except that a file whose
/// vertices have no faces (a PLY without a `face` element, an OFF declaring 0 faces, an OBJ of
/// `v` lines only, a glTF whose primitives are all in `POINTS` mode) is validated into a
/// [`PointCloud`] ([`PointCloud::new`]: finite, exact duplicates merged, at least
/// [`PointCloud::MIN_POINTS`] points) instead of being an error. A file with faces is a mesh
/// (a glTF's `POINTS` primitives are then ignored).
pub fn read_geometry(
    bytes: &[u8],
    hint: Option<Format>,
    limits: &Limits,
) -> Result<LoadedGeometry, MeshError> {
    let format = detect(bytes, hint, limits)?;
    read_geometry_of(bytes, format, limits)
}

/// [`read_geometry`] without detection: parses `bytes` as `format`. Checks
/// `limits.max_bytes` too.
pub fn read_geometry_as(
    bytes: &[u8],
    format: Format,
    limits: &Limits,
) -> Result<LoadedGeometry, MeshError> {
    check_size(bytes, limits)?;
    read_geometry_of(bytes, format, limits)
}

/// The byte limit, emptiness, then the format: detected, else the hint.
fn detect(bytes: &[u8], hint: Option<Format>, limits: &Limits) -> Result<Format, MeshError> {
    check_size(bytes, limits)?;
    if bytes.is_empty() {
        return Err(err!(Empty, "the file is empty"));
    }
    Format::detect(bytes).or(hint).ok_or_else(|| {
        err!(
            UnknownFormat,
            "unrecognised mesh format: expected PLY, OFF, OBJ, STL, glTF or GLB (give the format or a file extension)"
        )
    })
}

/// The byte limit, checked before anything is parsed.
fn check_size(bytes: &[u8], limits: &Limits) -> Result<(), MeshError> {
    if bytes.len() > limits.max_bytes {
        return Err(err!(
            LimitExceeded,
            "the file is {} bytes; the limit is {} bytes",
            bytes.len(),
            limits.max_bytes
        ));
    }
    Ok(())
}

/// Parses `bytes` as `format`, without detection (the fuzz targets and tests use this to
/// reach one reader). Checks `limits.max_bytes` too.
pub fn read_mesh_as(
    bytes: &[u8],
    format: Format,
    limits: &Limits,
) -> Result<LoadedMesh, MeshError> {
    check_size(bytes, limits)?;
    read_as(bytes, format, limits)
}

fn read_raw(bytes: &[u8], format: Format, limits: &Limits) -> Result<RawMesh, MeshError> {
    match format {
        Format::Ply => ply::read(bytes, limits),
        Format::Off => off::read(bytes, limits),
        Format::Obj => obj::read(bytes, limits),
        Format::Stl => stl::read(bytes, limits),
        Format::Gltf | Format::Glb => gltf::read(bytes, limits),
    }
}

fn read_as(bytes: &[u8], format: Format, limits: &Limits) -> Result<LoadedMesh, MeshError> {
    let raw = read_raw(bytes, format, limits)?;
    if raw.faces.is_empty() && !raw.positions.is_empty() {
        return Err(point_cloud_is_not_a_mesh(raw.positions.len()));
    }
    mesh_from_raw(raw, format)
}

fn read_geometry_of(
    bytes: &[u8],
    format: Format,
    limits: &Limits,
) -> Result<LoadedGeometry, MeshError> {
    let raw = read_raw(bytes, format, limits)?;
    if raw.faces.is_empty() && !raw.positions.is_empty() {
        let (points, report) = PointCloud::new(raw.positions)?;
        return Ok(LoadedGeometry { geometry: Geometry::Points(points), format, report });
    }
    let LoadedMesh { mesh, format, report } = mesh_from_raw(raw, format)?;
    Ok(LoadedGeometry { geometry: Geometry::Mesh(mesh), format, report })
}

/// Welds (every format but STL, whose reader welds as it goes) and validates.
fn mesh_from_raw(mut raw: RawMesh, format: Format) -> Result<LoadedMesh, MeshError> {
    if format != Format::Stl {
        weld_exact(&mut raw);
    }
    let (mesh, mut report) = TriMesh::new(raw.positions, raw.faces)?;
    report.triangulated_polygons = raw.triangulated_polygons;
    report.welded_vertices = raw.welded_vertices;
    Ok(LoadedMesh { mesh, format, report })
}

/// Merges vertices with exactly equal coordinates (`-0.0 == 0.0`), keeping the first of each
/// and renumbering the faces. Triangle soups (every face with its own three corners, as some
/// exporters write PLY and OBJ) and meshes split along texture seams are otherwise one
/// connected component per face or per chart: their Laplacian has one zero eigenvalue per
/// piece and the descriptor describes nothing. Distinct vertices at one position have no
/// meaning for the intrinsic geometry this crate serves.
fn weld_exact(raw: &mut RawMesh) {
    use std::collections::HashMap;
    let n = raw.positions.len();
    // A non-finite coordinate is an error TriMesh::new reports by the file's vertex number.
    if raw.positions.iter().flatten().any(|c| !c.is_finite()) {
        return;
    }
    let mut index: HashMap<[u64; 3], u32> = HashMap::with_capacity(n);
    let mut remap = Vec::with_capacity(n);
    let mut kept = Vec::with_capacity(n);
    for p in &raw.positions {
        let key = weld_key(*p);
        let next = kept.len() as u32;
        let id = *index.entry(key).or_insert(next);
        if id == next {
            kept.push(*p);
        }
        remap.push(id);
    }
    if kept.len() == n {
        return;
    }
    raw.welded_vertices += n - kept.len();
    raw.positions = kept;
    for f in &mut raw.faces {
        *f = f.map(|v| remap[v as usize]);
    }
}

/// The key under which positions weld: their exact bits, with `-0.0` normalised to `+0.0`.
pub(crate) fn weld_key(p: [f64; 3]) -> [u64; 3] {
    p.map(|c| (c + 0.0).to_bits())
}

/// What a reader produces: triangles with indices already checked against `positions`.
#[derive(Debug, Default)]
pub(crate) struct RawMesh {
    pub(crate) positions: Vec<[f64; 3]>,
    pub(crate) faces: Vec<[u32; 3]>,
    pub(crate) triangulated_polygons: usize,
    pub(crate) welded_vertices: usize,
}

impl RawMesh {
    /// Appends polygon `corners` (already in range), fan-triangulated, checking the face limit.
    pub(crate) fn push_polygon(
        &mut self,
        corners: &[u32],
        limits: &Limits,
    ) -> Result<(), MeshError> {
        debug_assert!(corners.len() >= 3);
        let added = corners.len() - 2;
        if self.faces.len() + added > limits.max_faces {
            return Err(err!(
                LimitExceeded,
                "the mesh has more than {} triangles (after triangulating polygons); the limit is {}",
                limits.max_faces,
                limits.max_faces
            ));
        }
        if added > 1 {
            self.triangulated_polygons += 1;
        }
        for k in 1..corners.len() - 1 {
            self.faces.push([corners[0], corners[k], corners[k + 1]]);
        }
        Ok(())
    }
}

/// A capacity for `declared` items that each take at least `min_bytes` of an input of `len`
/// bytes: never more than the input could hold.
pub(crate) fn capped_capacity(declared: u64, len: usize, min_bytes: usize) -> usize {
    declared.min((len / min_bytes.max(1)) as u64) as usize
}
