//! `GET /v1/openapi.json`: the OpenAPI 3.1 document of this API (utoipa).

use axum::extract::State;
use axum::routing::get;
use axum::{Json, Router};
use utoipa::OpenApi;

use crate::state::AppState;

/// The OpenAPI document, generated from the handlers' annotations.
#[derive(OpenApi)]
#[openapi(
    info(title = "tdsearch", description = "Temperature Distribution shape descriptors and similar-shape retrieval"),
    paths(
        crate::routes::shapes::upload,
        crate::routes::shapes::list_shapes,
        crate::routes::shapes::get_shape,
        crate::routes::shapes::delete_shape,
        crate::routes::shapes::similar,
        crate::routes::shapes::field,
        crate::routes::search::search,
        crate::routes::jobs::get_job,
        crate::routes::health::healthz,
        crate::routes::health::readyz,
        crate::routes::health::metrics_text,
        openapi_json,
    ),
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

/// The routes of this module.
pub(crate) fn router() -> Router<AppState> {
    Router::new().route("/v1/openapi.json", get(openapi_json))
}

/// This document.
#[utoipa::path(get, path = "/v1/openapi.json", tag = "health",
    responses((status = 200, description = "OpenAPI 3.1 document", content_type = "application/json")))]
#[allow(clippy::unused_async)] // an axum handler
pub(crate) async fn openapi_json(State(state): State<AppState>) -> Json<utoipa::openapi::OpenApi> {
    let mut doc = ApiDoc::openapi();
    let base = &state.config().server.base_path;
    if !base.is_empty() {
        doc.servers = Some(vec![utoipa::openapi::Server::new(base.clone())]);
    }
    Json(doc)
}
