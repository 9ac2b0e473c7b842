//! From upload bytes to the canonical, hashed mesh that is stored.

use tdsearch_mesh::{Format, Limits, MeshError, TriMesh};
use tdsearch_store::ContentHash;

/// A parsed, cleaned upload ready to be stored.
#[derive(Debug, Clone)]
pub struct PreparedMesh {
    /// The cleaned mesh.
    pub mesh: TriMesh,
    /// The format it was read as.
    pub format: Format,
    /// The canonical bytes ([`tdsearch_mesh::write_canonical_off`]) that are stored and hashed.
    pub canonical: Vec<u8>,
    /// blake3 of `canonical`.
    pub hash: ContentHash,
}

/// Parses and cleans an upload (CPU work: call from a worker thread or `spawn_blocking`).
///
/// # Errors
/// The reader's [`MeshError`]: unknown format, malformed, or over `limits`.
pub fn prepare_mesh(
    bytes: &[u8],
    hint: Option<Format>,
    limits: &Limits,
) -> Result<PreparedMesh, MeshError> {
    let loaded = tdsearch_mesh::read_mesh(bytes, hint, limits)?;
    let canonical = tdsearch_mesh::write_canonical_off(&loaded.mesh);
    let hash = ContentHash::of(&canonical);
    Ok(PreparedMesh { mesh: loaded.mesh, format: loaded.format, canonical, hash })
}

/// Reads a stored canonical mesh. Stored files were checked against the byte limit on upload,
/// so only the vertex and face limits apply.
pub fn read_canonical(bytes: &[u8], limits: &Limits) -> Result<TriMesh, MeshError> {
    let limits = Limits { max_bytes: usize::MAX, ..*limits };
    tdsearch_mesh::read_mesh_as(bytes, Format::Off, &limits).map(|l| l.mesh)
}
