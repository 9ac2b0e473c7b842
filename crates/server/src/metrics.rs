//! Prometheus metrics: one process-wide recorder, request latency middleware.

use std::sync::{Arc, OnceLock};
use std::time::Instant;

use axum::extract::{MatchedPath, Request, State};
use axum::middleware::Next;
use axum::response::Response;
use metrics_exporter_prometheus::{Matcher, PrometheusBuilder, PrometheusHandle};

use crate::contract::Contract;

/// Histogram buckets (seconds) for request latencies and descriptor times.
const SECONDS_BUCKETS: &[f64] = &[
    0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0,
    60.0, 120.0,
];

/// The process-wide Prometheus handle (the recorder is installed on first use). If another
/// recorder was installed first, a detached handle is returned and renders nothing.
pub(crate) fn handle() -> PrometheusHandle {
    static HANDLE: OnceLock<PrometheusHandle> = OnceLock::new();
    HANDLE
        .get_or_init(|| {
            let builder = PrometheusBuilder::new()
                .set_buckets_for_metric(Matcher::Suffix("_seconds".to_string()), SECONDS_BUCKETS)
                .unwrap_or_else(|_| PrometheusBuilder::new());
            let recorder = builder.build_recorder();
            let handle = recorder.handle();
            if metrics::set_global_recorder(recorder).is_err() {
                tracing::warn!("a metrics recorder was already installed; /metrics will be empty");
            }
            describe();
            handle
        })
        .clone()
}

fn describe() {
    metrics::describe_gauge!("tdsearch_queue_depth", "Pending descriptor jobs");
    metrics::describe_gauge!("tdsearch_index_vectors", "Vectors in the configured index");
    metrics::describe_gauge!(
        "tdsearch_warm_start",
        "1 if this process read its shapes and vectors from the last clean shutdown's warm-start file, 0 if from the store"
    );
    metrics::describe_histogram!(
        "tdsearch_exact_batch_queries",
        "Searches that shared one exact scan (batches of 2 or more)"
    );
    metrics::describe_counter!(
        "tdsearch_exact_batch_rescans_total",
        "Searches of a shared exact scan that the rounding bound sent to a scan of their own"
    );
    metrics::describe_counter!(
        "tdsearch_searches_abandoned_total",
        "Searches not run because their request was dropped (client gone, timeout) before their turn"
    );
    metrics::describe_counter!("tdsearch_jobs_completed_total", "Descriptor jobs completed");
    metrics::describe_counter!("tdsearch_jobs_failed_total", "Descriptor jobs failed");
    metrics::describe_histogram!(
        "tdsearch_descriptor_seconds",
        metrics::Unit::Seconds,
        "Time to compute one descriptor"
    );
    metrics::describe_counter!("tdsearch_http_requests_total", "HTTP requests by route and status");
    metrics::describe_counter!(
        "tdsearch_http_undocumented_responses_total",
        "Responses whose status the OpenAPI document does not declare for their route (should stay absent)"
    );
    metrics::describe_histogram!(
        "tdsearch_http_request_duration_seconds",
        metrics::Unit::Seconds,
        "HTTP request latency by route"
    );
}

/// Middleware recording each request's latency and status under its route template, and
/// every response the OpenAPI document does not declare ([`Contract`]).
pub(crate) async fn track_requests(
    State(contract): State<Arc<Contract>>,
    req: Request,
    next: Next,
) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_string(), |p| p.as_str().to_string());
    let method = req.method().to_string();
    let start = Instant::now();
    let response = next.run(req).await;
    let secs = start.elapsed().as_secs_f64();
    let code = response.status().as_u16();
    if route != "unmatched" && !contract.declares(&method, &route, code) {
        tracing::warn!(%method, %route, status = code, "response not declared in the OpenAPI document");
        metrics::counter!("tdsearch_http_undocumented_responses_total", "method" => method.clone(), "route" => route.clone(), "status" => code.to_string())
            .increment(1);
    }
    let status = code.to_string();
    metrics::histogram!("tdsearch_http_request_duration_seconds", "method" => method.clone(), "route" => route.clone())
        .record(secs);
    metrics::counter!("tdsearch_http_requests_total", "method" => method, "route" => route, "status" => status)
        .increment(1);
    response
}
