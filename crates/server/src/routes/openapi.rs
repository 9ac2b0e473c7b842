//! `GET /v1/openapi.json`: the OpenAPI 3.1 document of this API (utoipa).

use std::sync::Arc;

use axum::{Extension, Json};
use utoipa::openapi::content::ContentBuilder;
use utoipa::openapi::response::ResponseBuilder;
use utoipa::openapi::security::{ApiKey, ApiKeyValue, HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::openapi::Ref;
use utoipa::{Modify, OpenApi};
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
        crate::dto::UploadForm, crate::dto::JobList,
    )),
    modifiers(&SecuritySchemes),
    tags(
        (name = "shapes", description = "Upload, list, read and delete shapes"),
        (name = "search", description = "k nearest neighbours by L2 distance between descriptors"),
        (name = "jobs", description = "Descriptor jobs"),
        (name = "health", description = "Liveness, readiness, metrics"),
    )
)]
pub struct ApiDoc;

/// The two ways to send an API key (`server.api_keys`; without configured keys every route
/// is open, which the write operations' `security` lists as the empty requirement `{}`).
struct SecuritySchemes;

impl Modify for SecuritySchemes {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        let components = doc.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(
                HttpBuilder::new()
                    .scheme(HttpAuthScheme::Bearer)
                    .description(Some("`Authorization: Bearer KEY`, a key of `server.api_keys`"))
                    .build(),
            ),
        );
        components.add_security_scheme(
            "api_key",
            SecurityScheme::ApiKey(ApiKey::Header(ApiKeyValue::with_description(
                "X-Api-Key",
                "A key of `server.api_keys`",
            ))),
        );
    }
}

/// Responses every operation can give whatever its handler does, added to each operation of
/// the merged document: 408 (`server.request_timeout_secs`, the timeout layer), and for the
/// operations with a request body 413 (`server.max_body_bytes`) and 408 for a body that
/// does not arrive within `server.upload_deadline_secs`.
fn add_common_responses(doc: &mut utoipa::openapi::OpenApi) {
    let error = |description: &str| {
        ResponseBuilder::new()
            .description(description)
            .content(
                "application/json",
                ContentBuilder::new().schema(Some(Ref::from_schema_name("ErrorBody"))).build(),
            )
            .build()
    };
    for item in doc.paths.paths.values_mut() {
        for op in [&mut item.get, &mut item.post, &mut item.put, &mut item.patch, &mut item.delete]
            .into_iter()
            .flatten()
        {
            let responses = &mut op.responses.responses;
            responses.entry("408".into()).or_insert_with(|| {
                error("The request (or its body) took longer than the server allows").into()
            });
            if op.request_body.is_some() {
                responses
                    .entry("413".into())
                    .or_insert_with(|| error("The body is larger than the server allows").into());
            }
        }
    }
}

/// The router of every API route and its finished document.
pub(crate) fn api() -> (axum::Router<AppState>, utoipa::openapi::OpenApi) {
    let (router, mut doc) = api_routes().split_for_parts();
    add_common_responses(&mut doc);
    (router, doc)
}

/// Every API route with its OpenAPI path, under the document's frame.
fn api_routes() -> OpenApiRouter<AppState> {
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
    api().1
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
