//! `POST /v1/search`: nearest stored shapes of a mesh that is not stored, or of a descriptor.

use axum::extract::{FromRequest, RawQuery, Request, State};
use axum::http::{header, HeaderMap};
use axum::Json;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use tdsearch_engine::{prepare_mesh, HitFilter};

use crate::dto::{
    BatchSearchRequest, BatchSearchResponse, BatchSearchResult, DescriptorQuery, KQuery,
    SimilarResponse, UploadQuery,
};
use crate::error::{ApiError, ApiJson, ApiQuery, ErrorBody, ErrorDetail};
use crate::routes::extract::{
    blocking, check_k, check_labels, label_filter, parse_shape_id, read_mesh_body, truncate,
    while_waited, Collection, MeshUpload,
};
use crate::state::AppState;

/// The routes of this module.
pub(crate) fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(search)).routes(routes!(search_batch))
}

/// The k nearest stored shapes of a query that is not stored: a mesh body (computed with the
/// configured descriptor and returned as `descriptor`; nothing is stored) or JSON
/// `{"descriptor": [128 numbers]}`.
/// A read: no API key needed.
#[utoipa::path(
    post, path = "/v1/search", tag = "search", params(KQuery, crate::dto::LabelParam),
    request_body(
        description = "JSON `{\"descriptor\": [128 numbers]}`, or a mesh body as for `POST /v1/shapes` (computed with the configured descriptor, not stored)",
        content(
            (DescriptorQuery = "application/json"),
            (Vec<u8> = "application/octet-stream"),
            (Vec<u8> = "model/x-ply"),
            (Vec<u8> = "model/x-off"),
            (Vec<u8> = "model/obj"),
            (Vec<u8> = "model/stl"),
            (Vec<u8> = "model/gltf+json"),
            (Vec<u8> = "model/gltf-binary"),
        )),
    responses((status = 200, body = SimilarResponse), (status = 400, body = ErrorBody),
        (status = 413, body = ErrorBody), (status = 415, body = ErrorBody), (status = 422, body = ErrorBody))
)]
pub(crate) async fn search(
    State(state): State<AppState>,
    Collection(collection): Collection,
    ApiQuery(q): ApiQuery<KQuery>,
    RawQuery(raw): RawQuery,
    headers: HeaderMap,
    req: Request,
) -> Result<Json<SimilarResponse>, ApiError> {
    let k = check_k(&state, q.k)?;
    let filter = HitFilter { exact: q.exact.unwrap_or(false), ..label_filter(raw.as_deref())? };
    let is_json = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|ct| ct.trim().to_ascii_lowercase().starts_with("application/json"));
    let engine = state.engine().clone();
    let own = engine.collection_descriptor(&collection)?;
    let (descriptor_id, values, computed) = if is_json {
        let ApiJson(body) = ApiJson::<DescriptorQuery>::from_request(req, &state).await?;
        check_descriptor(&body.descriptor)?;
        (scoped_descriptor_id(&collection, &own, body.descriptor_id)?, body.descriptor, false)
    } else {
        let uq = UploadQuery { format: q.format.clone(), ..UploadQuery::default() };
        let MeshUpload { bytes, hint, .. } = read_mesh_body(&state, &uq, &headers, req).await?;
        let permit = state.cpu_permit().await?;
        let e = engine.clone();
        let c = collection.clone();
        let values = blocking(move || {
            let _permit = permit;
            let prepared = prepare_mesh(&bytes, hint, e.limits())?;
            Ok(e.describe_in(&c, &prepared.geometry)?.values)
        })
        .await?;
        (own, values, true)
    };
    let id = descriptor_id.clone();
    let query = computed.then(|| values.clone());
    let (filter, _waited) = while_waited(filter);
    let answer =
        blocking(move || Ok(engine.search_where(&collection, &id, &values, k, None, &filter)?))
            .await?;
    let hits = answer.hits.into_iter().map(Into::into).collect();
    let search = answer.path.as_str().to_string();
    Ok(Json(SimilarResponse { query: None, descriptor_id, k, hits, search, descriptor: query }))
}

/// The descriptor id a vector query of a collection is compared under: the one it gives, or the
/// collection's. The default collection also answers the ids of its older descriptors (before a
/// reindex); any other collection has one descriptor, and another id is a mistake (422).
fn scoped_descriptor_id(
    collection: &str,
    own: &str,
    given: Option<String>,
) -> Result<String, ApiError> {
    match given {
        None => Ok(own.to_owned()),
        Some(d) if d == own || collection == tdsearch_store::DEFAULT_COLLECTION => Ok(d),
        Some(d) => Err(ApiError::InvalidParameter(format!(
            "collection `{collection}` is described with `{own}`, not `{}`",
            truncate(&d)
        ))),
    }
}

fn check_descriptor(values: &[f32]) -> Result<(), ApiError> {
    let dim = tdsearch_descriptor::DIM;
    if values.len() != dim {
        return Err(ApiError::InvalidParameter(format!(
            "`descriptor` has {} values; expected {dim}",
            values.len()
        )));
    }
    if values.iter().any(|v| !v.is_finite()) {
        return Err(ApiError::InvalidParameter("`descriptor` values must be finite".into()));
    }
    Ok(())
}

/// Most queries in one `POST /v1/search/batch`.
const MAX_BATCH_QUERIES: usize = 256;

/// Many searches in one request: each query is a stored shape's id (its neighbours, as
/// `/similar`) or a descriptor (as `/search` with JSON), with one `k`, label filter and
/// `exact` for all. Answers come in the order of the queries, each with the status it would
/// have had alone. Queries of one descriptor id answered by the exact scan share one pass
/// over the vectors. A read: no API key needed.
#[utoipa::path(
    post, path = "/v1/search/batch", tag = "search",
    request_body(content = BatchSearchRequest, content_type = "application/json"),
    responses((status = 200, body = BatchSearchResponse), (status = 400, body = ErrorBody),
        (status = 413, body = ErrorBody), (status = 415, body = ErrorBody), (status = 422, body = ErrorBody))
)]
pub(crate) async fn search_batch(
    State(state): State<AppState>,
    Collection(collection): Collection,
    ApiJson(body): ApiJson<BatchSearchRequest>,
) -> Result<Json<BatchSearchResponse>, ApiError> {
    let k = check_k(&state, body.k)?;
    if body.queries.is_empty() || body.queries.len() > MAX_BATCH_QUERIES {
        return Err(ApiError::InvalidParameter(format!(
            "`queries` must hold 1 to {MAX_BATCH_QUERIES} queries"
        )));
    }
    let filter =
        HitFilter { labels: check_labels(body.labels)?, exact: body.exact, ..HitFilter::default() };
    let engine = state.engine().clone();
    let own = engine.collection_descriptor(&collection)?;
    let vector_id = scoped_descriptor_id(&collection, &own, body.descriptor_id)?;
    let permit = state.cpu_permit().await?;
    let (filter, _waited) = while_waited(filter);
    let results = blocking(move || {
        let _permit = permit;
        // Each query's descriptor id and vector, or why it has none.
        let mut slots: Vec<Result<Resolved, ApiError>> = Vec::with_capacity(body.queries.len());
        for q in body.queries {
            slots.push(match (q.shape_id, q.descriptor) {
                (Some(id), None) => parse_shape_id(&id).and_then(|id| {
                    let (d, v) = engine.query_of(id)?;
                    // A stored query shape is searched among the shapes of its collection,
                    // as `/similar` is: the batch's own collection.
                    let theirs = engine.collection_of(id)?;
                    if theirs != collection {
                        return Err(ApiError::InvalidParameter(format!(
                            "shape `{id}` is in collection `{theirs}`, not `{collection}`"
                        )));
                    }
                    Ok((d, v, Some(id)))
                }),
                (None, Some(v)) => check_descriptor(&v).map(|()| (vector_id.clone(), v, None)),
                _ => Err(ApiError::InvalidParameter(
                    "each query has exactly one of `shape_id` and `descriptor`".into(),
                )),
            });
        }
        // One batched search per descriptor id.
        let mut answers: Vec<Option<BatchSearchResult>> = (0..slots.len()).map(|_| None).collect();
        let mut groups: std::collections::BTreeMap<String, Vec<usize>> = Default::default();
        for (i, slot) in slots.iter().enumerate() {
            if let Ok((d, _, _)) = slot {
                groups.entry(d.clone()).or_default().push(i);
            }
        }
        for (descriptor_id, members) in groups {
            let queries: Vec<(Vec<f32>, Option<tdsearch_store::ShapeId>)> = members
                .iter()
                .map(|&i| match &slots[i] {
                    Ok((_, v, ex)) => (v.clone(), *ex),
                    Err(_) => unreachable!("only answerable queries are grouped"),
                })
                .collect();
            match engine.search_many(&collection, &descriptor_id, &queries, k, &filter) {
                Ok(found) => {
                    for (&i, answer) in members.iter().zip(found) {
                        let result = SimilarResponse {
                            query: queries_shape(&slots[i]),
                            descriptor_id: descriptor_id.clone(),
                            k,
                            hits: answer.hits.into_iter().map(Into::into).collect(),
                            search: answer.path.as_str().to_string(),
                            descriptor: None,
                        };
                        answers[i] = Some(BatchSearchResult {
                            status: 200,
                            result: Some(result),
                            error: None,
                        });
                    }
                }
                Err(e) => {
                    let failure = failed(&ApiError::from(e));
                    for &i in &members {
                        answers[i] = Some(failure.clone());
                    }
                }
            }
        }
        Ok(slots
            .into_iter()
            .zip(answers)
            .map(|(slot, answer)| match (slot, answer) {
                (Err(e), _) => failed(&e),
                (Ok(_), Some(a)) => a,
                (Ok(_), None) => failed(&ApiError::internal(anyhow::anyhow!("query not answered"))),
            })
            .collect())
    })
    .await?;
    Ok(Json(BatchSearchResponse { results }))
}

/// The result of a query that has no answer.
fn failed(e: &ApiError) -> BatchSearchResult {
    let (status, code) = e.status_and_code();
    if matches!(e, ApiError::Internal(_)) {
        tracing::error!(error = ?e, "batch search: a query failed");
    }
    BatchSearchResult {
        status: status.as_u16(),
        result: None,
        error: Some(ErrorDetail { code: code.to_string(), message: e.public_message() }),
    }
}

/// A batch query resolved to its descriptor id, vector and the shape it excludes (its own).
type Resolved = (String, Vec<f32>, Option<tdsearch_store::ShapeId>);

fn queries_shape(slot: &Result<Resolved, ApiError>) -> Option<String> {
    slot.as_ref().ok().and_then(|(_, _, ex)| ex.map(|id| id.to_string()))
}
