//! `POST /v1/search`: nearest stored shapes of a mesh that is not stored, or of a descriptor.

use axum::extract::{FromRequest, RawQuery, Request, State};
use axum::http::{header, HeaderMap};
use axum::Json;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use tdsearch_engine::{prepare_mesh, HitFilter};

use crate::dto::{DescriptorQuery, KQuery, SimilarResponse, UploadQuery};
use crate::error::{ApiError, ApiJson, ApiQuery, ErrorBody};
use crate::routes::extract::{blocking, check_k, label_filter, read_mesh_body, MeshUpload};
use crate::state::AppState;

/// The routes of this module.
pub(crate) fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(search))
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
    let (descriptor_id, values, computed) = if is_json {
        let ApiJson(body) = ApiJson::<DescriptorQuery>::from_request(req, &state).await?;
        let dim = tdsearch_descriptor::DIM;
        if body.descriptor.len() != dim {
            return Err(ApiError::InvalidParameter(format!(
                "`descriptor` has {} values; expected {dim}",
                body.descriptor.len()
            )));
        }
        if body.descriptor.iter().any(|v| !v.is_finite()) {
            return Err(ApiError::InvalidParameter("`descriptor` values must be finite".into()));
        }
        let id = body.descriptor_id.unwrap_or_else(|| engine.spec_id().to_string());
        (id, body.descriptor, false)
    } else {
        let uq = UploadQuery { format: q.format.clone(), ..UploadQuery::default() };
        let MeshUpload { bytes, hint, .. } = read_mesh_body(&state, &uq, &headers, req).await?;
        let permit = state.cpu_permit().await?;
        let e = engine.clone();
        let values = blocking(move || {
            let _permit = permit;
            let prepared = prepare_mesh(&bytes, hint, e.limits())?;
            Ok(e.describe(&prepared.geometry)?.values)
        })
        .await?;
        (engine.spec_id().to_string(), values, true)
    };
    let id = descriptor_id.clone();
    let query = computed.then(|| values.clone());
    let answer = blocking(move || Ok(engine.search_where(&id, &values, k, None, &filter)?)).await?;
    let hits = answer.hits.into_iter().map(Into::into).collect();
    let search = answer.path.as_str().to_string();
    Ok(Json(SimilarResponse { query: None, descriptor_id, k, hits, search, descriptor: query }))
}
