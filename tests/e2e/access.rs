//! Access control over real HTTP (issue 16): keys with scopes (read < write < admin), keyed
//! reads, `/metrics` for admins, keys from a secret file, and per-client rate limits.

use serde_json::{json, Value};
use tdsearch_e2e::*;

fn status(r: reqwest::blocking::RequestBuilder, key: Option<&str>) -> (u16, Value) {
    let r = match key {
        Some(k) => r.bearer_auth(k),
        None => r,
    };
    let r = r.send().expect("request");
    let s = r.status().as_u16();
    (s, r.json().unwrap_or(Value::Null))
}

#[test]
fn scoped_keys_keyed_reads_and_rate_limits() {
    let dir = tempfile::tempdir().unwrap();
    let secrets = tempfile::tempdir().unwrap();
    let key_file = secrets.path().join("admin-keys");
    std::fs::write(&key_file, "# mounted secret\n\nadmin-from-file-1\n").unwrap();
    let mut cfg = test_config(dir.path());
    cfg.server.api_keys_file = key_file.display().to_string();
    cfg.server.read_keys = vec!["read-key-0001".into()];
    cfg.server.write_keys = vec!["write-key-0001".into()];
    cfg.server.read_access = tdsearch_server::ReadAccess::Key;
    cfg.rate_limit.search_per_sec = 0.5;
    cfg.rate_limit.search_burst = 2;
    let server = TestServer::start(cfg);
    let c = client();
    let (read, write, admin) =
        (Some("read-key-0001"), Some("write-key-0001"), Some("admin-from-file-1"));
    let get = |path: &str| c.get(server.url(path));

    // Always open.
    for path in ["/healthz", "/readyz", "/v1/openapi.json"] {
        assert_eq!(status(get(path), None).0, 200, "{path}");
    }
    // Keyed reads: any scope reads; none is 401; an unknown key is 403.
    let (s, e) = status(get("/v1/shapes"), None);
    assert_eq!(s, 401, "{e}");
    assert_error(&e, "unauthorized");
    for key in [read, write, admin] {
        assert_eq!(status(get("/v1/shapes"), key).0, 200, "{key:?}");
    }
    let (s, e) = status(get("/v1/shapes"), Some("not-a-configured-key"));
    assert_eq!(s, 403, "{e}");
    // Writes need write: a read key is 403 naming the scope.
    let mesh = to_off(&mesh_family(1)[0].1);
    let up = || c.post(server.url("/v1/shapes?wait=60")).header("content-type", "model/x-off");
    let (s, e) = status(up().body(mesh.clone()), read);
    assert_eq!(s, 403, "{e}");
    assert!(e["error"]["message"].as_str().unwrap().contains("`write` scope"), "{e}");
    let (s, v) = status(up().body(mesh.clone()), write);
    assert_eq!(s, 201, "{v}");
    let id = v["shape_id"].as_str().unwrap().to_string();
    let (s, _) =
        status(c.patch(server.url(&format!("/v1/shapes/{id}"))).json(&json!({"label": "l"})), read);
    assert_eq!(s, 403);
    let (s, _) = status(
        c.patch(server.url(&format!("/v1/shapes/{id}"))).json(&json!({"label": "l"})),
        admin,
    );
    assert_eq!(s, 200, "admin includes write");
    // /metrics is for admins.
    assert_eq!(status(get("/metrics"), None).0, 401);
    assert_eq!(status(get("/metrics"), write).0, 403);
    // Searches: a read, rate limited per key (burst 2, then 429 with Retry-After).
    let search =
        || c.post(server.url("/v1/search?k=1")).json(&json!({"descriptor": vec![0.0; 128]}));
    assert_eq!(status(search(), None).0, 401);
    assert_eq!(status(search(), read).0, 200);
    assert_eq!(status(search(), read).0, 200);
    let r = search().bearer_auth("read-key-0001").send().unwrap();
    assert_eq!(r.status().as_u16(), 429);
    let retry: u64 = r.headers()["retry-after"].to_str().unwrap().parse().unwrap();
    assert!((1..=2).contains(&retry), "Retry-After {retry}");
    assert_error(&r.json().unwrap(), "rate_limited");
    assert_eq!(status(search(), write).0, 200, "another key has its own bucket");
    let batch = json!({"queries": [{"shape_id": id}]});
    assert_eq!(status(c.post(server.url("/v1/search/batch")).json(&batch), write).0, 200);
    assert_eq!(
        status(c.post(server.url("/v1/search/batch")).json(&batch), write).0,
        429,
        "batch searches share the search bucket"
    );
    // Uploads are not limited here (upload_per_sec = 0).
    for i in 1..4 {
        let m = to_off(&mesh_family(i + 1)[i].1);
        assert_eq!(status(up().body(m), write).0, 201);
    }
    assert_contract_held(&c, &server.base, admin);
    server.stop();

    // Without keys the same limits count per client address.
    let mut cfg = test_config(dir.path());
    cfg.rate_limit.upload_per_sec = 0.2;
    cfg.rate_limit.upload_burst = 1;
    let server = TestServer::start(cfg);
    let up = || c.post(server.url("/v1/shapes")).header("content-type", "model/x-off");
    assert_eq!(status(up().body(mesh.clone()), None).0, 200, "a duplicate, counted");
    let (s, e) = status(up().body(mesh.clone()), None);
    assert_eq!(s, 429, "{e}");
    assert_eq!(status(c.get(server.url("/v1/shapes")), None).0, 200, "reads are not limited");
    assert_contract_held(&c, &server.base, None);
    server.stop();
}
