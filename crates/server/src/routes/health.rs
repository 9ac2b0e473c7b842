//! `GET /healthz`, `GET /readyz`, `GET /metrics`.

use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::IntoResponse;
use axum::Json;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::dto::Readiness;
use crate::routes::extract::blocking;
use crate::state::AppState;

/// The routes of this module.
pub(crate) fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(healthz))
        .routes(routes!(readyz))
        .routes(routes!(metrics_text))
}

/// Liveness: the process answers.
#[utoipa::path(get, path = "/healthz", tag = "health", responses((status = 200, description = "Alive")))]
#[allow(clippy::unused_async)] // an axum handler
pub(crate) async fn healthz() -> Json<serde_json::Value> {
    Json(serde_json::json!({"status": "ok"}))
}

/// Readiness: the store answers, the index is loaded, the queue is below its bound, the
/// data directory has `store.min_free_bytes` free, and a read replica has caught up with the
/// primary's feed once since it started (`replica` then says how far it trails).
#[utoipa::path(get, path = "/readyz", tag = "health",
    responses((status = 200, body = Readiness), (status = 503, body = Readiness)))]
pub(crate) async fn readyz(State(state): State<AppState>) -> impl IntoResponse {
    let engine = state.engine().clone();
    let max_queue_depth = state.config().workers.max_queue_depth;
    let stopping = state.shutdown().is_cancelled();
    let s = state.clone();
    let r = blocking(move || {
        let (disk_ok, disk_free_bytes) = s.disk_ok();
        let depth = engine.queue().depth();
        let store = engine.store().shape_count().is_ok() && depth.is_ok();
        let queue_depth = depth.unwrap_or(0);
        let index_loaded = engine.index_loaded();
        let indexed = engine.indexed(engine.spec_id());
        let replica = engine.replica_status().map(|r| crate::dto::ReplicaView {
            position: r.position,
            behind: r.behind,
            lag_ms: r.lag_ms,
            last_apply_lag_ms: r.last_apply_lag_ms,
            applied: r.applied,
            caught_up: r.caught_up,
            primary: s.primary_url(),
            last_error: r.last_error,
        });
        let following = replica.as_ref().is_none_or(|r| r.caught_up);
        let ready = store
            && index_loaded
            && queue_depth < max_queue_depth
            && !stopping
            && disk_ok
            && following;
        Ok(Readiness {
            ready,
            store,
            index_loaded,
            queue_depth,
            max_queue_depth,
            indexed,
            disk_ok,
            disk_free_bytes,
            replica,
        })
    })
    .await;
    match r {
        Ok(r) => {
            let code = if r.ready { StatusCode::OK } else { StatusCode::SERVICE_UNAVAILABLE };
            (code, Json(r)).into_response()
        }
        Err(e) => e.into_response(),
    }
}

/// Prometheus text format: queue depth, jobs done and failed, descriptor time histogram,
/// request latencies by route.
#[utoipa::path(get, path = "/metrics", tag = "health",
    responses((status = 200, description = "Prometheus text exposition", content_type = "text/plain")))]
pub(crate) async fn metrics_text(State(state): State<AppState>) -> impl IntoResponse {
    let engine = state.engine().clone();
    let depth = blocking(move || {
        Ok((engine.queue().depth().unwrap_or(0), engine.indexed(engine.spec_id())))
    })
    .await;
    if let Ok((depth, indexed)) = depth {
        metrics::gauge!("tdsearch_queue_depth").set(depth as f64);
        metrics::gauge!("tdsearch_index_vectors").set(indexed as f64);
    }
    let handle = state.metrics();
    handle.run_upkeep();
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], handle.render())
}
