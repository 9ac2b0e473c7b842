//! The public record types: shapes, descriptors, jobs.

use crate::ids::{ContentHash, JobId, ShapeId};

/// Free-form JSON metadata of a shape (an object).
pub type Metadata = serde_json::Map<String, serde_json::Value>;

/// What search needs of a shape record, as [`Store::for_each_shape`](crate::Store::for_each_shape)
/// reads it: decoded without the other fields, borrowing the record's bytes where it can.
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeSummary<'a> {
    /// The shape's id.
    pub id: ShapeId,
    /// Its display name.
    pub name: Option<std::borrow::Cow<'a, str>>,
    /// Its class label.
    pub label: Option<std::borrow::Cow<'a, str>>,
    /// Its collection ([`DEFAULT_COLLECTION`] unless another).
    pub collection: std::borrow::Cow<'a, str>,
    /// Its metadata (empty when it has none).
    pub metadata: Metadata,
    /// The descriptor id it is (to be) described with ([`ShapeRecord::descriptor_id`]).
    pub descriptor_id: std::borrow::Cow<'a, str>,
}

/// A stored shape: what was uploaded, and where its descriptor computation stands.
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeRecord {
    /// The shape's id (random; see [`ShapeId::random`]).
    pub id: ShapeId,
    /// Optional display name.
    pub name: Option<String>,
    /// Optional class label (listing can filter on it).
    pub label: Option<String>,
    /// Free-form metadata (a JSON object).
    pub metadata: Metadata,
    /// The client's own id for the shape, unique in its collection (at most
    /// 256 bytes, no control characters); fixed at upload.
    pub external_id: Option<String>,
    /// The collection the shape lives in ([`DEFAULT_COLLECTION`] unless it was uploaded into
    /// another); fixed at upload. Geometry and external ids are unique within a collection.
    pub collection: String,
    /// Hash of the mesh file's bytes; names the mesh blob.
    pub mesh_hash: ContentHash,
    /// The mesh file's format ("ply", "off", "obj", "stl").
    pub format: String,
    /// Vertex count of the validated mesh.
    pub n_vertices: u64,
    /// Face count of the validated mesh.
    pub n_faces: u64,
    /// Upload time, milliseconds since the Unix epoch.
    pub created_at_ms: u64,
    /// Where the descriptor computation stands. Set by the store on submit (`Queued`).
    pub status: ShapeStatus,
    /// The shape's latest job. Set by the store on submit.
    pub job_id: Option<JobId>,
    /// The identifier of the descriptor parameters this shape is (to be) described with.
    pub descriptor_id: String,
}

/// The collection every store has, which needs no record: the shapes of the API's
/// `/v1/shapes` paths, described with the service's configured descriptor.
pub const DEFAULT_COLLECTION: &str = "default";

/// Longest collection name.
pub const MAX_COLLECTION_NAME_BYTES: usize = 64;

/// Why `name` cannot name a collection, if it cannot: it must be 1 to 64 of `a-z`, `0-9`,
/// `_` and `-`, starting with a letter or digit (so it is a path segment as it is, and a
/// key prefix that no other name extends ambiguously).
pub fn invalid_collection_name(name: &str) -> Option<String> {
    if name.is_empty() || name.len() > MAX_COLLECTION_NAME_BYTES {
        return Some(format!("a collection name has 1 to {MAX_COLLECTION_NAME_BYTES} characters"));
    }
    let ok = |c: char| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-';
    if !name.chars().all(ok) || !name.starts_with(|c: char| c.is_ascii_alphanumeric()) {
        return Some(
            "a collection name is made of a-z, 0-9, `_` and `-`, and starts with a letter or digit"
                .to_owned(),
        );
    }
    None
}

/// A collection other than [`DEFAULT_COLLECTION`]: a set of shapes described with one
/// descriptor, fixed when it was created. Similar-shape queries stay within a collection.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CollectionRecord {
    /// Its name ([`invalid_collection_name`] is `None` for it).
    pub name: String,
    /// The descriptor identifier every shape of it is described with.
    pub descriptor_id: String,
    /// Creation time, milliseconds since the Unix epoch.
    pub created_at_ms: u64,
}

/// Where a shape's descriptor computation stands. "Running" is never persisted: a claimed job's
/// shape stays `Queued` on disk, and the server reports "running" from its own memory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ShapeStatus {
    /// A job is pending or in flight.
    Queued,
    /// The descriptor under `descriptor_id` is stored.
    Ready,
    /// The computation failed.
    Failed {
        /// Why (the worker's message).
        reason: String,
    },
}

/// A descriptor as stored: the vector, optionally the per-vertex field it was computed from (for
/// colouring meshes in the web page), and how long it took.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredDescriptor {
    /// The descriptor vector (128 values for the TD family).
    pub values: Vec<f32>,
    /// The per-vertex scalar field (e.g. the average temperature), one value per vertex. Kept in
    /// its own tree, so listing and index loads never read it.
    pub field: Option<Vec<f32>>,
    /// Compute time in milliseconds.
    pub compute_ms: f64,
}

/// A job: compute the descriptor `descriptor_id` of shape `shape_id`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JobRecord {
    /// The job's id.
    pub id: JobId,
    /// The shape it describes.
    pub shape_id: ShapeId,
    /// The descriptor parameters identifier.
    pub descriptor_id: String,
    /// Pending, done or failed ("in flight" is not a persisted state).
    pub state: JobState,
    /// How many times a worker claimed it (a job that crashed the process counts).
    pub attempts: u32,
    /// Creation time, milliseconds since the Unix epoch.
    pub created_at_ms: u64,
    /// When it finished (done or failed).
    pub finished_at_ms: Option<u64>,
}

impl JobRecord {
    /// A new job, not yet claimed: `Pending`, no attempts, created at `created_at_ms`.
    pub fn pending(id: JobId, shape_id: ShapeId, descriptor_id: &str, created_at_ms: u64) -> Self {
        JobRecord {
            id,
            shape_id,
            descriptor_id: descriptor_id.to_owned(),
            state: JobState::Pending,
            attempts: 0,
            created_at_ms,
            finished_at_ms: None,
        }
    }
}

/// The persisted state of a job. In-flight jobs are `Pending` with an entry in the `inflight`
/// tree; [`Store::recover_jobs`](crate::Store::recover_jobs) moves them back at start-up.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum JobState {
    /// Waiting for (or held by) a worker.
    Pending,
    /// The descriptor was stored.
    Done,
    /// It failed, was superseded, or its shape was deleted.
    Failed {
        /// Why.
        reason: String,
    },
}

/// The answer of [`Store::submit`](crate::Store::submit).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Submitted {
    /// A new shape and job were stored (not yet flushed: flush before acknowledging).
    Enqueued {
        /// The new shape's id.
        shape_id: ShapeId,
        /// Its job.
        job_id: JobId,
    },
    /// A shape with the same mesh bytes already exists; nothing was written.
    Duplicate {
        /// The existing shape.
        shape_id: ShapeId,
    },
}

/// A job taken by a worker, with its shape.
#[derive(Debug, Clone, PartialEq)]
pub struct Claimed {
    /// The job (state `Pending`, attempts already counting this claim).
    pub job: JobRecord,
    /// The shape to describe.
    pub shape: ShapeRecord,
}

/// What [`Store::complete_job`](crate::Store::complete_job) / `fail_job` did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Finish {
    /// The result was recorded; the shape's status changed if this was its current job.
    Applied {
        /// Whether the shape's status (and descriptor id) changed: false when the shape has moved
        /// on to a newer job, so only the descriptor was kept.
        shape_updated: bool,
    },
    /// Nothing to do: the job had already finished (replay), was superseded, or its shape was deleted.
    Dropped,
}

/// What a [`Store::recover_jobs`](crate::Store::recover_jobs) pass did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Recovered {
    /// In-flight jobs moved back to pending.
    pub requeued: usize,
    /// Jobs that had been claimed `max_attempts` times without finishing (they crashed the
    /// process each time) and were failed instead.
    pub failed: usize,
}

/// An edit of a shape's descriptive fields ([`Store::edit_shape`](crate::Store::edit_shape)):
/// `None` leaves a field as it is; `Some(None)` clears a name or label. Nothing here changes the
/// geometry, so no descriptor is recomputed.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ShapeEdit {
    /// The new name, or `Some(None)` to remove it.
    pub name: Option<Option<String>>,
    /// The new label, or `Some(None)` to remove it.
    pub label: Option<Option<String>>,
    /// A JSON merge patch (RFC 7396) of the metadata: each key set to `null` is removed, an
    /// object merges into an object key by key, any other value replaces; `Some(None)` removes
    /// every key.
    pub metadata: Option<Option<Metadata>>,
}

/// What [`Store::cancel_job`](crate::Store::cancel_job) did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Cancelled {
    /// The job was pending: it is failed with the reason, and so is its shape (which can be
    /// retried).
    Cancelled,
    /// A worker holds the job: it cannot be taken back.
    Running,
    /// The job had already finished (done, failed or superseded): nothing changed.
    Finished(JobState),
}

/// What [`Store::retry_shape`](crate::Store::retry_shape) did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Retried {
    /// A new pending job was queued; the shape is `Queued` again.
    Queued(JobId),
    /// The shape has not failed (it is queued or ready): nothing changed.
    NotFailed(ShapeStatus),
}

/// Applies a JSON merge patch (RFC 7396) to a metadata object ([`ShapeEdit::metadata`]).
pub fn merge_metadata(target: &mut Metadata, patch: &Metadata) {
    for (k, v) in patch {
        match v {
            serde_json::Value::Null => {
                target.remove(k);
            }
            serde_json::Value::Object(p) => {
                if let Some(serde_json::Value::Object(t)) = target.get_mut(k) {
                    merge_metadata(t, p);
                } else {
                    let mut fresh = Metadata::new();
                    merge_metadata(&mut fresh, p);
                    target.insert(k.clone(), serde_json::Value::Object(fresh));
                }
            }
            other => {
                target.insert(k.clone(), other.clone());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merge_patch_follows_rfc_7396() {
        // The examples of RFC 7396, appendix A, that apply to objects.
        let obj = |v: serde_json::Value| v.as_object().cloned().unwrap();
        let cases = [
            (
                serde_json::json!({"a": "b"}),
                serde_json::json!({"a": "c"}),
                serde_json::json!({"a": "c"}),
            ),
            (
                serde_json::json!({"a": "b"}),
                serde_json::json!({"b": "c"}),
                serde_json::json!({"a": "b", "b": "c"}),
            ),
            (serde_json::json!({"a": "b"}), serde_json::json!({"a": null}), serde_json::json!({})),
            (
                serde_json::json!({"a": "b", "b": "c"}),
                serde_json::json!({"a": null}),
                serde_json::json!({"b": "c"}),
            ),
            (
                serde_json::json!({"a": ["b"]}),
                serde_json::json!({"a": "c"}),
                serde_json::json!({"a": "c"}),
            ),
            (
                serde_json::json!({"a": {"b": "c"}}),
                serde_json::json!({"a": {"b": "d", "c": null}}),
                serde_json::json!({"a": {"b": "d"}}),
            ),
            (
                serde_json::json!({"a": [{"b": "c"}]}),
                serde_json::json!({"a": [1]}),
                serde_json::json!({"a": [1]}),
            ),
            (
                serde_json::json!({"e": null}),
                serde_json::json!({"a": 1}),
                serde_json::json!({"e": null, "a": 1}),
            ),
            (
                serde_json::json!({}),
                serde_json::json!({"a": {"bb": {"ccc": null}}}),
                serde_json::json!({"a": {"bb": {}}}),
            ),
        ];
        for (target, patch, want) in cases {
            let mut t = obj(target);
            merge_metadata(&mut t, &obj(patch.clone()));
            assert_eq!(serde_json::Value::Object(t), want, "patch {patch}");
        }
    }
}
