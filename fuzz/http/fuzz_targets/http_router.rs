//! Fuzzes the HTTP layer: the real router (every route and the whole middleware stack) over a
//! real store in a temporary directory, workers off, driven with arbitrary methods, paths (the
//! API's templates with known or arbitrary ids), queries, headers and bodies (raw, JSON,
//! multipart, gzip-labelled). Every answer must be one the API promises: no 5xx but 503/507,
//! an error is the JSON error shape, and no response the OpenAPI document does not declare
//! (`tdsearch_http_undocumented_responses_total`, checked every 256 inputs).
#![no_main]

use std::sync::OnceLock;

use axum::body::Body;
use axum::http::{HeaderName, HeaderValue, Method, Request};
use http_body_util::BodyExt;
use libfuzzer_sys::arbitrary::{self, Arbitrary};
use libfuzzer_sys::fuzz_target;
use tower::ServiceExt;

struct Fixture {
    rt: tokio::runtime::Runtime,
    app: axum::Router,
    shape: String,
    job: String,
    _dir: tempfile::TempDir,
}

const OFF: &str = "OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n";

fn fixture() -> &'static Fixture {
    static F: OnceLock<Fixture> = OnceLock::new();
    F.get_or_init(|| {
        let dir = tempfile::tempdir().expect("temp dir");
        let mut config = tdsearch_server::Config::default();
        config.store.data_dir = dir.path().to_path_buf();
        config.store.min_free_bytes = 0;
        config.workers.enabled = false;
        config.server.max_body_bytes = 256 * 1024;
        config.limits.max_vertices = 20_000;
        config.limits.max_faces = 40_000;
        config.server.metrics_access = tdsearch_server::MetricsAccess::Open;
        let engine = tdsearch_engine::Engine::open(&config.engine_options().expect("options"))
            .expect("engine");
        let state = tdsearch_server::AppState::new(
            config,
            engine,
            tokio_util::sync::CancellationToken::new(),
        )
        .expect("state");
        let app = tdsearch_server::router(state);
        let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("rt");
        let (s, v) = rt.block_on(call(
            &app,
            Request::post("/v1/shapes").header("content-type", "model/x-off").body(Body::from(OFF)).unwrap(),
        ));
        assert_eq!(s, 202, "{v}");
        let shape = v["shape_id"].as_str().expect("shape id").to_string();
        let (s, c) = rt.block_on(call(
            &app,
            Request::post("/v1/collections")
                .header("content-type", "application/json")
                .body(Body::from(r#"{"name": "parts", "descriptor": "d2"}"#))
                .unwrap(),
        ));
        assert_eq!(s, 201, "{c}");
        let job = v["job_id"].as_str().expect("job id").to_string();
        Fixture { rt, app, shape, job, _dir: dir }
    })
}

async fn call(app: &axum::Router, req: Request<Body>) -> (u16, serde_json::Value) {
    let resp = app.clone().oneshot(req).await.expect("the router is infallible");
    let status = resp.status().as_u16();
    let bytes = resp.into_body().collect().await.expect("body").to_bytes();
    (status, serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::Null))
}

const PATHS: &[&str] = &[
    "/healthz", "/readyz", "/metrics", "/v1/openapi.json", "/v1/shapes", "/v1/shapes/{id}",
    "/v1/shapes/{id}/similar", "/v1/shapes/{id}/field", "/v1/shapes/{id}/mesh",
    "/v1/shapes/{id}/retry", "/v1/search", "/v1/search/batch", "/v1/jobs", "/v1/jobs/{id}",
    "/v1/jobs/{id}/cancel", "/v1/snapshots", "/v1/snapshots/{id}", "/", "/assets/app.js",
    "/{id}", "/v1/{id}", "/v1/collections", "/v1/collections/{id}", "/v1/collections/{id}/shapes",
    "/v1/collections/{id}/search", "/v1/collections/{id}/search/batch",
];
const METHODS: &[Method] =
    &[Method::GET, Method::POST, Method::PATCH, Method::DELETE, Method::PUT, Method::HEAD, Method::OPTIONS];
const TYPES: &[&str] = &[
    "application/json", "application/merge-patch+json", "model/x-off", "model/x-ply", "model/obj",
    "model/stl", "model/gltf-binary", "model/gltf+json", "application/octet-stream", "text/plain",
    "multipart/form-data; boundary=XyZ", "image/png",
];
// No `accept-encoding`: a compressed error body would not parse as the JSON this target checks
// (the compression layer itself is tower-http's, tested there).
const HEADERS: &[&str] =
    &["content-encoding", "authorization", "x-api-key", "accept", "content-length", "if-none-match"];

#[derive(Arbitrary, Debug)]
enum Id {
    KnownShape,
    KnownJob,
    /// `parts`, a collection the fixture made.
    KnownCollection,
    Raw(String),
}

#[derive(Arbitrary, Debug)]
enum BodyKind {
    Empty,
    Raw(Vec<u8>),
    Json(String),
    /// Parts: (field name, file name, bytes).
    Multipart(Vec<(String, Option<String>, Vec<u8>)>),
    Off,
}

#[derive(Arbitrary, Debug)]
struct Input {
    method: u8,
    path: u8,
    id: Id,
    query: String,
    content_type: Option<u8>,
    headers: Vec<(u8, String)>,
    body: BodyKind,
}

fn encode(s: &str) -> String {
    s.bytes()
        .map(|b| match b {
            b'a'..=b'z' | b'A'..=b'Z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' => (b as char).to_string(),
            _ => format!("%{b:02X}"),
        })
        .collect()
}

fn request(f: &Fixture, input: Input) -> Option<Request<Body>> {
    let mut method = METHODS[usize::from(input.method) % METHODS.len()].clone();
    let template = PATHS[usize::from(input.path) % PATHS.len()];
    // Snapshots write files in the background: never start one per input.
    if method == Method::POST && template == "/v1/snapshots" {
        method = Method::GET;
    }
    let id = match input.id {
        Id::KnownShape => f.shape.clone(),
        Id::KnownJob => f.job.clone(),
        Id::KnownCollection => "parts".to_owned(),
        Id::Raw(s) => encode(&s),
    };
    let mut uri = template.replace("{id}", &id);
    if !input.query.is_empty() {
        uri.push('?');
        uri.push_str(&input.query.replace(['#', ' '], "%20"));
    }
    let mut b = Request::builder().method(method).uri(uri);
    if let Some(ct) = input.content_type {
        b = b.header("content-type", TYPES[usize::from(ct) % TYPES.len()]);
    }
    for (h, v) in input.headers.into_iter().take(4) {
        let name = HeaderName::from_static(HEADERS[usize::from(h) % HEADERS.len()]);
        if let Ok(v) = HeaderValue::from_str(&v) {
            b = b.header(name, v);
        }
    }
    let body = match input.body {
        BodyKind::Empty => Body::empty(),
        BodyKind::Raw(v) => Body::from(v),
        BodyKind::Json(s) => Body::from(s),
        BodyKind::Off => Body::from(OFF),
        BodyKind::Multipart(parts) => {
            let mut out = Vec::new();
            for (name, file, bytes) in parts.into_iter().take(8) {
                out.extend_from_slice(b"--XyZ\r\nContent-Disposition: form-data; name=\"");
                out.extend_from_slice(name.as_bytes());
                out.push(b'"');
                if let Some(file) = file {
                    out.extend_from_slice(b"; filename=\"");
                    out.extend_from_slice(file.as_bytes());
                    out.push(b'"');
                }
                out.extend_from_slice(b"\r\n\r\n");
                out.extend_from_slice(&bytes);
                out.extend_from_slice(b"\r\n");
            }
            out.extend_from_slice(b"--XyZ--\r\n");
            Body::from(out)
        }
    };
    b.body(body).ok()
}

fuzz_target!(|input: Input| {
    static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let f = fixture();
    let head = METHODS[usize::from(input.method) % METHODS.len()] == Method::HEAD;
    let Some(req) = request(f, input) else { return };
    let (status, body) = f.rt.block_on(call(&f.app, req));
    assert!(status < 500 || status == 503 || status == 507, "status {status}: {body}");
    if status >= 400 && !head {
        assert!(body["error"]["code"].is_string(), "status {status} without the error shape: {body}");
    }
    if RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed) % 256 == 0 {
        let req = Request::get("/metrics").body(Body::empty()).unwrap();
        let resp = f.rt.block_on(f.app.clone().oneshot(req)).unwrap();
        let text = f.rt.block_on(resp.into_body().collect()).unwrap().to_bytes();
        let text = String::from_utf8_lossy(&text);
        let bad: Vec<&str> =
            text.lines().filter(|l| l.starts_with("tdsearch_http_undocumented_responses_total{")).collect();
        assert!(bad.is_empty(), "responses the OpenAPI document does not declare:\n{}", bad.join("\n"));
    }
});
