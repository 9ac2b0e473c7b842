//! `/v1/shapes`: upload, get, list, delete, similar, field.

use std::time::Duration;

use axum::extract::{RawQuery, Request, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use tdsearch_store::{ShapeEdit, ShapeId, ShapeRecord, ShapeStatus};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use tdsearch_engine::{prepare_mesh, read_canonical, Engine, HitFilter, Ingested, UploadMeta};

use crate::dto::{
    status_of, view, BatchItem, BatchUploadResponse, FieldView, JobView, KQuery, ListQuery,
    ShapeList, ShapePatch, ShapeState, ShapeView, SimilarResponse, UploadQuery, UploadResponse,
};
use crate::error::{ApiError, ApiJson, ApiPath, ApiQuery, ErrorBody, ErrorDetail};
use crate::routes::extract::{
    blocking, check_k, check_text, label_filter, page_limit, parse_shape_id, read_mesh_parts,
    truncate, while_waited, Collection, MeshUpload, UploadPart,
};
use crate::state::AppState;

/// The routes of this module.
pub(crate) fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(list_shapes, upload))
        .routes(routes!(get_shape, delete_shape, patch_shape))
        .routes(routes!(similar))
        .routes(routes!(field))
        .routes(routes!(mesh))
        .routes(routes!(retry))
}

fn load_shape(engine: &Engine, id: ShapeId) -> Result<ShapeRecord, ApiError> {
    engine.shape(id)?.ok_or_else(|| ApiError::NotFound(format!("no shape `{id}`")))
}

/// Store a mesh and queue its descriptor job.
///
/// The body is the mesh (raw bytes with a Content-Type such as `model/x-ply`, or `?format=`),
/// or `multipart/form-data` with a `file` field plus optional `name`, `label`, `metadata`.
/// Several `file` parts (at most 256) are several shapes: the answer is `207` with one item
/// per file, in order, each with the status its own upload would have had (`label`,
/// `metadata` and `format` apply to every file; each is named after its file name).
/// Nothing is acknowledged before the mesh file, the shape record and the job are durable.
#[utoipa::path(
    post, path = "/v1/shapes", tag = "shapes",
    params(UploadQuery),
    request_body(
        description = "A mesh (PLY, OFF, OBJ, STL, glTF/GLB; a point cloud as PLY/OFF/OBJ without faces): the raw body with a mesh Content-Type (or `application/octet-stream` and ?format=, or the content sniffed), optionally `Content-Encoding: gzip`; or multipart/form-data with one `file` part, or several (a batch: `207`)",
        content(
            (Vec<u8> = "application/octet-stream"),
            (Vec<u8> = "model/x-ply"),
            (Vec<u8> = "model/x-off"),
            (Vec<u8> = "model/obj"),
            (Vec<u8> = "model/stl"),
            (Vec<u8> = "model/gltf+json"),
            (Vec<u8> = "model/gltf-binary"),
            (crate::dto::UploadForm = "multipart/form-data"),
        )),
    security((), ("bearer" = []), ("api_key" = [])),
    responses(
        (status = 202, description = "Stored and queued", body = UploadResponse),
        (status = 201, description = "Ready within ?wait=", body = UploadResponse),
        (status = 200, description = "The same geometry is already stored", body = UploadResponse),
        (status = 207, description = "Several files: one outcome per file, in order", body = BatchUploadResponse),
        (status = 400, description = "Malformed mesh", body = ErrorBody),
        (status = 401, description = "API key missing", body = ErrorBody),
        (status = 403, description = "API key wrong", body = ErrorBody),
        (status = 413, description = "Too large", body = ErrorBody),
        (status = 409, description = "The `external_id` is another shape's, which has other geometry", body = ErrorBody),
        (status = 415, description = "Unknown format", body = ErrorBody),
        (status = 422, description = "Bad parameter", body = ErrorBody),
        (status = 503, description = "Queue full (Retry-After), or shutting down", body = ErrorBody),
        (status = 507, description = "Too little free disk space (`store.min_free_bytes`)", body = ErrorBody),
    )
)]
pub(crate) async fn upload(
    State(state): State<AppState>,
    Collection(collection): Collection,
    ApiQuery(query): ApiQuery<UploadQuery>,
    headers: HeaderMap,
    req: Request,
) -> Result<Response, ApiError> {
    if state.shutdown().is_cancelled() {
        return Err(ApiError::Unavailable("the service is shutting down".into()));
    }
    // An unknown collection is refused before the body is read.
    state.engine().collection_descriptor(&collection)?;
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
        blocking(move || e.queue().depth().map_err(ApiError::from)).await?
    };
    let max_depth = state.config().workers.max_queue_depth;
    if depth >= max_depth {
        return Err(ApiError::QueueFull {
            depth,
            retry_after_secs: state.config().workers.retry_after_secs,
        });
    }
    let mut parts = read_mesh_parts(&state, &query, &headers, req).await?;
    if parts.len() > 1 {
        if wait.is_some() {
            return Err(ApiError::InvalidParameter(
                "`wait` applies to one file: poll the shapes of a batch".into(),
            ));
        }
        return upload_batch(&state, &collection, parts).await;
    }
    let Some(UploadPart { upload, .. }) = parts.pop() else {
        return Err(ApiError::BadRequest("multipart upload without a `file` field".into()));
    };
    let upload = upload?;
    let given = upload.meta.clone();
    let ingested = ingest_one(&state, &collection, upload).await?;
    engine.store().flush_async().await.map_err(ApiError::from)?;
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
                        status: if engine.is_running(shape_id) {
                            ShapeState::Running
                        } else {
                            ShapeState::Queued
                        },
                        duplicate: false,
                        shape: None,
                        ignored: Vec::new(),
                    };
                    return Ok((StatusCode::ACCEPTED, [(header::LOCATION, location)], Json(body))
                        .into_response());
                }
            }
        }
    };
    let duplicate = status_code == StatusCode::OK;
    let rec = rec.ok_or_else(|| ApiError::NotFound(format!("no shape `{shape_id}`")))?;
    let ignored = if duplicate { ignored_fields(&given, &rec) } else { Vec::new() };
    let shape = view(&engine, rec, true)?;
    let body = UploadResponse {
        shape_id: shape.id.clone(),
        job_id: shape.job_id.clone(),
        status: shape.status,
        duplicate,
        shape: Some(shape),
        ignored,
    };
    Ok((status_code, [(header::LOCATION, location)], Json(body)).into_response())
}

/// Parses, cleans and stores one mesh and queues its job (not flushed).
async fn ingest_one(
    state: &AppState,
    collection: &str,
    upload: MeshUpload,
) -> Result<Ingested, ApiError> {
    let MeshUpload { bytes, hint, mut meta } = upload;
    meta.collection = Some(collection.to_owned());
    let permit = state.cpu_permit().await?;
    let e = state.engine().clone();
    blocking(move || {
        let _permit = permit;
        let prepared = prepare_mesh(&bytes, hint, e.limits())?;
        Ok(e.ingest(&prepared, meta)?)
    })
    .await
}

/// Several files of one multipart upload: each is stored and queued as if uploaded alone
/// (or refused alone), in order, then everything stored is flushed once and the answer (207)
/// gives each file's outcome with the status its own upload would have had.
async fn upload_batch(
    state: &AppState,
    collection: &str,
    parts: Vec<UploadPart>,
) -> Result<Response, ApiError> {
    let engine = state.engine().clone();
    let max_depth = state.config().workers.max_queue_depth;
    let mut outcomes = Vec::with_capacity(parts.len());
    for UploadPart { file_name, upload } in parts {
        let outcome = async {
            let upload = upload?;
            let depth = {
                let e = engine.clone();
                blocking(move || e.queue().depth().map_err(ApiError::from)).await?
            };
            if depth >= max_depth {
                return Err(ApiError::QueueFull {
                    depth,
                    retry_after_secs: state.config().workers.retry_after_secs,
                });
            }
            let given = upload.meta.clone();
            Ok((ingest_one(state, collection, upload).await?, given))
        }
        .await;
        outcomes.push((file_name, outcome));
    }
    engine.store().flush_async().await.map_err(ApiError::from)?;
    let e = engine.clone();
    let items = blocking(move || {
        outcomes
            .into_iter()
            .map(|(file, outcome)| {
                Ok(match outcome {
                    Ok((Ingested::Queued { shape_id, job_id }, _)) => BatchItem {
                        file,
                        status: StatusCode::ACCEPTED.as_u16(),
                        shape_id: Some(shape_id.to_string()),
                        job_id: Some(job_id.to_string()),
                        duplicate: Some(false),
                        ignored: Vec::new(),
                        error: None,
                    },
                    Ok((Ingested::Duplicate { shape_id }, given)) => {
                        let rec = load_shape(&e, shape_id)?;
                        BatchItem {
                            file,
                            status: StatusCode::OK.as_u16(),
                            shape_id: Some(shape_id.to_string()),
                            job_id: rec.job_id.map(|j| j.to_string()),
                            duplicate: Some(true),
                            ignored: ignored_fields(&given, &rec),
                            error: None,
                        }
                    }
                    Err(err) => {
                        let (status, code) = err.status_and_code();
                        if matches!(err, ApiError::Internal(_)) {
                            tracing::error!(error = ?err, "batch upload: a file failed");
                        }
                        BatchItem {
                            file,
                            status: status.as_u16(),
                            shape_id: None,
                            job_id: None,
                            duplicate: None,
                            ignored: Vec::new(),
                            error: Some(ErrorDetail {
                                code: code.to_string(),
                                message: err.public_message(),
                            }),
                        }
                    }
                })
            })
            .collect::<Result<Vec<_>, ApiError>>()
    })
    .await?;
    let stored = items.iter().filter(|i| i.error.is_none()).count();
    let body = BatchUploadResponse { stored, refused: items.len() - stored, items };
    Ok((StatusCode::MULTI_STATUS, Json(body)).into_response())
}

/// The fields an upload gave that differ from the stored duplicate's (the rule: an upload of
/// stored geometry changes nothing; the answer names what it did not apply).
fn ignored_fields(given: &UploadMeta, stored: &ShapeRecord) -> Vec<String> {
    let mut out = Vec::new();
    if given.name.is_some() && given.name != stored.name {
        out.push("name".to_string());
    }
    if given.label.is_some() && given.label != stored.label {
        out.push("label".to_string());
    }
    if !given.metadata.is_empty() && given.metadata != stored.metadata {
        out.push("metadata".to_string());
    }
    if given.external_id.is_some() && given.external_id != stored.external_id {
        out.push("external_id".to_string());
    }
    out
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
        let Some(rec) = engine.shape(id)? else {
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
    Collection(collection): Collection,
    ApiQuery(q): ApiQuery<ListQuery>,
) -> Result<Json<ShapeList>, ApiError> {
    state.engine().collection_descriptor(&collection)?;
    let limit = page_limit(q.limit)?;
    let after = match q.after.as_deref().filter(|a| !a.is_empty()) {
        None => None,
        Some(a) => Some(a.parse::<ShapeId>().map_err(|_| {
            ApiError::InvalidParameter(format!("`after` is not a shape id: `{}`", truncate(a)))
        })?),
    };
    let engine = state.engine().clone();
    blocking(move || {
        let label = q.label.as_deref().filter(|l| !l.is_empty());
        if let Some(x) = q.external_id.as_deref() {
            // One shape or none; `label` and `after` still apply to it.
            let found = engine.store().shape_by_external_id(&collection, x);
            let rec = match found.map_err(ApiError::from)? {
                Some(id) => engine.shape(id)?,
                None => None,
            };
            let rec = rec.filter(|r| {
                label.is_none_or(|l| r.label.as_deref() == Some(l))
                    && after.is_none_or(|a| r.id > a)
            });
            let items =
                rec.into_iter().map(|r| view(&engine, r, false)).collect::<Result<_, _>>()?;
            return Ok(Json(ShapeList { items, next: None }));
        }
        let recs = engine
            .store()
            .list_shapes(Some(&collection), after, limit, label)
            .map_err(ApiError::from)?;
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
    security((), ("bearer" = []), ("api_key" = [])),
    responses((status = 204), (status = 401, body = ErrorBody), (status = 403, body = ErrorBody), (status = 404, body = ErrorBody))
)]
pub(crate) async fn delete_shape(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<StatusCode, ApiError> {
    let id = parse_shape_id(&id)?;
    let engine = state.engine().clone();
    let existed = blocking(move || engine.delete(id).map_err(ApiError::from)).await?;
    if !existed {
        return Err(ApiError::NotFound(format!("no shape `{id}`")));
    }
    state.engine().store().flush_async().await.map_err(ApiError::from)?;
    Ok(StatusCode::NO_CONTENT)
}

/// Edit a shape's name, label or metadata: a JSON merge patch (RFC 7396; a field left out
/// stays, `null` removes it, `metadata` merges key by key). Nothing is recomputed. Answers the
/// shape as it is now.
#[utoipa::path(
    patch, path = "/v1/shapes/{id}", tag = "shapes",
    params(("id" = String, Path, description = "Shape id")),
    request_body(content(
        (ShapePatch = "application/merge-patch+json"),
        (ShapePatch = "application/json"),
    )),
    security((), ("bearer" = []), ("api_key" = [])),
    responses((status = 200, body = ShapeView), (status = 400, description = "Not JSON", body = ErrorBody),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
        (status = 404, body = ErrorBody), (status = 413, body = ErrorBody),
        (status = 415, description = "Not a JSON body", body = ErrorBody),
        (status = 422, description = "Unknown field, wrong type, or over the limits", body = ErrorBody))
)]
pub(crate) async fn patch_shape(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    ApiJson(patch): ApiJson<ShapePatch>,
) -> Result<Json<ShapeView>, ApiError> {
    let id = parse_shape_id(&id)?;
    let edit = ShapeEdit {
        name: patch.name.map(|n| check_text("name", n)).transpose()?,
        label: patch.label.map(|l| check_text("label", l)).transpose()?,
        metadata: patch.metadata,
    };
    let engine = state.engine().clone();
    let rec = {
        let e = engine.clone();
        blocking(move || Ok(e.edit(id, &edit)?)).await?
    };
    engine.store().flush_async().await.map_err(ApiError::from)?;
    blocking(move || view(&engine, rec, true).map(Json)).await
}

/// Queue a failed shape again: a new job under its descriptor id (`202`, the job; its
/// `Location` is the job). Only a failed shape can be retried (`409` otherwise).
#[utoipa::path(
    post, path = "/v1/shapes/{id}/retry", tag = "shapes",
    params(("id" = String, Path, description = "Shape id")),
    security((), ("bearer" = []), ("api_key" = [])),
    responses((status = 202, description = "Queued again", body = JobView),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 409, description = "The shape has not failed", body = ErrorBody),
        (status = 503, description = "Queue full (Retry-After), or shutting down", body = ErrorBody),
        (status = 507, description = "Too little free disk space", body = ErrorBody))
)]
pub(crate) async fn retry(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Response, ApiError> {
    let id = parse_shape_id(&id)?;
    let engine = state.engine().clone();
    let depth = {
        let e = engine.clone();
        blocking(move || e.queue().depth().map_err(ApiError::from)).await?
    };
    if depth >= state.config().workers.max_queue_depth {
        return Err(ApiError::QueueFull {
            depth,
            retry_after_secs: state.config().workers.retry_after_secs,
        });
    }
    let job_id = {
        let e = engine.clone();
        blocking(move || Ok(e.retry(id)?)).await?
    };
    engine.store().flush_async().await.map_err(ApiError::from)?;
    let job = blocking(move || {
        let job = engine
            .queue()
            .job(job_id)
            .map_err(ApiError::from)?
            .ok_or_else(|| ApiError::NotFound(format!("no job `{job_id}`")))?;
        Ok(crate::routes::jobs::view_of(&engine, job))
    })
    .await?;
    let location = state.url(&format!("/v1/jobs/{job_id}"));
    Ok((StatusCode::ACCEPTED, [(header::LOCATION, location)], Json(job)).into_response())
}

/// The stored mesh: the cleaned geometry as OFF (`model/x-off`; what the descriptor was
/// computed from: the upload's format, as read, is the shape's `format`). A point cloud is an
/// OFF without faces.
#[utoipa::path(
    get, path = "/v1/shapes/{id}/mesh", tag = "shapes",
    params(("id" = String, Path, description = "Shape id")),
    responses((status = 200, description = "The mesh as OFF", content_type = "model/x-off", body = Vec<u8>),
        (status = 404, body = ErrorBody))
)]
pub(crate) async fn mesh(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Response, ApiError> {
    let id = parse_shape_id(&id)?;
    let engine = state.engine().clone();
    let (bytes, file) = blocking(move || {
        let rec = load_shape(&engine, id)?;
        let bytes = engine.store().mesh_blob(&rec.mesh_hash).map_err(ApiError::from)?;
        Ok((bytes, format!("{id}.off")))
    })
    .await?;
    let disposition = format!("attachment; filename=\"{file}\"");
    Ok((
        [
            (header::CONTENT_TYPE, "model/x-off".to_string()),
            (header::CONTENT_DISPOSITION, disposition),
        ],
        bytes,
    )
        .into_response())
}

/// The k nearest stored shapes of a ready shape (itself excluded).
#[utoipa::path(
    get, path = "/v1/shapes/{id}/similar", tag = "search",
    params(("id" = String, Path, description = "Shape id"), KQuery, crate::dto::LabelParam),
    responses((status = 200, body = SimilarResponse), (status = 404, body = ErrorBody),
        (status = 409, description = "Not ready", body = ErrorBody), (status = 422, body = ErrorBody))
)]
pub(crate) async fn similar(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
    ApiQuery(q): ApiQuery<KQuery>,
    RawQuery(raw): RawQuery,
) -> Result<Json<SimilarResponse>, ApiError> {
    let id = parse_shape_id(&id)?;
    let k = check_k(&state, q.k)?;
    let filter = HitFilter { exact: q.exact.unwrap_or(false), ..label_filter(raw.as_deref())? };
    let (filter, _waited) = while_waited(filter);
    let engine = state.engine().clone();
    blocking(move || {
        let (descriptor_id, answer) = engine.similar_where(id, k, &filter)?;
        Ok(Json(SimilarResponse {
            query: Some(id.to_string()),
            descriptor_id,
            k,
            hits: answer.hits.into_iter().map(Into::into).collect(),
            search: answer.path.as_str().to_string(),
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
                status_of(&engine, &rec).0.as_str()
            )));
        }
        let d = engine
            .store()
            .descriptor(id, &rec.descriptor_id)
            .map_err(ApiError::from)?
            .ok_or_else(|| ApiError::Conflict(format!("shape `{id}` has no descriptor")))?;
        let Some(field) = d.field else {
            return Err(ApiError::Conflict(format!(
                "descriptor `{}` has no per-vertex field",
                rec.descriptor_id
            )));
        };
        let bytes = engine.store().mesh_blob(&rec.mesh_hash).map_err(ApiError::from)?;
        let geometry = read_canonical(&bytes, engine.limits())
            .map_err(|e| ApiError::internal(anyhow::anyhow!("stored mesh of {id} invalid: {e}")))?;
        if field.len() != geometry.n_vertices() {
            return Err(ApiError::internal(anyhow::anyhow!(
                "field of {id} has {} values for {} vertices",
                field.len(),
                geometry.n_vertices()
            )));
        }
        let positions = geometry.positions().iter().flatten().map(|&c| c as f32).collect();
        let faces = geometry.faces().iter().flatten().copied().collect();
        Ok(Json(FieldView {
            shape_id: id.to_string(),
            descriptor_id: rec.descriptor_id,
            n_vertices: geometry.n_vertices(),
            n_faces: geometry.n_faces(),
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
}
