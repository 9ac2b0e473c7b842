//! `GET /v1/openapi.json`: the OpenAPI 3.1 document of this API (utoipa).

use std::sync::Arc;

use axum::{Extension, Json};
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::state::AppState;

/// The document's frame: info, shared schemas and tags. The paths are not listed here: each
/// route module registers its handlers with `routes!` where it declares them, so the document
/// cannot drift from the router ([`document`]).
#[derive(OpenApi)]
#[openapi(
    info(title = "tdsearch", description = "Temperature Distribution shape descriptors and similar-shape retrieval"),
    components(schemas(
        crate::dto::ShapeView, crate::dto::DescriptorView, crate::dto::UploadResponse,
        crate::dto::ShapeList, crate::dto::Hit, crate::dto::SimilarResponse,
        crate::dto::DescriptorQuery, crate::dto::JobView, crate::dto::FieldView,
        crate::dto::Readiness, crate::dto::ShapeState, crate::dto::JobStatus, crate::error::ErrorBody, crate::error::ErrorDetail,
    )),
    tags(
        (name = "shapes", description = "Upload, list, read and delete shapes"),
        (name = "search", description = "k nearest neighbours by L2 distance between descriptors"),
        (name = "jobs", description = "Descriptor jobs"),
        (name = "health", description = "Liveness, readiness, metrics"),
    )
)]
pub struct ApiDoc;

/// Every API route with its OpenAPI path, under the document's frame.
pub(crate) fn api_routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .merge(crate::routes::shapes::router())
        .merge(crate::routes::search::router())
        .merge(crate::routes::jobs::router())
        .merge(crate::routes::health::router())
        .routes(routes!(openapi_json))
}

/// The OpenAPI document of every route the server serves (without a base path).
#[must_use]
pub fn document() -> utoipa::openapi::OpenApi {
    api_routes().split_for_parts().1
}

/// The document served by `GET /v1/openapi.json`, built once with the router.
#[derive(Clone)]
pub(crate) struct ServedDocument(pub(crate) Arc<utoipa::openapi::OpenApi>);

/// This document.
#[utoipa::path(get, path = "/v1/openapi.json", tag = "health",
    responses((status = 200, description = "OpenAPI 3.1 document", content_type = "application/json")))]
#[allow(clippy::unused_async)] // an axum handler
pub(crate) async fn openapi_json(
    Extension(ServedDocument(doc)): Extension<ServedDocument>,
) -> Json<utoipa::openapi::OpenApi> {
    Json((*doc).clone())
}
