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
        crate::dto::UploadForm, crate::dto::JobList, crate::dto::CollectionView,
        crate::dto::CollectionList, crate::dto::NewCollection,
    )),
    modifiers(&SecuritySchemes),
    tags(
        (name = "shapes", description = "Upload, list, read and delete shapes"),
        (name = "collections", description = "Named sets of shapes with their own descriptor, searched on their own"),
        (name = "search", description = "k nearest neighbours by L2 distance between descriptors"),
        (name = "jobs", description = "Descriptor jobs"),
        (name = "health", description = "Liveness, readiness, metrics"),
        (name = "operations", description = "Snapshots of the whole service (admin)"),
    )
)]
pub struct ApiDoc;

/// The two ways to send an API key (`server.api_keys`, `write_keys`, `read_keys`; without
/// configured keys every route is open, which each operation's `security` lists as the empty
/// requirement `{}`).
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
/// An error answer with the JSON error body.
pub(crate) fn error(description: &str) -> utoipa::openapi::Response {
    ResponseBuilder::new()
        .description(description)
        .content(
            "application/json",
            ContentBuilder::new().schema(Some(Ref::from_schema_name("ErrorBody"))).build(),
        )
        .build()
}

fn add_common_responses(doc: &mut utoipa::openapi::OpenApi) {
    for item in doc.paths.paths.values_mut() {
        for op in [&mut item.get, &mut item.post, &mut item.put, &mut item.patch, &mut item.delete]
            .into_iter()
            .flatten()
        {
            let responses = &mut op.responses.responses;
            responses.entry("408".into()).or_insert_with(|| {
                error("The request (or its body) took longer than the server allows").into()
            });
            // The body layers judge every request of a served method, whether or not its
            // operation reads a body: a declared `Content-Length` over the limit, or a
            // `Content-Encoding` other than gzip, is answered before the handler.
            responses.entry("413".into()).or_insert_with(|| {
                error("The body (or its declared length) is larger than the server allows").into()
            });
            responses.entry("415".into()).or_insert_with(|| {
                error("The body's Content-Encoding is not one the server decodes (gzip)").into()
            });
        }
    }
}

/// Security requirements and the 401/403/429 answers of every operation (and the 421 of a
/// read replica to a write, [`crate::access::primary_only`]), from the rule the
/// access middleware applies ([`crate::access::rule_of`]): an open route has none; any other
/// may need a key (the empty requirement `{}` first: without configured keys, or for a read
/// with `server.read_access = "open"`, none is needed); a rate-limited one may answer 429.
fn add_access(doc: &mut utoipa::openapi::OpenApi) {
    use utoipa::openapi::security::SecurityRequirement;
    for (path, item) in &mut doc.paths.paths {
        for (method, op) in [
            (axum::http::Method::GET, &mut item.get),
            (axum::http::Method::POST, &mut item.post),
            (axum::http::Method::PUT, &mut item.put),
            (axum::http::Method::PATCH, &mut item.patch),
            (axum::http::Method::DELETE, &mut item.delete),
        ] {
            let Some(op) = op else { continue };
            let rule = crate::access::rule_of(&method, path);
            let Some(scope) = rule.scope else {
                op.security = None;
                continue;
            };
            let no_scopes: [&str; 0] = [];
            op.security = Some(vec![
                SecurityRequirement::default(),
                SecurityRequirement::new("bearer", no_scopes),
                SecurityRequirement::new("api_key", no_scopes),
            ]);
            let responses = &mut op.responses.responses;
            responses.entry("401".into()).or_insert_with(|| {
                error(&format!("An API key with the `{}` scope is needed", scope.as_str())).into()
            });
            responses
                .entry("403".into())
                .or_insert_with(|| error("The API key is not valid, or lacks the scope").into());
            if rule.rate.is_some() {
                responses.entry("429".into()).or_insert_with(|| {
                    error("Over this client's rate limit (`[rate_limit]`); Retry-After").into()
                });
            }
            if crate::access::primary_only(&method, path) {
                responses.entry("421".into()).or_insert_with(|| {
                    error("This server is a read replica (`queue.follow`): send it to the primary")
                        .into()
                });
            }
        }
    }
}

/// The router of every API route and its finished document.
pub(crate) fn api() -> (axum::Router<AppState>, utoipa::openapi::OpenApi) {
    let (router, mut doc) = api_routes().split_for_parts();
    crate::routes::collections::scoped_paths(&mut doc);
    add_common_responses(&mut doc);
    add_access(&mut doc);
    (router, doc)
}

/// Every API route with its OpenAPI path, under the document's frame.
fn api_routes() -> OpenApiRouter<AppState> {
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .merge(crate::routes::shapes::router())
        .merge(crate::routes::collections::router())
        .merge(crate::routes::search::router())
        .merge(crate::routes::jobs::router())
        .merge(crate::routes::snapshots::router())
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
