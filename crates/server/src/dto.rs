//! The JSON wire types of the API (the only serialisable views of shapes, jobs and hits).

use serde::{Deserialize, Serialize};
use tdsearch_engine::Engine;
use tdsearch_queue::JobState;
use tdsearch_store::{ShapeRecord, ShapeStatus};
use utoipa::{IntoParams, ToSchema};

use crate::error::ApiError;

/// Where a shape is in its life: the one spelling of these words on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum ShapeState {
    /// Its descriptor job is waiting for a worker.
    Queued,
    /// A worker is computing its descriptor now.
    Running,
    /// Its descriptor is stored and searchable.
    Ready,
    /// Its job failed (`reason` says why).
    Failed,
}

impl ShapeState {
    /// The wire word (`queued`, `running`, `ready`, `failed`).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Queued => "queued",
            Self::Running => "running",
            Self::Ready => "ready",
            Self::Failed => "failed",
        }
    }
}

/// Where a descriptor job is in its life.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobStatus {
    /// Waiting for a worker.
    Pending,
    /// A worker is computing it now.
    Running,
    /// Its descriptor was stored.
    Done,
    /// It failed, was superseded, or its shape was deleted (`reason` says which).
    Failed,
}

/// The wire state of a job (`running` comes from the workers' in-memory set).
pub(crate) fn job_status_of(
    engine: &Engine,
    shape: tdsearch_store::ShapeId,
    state: &JobState,
) -> (JobStatus, Option<String>) {
    match state {
        JobState::Pending if engine.is_running(shape) => (JobStatus::Running, None),
        JobState::Pending => (JobStatus::Pending, None),
        JobState::Done => (JobStatus::Done, None),
        JobState::Failed { reason } => (JobStatus::Failed, Some(reason.clone())),
    }
}

/// A stored shape.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ShapeView {
    /// Shape id (32 lowercase hex digits).
    pub id: String,
    /// `queued`, `running`, `ready` or `failed`.
    pub status: ShapeState,
    /// Why the job failed, when `status` is `failed`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Optional display name.
    pub name: Option<String>,
    /// Optional class label (used by `?label=` and by evaluations).
    pub label: Option<String>,
    /// Free-form metadata given at upload.
    #[schema(value_type = Object)]
    pub metadata: serde_json::Map<String, serde_json::Value>,
    /// The client's own id given at upload (`?external_id=`), unique in its collection.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub external_id: Option<String>,
    /// The collection it lives in (`default` for the shapes of `/v1/shapes`).
    pub collection: String,
    /// Format of the uploaded file (`ply`, `off`, `obj`, `stl`).
    pub format: String,
    /// Vertices after clean-up.
    pub n_vertices: u64,
    /// Faces after clean-up.
    pub n_faces: u64,
    /// Upload time, milliseconds since the Unix epoch.
    pub created_at_ms: u64,
    /// The job computing its descriptor.
    pub job_id: Option<String>,
    /// Content hash (blake3, hex) of the cleaned mesh: equal geometry, equal hash.
    pub mesh_hash: String,
    /// Parameter identifier of the descriptor (computed or to be computed).
    pub descriptor_id: String,
    /// The descriptor, when `status` is `ready`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub descriptor: Option<DescriptorView>,
}

/// `POST /v1/collections`: a new collection.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewCollection {
    /// 1 to 64 of `a-z`, `0-9`, `_`, `-`, starting with a letter or digit.
    pub name: String,
    /// The descriptor its shapes are described with, fixed for the collection: a name
    /// (`hybrid`, `td-ms`, `td`, `td-paper`, `shapedna`, `d2`, `evd`) or a full descriptor
    /// id. Default: the service's configured descriptor.
    #[serde(default)]
    pub descriptor: Option<String>,
}

/// A collection.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct CollectionView {
    /// Its name.
    pub name: String,
    /// The descriptor id of its shapes.
    pub descriptor_id: String,
    /// How many shapes it has.
    pub shapes: usize,
    /// Creation time, milliseconds since the Unix epoch (absent for `default`, which always
    /// exists).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub created_at_ms: Option<u64>,
}

impl From<tdsearch_engine::CollectionInfo> for CollectionView {
    fn from(c: tdsearch_engine::CollectionInfo) -> Self {
        CollectionView {
            name: c.name,
            descriptor_id: c.descriptor_id,
            shapes: c.shapes,
            created_at_ms: c.created_at_ms,
        }
    }
}

/// `GET /v1/collections`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct CollectionList {
    /// `default` first, then by name.
    pub items: Vec<CollectionView>,
}

/// A descriptor with its parameter identifier.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct DescriptorView {
    /// Parameter identifier: only descriptors with equal ids are compared.
    pub id: String,
    /// The 128 values.
    pub values: Vec<f32>,
    /// Time spent computing it, milliseconds.
    pub compute_ms: f64,
}

/// The answer to an upload.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct UploadResponse {
    /// The shape id.
    pub shape_id: String,
    /// The job computing the descriptor (absent for a duplicate whose job is gone).
    pub job_id: Option<String>,
    /// The shape's status now.
    pub status: ShapeState,
    /// True when the same geometry was already stored: nothing new was stored or queued.
    pub duplicate: bool,
    /// The full shape, for `200` (duplicate) and `201` (ready within `?wait=`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shape: Option<ShapeView>,
    /// For a duplicate: the fields this upload gave (`name`, `label`, `metadata`) that differ
    /// from the stored shape's and were not applied: an upload never changes a stored shape
    /// (`PATCH /v1/shapes/{id}` does). Absent when empty.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ignored: Vec<String>,
}

/// One file of a batch upload (several `file` parts in one `POST /v1/shapes`).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct BatchItem {
    /// The part's file name.
    pub file: Option<String>,
    /// The status an upload of this file alone would have answered: `202` stored and
    /// queued, `200` a duplicate, or an error status with `error`.
    pub status: u16,
    /// The shape id (stored or duplicate).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub shape_id: Option<String>,
    /// The job computing its descriptor.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub job_id: Option<String>,
    /// True when the same geometry was already stored.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub duplicate: Option<bool>,
    /// For a duplicate: the fields given that were not applied (as in [`UploadResponse`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ignored: Vec<String>,
    /// Why this file was refused.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<crate::error::ErrorDetail>,
}

/// The answer (`207`) to a batch upload.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct BatchUploadResponse {
    /// Files stored (or found stored): durable when this answer is sent.
    pub stored: usize,
    /// Files refused (each item says why).
    pub refused: usize,
    /// One per `file` part, in order.
    pub items: Vec<BatchItem>,
}

/// The body of `PATCH /v1/shapes/{id}`: a JSON merge patch (RFC 7396) of the shape's
/// descriptive fields. A field left out stays as it is; `null` removes it. The geometry, and
/// so the descriptor, never changes.
#[derive(Debug, Clone, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub(crate) struct ShapePatch {
    /// The new display name; `null` removes it.
    #[serde(default, deserialize_with = "present")]
    #[schema(value_type = Option<String>)]
    pub name: Option<Option<String>>,
    /// The new class label; `null` removes it. `?label=` filters see it at once.
    #[serde(default, deserialize_with = "present")]
    #[schema(value_type = Option<String>)]
    pub label: Option<Option<String>>,
    /// Merged into the stored metadata key by key (a key set to `null` is removed, an object
    /// merges into an object); `null` removes every key.
    #[serde(default, deserialize_with = "present")]
    #[schema(value_type = Option<Object>)]
    pub metadata: Option<Option<serde_json::Map<String, serde_json::Value>>>,
}

/// A field that is present in the JSON (`null` included) deserializes to `Some`; one that is
/// absent falls back to `#[serde(default)]` (`None`).
fn present<'de, D, T>(d: D) -> Result<Option<T>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Deserialize<'de>,
{
    T::deserialize(d).map(Some)
}

/// Query parameters of `POST /v1/shapes`.
#[derive(Debug, Clone, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub(crate) struct UploadQuery {
    /// Mesh format (`ply`, `off`, `obj`, `stl`) when the Content-Type does not say.
    pub format: Option<String>,
    /// Seconds to wait for the descriptor (bounded by `server.max_wait_secs`).
    pub wait: Option<f64>,
    /// Display name (raw-body uploads; multipart uses a `name` field).
    pub name: Option<String>,
    /// Class label (raw-body uploads; multipart uses a `label` field).
    pub label: Option<String>,
    /// Metadata as a JSON object (raw-body uploads; multipart uses a `metadata` field).
    pub metadata: Option<String>,
    /// The client's own id for the shape (at most 256 bytes, no control characters; unique):
    /// `GET /v1/shapes?external_id=` finds it, and uploading the same geometry with it again
    /// answers the stored shape (`200`); with other geometry, `409`.
    pub external_id: Option<String>,
}

/// The `multipart/form-data` form of `POST /v1/shapes` (documentation only: the handler reads
/// the parts as they stream in).
#[derive(Debug, ToSchema)]
#[allow(dead_code)] // read by utoipa's derive, never built
pub(crate) struct UploadForm {
    /// The mesh file (its file name's extension hints the format). Several `file` parts are a
    /// batch: one shape each, answered with 207 and one outcome per file.
    #[schema(value_type = String, format = Binary)]
    pub file: Vec<u8>,
    /// Display name (default: the file name without its extension).
    pub name: Option<String>,
    /// Class label.
    pub label: Option<String>,
    /// Metadata as a JSON object.
    pub metadata: Option<String>,
    /// The client's own id for the shape (one file only).
    pub external_id: Option<String>,
    /// Mesh format (`ply`, `off`, `obj`, `stl`, `gltf`, `glb`) when nothing else says.
    pub format: Option<String>,
}

/// One page of shapes.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ShapeList {
    /// The shapes, ordered by id.
    pub items: Vec<ShapeView>,
    /// Pass as `?after=` for the next page; absent on the last page.
    pub next: Option<String>,
}

/// Query parameters of `GET /v1/shapes`.
#[derive(Debug, Clone, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub(crate) struct ListQuery {
    /// Cursor: the `next` of the previous page.
    pub after: Option<String>,
    /// Page size, 1 to 500 (default 50).
    pub limit: Option<usize>,
    /// Only shapes with this label.
    pub label: Option<String>,
    /// Only the shape with this external id (the client's own id given at upload): a page of
    /// one shape, or none.
    pub external_id: Option<String>,
}

/// Query parameters of similarity queries.
#[derive(Debug, Clone, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub(crate) struct KQuery {
    /// Number of neighbours, 1 to `server.max_k` (default 10).
    pub k: Option<usize>,
    /// Mesh format of a `POST /v1/search` mesh body when the Content-Type does not say.
    pub format: Option<String>,
    /// `true`: answer from the exact scan even when the collection has an approximate (HNSW)
    /// index (default false; below `index.approximate_min_vectors` shapes every answer is
    /// exact).
    pub exact: Option<bool>,
}

/// The label filter of `/similar` and `/search` (documentation only: the handlers read the
/// repeated parameter from the raw query, `routes::extract::label_filter`).
#[derive(Debug, IntoParams)]
#[into_params(parameter_in = Query)]
#[allow(dead_code)] // read by utoipa's derive, never built
pub(crate) struct LabelParam {
    /// Only shapes with this label; repeat for any of several (`?label=a&label=b`, at most
    /// 64). Metadata filters go beside it as `meta.KEY=VALUE` (each must hold: the key's value
    /// is that string, or that number, boolean or `null`; at most 16). The filter runs inside
    /// the scan, so the answer has `k` hits whenever `k` shapes match.
    #[param(style = Form, explode = true)]
    pub label: Option<Vec<String>>,
}

/// One neighbour.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Hit {
    /// Shape id.
    pub id: String,
    /// Its name.
    pub name: Option<String>,
    /// Its label.
    pub label: Option<String>,
    /// L2 distance between the descriptors.
    pub distance: f32,
}

impl From<tdsearch_engine::Hit> for Hit {
    fn from(h: tdsearch_engine::Hit) -> Self {
        Self { id: h.id.to_string(), name: h.name, label: h.label, distance: h.distance }
    }
}

/// The answer to a similarity query.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct SimilarResponse {
    /// The query shape, for `/similar`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub query: Option<String>,
    /// Descriptor parameter identifier the distances were computed with.
    pub descriptor_id: String,
    /// `k` as requested.
    pub k: usize,
    /// Nearest first.
    pub hits: Vec<Hit>,
    /// Which index answered: `exact` (the full scan) or `approximate` (the HNSW graph).
    pub search: String,
    /// The query's descriptor when the server computed it (`POST /v1/search` with a mesh
    /// body), so a client can compare it with the neighbours' without storing the mesh.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub descriptor: Option<Vec<f32>>,
}

/// `POST /v1/search` with a JSON body.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DescriptorQuery {
    /// A descriptor (128 values).
    pub descriptor: Vec<f32>,
    /// Its parameter identifier; default: the configured descriptor.
    pub descriptor_id: Option<String>,
}

/// One query of `POST /v1/search/batch`: a stored shape (its neighbours, itself excluded)
/// or a descriptor.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct BatchQuery {
    /// A stored, ready shape: as `GET /v1/shapes/{id}/similar`.
    pub shape_id: Option<String>,
    /// A descriptor (128 values): as `POST /v1/search` with JSON.
    pub descriptor: Option<Vec<f32>>,
}

/// `POST /v1/search/batch`: many searches in one request, with one `k` and filter.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct BatchSearchRequest {
    /// The queries (1 to 256), each a `shape_id` or a `descriptor`.
    pub queries: Vec<BatchQuery>,
    /// Neighbours per query, 1 to `server.max_k` (default 10).
    pub k: Option<usize>,
    /// Only shapes with one of these labels.
    #[serde(default)]
    pub labels: Vec<String>,
    /// Answer from the exact scan even when an approximate index exists.
    #[serde(default)]
    pub exact: bool,
    /// The parameter identifier of the `descriptor` queries; default: the configured one.
    pub descriptor_id: Option<String>,
}

/// One answer of a batch search, in the order of the queries.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct BatchSearchResult {
    /// The status this query alone would have answered (200, or 404/409/422 with `error`).
    pub status: u16,
    /// The answer, when `status` is 200.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub result: Option<SimilarResponse>,
    /// Why this query has no answer.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<crate::error::ErrorDetail>,
}

/// The answer of `POST /v1/search/batch`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct BatchSearchResponse {
    /// One per query, in order.
    pub results: Vec<BatchSearchResult>,
}

/// A job.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct JobView {
    /// Job id.
    pub id: String,
    /// The shape it computes.
    pub shape_id: String,
    /// Descriptor parameter identifier.
    pub descriptor_id: String,
    /// `pending`, `running`, `done` or `failed`.
    pub state: JobStatus,
    /// Why it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// How many times it was claimed.
    pub attempts: u32,
    /// Creation time, ms since the epoch.
    pub created_at_ms: u64,
    /// End time, ms since the epoch.
    pub finished_at_ms: Option<u64>,
}

/// One page of jobs.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct JobList {
    /// The jobs, in submission order.
    pub items: Vec<JobView>,
    /// Pass as `?after=` for the next page; absent when no job is left to look at.
    pub next: Option<String>,
}

/// Query parameters of `GET /v1/jobs`.
#[derive(Debug, Clone, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub(crate) struct JobListQuery {
    /// Only jobs in this state (`pending`, `running`, `done`, `failed`).
    pub status: Option<JobStatus>,
    /// Cursor: the `next` of the previous page.
    pub after: Option<String>,
    /// Page size, 1 to 500 (default 50).
    pub limit: Option<usize>,
}

/// The mesh and its per-vertex average temperature, for colouring.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct FieldView {
    /// Shape id.
    pub shape_id: String,
    /// Descriptor parameter identifier the field belongs to.
    pub descriptor_id: String,
    /// Vertex count.
    pub n_vertices: usize,
    /// Face count.
    pub n_faces: usize,
    /// Vertex positions, flat `x0 y0 z0 x1 ...` (3 per vertex).
    pub positions: Vec<f32>,
    /// Triangles, flat `a0 b0 c0 a1 ...` (3 per face), indices into the vertices.
    pub faces: Vec<u32>,
    /// Per-vertex average temperature `AVG_t`, scaled to [0, 1].
    pub avg_t: Vec<f32>,
}

/// `GET /readyz`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Readiness {
    /// True when every check passes.
    pub ready: bool,
    /// The store answered.
    pub store: bool,
    /// The index was loaded from the store.
    pub index_loaded: bool,
    /// Pending jobs.
    pub queue_depth: usize,
    /// `workers.max_queue_depth`.
    pub max_queue_depth: usize,
    /// Vectors in the index of the configured descriptor.
    pub indexed: usize,
    /// The data directory has at least `store.min_free_bytes` free (true when unchecked).
    pub disk_ok: bool,
    /// Free bytes on the data directory's filesystem, when checked.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub disk_free_bytes: Option<u64>,
    /// On a read replica: how far it trails the primary (absent elsewhere).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replica: Option<ReplicaView>,
}

/// A read replica's progress in the primary's feed (`replica` in [`Readiness`]).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ReplicaView {
    /// The last feed sequence applied.
    pub position: u64,
    /// Feed messages not yet applied, as of the last read (0: caught up).
    pub behind: u64,
    /// How far behind the primary its answers may be, in ms (0 when caught up; absent while
    /// it has applied nothing since it started and is behind).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lag_ms: Option<u64>,
    /// From the primary's publish to this replica's import, for the last message, in ms.
    pub last_apply_lag_ms: u64,
    /// Feed messages applied since this process started.
    pub applied: u64,
    /// It reached the end of the feed once since it started (it is ready from then on).
    pub caught_up: bool,
    /// The primary's URL, as configured (`queue.primary_url`), if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub primary: Option<String>,
    /// The last error reading or applying the feed, while it lasts.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub last_error: Option<String>,
}

/// The wire status of a record (`running` comes from the workers' in-memory set).
pub(crate) fn status_of(engine: &Engine, rec: &ShapeRecord) -> (ShapeState, Option<String>) {
    match &rec.status {
        ShapeStatus::Queued if engine.is_running(rec.id) => (ShapeState::Running, None),
        ShapeStatus::Queued => (ShapeState::Queued, None),
        ShapeStatus::Ready => (ShapeState::Ready, None),
        ShapeStatus::Failed { reason } => (ShapeState::Failed, Some(reason.clone())),
    }
}

/// The view of a record, with its descriptor when ready and `with_descriptor`.
pub(crate) fn view(
    engine: &Engine,
    rec: ShapeRecord,
    with_descriptor: bool,
) -> Result<ShapeView, ApiError> {
    let (status, reason) = status_of(engine, &rec);
    let descriptor = if with_descriptor && matches!(rec.status, ShapeStatus::Ready) {
        engine.store().descriptor(rec.id, &rec.descriptor_id)?.map(|d| DescriptorView {
            id: rec.descriptor_id.clone(),
            values: d.values,
            compute_ms: d.compute_ms,
        })
    } else {
        None
    };
    Ok(ShapeView {
        id: rec.id.to_string(),
        status,
        reason,
        name: rec.name,
        label: rec.label,
        metadata: rec.metadata,
        external_id: rec.external_id,
        collection: rec.collection,
        format: rec.format,
        n_vertices: rec.n_vertices,
        n_faces: rec.n_faces,
        created_at_ms: rec.created_at_ms,
        job_id: rec.job_id.map(|j| j.to_string()),
        mesh_hash: rec.mesh_hash.to_string(),
        descriptor_id: rec.descriptor_id,
        descriptor,
    })
}
