//! On-disk encodings of the records (schema v1) and the key layout.
//!
//! Every value starts with a one-byte record version ([`RECORD_V1`]). Shapes and jobs are JSON
//! after that byte; descriptors and fields are little-endian binary (exact f32 round trip,
//! 4 bytes a value).

use std::borrow::Cow;

use serde::{Deserialize, Serialize};

use crate::error::StoreError;
use crate::ids::{JobId, ShapeId};
use crate::records::{
    CollectionRecord, JobRecord, JobState, Metadata, ShapeRecord, ShapeStatus, ShapeSummary,
    DEFAULT_COLLECTION,
};

/// Version byte of every record written by schema v1.
pub(crate) const RECORD_V1: u8 = 1;

/// Tree names (the one place they are spelled).
pub(crate) mod tree {
    /// Schema version and other store-wide values.
    pub(crate) const META: &str = "meta";
    /// `shape id (16 B BE)` -> shape record.
    pub(crate) const SHAPES: &str = "shapes";
    /// `blake3 (32 B)` -> shape id (16 B).
    pub(crate) const BY_HASH: &str = "by_hash";
    /// `u16 BE label length ++ label ++ shape id` -> empty.
    pub(crate) const BY_LABEL: &str = "by_label";
    /// `shape id (16 B) ++ descriptor id (UTF-8)` -> descriptor (binary).
    pub(crate) const DESCRIPTORS: &str = "descriptors";
    /// Same key as `descriptors` -> per-vertex field (binary).
    pub(crate) const FIELDS: &str = "fields";
    /// `job id (16 B BE)` -> job record.
    pub(crate) const JOBS: &str = "jobs";
    /// `job id` -> shape id: jobs waiting for a worker, FIFO by key.
    pub(crate) const PENDING: &str = "pending";
    /// `job id` -> shape id: jobs claimed by a worker of the running process.
    pub(crate) const INFLIGHT: &str = "inflight";
    /// `external id (UTF-8)` -> shape id (16 B): the clients' own ids, unique in a collection
    /// (the key of a shape of another collection than the default is prefixed, see
    /// [`super::external_key`]).
    pub(crate) const BY_EXTERNAL: &str = "by_external";
    /// `collection name` -> collection record (every collection but the default).
    pub(crate) const COLLECTIONS: &str = "collections";
    /// `u8 name length ++ collection name ++ shape id` -> empty: the shapes of every
    /// collection but the default.
    pub(crate) const BY_COLLECTION: &str = "by_collection";
    /// The change log of a primary and a replica's feed position
    /// (`crate::replication`; not in snapshots).
    pub(crate) const REPLICATION: &str = "replication";
}

/// Key of the schema version in the `meta` tree (value: u32 BE).
pub(crate) const META_SCHEMA_VERSION: &[u8] = b"schema_version";

/// Limits on stored strings, so a record cannot grow without bound.
pub(crate) const MAX_NAME_BYTES: usize = 1024;
/// Largest metadata object, as compact JSON (the server's limit on what it accepts).
pub(crate) const MAX_METADATA_BYTES: usize = 64 * 1024;
/// Longest descriptor identifier.
pub(crate) const MAX_DESCRIPTOR_ID_BYTES: usize = 512;
/// Longest format string.
pub(crate) const MAX_FORMAT_BYTES: usize = 32;
/// Longest external id.
pub const MAX_EXTERNAL_ID_BYTES: usize = 256;

pub(crate) fn descriptor_key(shape: ShapeId, descriptor_id: &str) -> Vec<u8> {
    let mut k = Vec::with_capacity(16 + descriptor_id.len());
    k.extend_from_slice(&shape.to_key());
    k.extend_from_slice(descriptor_id.as_bytes());
    k
}

/// Key of a shape's mesh hash in `by_hash`: the bare hash (32 B) in the default collection (the
/// layout before collections existed), the hash ++ the collection name in any other.
pub(crate) fn hash_key(collection: &str, hash: &crate::ids::ContentHash) -> Vec<u8> {
    let mut k = hash.as_bytes().to_vec();
    if collection != crate::records::DEFAULT_COLLECTION {
        k.extend_from_slice(collection.as_bytes());
    }
    k
}

/// Key of an external id in `by_external`: the id itself in the default collection, the
/// collection name ++ `0x00` ++ the id in any other (an external id has no control
/// characters, so no default-collection key has that form).
pub(crate) fn external_key(collection: &str, external_id: &str) -> Vec<u8> {
    let mut k = Vec::with_capacity(collection.len() + 1 + external_id.len());
    if collection != crate::records::DEFAULT_COLLECTION {
        k.extend_from_slice(collection.as_bytes());
        k.push(0);
    }
    k.extend_from_slice(external_id.as_bytes());
    k
}

/// Prefix of a collection's entries in `by_collection`.
pub(crate) fn member_prefix(collection: &str) -> Vec<u8> {
    let mut k = Vec::with_capacity(1 + collection.len() + 16);
    // Names are at most MAX_COLLECTION_NAME_BYTES (64) before any key is built.
    k.push(collection.len() as u8);
    k.extend_from_slice(collection.as_bytes());
    k
}

pub(crate) fn member_key(collection: &str, shape: ShapeId) -> Vec<u8> {
    let mut k = member_prefix(collection);
    k.extend_from_slice(&shape.to_key());
    k
}

pub(crate) fn label_prefix(label: &str) -> Vec<u8> {
    let mut k = Vec::with_capacity(2 + label.len() + 16);
    // Labels are capped at MAX_NAME_BYTES (< u16::MAX) before any key is built.
    k.extend_from_slice(&(label.len() as u16).to_be_bytes());
    k.extend_from_slice(label.as_bytes());
    k
}

pub(crate) fn label_key(label: &str, shape: ShapeId) -> Vec<u8> {
    let mut k = label_prefix(label);
    k.extend_from_slice(&shape.to_key());
    k
}

#[derive(Serialize, Deserialize)]
struct ShapeV1 {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    name: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    label: Option<String>,
    #[serde(default)]
    metadata: Metadata,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    external_id: Option<String>,
    /// Absent in the default collection (and in every record written before collections).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    collection: Option<String>,
    mesh_hash: String,
    format: String,
    n_vertices: u64,
    n_faces: u64,
    created_at_ms: u64,
    status: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    reason: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    job_id: Option<String>,
    descriptor_id: String,
}

/// The fields of [`ShapeV1`] that [`decode_shape_summary`] reads (serde skips the others
/// without allocating).
#[derive(Deserialize)]
struct ShapeSummaryV1<'a> {
    #[serde(default, borrow)]
    name: Option<Text<'a>>,
    #[serde(default, borrow)]
    label: Option<Text<'a>>,
    #[serde(default)]
    metadata: Metadata,
    #[serde(default, borrow)]
    collection: Option<Text<'a>>,
    #[serde(borrow)]
    descriptor_id: Cow<'a, str>,
}

/// A string borrowed from the record when it has no escapes (serde borrows a `Cow` only as a
/// field of its own, not inside an `Option`).
#[derive(Deserialize)]
struct Text<'a>(#[serde(borrow)] Cow<'a, str>);

pub(crate) fn decode_shape_summary(
    id: ShapeId,
    bytes: &[u8],
) -> Result<ShapeSummary<'_>, StoreError> {
    const T: &str = tree::SHAPES;
    let v: ShapeSummaryV1<'_> = serde_json::from_slice(strip_version(T, bytes)?)
        .map_err(|e| StoreError::corrupt(T, format!("shape {id}: {e}")))?;
    Ok(ShapeSummary {
        id,
        name: v.name.map(|t| t.0),
        label: v.label.map(|t| t.0),
        collection: v.collection.map_or(Cow::Borrowed(DEFAULT_COLLECTION), |t| t.0),
        metadata: v.metadata,
        descriptor_id: v.descriptor_id,
    })
}

#[derive(Serialize, Deserialize)]
struct CollectionV1 {
    descriptor_id: String,
    created_at_ms: u64,
}

pub(crate) fn encode_collection(c: &CollectionRecord) -> Vec<u8> {
    versioned_json(&CollectionV1 {
        descriptor_id: c.descriptor_id.clone(),
        created_at_ms: c.created_at_ms,
    })
}

pub(crate) fn decode_collection(name: &[u8], bytes: &[u8]) -> Result<CollectionRecord, StoreError> {
    const T: &str = tree::COLLECTIONS;
    let name = std::str::from_utf8(name)
        .map_err(|_| StoreError::corrupt(T, "collection name not UTF-8"))?
        .to_owned();
    let v: CollectionV1 = serde_json::from_slice(strip_version(T, bytes)?)
        .map_err(|e| StoreError::corrupt(T, format!("collection {name}: {e}")))?;
    Ok(CollectionRecord { name, descriptor_id: v.descriptor_id, created_at_ms: v.created_at_ms })
}

#[derive(Serialize, Deserialize)]
struct JobV1 {
    shape_id: String,
    descriptor_id: String,
    state: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    reason: Option<String>,
    attempts: u32,
    created_at_ms: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    finished_at_ms: Option<u64>,
}

fn versioned_json<T: Serialize>(v: &T) -> Vec<u8> {
    let mut out = vec![RECORD_V1];
    // Serialising these plain structs (strings, numbers, a JSON map) cannot fail.
    serde_json::to_writer(&mut out, v).expect("record serialisation is infallible");
    out
}

fn strip_version<'a>(tree: &'static str, bytes: &'a [u8]) -> Result<&'a [u8], StoreError> {
    match bytes.split_first() {
        Some((&RECORD_V1, rest)) => Ok(rest),
        Some((v, _)) => Err(StoreError::corrupt(tree, format!("unknown record version {v}"))),
        None => Err(StoreError::corrupt(tree, "empty record")),
    }
}

pub(crate) fn encode_shape(s: &ShapeRecord) -> Vec<u8> {
    let (status, reason) = match &s.status {
        ShapeStatus::Queued => ("queued", None),
        ShapeStatus::Ready => ("ready", None),
        ShapeStatus::Failed { reason } => ("failed", Some(reason.clone())),
    };
    versioned_json(&ShapeV1 {
        name: s.name.clone(),
        label: s.label.clone(),
        metadata: s.metadata.clone(),
        external_id: s.external_id.clone(),
        collection: (s.collection != DEFAULT_COLLECTION).then(|| s.collection.clone()),
        mesh_hash: s.mesh_hash.to_string(),
        format: s.format.clone(),
        n_vertices: s.n_vertices,
        n_faces: s.n_faces,
        created_at_ms: s.created_at_ms,
        status: status.to_owned(),
        reason,
        job_id: s.job_id.map(|j| j.to_string()),
        descriptor_id: s.descriptor_id.clone(),
    })
}

pub(crate) fn decode_shape(id: ShapeId, bytes: &[u8]) -> Result<ShapeRecord, StoreError> {
    const T: &str = tree::SHAPES;
    let v: ShapeV1 = serde_json::from_slice(strip_version(T, bytes)?)
        .map_err(|e| StoreError::corrupt(T, format!("shape {id}: {e}")))?;
    let status = match (v.status.as_str(), v.reason) {
        ("queued", _) => ShapeStatus::Queued,
        ("ready", _) => ShapeStatus::Ready,
        ("failed", r) => ShapeStatus::Failed { reason: r.unwrap_or_default() },
        (other, _) => return Err(StoreError::corrupt(T, format!("shape {id}: status {other:?}"))),
    };
    Ok(ShapeRecord {
        id,
        name: v.name,
        label: v.label,
        metadata: v.metadata,
        external_id: v.external_id,
        collection: v.collection.unwrap_or_else(|| DEFAULT_COLLECTION.to_owned()),
        mesh_hash: v
            .mesh_hash
            .parse()
            .map_err(|e| StoreError::corrupt(T, format!("shape {id}: mesh_hash: {e}")))?,
        format: v.format,
        n_vertices: v.n_vertices,
        n_faces: v.n_faces,
        created_at_ms: v.created_at_ms,
        status,
        job_id: v
            .job_id
            .map(|j| j.parse::<JobId>())
            .transpose()
            .map_err(|e| StoreError::corrupt(T, format!("shape {id}: job_id: {e}")))?,
        descriptor_id: v.descriptor_id,
    })
}

pub(crate) fn encode_job(j: &JobRecord) -> Vec<u8> {
    let (state, reason) = match &j.state {
        JobState::Pending => ("pending", None),
        JobState::Done => ("done", None),
        JobState::Failed { reason } => ("failed", Some(reason.clone())),
    };
    versioned_json(&JobV1 {
        shape_id: j.shape_id.to_string(),
        descriptor_id: j.descriptor_id.clone(),
        state: state.to_owned(),
        reason,
        attempts: j.attempts,
        created_at_ms: j.created_at_ms,
        finished_at_ms: j.finished_at_ms,
    })
}

pub(crate) fn decode_job(id: JobId, bytes: &[u8]) -> Result<JobRecord, StoreError> {
    const T: &str = tree::JOBS;
    let v: JobV1 = serde_json::from_slice(strip_version(T, bytes)?)
        .map_err(|e| StoreError::corrupt(T, format!("job {id}: {e}")))?;
    let state = match (v.state.as_str(), v.reason) {
        ("pending", _) => JobState::Pending,
        ("done", _) => JobState::Done,
        ("failed", r) => JobState::Failed { reason: r.unwrap_or_default() },
        (other, _) => return Err(StoreError::corrupt(T, format!("job {id}: state {other:?}"))),
    };
    Ok(JobRecord {
        id,
        shape_id: v
            .shape_id
            .parse()
            .map_err(|e| StoreError::corrupt(T, format!("job {id}: shape_id: {e}")))?,
        descriptor_id: v.descriptor_id,
        state,
        attempts: v.attempts,
        created_at_ms: v.created_at_ms,
        finished_at_ms: v.finished_at_ms,
    })
}

fn push_f32s(out: &mut Vec<u8>, v: &[f32]) {
    out.extend_from_slice(&(v.len() as u32).to_le_bytes());
    for x in v {
        out.extend_from_slice(&x.to_le_bytes());
    }
}

fn read_f32s(tree: &'static str, b: &[u8]) -> Result<Vec<f32>, StoreError> {
    let values = f32_bytes(tree, b)?;
    Ok(values.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect())
}

/// The value bytes of `[n u32 LE][n x f32 LE]`, checked against `n`.
fn f32_bytes<'a>(tree: &'static str, b: &'a [u8]) -> Result<&'a [u8], StoreError> {
    let (n, rest) = b.split_at_checked(4).ok_or_else(|| StoreError::corrupt(tree, "truncated"))?;
    let n = u32::from_le_bytes(n.try_into().expect("4 bytes")) as usize;
    // The count is checked against the bytes actually present before anything is allocated.
    if rest.len() != n.checked_mul(4).ok_or_else(|| StoreError::corrupt(tree, "bad length"))? {
        return Err(StoreError::corrupt(tree, format!("{n} values but {} bytes", rest.len())));
    }
    Ok(rest)
}

/// `[1][compute_ms f64 LE][n u32 LE][n x f32 LE]`
pub(crate) fn encode_descriptor(values: &[f32], compute_ms: f64) -> Vec<u8> {
    let mut out = Vec::with_capacity(1 + 8 + 4 + 4 * values.len());
    out.push(RECORD_V1);
    out.extend_from_slice(&compute_ms.to_le_bytes());
    push_f32s(&mut out, values);
    out
}

/// Returns `(values, compute_ms)`.
pub(crate) fn decode_descriptor(b: &[u8]) -> Result<(Vec<f32>, f64), StoreError> {
    const T: &str = tree::DESCRIPTORS;
    let rest = strip_version(T, b)?;
    let (ms, rest) = rest.split_at_checked(8).ok_or_else(|| StoreError::corrupt(T, "truncated"))?;
    let ms = f64::from_le_bytes(ms.try_into().expect("8 bytes"));
    Ok((read_f32s(T, rest)?, ms))
}

/// [`decode_descriptor`]'s values into `out` (cleared first; its allocation is reused).
pub(crate) fn decode_descriptor_into(b: &[u8], out: &mut Vec<f32>) -> Result<(), StoreError> {
    const T: &str = tree::DESCRIPTORS;
    let rest = strip_version(T, b)?;
    let rest = rest.get(8..).ok_or_else(|| StoreError::corrupt(T, "truncated"))?;
    let values = f32_bytes(T, rest)?;
    out.clear();
    out.extend(values.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))));
    Ok(())
}

/// `[1][n u32 LE][n x f32 LE]`
pub(crate) fn encode_field(values: &[f32]) -> Vec<u8> {
    let mut out = Vec::with_capacity(1 + 4 + 4 * values.len());
    out.push(RECORD_V1);
    push_f32s(&mut out, values);
    out
}

pub(crate) fn decode_field(b: &[u8]) -> Result<Vec<f32>, StoreError> {
    read_f32s(tree::FIELDS, strip_version(tree::FIELDS, b)?)
}

pub(crate) fn decode_shape_id(tree: &'static str, b: &[u8]) -> Result<ShapeId, StoreError> {
    if b.len() != 16 {
        return Err(StoreError::corrupt(tree, format!("shape id of {} bytes", b.len())));
    }
    ShapeId::from_key(b).ok_or_else(|| StoreError::corrupt(tree, "bad shape id"))
}

pub(crate) fn decode_job_id(tree: &'static str, b: &[u8]) -> Result<JobId, StoreError> {
    if b.len() != 16 {
        return Err(StoreError::corrupt(tree, format!("job id of {} bytes", b.len())));
    }
    JobId::from_key(b).ok_or_else(|| StoreError::corrupt(tree, "bad job id"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn descriptor_encoding_is_exact_and_rejects_truncation() {
        let v = vec![0.1f32, -3.5e-12, f32::MAX, 1.0 / 3.0];
        let b = encode_descriptor(&v, 12.5);
        assert_eq!(decode_descriptor(&b).unwrap(), (v.clone(), 12.5));
        assert!(decode_descriptor(&b[..b.len() - 1]).is_err());
        assert!(decode_descriptor(&[]).is_err());
        assert!(decode_descriptor(&[2, 0, 0]).is_err());
        // A huge declared count with few bytes is rejected without allocating.
        let mut bad = vec![RECORD_V1];
        bad.extend_from_slice(&0f64.to_le_bytes());
        bad.extend_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode_descriptor(&bad).is_err());
        assert_eq!(decode_field(&encode_field(&v)).unwrap(), v);
    }
}
