//! `oneshot` tests of the router: no socket, a real store in a temp dir.

use axum::body::Body;
use axum::http::{Request, StatusCode};
use http_body_util::BodyExt;
use tdsearch_engine::Engine;
use tdsearch_server::{router, AppState, Config};
use tokio_util::sync::CancellationToken;
use tower::ServiceExt;

fn app(dir: &std::path::Path, tweak: impl FnOnce(&mut Config)) -> axum::Router {
    let mut config = Config::default();
    config.store.data_dir = dir.to_path_buf();
    tweak(&mut config);
    let engine = Engine::open(&config.engine_options().expect("options")).expect("engine");
    router(AppState::new(config, engine, CancellationToken::new()).expect("state"))
}

async fn call(app: &axum::Router, req: Request<Body>) -> (StatusCode, serde_json::Value) {
    let resp = app.clone().oneshot(req).await.expect("infallible");
    let status = resp.status();
    let bytes = resp.into_body().collect().await.expect("body").to_bytes();
    (status, serde_json::from_slice(&bytes).unwrap_or(serde_json::Value::Null))
}

fn get(uri: &str) -> Request<Body> {
    Request::get(uri).body(Body::empty()).expect("request")
}

#[tokio::test]
async fn health_openapi_and_json_errors() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(dir.path(), |_| {});
    let (s, v) = call(&app, get("/healthz")).await;
    assert_eq!((s, v["status"].as_str()), (StatusCode::OK, Some("ok")));
    let (s, v) = call(&app, get("/readyz")).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    assert_eq!(v["index_loaded"], true);
    let (s, v) = call(&app, get("/v1/openapi.json")).await;
    assert_eq!(s, StatusCode::OK);
    assert!(v["paths"]["/v1/shapes/{id}/similar"]["get"].is_object(), "{v}");
    let (s, v) = call(&app, get("/v1/shapes/ffffffffffffffffffffffffffffffff")).await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    assert_eq!(v["error"]["code"], "not_found");
    let (s, v) = call(&app, get("/v1/shapes?limit=9999")).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    assert_eq!(v["error"]["code"], "invalid_parameter");
    let (s, v) = call(&app, get("/v1/shapes?limit=notanumber")).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    let (s, v) = call(&app, get("/no/such/route")).await;
    assert_eq!(s, StatusCode::NOT_FOUND);
    assert_eq!(v["error"]["code"], "not_found");
    let (s, v) = call(&app, get("/v1/shapes")).await;
    assert_eq!(s, StatusCode::OK);
    assert_eq!(v["items"].as_array().map(Vec::len), Some(0));
}

#[tokio::test]
async fn base_path_prefixes_every_route() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(dir.path(), |c| c.server.base_path = "/tds".into());
    let (s, _) = call(&app, get("/tds/healthz")).await;
    assert_eq!(s, StatusCode::OK);
    let (s, v) = call(&app, get("/tds/v1/shapes")).await;
    assert_eq!(s, StatusCode::OK, "{v}");
    let (s, v) = call(&app, get("/v1/shapes")).await;
    assert_eq!(s, StatusCode::NOT_FOUND, "{v}");
    assert_eq!(v["error"]["code"], "not_found");
}

#[tokio::test]
async fn oversized_body_is_413_in_the_json_shape() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(dir.path(), |c| c.server.max_body_bytes = 1000);
    let req = Request::post("/v1/shapes?format=off")
        .header("content-length", "5000")
        .body(Body::from(vec![b'x'; 5000]))
        .unwrap();
    let (s, v) = call(&app, req).await;
    assert_eq!(s, StatusCode::PAYLOAD_TOO_LARGE);
    assert_eq!(v["error"]["code"], "too_large", "{v}");
    // No Content-Length: the limit applies while the body is read.
    let req = Request::post("/v1/shapes?format=off").body(Body::from(vec![b'x'; 5000])).unwrap();
    assert!(req.headers().get("content-length").is_none());
    let (s, v) = call(&app, req).await;
    assert_eq!(s, StatusCode::PAYLOAD_TOO_LARGE, "{v}");
    assert_eq!(v["error"]["code"], "too_large", "{v}");
    let req = Request::post("/v1/search?format=off").body(Body::from(vec![b'x'; 5000])).unwrap();
    assert_eq!(call(&app, req).await.0, StatusCode::PAYLOAD_TOO_LARGE);
}

#[tokio::test]
async fn writes_need_a_key_when_keys_are_configured() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(dir.path(), |c| c.server.api_keys = vec!["k-123456789".into()]);
    let off = "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
    let req = Request::post("/v1/shapes")
        .header("content-length", off.len().to_string())
        .body(Body::from(off))
        .unwrap();
    let resp = app.clone().oneshot(req).await.unwrap();
    assert_eq!(resp.status(), StatusCode::UNAUTHORIZED);
    // Answered without reading the body: the connection must not be reused.
    assert_eq!(resp.headers().get("connection").map(|v| v.as_bytes()), Some(&b"close"[..]));
    let req = Request::post("/v1/shapes")
        .header("x-api-key", "k-12345678")
        .body(Body::from(off))
        .unwrap();
    assert_eq!(call(&app, req).await.0, StatusCode::FORBIDDEN);
    let req = Request::post("/v1/shapes")
        .header("authorization", "Bearer k-123456789")
        .body(Body::from(off))
        .unwrap();
    let (s, v) = call(&app, req).await;
    assert_eq!(s, StatusCode::ACCEPTED, "{v}");
    let req = Request::delete(format!("/v1/shapes/{}", v["shape_id"].as_str().unwrap()))
        .body(Body::empty())
        .unwrap();
    assert_eq!(call(&app, req).await.0, StatusCode::UNAUTHORIZED);
}

/// The document is assembled from the routes themselves (utoipa-axum), so it lists exactly the
/// routes and methods the router serves.
#[tokio::test]
async fn openapi_lists_every_route_and_method() {
    let dir = tempfile::tempdir().unwrap();
    let app = app(dir.path(), |_| {});
    let (s, v) = call(&app, get("/v1/openapi.json")).await;
    assert_eq!(s, StatusCode::OK);
    let mut listed: Vec<String> = v["paths"]
        .as_object()
        .expect("paths")
        .iter()
        .flat_map(|(p, ops)| {
            ops.as_object().expect("operations").keys().map(move |m| format!("{m} {p}"))
        })
        .collect();
    listed.sort();
    let expected = [
        "delete /v1/collections/{collection}",
        "delete /v1/shapes/{id}",
        "delete /v1/snapshots/{name}",
        "get /healthz",
        "get /metrics",
        "get /readyz",
        "get /v1/collections",
        "get /v1/collections/{collection}",
        "get /v1/collections/{collection}/shapes",
        "get /v1/jobs",
        "get /v1/jobs/{id}",
        "get /v1/openapi.json",
        "get /v1/shapes",
        "get /v1/shapes/{id}",
        "get /v1/shapes/{id}/field",
        "get /v1/shapes/{id}/mesh",
        "get /v1/shapes/{id}/similar",
        "get /v1/snapshots",
        "get /v1/snapshots/{name}",
        "patch /v1/shapes/{id}",
        "post /v1/collections",
        "post /v1/collections/{collection}/search",
        "post /v1/collections/{collection}/search/batch",
        "post /v1/collections/{collection}/shapes",
        "post /v1/jobs/{id}/cancel",
        "post /v1/reindex",
        "post /v1/search",
        "post /v1/search/batch",
        "post /v1/shapes",
        "post /v1/shapes/{id}/retry",
        "post /v1/snapshots",
    ];
    assert_eq!(listed, expected);
    for route in expected {
        let (method, path) = route.split_once(' ').unwrap();
        let probe = path.replace("{id}", "ffffffffffffffffffffffffffffffff");
        let req = Request::builder().method(method.to_uppercase().as_str()).uri(&probe);
        let (s, v) = call(&app, req.body(Body::empty()).unwrap()).await;
        assert_ne!(s, StatusCode::METHOD_NOT_ALLOWED, "{route} is documented but not routed");
        assert_ne!(v["error"]["message"], "no such route", "{route} is documented but not routed");
    }
}
