//! The HTTP routes; each module owns its `router()`. [`router`] assembles them with the
//! middleware stack.

use std::time::Duration;

use axum::extract::DefaultBodyLimit;
use axum::http::{HeaderName, HeaderValue, Method, StatusCode};
use axum::Router;
use tower::ServiceBuilder;
use tower_http::catch_panic::CatchPanicLayer;
use tower_http::compression::CompressionLayer;
use tower_http::cors::{AllowOrigin, CorsLayer};
use tower_http::decompression::RequestDecompressionLayer;
use tower_http::limit::RequestBodyLimitLayer;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::timeout::{RequestBodyDeadlineLayer, TimeoutLayer};
use tower_http::trace::{DefaultOnResponse, TraceLayer};

use crate::error::ApiError;
use crate::state::AppState;

pub(crate) mod collections;
pub(crate) mod extract;
pub(crate) mod health;
pub(crate) mod jobs;
pub(crate) mod openapi;
pub(crate) mod search;
pub(crate) mod shapes;
pub(crate) mod snapshots;

/// The whole application: every route under `server.base_path`, with request ids, tracing,
/// CORS (configured origins only), compression, the request timeout (408), the body limit
/// (413, also for streamed bodies), the upload deadline, request metrics and the JSON error
/// shape for every error response.
pub fn router(state: AppState) -> Router {
    let cfg = state.config().server.clone();
    let request_id = HeaderName::from_static("x-request-id");
    let cors = (!cfg.cors_origins.is_empty()).then(|| {
        // Config::validate checked every origin, so none is dropped here.
        let origins: Vec<HeaderValue> =
            cfg.cors_origins.iter().filter_map(|o| HeaderValue::from_str(o).ok()).collect();
        let allow = if cfg.cors_origins.iter().any(|o| o == "*") {
            AllowOrigin::any()
        } else {
            AllowOrigin::list(origins)
        };
        CorsLayer::new()
            .allow_origin(allow)
            .allow_methods([Method::GET, Method::POST, Method::PATCH, Method::DELETE])
            .allow_headers([
                axum::http::header::CONTENT_TYPE,
                axum::http::header::AUTHORIZATION,
                HeaderName::from_static("x-api-key"),
            ])
            .expose_headers([axum::http::header::LOCATION, request_id.clone()])
            .max_age(Duration::from_secs(600))
    });
    let (api, mut doc) = openapi::api();
    if !cfg.base_path.is_empty() {
        doc.servers = Some(vec![utoipa::openapi::Server::new(cfg.base_path.clone())]);
    }
    let contract = std::sync::Arc::new(crate::contract::Contract::new(&doc, &cfg.base_path));
    let api = api
        // Keys, scopes and rate limits, by matched route, before any handler or body read.
        .route_layer(axum::middleware::from_fn_with_state(
            (state.clone(), std::sync::Arc::clone(&contract)),
            crate::access::authorize,
        ))
        .layer(axum::Extension(openapi::ServedDocument(std::sync::Arc::new(doc))))
        .layer(
            ServiceBuilder::new()
                .layer(axum::middleware::from_fn_with_state(
                    std::sync::Arc::clone(&contract),
                    crate::metrics::track_requests,
                ))
                .layer(axum::middleware::from_fn_with_state(
                    contract,
                    crate::contract::reject_unserved_methods,
                ))
                .layer(CompressionLayer::new())
                .layer(axum::middleware::from_fn(crate::error::normalize_error_responses))
                .layer(CatchPanicLayer::custom(crate::error::panic_response))
                .layer(TimeoutLayer::with_status_code(
                    StatusCode::REQUEST_TIMEOUT,
                    Duration::from_secs_f64(cfg.request_timeout_secs),
                ))
                // `Content-Encoding: gzip` bodies are inflated here, outside the body limit, so
                // the limit bounds the inflated bytes (no gzip bomb gets past it); another
                // encoding answers 415.
                .layer(RequestDecompressionLayer::new())
                .layer(RequestBodyLimitLayer::new(cfg.max_body_bytes))
                .layer(RequestBodyDeadlineLayer::new(Duration::from_secs_f64(
                    cfg.upload_deadline_secs,
                )))
                .layer(DefaultBodyLimit::max(cfg.max_body_bytes)),
        )
        .with_state(state);
    let app = if cfg.base_path.is_empty() { api } else { Router::new().nest(&cfg.base_path, api) };
    // The page's routes answer errors (a 405 for a wrong method) in the same JSON shape.
    let web = crate::web::router(&cfg.base_path)
        .layer(axum::middleware::from_fn(crate::error::normalize_error_responses));
    app.merge(web)
        .fallback(|| async { ApiError::NotFound("no such route".into()) })
        .layer(
        ServiceBuilder::new()
            .layer(SetRequestIdLayer::new(request_id.clone(), MakeRequestUuid))
            .layer(TraceLayer::new_for_http().make_span_with(|req: &axum::http::Request<_>| {
                let id = req
                    .headers()
                    .get("x-request-id")
                    .and_then(|v| v.to_str().ok())
                    .unwrap_or("-")
                    .to_string();
                tracing::info_span!("request", method = %req.method(), uri = %req.uri(), request_id = %id)
            })
            .on_response(DefaultOnResponse::new().level(tracing::Level::INFO)))
            .layer(PropagateRequestIdLayer::new(request_id))
            .option_layer(cors),
    )
}
