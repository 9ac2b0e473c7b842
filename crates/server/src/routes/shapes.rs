//! `/v1/shapes`: upload, get, list, delete, similar, field.

use std::time::Duration;

use axum::body::Bytes;
use axum::extract::{FromRequest, Multipart, Request, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use tdsearch_mesh::Format;
use tdsearch_store::{ShapeId, ShapeRecord, ShapeStatus};

use crate::dto::{
    DescriptorView, FieldView, KQuery, ListQuery, ShapeList, ShapeView, SimilarResponse,
    UploadQuery, UploadResponse,
};
use crate::engine::{prepare_mesh, read_canonical, Engine, Ingested, UploadMeta};
use crate::error::{ApiError, ApiPath, ApiQuery, ErrorBody};
use crate::state::AppState;

/// Longest accepted name or label.
const MAX_NAME_LEN: usize = 256;
/// Largest accepted metadata object (JSON bytes).
const MAX_METADATA_BYTES: usize = 64 * 1024;
/// Largest page of `GET /v1/shapes`.
const MAX_PAGE: usize = 500;
/// Default page size.
const DEFAULT_PAGE: usize = 50;
/// Default `k`.
pub(crate) const DEFAULT_K: usize = 10;

/// The routes of this module.
pub(crate) fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/shapes", get(list_shapes).post(upload))
        .route("/v1/shapes/{id}", get(get_shape).delete(delete_shape))
        .route("/v1/shapes/{id}/similar", get(similar))
        .route("/v1/shapes/{id}/field", get(field))
}

/// Parses a shape id from a path; anything that is not an id names no shape (404).
pub(crate) fn parse_shape_id(s: &str) -> Result<ShapeId, ApiError> {
    s.parse::<ShapeId>().map_err(|_| ApiError::NotFound(format!("no shape `{}`", truncate(s))))
}

fn truncate(s: &str) -> String {
    s.chars().take(64).collect()
}

/// Runs blocking work off the executor; a panic there becomes an internal error.
pub(crate) async fn blocking<T, F>(f: F) -> Result<T, ApiError>
where
    F: FnOnce() -> Result<T, ApiError> + Send + 'static,
    T: Send + 'static,
{
    tokio::task::spawn_blocking(f).await.map_err(ApiError::internal)?
}

/// The wire status of a record (`running` comes from the workers' in-memory set).
pub(crate) fn status_of(engine: &Engine, rec: &ShapeRecord) -> (&'static str, Option<String>) {
    match &rec.status {
        ShapeStatus::Queued if engine.is_running(rec.id) => ("running", None),
        ShapeStatus::Queued => ("queued", None),
        ShapeStatus::Ready => ("ready", None),
        ShapeStatus::Failed { reason } => ("failed", Some(reason.clone())),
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
        engine.store().descriptor(rec.id, &rec.descriptor_id).map_err(ApiError::internal)?.map(
            |d| DescriptorView {
                id: rec.descriptor_id.clone(),
                values: d.values,
                compute_ms: d.compute_ms,
            },
        )
    } else {
        None
    };
    Ok(ShapeView {
        id: rec.id.to_string(),
        status: status.to_string(),
        reason,
        name: rec.name,
        label: rec.label,
        metadata: rec.metadata,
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

fn load_shape(engine: &Engine, id: ShapeId) -> Result<ShapeRecord, ApiError> {
    engine
        .store()
        .shape(id)
        .map_err(ApiError::internal)?
        .ok_or_else(|| ApiError::NotFound(format!("no shape `{id}`")))
}

/// Resolves the format of an upload: `?format=`, then the Content-Type (unless generic), then
/// the file name's extension; `None` lets the reader detect it from the bytes.
pub(crate) fn format_hint(
    explicit: Option<&str>,
    content_type: Option<&str>,
    file_name: Option<&str>,
) -> Result<Option<Format>, ApiError> {
    if let Some(f) = explicit.map(str::trim).filter(|f| !f.is_empty()) {
        return Format::from_extension(f).map(Some).ok_or_else(|| {
            ApiError::UnsupportedFormat(format!("unknown mesh format `{}`", truncate(f)))
        });
    }
    if let Some(ct) = content_type {
        let essence = ct.split(';').next().unwrap_or("").trim().to_ascii_lowercase();
        let generic = essence.is_empty()
            || essence == "application/octet-stream"
            || essence == "text/plain"
            || essence == "application/x-www-form-urlencoded";
        if !generic {
            return Format::from_mime(&essence).map(Some).ok_or_else(|| {
                ApiError::UnsupportedFormat(format!(
                    "unsupported Content-Type `{}`: send a mesh (PLY, OFF, OBJ, STL) or set ?format=",
                    truncate(&essence)
                ))
            });
        }
    }
    if let Some(ext) = file_name.and_then(|n| n.rsplit_once('.')).map(|(_, e)| e) {
        if let Some(f) = Format::from_extension(ext) {
            return Ok(Some(f));
        }
    }
    Ok(None)
}

fn check_text(field: &str, v: Option<String>) -> Result<Option<String>, ApiError> {
    match v {
        Some(s) if s.chars().count() > MAX_NAME_LEN => Err(ApiError::InvalidParameter(format!(
            "`{field}` is longer than {MAX_NAME_LEN} characters"
        ))),
        Some(s) if s.is_empty() => Ok(None),
        other => Ok(other),
    }
}

fn parse_metadata(
    raw: Option<&str>,
) -> Result<serde_json::Map<String, serde_json::Value>, ApiError> {
    let Some(raw) = raw.map(str::trim).filter(|r| !r.is_empty()) else {
        return Ok(serde_json::Map::new());
    };
    if raw.len() > MAX_METADATA_BYTES {
        return Err(ApiError::InvalidParameter(format!(
            "`metadata` is larger than {MAX_METADATA_BYTES} bytes"
        )));
    }
    match serde_json::from_str::<serde_json::Value>(raw) {
        Ok(serde_json::Value::Object(m)) => Ok(m),
        Ok(_) => Err(ApiError::InvalidParameter("`metadata` must be a JSON object".into())),
        Err(e) => Err(ApiError::InvalidParameter(format!("`metadata` is not valid JSON: {e}"))),
    }
}

/// A mesh body with its format hint and metadata.
pub(crate) struct MeshUpload {
    pub(crate) bytes: Bytes,
    pub(crate) hint: Option<Format>,
    pub(crate) meta: UploadMeta,
}

/// Reads a raw or multipart mesh body.
pub(crate) async fn read_mesh_body(
    state: &AppState,
    query: &UploadQuery,
    headers: &HeaderMap,
    req: Request,
) -> Result<MeshUpload, ApiError> {
    let content_type = headers.get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok());
    let is_multipart = content_type
        .is_some_and(|ct| ct.trim().to_ascii_lowercase().starts_with("multipart/form-data"));
    if !is_multipart {
        let bytes = axum::body::to_bytes(req.into_body(), state.config().server.max_body_bytes)
            .await
            .map_err(|e| ApiError::from_body_error(&e))?;
        if bytes.is_empty() {
            return Err(ApiError::MalformedMesh("the request body is empty".into()));
        }
        let hint = format_hint(query.format.as_deref(), content_type, query.name.as_deref())?;
        let meta = UploadMeta {
            name: check_text("name", query.name.clone())?,
            label: check_text("label", query.label.clone())?,
            metadata: parse_metadata(query.metadata.as_deref())?,
        };
        return Ok(MeshUpload { bytes, hint, meta });
    }
    let mut multipart = Multipart::from_request(req, state)
        .await
        .map_err(|e| ApiError::BadRequest(e.body_text()))?;
    let mut file: Option<(Bytes, Option<String>, Option<String>)> = None;
    let (mut name, mut label, mut metadata, mut format) =
        (query.name.clone(), query.label.clone(), query.metadata.clone(), query.format.clone());
    loop {
        let field = match multipart.next_field().await {
            Ok(Some(f)) => f,
            Ok(None) => break,
            Err(e) => return Err(multipart_error(&e)),
        };
        let field_name = field.name().unwrap_or("").to_string();
        match field_name.as_str() {
            "file" | "mesh" => {
                let file_name = field.file_name().map(str::to_string);
                let ct = field.content_type().map(str::to_string);
                let data = field.bytes().await.map_err(|e| multipart_error(&e))?;
                file = Some((data, file_name, ct));
            }
            "name" | "label" | "metadata" | "format" => {
                let text = field.text().await.map_err(|e| multipart_error(&e))?;
                if text.len() > MAX_METADATA_BYTES {
                    return Err(ApiError::InvalidParameter(format!(
                        "field `{field_name}` is too long"
                    )));
                }
                let slot = match field_name.as_str() {
                    "name" => &mut name,
                    "label" => &mut label,
                    "metadata" => &mut metadata,
                    _ => &mut format,
                };
                *slot = Some(text);
            }
            _ => {
                // Drain and ignore unknown fields (browsers may add some).
                let _ = field.bytes().await.map_err(|e| multipart_error(&e))?;
            }
        }
    }
    let Some((bytes, file_name, part_ct)) = file else {
        return Err(ApiError::BadRequest("multipart upload without a `file` field".into()));
    };
    if bytes.is_empty() {
        return Err(ApiError::MalformedMesh("the uploaded file is empty".into()));
    }
    let hint = format_hint(format.as_deref(), part_ct.as_deref(), file_name.as_deref())?;
    let name = name.or_else(|| {
        file_name.as_deref().map(|n| n.rsplit_once('.').map_or(n, |(stem, _)| stem).to_string())
    });
    let meta = UploadMeta {
        name: check_text("name", name)?,
        label: check_text("label", label)?,
        metadata: parse_metadata(metadata.as_deref())?,
    };
    Ok(MeshUpload { bytes, hint, meta })
}

fn multipart_error(e: &axum::extract::multipart::MultipartError) -> ApiError {
    match e.status() {
        StatusCode::PAYLOAD_TOO_LARGE => {
            ApiError::TooLarge("the request body is larger than the configured limit".into())
        }
        _ => {
            if let Some(src) = std::error::Error::source(e) {
                let mapped = ApiError::from_body_error(src);
                if !matches!(mapped, ApiError::BadRequest(_)) {
                    return mapped;
                }
            }
            ApiError::BadRequest(e.body_text())
        }
    }
}

/// Store a mesh and queue its descriptor job.
///
/// The body is the mesh (raw bytes with a Content-Type such as `model/x-ply`, or `?format=`),
/// or `multipart/form-data` with a `file` field plus optional `name`, `label`, `metadata`.
/// Nothing is acknowledged before the mesh file, the shape record and the job are durable.
#[utoipa::path(
    post, path = "/v1/shapes", tag = "shapes",
    params(UploadQuery),
    request_body(content = Vec<u8>, content_type = "application/octet-stream",
        description = "A mesh: PLY, OFF, OBJ or STL, raw (any mesh Content-Type, or ?format=) or as the `file` field of multipart/form-data"),
    responses(
        (status = 202, description = "Stored and queued", body = UploadResponse),
        (status = 201, description = "Ready within ?wait=", body = UploadResponse),
        (status = 200, description = "The same geometry is already stored", body = UploadResponse),
        (status = 400, description = "Malformed mesh", body = ErrorBody),
        (status = 401, description = "API key missing", body = ErrorBody),
        (status = 403, description = "API key wrong", body = ErrorBody),
        (status = 413, description = "Too large", body = ErrorBody),
        (status = 415, description = "Unknown format", body = ErrorBody),
        (status = 422, description = "Bad parameter", body = ErrorBody),
        (status = 503, description = "Queue full (Retry-After)", body = ErrorBody),
    )
)]
pub(crate) async fn upload(
    State(state): State<AppState>,
    ApiQuery(query): ApiQuery<UploadQuery>,
    headers: HeaderMap,
    req: Request,
) -> Result<Response, ApiError> {
    state.authorize_write(&headers)?;
    if state.shutdown().is_cancelled() {
        return Err(ApiError::Unavailable("the service is shutting down".into()));
    }
    let wait = match query.wait {
        None => None,
        Some(w) if w.is_finite() && w >= 0.0 => {
            let max = state.config().server.max_wait_secs as f64;
            let cap = (state.config().server.request_timeout_secs * 0.9).min(max);
            if w > max {
                return Err(ApiError::InvalidParameter(format!(
                    "`wait` must be between 0 and {max} seconds"
                )));
            }
            Some(Duration::from_secs_f64(w.min(cap)))
        }
        Some(_) => {
            return Err(ApiError::InvalidParameter("`wait` must be a number of seconds".into()))
        }
    };
    let engine = state.engine().clone();
    let disk = {
        let s = state.clone();
        blocking(move || Ok(s.disk_ok())).await?
    };
    if let (false, free) = disk {
        return Err(ApiError::InsufficientStorage(format!(
            "the server's disk is nearly full ({} bytes free, {} required); nothing was stored",
            free.unwrap_or(0),
            state.config().store.min_free_bytes
        )));
    }
    let depth = {
        let e = engine.clone();
        blocking(move || e.queue().depth().map_err(ApiError::internal)).await?
    };
    let max_depth = state.config().workers.max_queue_depth;
    if depth >= max_depth {
        return Err(ApiError::QueueFull {
            depth,
            retry_after_secs: state.config().workers.retry_after_secs,
        });
    }
    let MeshUpload { bytes, hint, meta } = read_mesh_body(&state, &query, &headers, req).await?;
    let ingested = {
        let permit = state.cpu_permit().await?;
        let e = engine.clone();
        blocking(move || {
            let _permit = permit;
            let prepared = prepare_mesh(&bytes, hint, e.limits())?;
            e.ingest(&prepared, meta)
        })
        .await?
    };
    engine.store().flush_async().await.map_err(ApiError::internal)?;
    let shape_id = ingested.shape_id();
    let location = state.url(&format!("/v1/shapes/{shape_id}"));
    let (status_code, rec) = match ingested {
        Ingested::Duplicate { .. } => (StatusCode::OK, Some(load_shape(&engine, shape_id)?)),
        Ingested::Queued { job_id, .. } => {
            let done = match wait {
                Some(d) if !d.is_zero() => wait_until_done(&state, shape_id, d).await?,
                _ => None,
            };
            match done {
                Some(rec) => (StatusCode::CREATED, Some(rec)),
                None => {
                    let body = UploadResponse {
                        shape_id: shape_id.to_string(),
                        job_id: Some(job_id.to_string()),
                        status: if engine.is_running(shape_id) { "running" } else { "queued" }
                            .to_string(),
                        duplicate: false,
                        shape: None,
                    };
                    return Ok((StatusCode::ACCEPTED, [(header::LOCATION, location)], Json(body))
                        .into_response());
                }
            }
        }
    };
    let duplicate = status_code == StatusCode::OK;
    let rec = rec.ok_or_else(|| ApiError::NotFound(format!("no shape `{shape_id}`")))?;
    let shape = view(&engine, rec, true)?;
    let body = UploadResponse {
        shape_id: shape.id.clone(),
        job_id: shape.job_id.clone(),
        status: shape.status.clone(),
        duplicate,
        shape: Some(shape),
    };
    Ok((status_code, [(header::LOCATION, location)], Json(body)).into_response())
}

/// Waits until the shape's job has finished (ready or failed), the time is up, or the service
/// is shutting down. Returns the finished record.
async fn wait_until_done(
    state: &AppState,
    id: ShapeId,
    wait: Duration,
) -> Result<Option<ShapeRecord>, ApiError> {
    let engine = state.engine();
    let deadline = tokio::time::Instant::now() + wait;
    loop {
        let notified = engine.completions().notified();
        tokio::pin!(notified);
        notified.as_mut().enable();
        let Some(rec) = engine.store().shape(id).map_err(ApiError::internal)? else {
            return Ok(None);
        };
        if !matches!(rec.status, ShapeStatus::Queued) {
            return Ok(Some(rec));
        }
        tokio::select! {
            () = &mut notified => {}
            () = tokio::time::sleep_until(deadline) => return Ok(None),
            () = state.shutdown().cancelled() => return Ok(None),
        }
    }
}

/// A shape: status, metadata and, when ready, its descriptor.
#[utoipa::path(
    get, path = "/v1/shapes/{id}", tag = "shapes",
    params(("id" = String, Path, description = "Shape id")),
    responses((status = 200, body = ShapeView), (status = 404, body = ErrorBody))
)]
pub(crate) async fn get_shape(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Json<ShapeView>, ApiError> {
    let id = parse_shape_id(&id)?;
    let engine = state.engine().clone();
    blocking(move || {
        let rec = load_shape(&engine, id)?;
        view(&engine, rec, true).map(Json)
    })
    .await
}

/// Shapes ordered by id, with cursor pagination and a label filter.
#[utoipa::path(
    get, path = "/v1/shapes", tag = "shapes", params(ListQuery),
    responses((status = 200, body = ShapeList), (status = 422, body = ErrorBody))
)]
pub(crate) async fn list_shapes(
    State(state): State<AppState>,
    ApiQuery(q): ApiQuery<ListQuery>,
) -> Result<Json<ShapeList>, ApiError> {
    let limit = q.limit.unwrap_or(DEFAULT_PAGE);
    if limit == 0 || limit > MAX_PAGE {
        return Err(ApiError::InvalidParameter(format!(
            "`limit` must be between 1 and {MAX_PAGE}"
        )));
    }
    let after = match q.after.as_deref().filter(|a| !a.is_empty()) {
        None => None,
        Some(a) => Some(a.parse::<ShapeId>().map_err(|_| {
            ApiError::InvalidParameter(format!("`after` is not a shape id: `{}`", truncate(a)))
        })?),
    };
    let engine = state.engine().clone();
    blocking(move || {
        let label = q.label.as_deref().filter(|l| !l.is_empty());
        let recs = engine.store().list_shapes(after, limit, label).map_err(ApiError::internal)?;
        let next = (recs.len() == limit).then(|| recs.last().map(|r| r.id.to_string())).flatten();
        let items =
            recs.into_iter().map(|r| view(&engine, r, false)).collect::<Result<Vec<_>, _>>()?;
        Ok(Json(ShapeList { items, next }))
    })
    .await
}

/// Delete a shape, its descriptors and its pending job.
#[utoipa::path(
    delete, path = "/v1/shapes/{id}", tag = "shapes",
    params(("id" = String, Path, description = "Shape id")),
    responses((status = 204), (status = 401, body = ErrorBody), (status = 403, body = ErrorBody), (status = 404, body = ErrorBody))
)]
pub(crate) async fn delete_shape(
    State(state): State<AppState>,
    headers: HeaderMap,
    ApiPath(id): ApiPath<String>,
) -> Result<StatusCode, ApiError> {
    state.authorize_write(&headers)?;
    let id = parse_shape_id(&id)?;
    let engine = state.engine().clone();
    let existed = blocking(move || engine.delete(id).map_err(ApiError::internal)).await?;
    if !existed {
        return Err(ApiError::NotFound(format!("no shape `{id}`")));
    }
    state.engine().store().flush_async().await.map_err(ApiError::internal)?;
    Ok(StatusCode::NO_CONTENT)
}

/// Checks `k` against `server.max_k`.
pub(crate) fn check_k(state: &AppState, k: Option<usize>) -> Result<usize, ApiError> {
    let max = state.config().server.max_k;
    match k.unwrap_or(DEFAULT_K) {
        k if (1..=max).contains(&k) => Ok(k),
        _ => Err(ApiError::InvalidParameter(format!("`k` must be between 1 and {max}"))),
    }
}

/// The k nearest stored shapes of a ready shape (itself excluded).
#[utoipa::path(
    get, path = "/v1/shapes/{id}/similar", tag = "search",
    params(("id" = String, Path, description = "Shape id"), KQuery),
    responses((status = 200, body = SimilarResponse), (status = 404, body = ErrorBody),
        (status = 409, description = "Not ready", body = ErrorBody), (status = 422, body = ErrorBody))
)]
pub(crate) async fn similar(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    ApiQuery(q): ApiQuery<KQuery>,
) -> Result<Json<SimilarResponse>, ApiError> {
    let id = parse_shape_id(&id)?;
    let k = check_k(&state, q.k)?;
    let engine = state.engine().clone();
    blocking(move || {
        let (descriptor_id, hits) = engine.similar(id, k)?;
        Ok(Json(SimilarResponse {
            query: Some(id.to_string()),
            descriptor_id,
            k,
            hits,
            descriptor: None,
        }))
    })
    .await
}

/// The mesh and its per-vertex average temperature (for colouring in the web page).
#[utoipa::path(
    get, path = "/v1/shapes/{id}/field", tag = "shapes",
    params(("id" = String, Path, description = "Shape id")),
    responses((status = 200, body = FieldView), (status = 404, body = ErrorBody),
        (status = 409, description = "Not ready, or the descriptor has no per-vertex field", body = ErrorBody),
        (status = 413, description = "More vertices than server.field_max_vertices", body = ErrorBody))
)]
pub(crate) async fn field(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Json<FieldView>, ApiError> {
    let id = parse_shape_id(&id)?;
    let engine = state.engine().clone();
    let max_vertices = state.config().server.field_max_vertices;
    blocking(move || {
        let rec = load_shape(&engine, id)?;
        if rec.n_vertices > max_vertices as u64 {
            return Err(ApiError::TooLarge(format!(
                "shape `{id}` has {} vertices; the field endpoint returns at most {max_vertices}",
                rec.n_vertices
            )));
        }
        if !matches!(rec.status, ShapeStatus::Ready) {
            return Err(ApiError::Conflict(format!(
                "shape `{id}` is not ready (status {})",
                status_of(&engine, &rec).0
            )));
        }
        let d = engine
            .store()
            .descriptor(id, &rec.descriptor_id)
            .map_err(ApiError::internal)?
            .ok_or_else(|| ApiError::Conflict(format!("shape `{id}` has no descriptor")))?;
        let Some(field) = d.field else {
            return Err(ApiError::Conflict(format!(
                "descriptor `{}` has no per-vertex field",
                rec.descriptor_id
            )));
        };
        let bytes = engine.store().mesh_blob(&rec.mesh_hash).map_err(ApiError::internal)?;
        let mesh = read_canonical(&bytes, engine.limits())
            .map_err(|e| ApiError::internal(anyhow::anyhow!("stored mesh of {id} invalid: {e}")))?;
        if field.len() != mesh.n_vertices() {
            return Err(ApiError::internal(anyhow::anyhow!(
                "field of {id} has {} values for {} vertices",
                field.len(),
                mesh.n_vertices()
            )));
        }
        let positions = mesh.positions().iter().flatten().map(|&c| c as f32).collect();
        let faces = mesh.faces().iter().flatten().copied().collect();
        Ok(Json(FieldView {
            shape_id: id.to_string(),
            descriptor_id: rec.descriptor_id,
            n_vertices: mesh.n_vertices(),
            n_faces: mesh.n_faces(),
            positions,
            faces,
            avg_t: unit_range(&field),
        }))
    })
    .await
}

/// The descriptor crate maps the field to [0, 1] already; this only guards the contract
/// (clamps, and maps non-finite values to 0).
pub(crate) fn unit_range(v: &[f32]) -> Vec<f32> {
    v.iter().map(|&x| if x.is_finite() { x.clamp(0.0, 1.0) } else { 0.0 }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_range_clamps_into_0_1() {
        assert_eq!(unit_range(&[-0.5, 0.25, 2.0, f32::NAN]), vec![0.0, 0.25, 1.0, 0.0]);
        assert!(unit_range(&[]).is_empty());
    }

    #[test]
    fn format_hint_precedence() {
        assert_eq!(
            format_hint(Some("off"), Some("model/stl"), Some("a.obj")).unwrap(),
            Some(Format::Off)
        );
        assert!(matches!(
            format_hint(Some("xyz"), None, None),
            Err(ApiError::UnsupportedFormat(_))
        ));
        assert_eq!(
            format_hint(None, Some("application/octet-stream"), Some("a.stl")).unwrap(),
            Some(Format::Stl)
        );
        assert_eq!(format_hint(None, None, None).unwrap(), None);
        assert!(matches!(
            format_hint(None, Some("image/png"), None),
            Err(ApiError::UnsupportedFormat(_))
        ));
    }

    #[test]
    fn metadata_must_be_an_object() {
        assert!(parse_metadata(Some("{\"a\": 1}")).unwrap().contains_key("a"));
        assert!(parse_metadata(None).unwrap().is_empty());
        assert!(matches!(parse_metadata(Some("[1]")), Err(ApiError::InvalidParameter(_))));
        assert!(matches!(parse_metadata(Some("{")), Err(ApiError::InvalidParameter(_))));
    }
}
