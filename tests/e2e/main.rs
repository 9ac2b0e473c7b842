//! End-to-end tests: the real service on port 0 over a real sled directory in a temp dir,
//! real HTTP requests; the crash test kills a real server process with SIGKILL.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{Read, Write};
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use tdsearch_e2e::*;
use tdsearch_mesh::TriMesh;

mod access;
mod isolation;
mod nats;
mod operations;
mod snapshots;

const WAIT: Duration = Duration::from_secs(120);

/// Entry point of the self-exec child server (see `tdsearch_e2e::child_server_main`); does
/// nothing unless started by `ChildServer::spawn`.
#[test]
#[ignore = "entry point of the child server process, run by ChildServer::spawn"]
fn __child_server() {
    child_server_main();
}

fn id_of(v: &Value) -> String {
    v["shape_id"].as_str().unwrap_or_else(|| panic!("no shape_id in {v}")).to_string()
}

/// Uploads in every format, waits, checks dedupe by geometry, `/similar` against a brute-force
/// scan over the GET'd descriptors, search, field, jobs, delete, pagination, metrics and
/// OpenAPI; then restarts on the same directory and finds everything again.
#[test]
fn formats_similar_bruteforce_and_restart() {
    let dir = tempfile::tempdir().unwrap();
    let c = client();
    let server = TestServer::start(test_config(dir.path()));
    let family = mesh_family(9);
    let mut ids = Vec::new();
    let mut labels = BTreeMap::new();
    for (i, (label, mesh)) in family.iter().enumerate() {
        let name = format!("shape-{i}");
        let q = format!("?wait=60&name={name}&label={label}");
        let (status, v) = match i % 6 {
            0 => upload(&c, &server.base, &q, "application/octet-stream", to_off(mesh)),
            1 => upload(&c, &server.base, &q, "model/x-ply", to_ply_ascii(mesh)),
            2 => upload(
                &c,
                &server.base,
                &format!("{q}&format=ply"),
                "application/octet-stream",
                to_ply_binary(mesh),
            ),
            3 => upload(&c, &server.base, &q, "model/obj", to_obj(mesh)),
            4 => upload(
                &c,
                &server.base,
                &format!("{q}&format=stl"),
                "application/octet-stream",
                to_stl_binary(mesh),
            ),
            _ => {
                let form = reqwest::blocking::multipart::Form::new()
                    .part(
                        "file",
                        reqwest::blocking::multipart::Part::bytes(to_off(mesh))
                            .file_name(format!("{name}.off")),
                    )
                    .text("label", label.clone())
                    .text("metadata", r#"{"source": "multipart", "n": 5}"#);
                let r = c.post(server.url("/v1/shapes?wait=60")).multipart(form).send().unwrap();
                let s = r.status().as_u16();
                (s, r.json().unwrap())
            }
        };
        // One idle worker and ?wait=60: each upload is ready before the answer.
        assert_eq!(status, 201, "upload {i}: {v}");
        {
            assert_eq!(v["status"], "ready", "{v}");
            assert_eq!(
                v["shape"]["descriptor"]["values"].as_array().map(Vec::len),
                Some(128),
                "{v}"
            );
        }
        let id = id_of(&v);
        labels.insert(id.clone(), label.clone());
        ids.push(id);
    }
    // Every upload becomes ready with a 128-value descriptor.
    let mut descriptors = BTreeMap::new();
    for (i, id) in ids.iter().enumerate() {
        let v = wait_done(&c, &server.base, id, WAIT);
        assert_eq!(v["status"], "ready", "{v}");
        assert_eq!(v["label"].as_str(), Some(labels[id].as_str()));
        if i % 6 != 5 {
            assert_eq!(v["name"].as_str(), Some(format!("shape-{i}").as_str()));
        } else {
            assert_eq!(
                v["name"].as_str(),
                Some(format!("shape-{i}").as_str()),
                "multipart name from file name"
            );
            assert_eq!(v["metadata"]["source"], "multipart");
        }
        let d = floats(&v["descriptor"]["values"]);
        assert_eq!(d.len(), 128);
        assert!(d.iter().all(|x| x.is_finite()));
        descriptors.insert(id.clone(), d);
    }

    // The same geometry in another format is the same shape: 200, not recomputed.
    let (status, v) = upload(
        &c,
        &server.base,
        "?format=ply",
        "application/octet-stream",
        to_ply_binary(&family[0].1),
    );
    assert_eq!(status, 200, "{v}");
    assert_eq!(v["duplicate"], true);
    assert_eq!(id_of(&v), ids[0]);
    let (status, v) = upload(&c, &server.base, "", "model/x-ply", to_ply_ascii(&family[3].1));
    assert_eq!(status, 200, "{v}");
    assert_eq!(id_of(&v), ids[3]);

    // /similar equals a brute-force scan over the descriptors we read back.
    let similar_before = check_similar_against_bruteforce(&c, &server.base, &ids, &descriptors);
    check_label_filters(&c, &server.base, &ids, &labels, &descriptors);

    // Search by descriptor and by a mesh that is not stored.
    let r = c
        .post(server.url("/v1/search?k=3"))
        .json(&json!({"descriptor": descriptors[&ids[4]]}))
        .send()
        .unwrap();
    assert_eq!(r.status(), 200);
    let v: Value = r.json().unwrap();
    assert_eq!(v["hits"][0]["id"].as_str(), Some(ids[4].as_str()), "{v}");
    assert!(v["hits"][0]["distance"].as_f64().unwrap() < 1e-6);
    let r = c
        .post(server.url("/v1/search?k=3"))
        .header("content-type", "application/octet-stream")
        .body(to_off(&family[2].1))
        .send()
        .unwrap();
    assert_eq!(r.status(), 200);
    let v: Value = r.json().unwrap();
    assert_eq!(v["hits"][0]["id"].as_str(), Some(ids[2].as_str()), "{v}");
    // The computed query descriptor comes back, equal to the stored one of the same mesh.
    let got = v["descriptor"].as_array().expect("a mesh search returns its descriptor");
    let want = &descriptors[&ids[2]];
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(want) {
        assert!((g.as_f64().unwrap() - w).abs() < 1e-6, "{g} vs {w}");
    }
    let (s, list) = get_json(&c, &server.url("/v1/shapes?limit=500"));
    assert_eq!(s, 200);
    assert_eq!(list["items"].as_array().unwrap().len(), ids.len(), "search must not store");

    // Pagination covers every shape exactly once, in id order; the label filter filters.
    let mut seen = Vec::new();
    let mut after = String::new();
    loop {
        let (s, page) = get_json(&c, &server.url(&format!("/v1/shapes?limit=4&after={after}")));
        assert_eq!(s, 200, "{page}");
        let items = page["items"].as_array().unwrap();
        assert!(items.len() <= 4);
        seen.extend(items.iter().map(|i| i["id"].as_str().unwrap().to_string()));
        match page["next"].as_str() {
            Some(n) => after = n.to_string(),
            None => break,
        }
    }
    let mut sorted = ids.clone();
    sorted.sort();
    assert_eq!(seen, sorted);
    let (_, tori) = get_json(&c, &server.url("/v1/shapes?label=torus"));
    let tori: BTreeSet<_> = tori["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["id"].as_str().unwrap().to_string())
        .collect();
    let expected: BTreeSet<_> =
        labels.iter().filter(|(_, l)| *l == "torus").map(|(i, _)| i.clone()).collect();
    assert_eq!(tori, expected);

    // The field: the mesh and AVG_t scaled to [0, 1].
    let (s, f) = get_json(&c, &server.url(&format!("/v1/shapes/{}/field", ids[0])));
    assert_eq!(s, 200, "{f}");
    let nv = family[0].1.n_vertices();
    assert_eq!(f["n_vertices"].as_u64(), Some(nv as u64));
    assert_eq!(f["positions"].as_array().unwrap().len(), 3 * nv);
    assert_eq!(f["faces"].as_array().unwrap().len(), 3 * family[0].1.n_faces());
    let t = floats(&f["avg_t"]);
    assert_eq!(t.len(), nv);
    assert!(t.iter().all(|x| (0.0..=1.0).contains(x)));
    assert!(t.iter().any(|&x| x != t[0]), "a torus is not uniformly warm");

    // The job of an upload is done.
    let (_, shape) = get_json(&c, &server.url(&format!("/v1/shapes/{}", ids[1])));
    let job = shape["job_id"].as_str().expect("job id").to_string();
    let (s, j) = get_json(&c, &server.url(&format!("/v1/jobs/{job}")));
    assert_eq!(s, 200, "{j}");
    assert_eq!(j["state"], "done");
    assert_eq!(j["shape_id"].as_str(), Some(ids[1].as_str()));

    // Metrics and OpenAPI.
    assert_contract_held(&c, &server.base, None);
    let m = c.get(server.url("/metrics")).send().unwrap().text().unwrap();
    for name in [
        "tdsearch_queue_depth",
        "tdsearch_jobs_completed_total",
        "tdsearch_descriptor_seconds_bucket",
        "tdsearch_http_request_duration_seconds_bucket",
    ] {
        assert!(m.contains(name), "metrics lack {name}:\n{m}");
    }
    let (s, doc) = get_json(&c, &server.url("/v1/openapi.json"));
    assert_eq!(s, 200);
    for p in [
        "/v1/shapes",
        "/v1/shapes/{id}",
        "/v1/shapes/{id}/similar",
        "/v1/search",
        "/v1/jobs/{id}",
        "/v1/shapes/{id}/field",
    ] {
        assert!(doc["paths"].get(p).is_some(), "openapi lacks {p}");
    }
    let (s, r) = get_json(&c, &server.url("/readyz"));
    assert_eq!(s, 200, "{r}");
    assert_eq!(r["indexed"].as_u64(), Some(ids.len() as u64));

    // Restart on the same directory: everything is found again, with the same neighbours.
    server.stop();
    let server = TestServer::start(test_config(dir.path()));
    for id in &ids {
        let (s, v) = get_json(&c, &server.url(&format!("/v1/shapes/{id}")));
        assert_eq!(s, 200);
        assert_eq!(v["status"], "ready");
        assert_eq!(floats(&v["descriptor"]["values"]), descriptors[id]);
    }
    let similar_after = check_similar_against_bruteforce(&c, &server.base, &ids, &descriptors);
    assert_eq!(similar_before, similar_after);

    // Delete: gone from the store and from every neighbour list.
    let victim = ids[1].clone();
    let r = c.delete(server.url(&format!("/v1/shapes/{victim}"))).send().unwrap();
    assert_eq!(r.status(), 204);
    let (s, v) = get_json(&c, &server.url(&format!("/v1/shapes/{victim}")));
    assert_eq!(s, 404);
    assert_error(&v, "not_found");
    let r = c.delete(server.url(&format!("/v1/shapes/{victim}"))).send().unwrap();
    assert_eq!(r.status(), 404);
    let (_, v) = get_json(&c, &server.url(&format!("/v1/shapes/{}/similar?k=50", ids[0])));
    let hits: Vec<_> = v["hits"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h["id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(hits.len(), ids.len() - 2, "{v}");
    assert!(!hits.contains(&victim));
    server.stop();
}

/// For every shape, `/similar?k=K` must list the K nearest others by L2 over the descriptors,
/// nearest first, with the same distances. Returns the neighbour lists.
/// `?label=` (repeatable) filters inside the scan: the hits are the brute-force ranking
/// restricted to those labels, as many as match up to k, on `/similar` and `/search`.
fn check_label_filters(
    c: &reqwest::blocking::Client,
    base: &str,
    ids: &[String],
    labels: &BTreeMap<String, String>,
    descriptors: &BTreeMap<String, Vec<f64>>,
) {
    let id = &ids[0];
    let mut names: Vec<&String> = labels.values().collect();
    names.sort();
    names.dedup();
    assert!(names.len() >= 2, "the family has several labels");
    let wanted = [names[0].as_str(), names[1].as_str()];
    let mut brute: Vec<(f64, &String)> = ids
        .iter()
        .filter(|o| *o != id && wanted.contains(&labels[*o].as_str()))
        .map(|o| (l2(&descriptors[id], &descriptors[o]), o))
        .collect();
    brute.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(b.1)));
    for k in [1, 2, brute.len() + 3] {
        let q = format!("k={k}&label={}&label={}", wanted[0], wanted[1]);
        let (s, v) = get_json(c, &format!("{base}/v1/shapes/{id}/similar?{q}"));
        assert_eq!(s, 200, "{v}");
        let hits = v["hits"].as_array().unwrap();
        assert_eq!(hits.len(), k.min(brute.len()), "k hits whenever k match: {v}");
        for (h, (d, bid)) in hits.iter().zip(&brute) {
            assert!(wanted.contains(&h["label"].as_str().unwrap()), "{v}");
            let hd = h["distance"].as_f64().unwrap();
            assert!((hd - d).abs() <= 1e-4 * (1.0 + d), "{hd} vs {d} ({bid}): {v}");
        }
        let r = c
            .post(format!("{base}/v1/search?{q}"))
            .json(&json!({"descriptor": descriptors[id]}))
            .send()
            .unwrap();
        assert_eq!(r.status(), 200);
        let v: Value = r.json().unwrap();
        let hits = v["hits"].as_array().unwrap();
        // The query is not excluded here: the shape itself counts when its label is wanted.
        let own = usize::from(wanted.contains(&labels[id].as_str()));
        assert_eq!(hits.len(), k.min(brute.len() + own), "{v}");
        assert!(hits.iter().all(|h| wanted.contains(&h["label"].as_str().unwrap())), "{v}");
    }
    let (s, v) = get_json(c, &format!("{base}/v1/shapes/{id}/similar?k=5&label=no-such-label"));
    assert_eq!(s, 200, "{v}");
    assert_eq!(v["hits"].as_array().unwrap().len(), 0, "{v}");
    let many: String = (0..65).map(|i| format!("&label=l{i}")).collect();
    let (s, v) = get_json(c, &format!("{base}/v1/shapes/{id}/similar?k=5{many}"));
    assert_eq!(s, 422, "{v}");
}

fn check_similar_against_bruteforce(
    c: &reqwest::blocking::Client,
    base: &str,
    ids: &[String],
    descriptors: &BTreeMap<String, Vec<f64>>,
) -> Vec<Vec<String>> {
    let k = 4;
    let mut all = Vec::new();
    for id in ids {
        let (s, v) = get_json(c, &format!("{base}/v1/shapes/{id}/similar?k={k}"));
        assert_eq!(s, 200, "{v}");
        let hits = v["hits"].as_array().unwrap();
        assert_eq!(hits.len(), k);
        let mut brute: Vec<(f64, &String)> = ids
            .iter()
            .filter(|o| *o != id)
            .map(|o| (l2(&descriptors[id], &descriptors[o]), o))
            .collect();
        brute.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(b.1)));
        let mut prev = 0.0;
        for (rank, h) in hits.iter().enumerate() {
            let d = h["distance"].as_f64().unwrap();
            assert!(d >= prev, "not nearest first: {v}");
            prev = d;
            assert!(
                (d - brute[rank].0).abs() <= 1e-4 * (1.0 + brute[rank].0),
                "rank {rank}: {d} vs {}",
                brute[rank].0
            );
            let hid = h["id"].as_str().unwrap();
            assert_ne!(hid, id, "the shape itself is excluded");
            // Equal distances may come in either order; otherwise the ids must match.
            let tied = brute
                .iter()
                .any(|(bd, bid)| bid.as_str() == hid && (bd - d).abs() <= 1e-4 * (1.0 + d));
            assert!(tied, "rank {rank}: {hid} is not at distance {d}");
            assert!(h["name"].is_string());
        }
        all.push(hits.iter().map(|h| h["id"].as_str().unwrap().to_string()).collect());
    }
    all
}

/// Every documented error status, from real requests, in the one JSON shape; never a 5xx for
/// bad input, and the server stays up.
#[test]
fn every_error_status_from_real_requests() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = test_config(dir.path());
    cfg.workers.enabled = false; // jobs stay queued: 409 and a full queue are deterministic
    cfg.workers.max_queue_depth = 3;
    cfg.workers.retry_after_secs = 7;
    cfg.server.api_keys = vec!["key-0123456789".into()];
    cfg.server.max_body_bytes = 300_000;
    cfg.server.upload_deadline_secs = 1.0;
    cfg.server.max_wait_secs = 10;
    let server = TestServer::start(cfg);
    let c = client();
    let key = ("authorization", "Bearer key-0123456789");
    let post = |q: &str, ct: &str, body: Vec<u8>| {
        let r = c
            .post(server.url(&format!("/v1/shapes{q}")))
            .header(key.0, key.1)
            .header("content-type", ct)
            .body(body)
            .send()
            .unwrap();
        let s = r.status().as_u16();
        let h = r.headers().clone();
        let v: Value = r.json().unwrap_or(Value::Null);
        (s, v, h)
    };
    let family = mesh_family(4);

    // 401 without a key, 403 with a wrong one, 202 with the right one (X-Api-Key works too).
    let (s, v) = upload(&c, &server.base, "", "model/x-ply", to_ply_ascii(&family[0].1));
    assert_eq!(s, 401, "{v}");
    assert_error(&v, "unauthorized");
    let r = c
        .post(server.url("/v1/shapes"))
        .header("authorization", "Bearer nope-nope-nope")
        .body(to_off(&family[0].1))
        .send()
        .unwrap();
    assert_eq!(r.status(), 403);
    assert_error(&r.json().unwrap(), "forbidden");
    let r = c
        .post(server.url("/v1/shapes"))
        .header("x-api-key", "key-0123456789")
        .body(to_off(&family[0].1))
        .send()
        .unwrap();
    assert_eq!(r.status(), 202);
    assert!(r.headers().get("location").is_some());
    let queued: Value = r.json().unwrap();
    assert_eq!(queued["status"], "queued");
    let queued_id = id_of(&queued);

    // 409: not ready yet.
    let (s, v) = get_json(&c, &server.url(&format!("/v1/shapes/{queued_id}/similar?k=3")));
    assert_eq!(s, 409, "{v}");
    assert_error(&v, "conflict");
    let (s, v) = get_json(&c, &server.url(&format!("/v1/shapes/{queued_id}/field")));
    assert_eq!(s, 409, "{v}");

    // 400: malformed meshes, with the parser's message.
    let malformed: Vec<(String, Vec<u8>)> = vec![
        ("truncated off".into(), b"OFF\n4 2 0\n0 0 0\n1 0 0\n".to_vec()),
        ("index out of range".into(), b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n".to_vec()),
        ("nan coordinate".into(), b"OFF\n3 1 0\nnan 0 0\n1 0 0\n0 1 0\n3 0 1 2\n".to_vec()),
        ("huge count".into(), b"OFF\n2147483648 1 0\n0 0 0\n".to_vec()),
        ("ply negative list".into(), b"ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list int int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n-3 0 1 2\n".to_vec()),
        ("truncated binary ply".into(), to_ply_binary(&family[1].1)[..300].to_vec()),
    ];
    let mut n400 = 0;
    for (what, bytes) in &malformed {
        let (s, v, _) = post("", "application/octet-stream", bytes.clone());
        assert!((400..500).contains(&s), "{what}: {s} {v}");
        assert!(v["error"]["code"].is_string(), "{what}: {v}");
        if s == 400 {
            n400 += 1;
            assert_eq!(v["error"]["code"], "malformed_mesh", "{what}: {v}");
        }
    }
    assert!(n400 >= 5, "malformed meshes answer 400");
    // The mesh crate's corpus of bad files, each with its expected error kind: every one gets
    // its documented status, with the file extension as the format hint (as the crate's test).
    let corpus =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../crates/mesh/tests/corpus");
    let expected = std::fs::read_to_string(corpus.join("expected.txt")).unwrap_or_default();
    let mut n_corpus = 0;
    for line in expected.lines().filter(|l| !l.starts_with('#')) {
        let mut parts = line.split_whitespace();
        let (Some(file), Some(kind)) = (parts.next(), parts.next()) else { continue };
        if kind == "ok" {
            continue; // valid meshes would be stored and fill this server's small queue
        }
        let bytes = std::fs::read(corpus.join(file)).unwrap();
        let want = match kind {
            "unknown_format" | "unsupported" => 415,
            "limit_exceeded" => 413,
            // An empty body is refused at the HTTP edge; a parsed file with nothing to
            // describe is 422.
            "empty" if bytes.is_empty() => 400,
            "empty" => 422,
            _ => 400,
        };
        let q = match file.rsplit_once('.') {
            Some((_, ext)) if ["ply", "off", "obj", "stl"].contains(&ext) => {
                format!("?format={ext}")
            }
            _ => String::new(),
        };
        let (s, v, _) = post(&q, "application/octet-stream", bytes);
        assert_eq!(s, want, "{file} ({kind}): {v}");
        assert!(v["error"]["message"].as_str().is_some_and(|m| !m.is_empty()), "{file}: {v}");
        n_corpus += 1;
    }
    assert!(n_corpus >= 40, "the mesh corpus was read: {n_corpus} bad files");

    // 413: too large, with and without Content-Length.
    let big = vec![b'x'; 400_000];
    let (s, v, _) = post("?format=off", "application/octet-stream", big.clone());
    assert_eq!(s, 413, "{v}");
    assert_error(&v, "too_large");
    // Streamed (chunked, no Content-Length): the server answers 413 as soon as the limit is
    // passed and closes the connection, so the client may see the 413 or a reset while still
    // sending (crates/server/tests/router.rs checks the status itself); never a success.
    let streamed = c
        .post(server.url("/v1/shapes?format=off"))
        .header(key.0, key.1)
        .body(reqwest::blocking::Body::new(std::io::Cursor::new(big)))
        .send();
    if let Ok(r) = streamed {
        assert_eq!(r.status(), 413);
        assert_error(&r.json().unwrap(), "too_large");
    }

    // 415: unknown format.
    let (s, v, _) = post("?format=xyz", "application/octet-stream", to_off(&family[1].1));
    assert_eq!(s, 415, "{v}");
    assert_error(&v, "unsupported_format");
    let (s, v, _) = post("", "image/png", to_off(&family[1].1));
    assert_eq!(s, 415, "{v}");
    let (s, v, _) =
        post("", "application/octet-stream", b"\x89PNG\r\n\x1a\n not a mesh at all".to_vec());
    assert!(s == 415 || s == 400, "{s} {v}");

    // 404: unknown ids and routes; 405: wrong method.
    for path in [
        "/v1/shapes/00000000000000000000000000000000",
        "/v1/shapes/not-an-id",
        "/v1/shapes/0123/similar",
        "/v1/jobs/999999999",
        "/v1/jobs/x",
        "/v1/nothing",
    ] {
        let (s, v) = get_json(&c, &server.url(path));
        assert_eq!(s, 404, "{path}: {v}");
        assert_error(&v, "not_found");
    }
    let r = c.put(server.url("/v1/shapes")).send().unwrap();
    assert_eq!(r.status(), 405);
    assert_error(&r.json().unwrap(), "method_not_allowed");
    // A method the route does not serve is 405 before any body layer judges the request (the
    // HTTP fuzz target found 415 here, from the decompression layer).
    let r =
        c.delete(server.url("/v1/openapi.json")).header("content-encoding", "br").send().unwrap();
    assert_eq!(r.status(), 405);
    assert_eq!(r.headers().get("allow").and_then(|v| v.to_str().ok()), Some("GET, HEAD"));
    assert_error(&r.json().unwrap(), "method_not_allowed");
    // The page's routes too (found by the HTTP fuzz target: an empty 405 body).
    for path in ["/", "/assets/app.js"] {
        let r = c.delete(server.url(path)).send().unwrap();
        assert_eq!(r.status(), 405, "{path}");
        assert!(r.headers().contains_key("allow"), "{path}: 405 says what is allowed");
        assert_error(&r.json().unwrap(), "method_not_allowed");
    }

    // 422: bad parameters.
    for path in [
        format!("/v1/shapes/{queued_id}/similar?k=0"),
        format!("/v1/shapes/{queued_id}/similar?k=51"),
        format!("/v1/shapes/{queued_id}/similar?k=abc"),
        "/v1/shapes?limit=0".into(),
        "/v1/shapes?after=zzz".into(),
    ] {
        let (s, v) = get_json(&c, &server.url(&path));
        assert_eq!(s, 422, "{path}: {v}");
        assert_error(&v, "invalid_parameter");
    }
    for q in ["?wait=-1", "?wait=11", "?metadata=[1,2]", "?metadata=%7Bnope"] {
        let (s, v, _) = post(q, "application/octet-stream", to_off(&family[1].1));
        assert_eq!(s, 422, "{q}: {v}");
    }
    let r = c
        .post(server.url("/v1/search?k=3"))
        .json(&json!({"descriptor": [1.0, 2.0]}))
        .send()
        .unwrap();
    assert_eq!(r.status(), 422);
    let r = c
        .post(server.url("/v1/search?k=3"))
        .header("content-type", "application/json")
        .body("{not json")
        .send()
        .unwrap();
    assert_eq!(r.status(), 400);
    assert_error(&r.json().unwrap(), "bad_request");
    // Two `file` parts to search (one query mesh): 400 naming the rule, not the last file
    // kept and the first dropped. (An upload of several files is a batch: operations.rs.)
    let part = |i: usize| {
        reqwest::blocking::multipart::Part::bytes(to_off(&family[i].1))
            .file_name(format!("m{i}.off"))
    };
    let form =
        reqwest::blocking::multipart::Form::new().part("file", part(0)).part("file", part(1));
    let r = c.post(server.url("/v1/search?k=3")).multipart(form).send().unwrap();
    assert_eq!(r.status(), 400);
    let v: Value = r.json().unwrap();
    assert_error(&v, "bad_request");
    assert!(v.to_string().contains("several `file` parts"), "{v}");
    // Search is a read: no key needed.
    let r = c
        .post(server.url("/v1/search?k=3"))
        .json(&json!({"descriptor": vec![0.0; 128]}))
        .send()
        .unwrap();
    assert_eq!(r.status(), 200);

    // 408: an upload slower than the deadline. A raw connection that sends the head and one
    // byte of a 20-byte body, then nothing: the server must answer 408 (not reset, not hang).
    // Nothing unread is left in the server's socket, so its close is orderly and the answer
    // always reaches us.
    let t = Instant::now();
    let mut sock = std::net::TcpStream::connect(server.base.trim_start_matches("http://")).unwrap();
    sock.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let head = format!(
        "POST /v1/shapes?format=off HTTP/1.1\r\nHost: x\r\nAuthorization: {}\r\n\
         Content-Type: application/octet-stream\r\nContent-Length: 20\r\n\r\nO",
        key.1
    );
    sock.write_all(head.as_bytes()).unwrap();
    let mut answer = Vec::new();
    sock.read_to_end(&mut answer).expect("the server answers a slow upload and closes");
    let answer = String::from_utf8_lossy(&answer);
    assert!(answer.starts_with("HTTP/1.1 408"), "slow upload: {answer}");
    assert!(answer.contains("\"timeout\""), "the JSON error shape: {answer}");
    assert!(t.elapsed() < Duration::from_secs(5), "slow upload cut after the deadline");

    // 503 with Retry-After once max_queue_depth jobs are pending.
    let (s, v, _) = post("", "application/octet-stream", to_off(&family[1].1));
    assert_eq!(s, 202, "{v}");
    let (s, v, _) = post("", "application/octet-stream", to_off(&family[2].1));
    assert_eq!(s, 202, "{v}");
    let (s, v, h) = post("", "application/octet-stream", to_off(&family[3].1));
    assert_eq!(s, 503, "{v}");
    assert_error(&v, "queue_full");
    assert_eq!(h.get("retry-after").and_then(|v| v.to_str().ok()), Some("7"));
    let (s, r) = get_json(&c, &server.url("/readyz"));
    assert_eq!(s, 503, "a saturated queue is not ready: {r}");
    assert_eq!(r["queue_depth"].as_u64(), Some(3));

    // Deletes need the key too.
    let r = c.delete(server.url(&format!("/v1/shapes/{queued_id}"))).send().unwrap();
    assert_eq!(r.status(), 401);
    let r = c
        .delete(server.url(&format!("/v1/shapes/{queued_id}")))
        .header("x-api-key", "wrong-wrong-wrong")
        .send()
        .unwrap();
    assert_eq!(r.status(), 403);
    let r = c
        .delete(server.url(&format!("/v1/shapes/{queued_id}")))
        .header(key.0, key.1)
        .send()
        .unwrap();
    assert_eq!(r.status(), 204);
    // Deleting a queued shape drops its job: the queue has room again.
    let (s, v, _) = post("", "application/octet-stream", to_off(&family[3].1));
    assert_eq!(s, 202, "{v}");

    // The job list: every job here is pending (no workers), in submission order, paged.
    let (s, all) = get_json(&c, &server.url("/v1/jobs?limit=500"));
    assert_eq!(s, 200, "{all}");
    let jobs = all["items"].as_array().unwrap();
    assert!(jobs.len() >= 2, "{all}");
    assert!(all["next"].is_null(), "one page holds them all: {all}");
    let (_, pending) = get_json(&c, &server.url("/v1/jobs?status=pending&limit=500"));
    let pending = pending["items"].as_array().unwrap().len();
    let (_, failed) = get_json(&c, &server.url("/v1/jobs?status=failed&limit=500"));
    let failed = failed["items"].as_array().unwrap().len();
    assert_eq!(pending + failed, jobs.len(), "pending or failed (deleted shapes): {all}");
    let (_, done) = get_json(&c, &server.url("/v1/jobs?status=done"));
    assert_eq!(done["items"].as_array().unwrap().len(), 0, "{done}");
    let (_, first) = get_json(&c, &server.url("/v1/jobs?limit=1"));
    assert_eq!(first["items"][0]["id"], jobs[0]["id"]);
    let next = first["next"].as_str().expect("a next page").to_string();
    let (_, second) = get_json(&c, &server.url(&format!("/v1/jobs?limit=1&after={next}")));
    assert_eq!(second["items"][0]["id"], jobs[1]["id"], "{second}");
    for bad in ["/v1/jobs?limit=0", "/v1/jobs?after=nope", "/v1/jobs?status=sleeping"] {
        let (s, v) = get_json(&c, &server.url(bad));
        assert_eq!(s, 422, "{bad}: {v}");
    }

    let (s, _) = get_json(&c, &server.url("/healthz"));
    assert_eq!(s, 200, "still alive");
    // Every status above, each error on purpose, is one the OpenAPI document declares.
    assert_contract_held(&c, &server.base, Some("key-0123456789"));
    server.stop();
}

/// Kill the server with SIGKILL while jobs are queued and running; after a restart every
/// upload that was acknowledged becomes ready, exactly once.
#[test]
fn sigkill_with_jobs_in_flight_loses_no_acknowledged_upload() {
    let dir = tempfile::tempdir().unwrap();
    let c = client();
    let env = [("TDSEARCH__WORKERS__COUNT", "1")];
    let server = ChildServer::spawn(dir.path(), &env);
    // Two larger meshes first keep the single worker busy while the small ones queue behind.
    let mut family: Vec<TriMesh> = (0..2)
        .map(|i| {
            let s = primitives::geodesic_sphere(5);
            let k = 1.0 + 0.1 * f64::from(i);
            let p = s.positions().iter().map(|p| [p[0] * k, p[1], p[2]]).collect();
            f32_exact(&TriMesh::from_raw(p, s.faces().to_vec()).unwrap())
        })
        .collect();
    family.extend(mesh_family(10).into_iter().map(|(_, m)| m));
    let mut acked = Vec::new();
    for mesh in &family {
        let (s, v) = upload(&c, &server.base, "", "application/octet-stream", to_off(mesh));
        assert_eq!(s, 202, "{v}");
        acked.push(id_of(&v));
    }
    let mut not_ready = 0;
    for id in &acked {
        let (_, v) = get_json(&c, &server.url(&format!("/v1/shapes/{id}")));
        if v["status"] != "ready" {
            not_ready += 1;
        }
    }
    assert!(not_ready > 0, "every job finished before the kill; the test proves nothing");
    server.kill9();

    let server = ChildServer::spawn(dir.path(), &env);
    for id in &acked {
        let v = wait_done(&c, &server.base, id, WAIT);
        assert_eq!(v["status"], "ready", "{v}");
    }
    let (_, list) = get_json(&c, &server.url("/v1/shapes?limit=500"));
    let listed: Vec<_> = list["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(listed.len(), acked.len(), "nothing duplicated, nothing lost");
    assert_eq!(listed.into_iter().collect::<BTreeSet<_>>(), acked.iter().cloned().collect());
    let status = server.terminate(Duration::from_secs(30)).expect("SIGTERM stops the server");
    assert!(status.success(), "graceful exit: {status:?}");
}

/// CORS answers only the configured origins; every response carries a request id.
#[test]
fn cors_and_request_ids() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = test_config(dir.path());
    cfg.server.cors_origins = vec!["http://allowed.test".into()];
    let server = TestServer::start(cfg);
    let c = client();
    let r = c.get(server.url("/healthz")).header("origin", "http://allowed.test").send().unwrap();
    assert_eq!(
        r.headers().get("access-control-allow-origin").and_then(|v| v.to_str().ok()),
        Some("http://allowed.test")
    );
    assert!(r.headers().get("x-request-id").is_some());
    let r = c.get(server.url("/healthz")).header("origin", "http://evil.test").send().unwrap();
    assert!(r.headers().get("access-control-allow-origin").is_none());
    let r = c.get(server.url("/healthz")).header("x-request-id", "my-id-42").send().unwrap();
    assert_eq!(r.headers().get("x-request-id").and_then(|v| v.to_str().ok()), Some("my-id-42"));
    let r = c
        .request(reqwest::Method::OPTIONS, server.url("/v1/shapes"))
        .header("origin", "http://allowed.test")
        .header("access-control-request-method", "POST")
        .send()
        .unwrap();
    assert!(r.status().is_success());
    assert!(r
        .headers()
        .get("access-control-allow-methods")
        .is_some_and(|m| m.to_str().unwrap().contains("POST")));
    server.stop();
}

/// `ingest --server` and `similar --server` against a running service, which keeps running:
/// files are uploaded over HTTP with their names, labels and `source` metadata, `--wait` waits
/// for the descriptors, a broken file makes exit 3, a missing write key or no service exit 1
/// with the reason, and `similar --server` answers what `/similar` does.
#[test]
fn cli_ingest_and_similar_against_a_running_server() {
    let bin = tdsearch_binary()
        .unwrap_or_else(|why| panic!("cli_ingest_and_similar_against_a_running_server: {why}"));
    let meshes = tempfile::tempdir().unwrap();
    for (i, (label, mesh)) in mesh_family(6).iter().enumerate() {
        let d = meshes.path().join(label);
        std::fs::create_dir_all(&d).unwrap();
        let (ext, bytes) =
            if i % 2 == 0 { ("off", to_off(mesh)) } else { ("ply", to_ply_binary(mesh)) };
        std::fs::write(d.join(format!("m{i}.{ext}")), bytes).unwrap();
    }
    std::fs::write(meshes.path().join("broken.off"), b"OFF\n3 1 0\n0 0 0\n").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = test_config(dir.path());
    cfg.server.write_keys = vec!["cli-write-key-1".into()];
    let server = TestServer::start(cfg);
    let run = |args: &[&str], key: Option<&str>| {
        let mut cmd = std::process::Command::new(&bin);
        cmd.args(args).env("RUST_LOG", "warn").env_remove("TDSEARCH_API_KEY");
        if let Some(k) = key {
            cmd.env("TDSEARCH_API_KEY", k);
        }
        let out = cmd.output().expect("run tdsearch");
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        (out.status.code(), stdout, stderr)
    };
    let dir_arg = meshes.path().to_str().unwrap();
    // Without the key: the first upload is refused (401), which ends the command (exit 1).
    let (code, out, err) = run(&["ingest", dir_arg, "--server", &server.base], None);
    assert_eq!(code, Some(1), "{out}\n{err}");
    assert!(err.contains("401"), "the service's refusal is shown: {err}");
    // Nothing answers there: exit 1.
    let (code, _, err) = run(&["ingest", dir_arg, "--server", "http://127.0.0.1:9"], None);
    assert_eq!(code, Some(1), "{err}");
    // With the key: 6 stored, the broken file rejected, descriptors waited for.
    let (code, out, err) = run(
        &["ingest", dir_arg, "--server", &server.base, "--label-from-dir", "--wait"],
        Some("cli-write-key-1"),
    );
    assert_eq!(code, Some(3), "one broken file: {out}\n{err}");
    assert!(out.contains("stored 6 new shapes (0 duplicates, 1 rejected)"), "{out}");
    assert!(out.contains("computed 6 descriptors (0 failed)"), "{out}");
    assert!(err.contains("broken.off"), "{err}");
    let c = client();
    let (_, list) = get_json(&c, &server.url("/v1/shapes?limit=100"));
    let items = list["items"].as_array().unwrap();
    assert_eq!(items.len(), 6, "{list}");
    assert!(items.iter().all(|i| i["status"] == "ready"), "{list}");
    let m0 = items.iter().find(|i| i["name"] == "m0").expect("m0 by its file name");
    assert_eq!(m0["label"], mesh_family(6)[0].0.as_str(), "labelled by its directory");
    assert!(m0["metadata"]["source"].as_str().unwrap().ends_with("m0.off"), "{m0}");
    // Again: all duplicates.
    let (_, out, _) = run(&["ingest", dir_arg, "--server", &server.base], Some("cli-write-key-1"));
    assert!(out.contains("stored 0 new shapes (6 duplicates, 1 rejected)"), "{out}");
    // similar --server --json is the service's /similar.
    let id = m0["id"].as_str().unwrap();
    let (code, out, err) =
        run(&["similar", id, "-k", "3", "--server", &server.base, "--json"], None);
    assert_eq!(code, Some(0), "{err}");
    let cli: Value = serde_json::from_str(&out).unwrap();
    let (_, http) = get_json(&c, &server.url(&format!("/v1/shapes/{id}/similar?k=3")));
    assert_eq!(cli["hits"], http["hits"]);
    let (code, out, _) = run(&["similar", id, "--server", &server.base], None);
    assert_eq!(code, Some(0));
    assert!(out.contains("neighbours of") && out.lines().count() == 2 + 5, "{out}");
    server.stop();
}

/// The command-line companions on a real data directory: `ingest` (labels from directories),
/// then the service sees every shape ready; `similar --json` agrees with the service's
/// `/similar`; `reindex` with another descriptor recomputes every shape. Needs an up-to-date
/// `tdsearch` binary (`scripts/test.sh` builds it first); without one it fails.
#[test]
fn cli_ingest_similar_reindex() {
    // The real binary is what this test is about: without an up-to-date one it fails.
    let bin = tdsearch_binary().unwrap_or_else(|why| panic!("cli_ingest_similar_reindex: {why}"));
    let meshes = tempfile::tempdir().unwrap();
    let family = mesh_family(9);
    for (i, (label, mesh)) in family.iter().enumerate() {
        let d = meshes.path().join(label);
        std::fs::create_dir_all(&d).unwrap();
        let (ext, bytes) = match i % 3 {
            0 => ("off", to_off(mesh)),
            1 => ("ply", to_ply_binary(mesh)),
            _ => ("obj", to_obj(mesh)),
        };
        std::fs::write(d.join(format!("m{i}.{ext}")), bytes).unwrap();
    }
    std::fs::write(meshes.path().join("broken.off"), b"OFF\n3 1 0\n0 0 0\n").unwrap();
    let data = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| {
        let out = std::process::Command::new(&bin)
            .args(args)
            .env("RUST_LOG", "warn")
            .output()
            .expect("run tdsearch");
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        (out.status.code(), stdout, stderr)
    };
    // Exit codes: 0 everything done, 3 ran to the end with files rejected (main.rs).
    let (done, partial) = (Some(0), Some(3));
    let d = data.path().to_str().unwrap();
    let (ok, out, err) = run(&[
        "ingest",
        meshes.path().to_str().unwrap(),
        "--data",
        d,
        "--label-from-dir",
        "--threads",
        "1",
    ]);
    assert_eq!(ok, partial, "ingest with a broken file: {out}\n{err}");
    assert!(out.contains("stored 9 new shapes (0 duplicates, 1 rejected)"), "{out}");
    assert!(out.contains("computed 9 descriptors (0 failed)"), "{out}");
    assert!(err.contains("broken.off"), "the rejected file is named: {err}");
    let (ok, out, _) = run(&["ingest", meshes.path().to_str().unwrap(), "--data", d]);
    assert_eq!(ok, partial);
    assert!(
        out.contains("stored 0 new shapes (9 duplicates"),
        "re-ingesting stores nothing: {out}"
    );

    let server = TestServer::start(test_config(data.path()));
    let c = client();
    let (_, list) = get_json(&c, &server.url("/v1/shapes?limit=100"));
    let items = list["items"].as_array().unwrap();
    assert_eq!(items.len(), 9);
    assert!(items.iter().all(|i| i["status"] == "ready"), "{list}");
    let (_, tori) = get_json(&c, &server.url("/v1/shapes?label=torus"));
    assert_eq!(tori["items"].as_array().unwrap().len(), 3);
    let id = items[0]["id"].as_str().unwrap().to_string();
    let (_, via_http) = get_json(&c, &server.url(&format!("/v1/shapes/{id}/similar?k=4")));
    server.stop();

    let (ok, out, err) = run(&["similar", &id, "-k", "4", "--data", d, "--json"]);
    assert_eq!(ok, done, "{err}");
    let via_cli: Value = serde_json::from_str(&out).unwrap();
    assert_eq!(via_cli["hits"], via_http["hits"]);
    let (ok, out, _) = run(&["similar", &id, "-k", "2", "--data", d]);
    assert_eq!(ok, done);
    assert_eq!(out.lines().count(), 4, "title, header and 2 rows: {out}");

    let (ok, out, err) =
        run(&["reindex", "--data", d, "--descriptor", "d2/pairs=20000", "--threads", "1"]);
    assert_eq!(ok, done, "{out}\n{err}");
    assert!(out.contains("queued 9 shapes"), "{out}");
    assert!(out.contains("recomputed 9 descriptors (0 failed)"), "{out}");
    let (ok, out, err) = run(&["similar", &id, "-k", "3", "--data", d, "--json"]);
    assert_eq!(ok, done, "{err}");
    let v: Value = serde_json::from_str(&out).unwrap();
    assert!(v["descriptor_id"].as_str().unwrap().starts_with("d2/"), "{v}");
    assert_eq!(v["hits"].as_array().unwrap().len(), 3);
}

/// A job that cannot complete (its stored mesh file was damaged on disk) fails with a reason:
/// the shape and job say `failed` and why, and `/similar` answers 409.
#[test]
fn a_failed_job_records_why() {
    let dir = tempfile::tempdir().unwrap();
    let c = client();
    let mut cfg = test_config(dir.path());
    cfg.workers.enabled = false;
    let server = TestServer::start(cfg);
    let (s, v) = upload(&c, &server.base, "", "model/off", to_off(&mesh_family(1)[0].1));
    assert_eq!(s, 202, "{v}");
    let id = id_of(&v);
    let job = v["job_id"].as_str().unwrap().to_string();
    server.stop();
    // Damage the (only) mesh file.
    let mut stack = vec![dir.path().join("meshes")];
    let mut files = Vec::new();
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            if e.path().is_dir() {
                stack.push(e.path());
            } else {
                files.push(e.path());
            }
        }
    }
    assert_eq!(files.len(), 1, "{files:?}");
    std::fs::write(&files[0], b"OFF\n1 0 0\nnot a mesh\n").unwrap();

    let server = TestServer::start(test_config(dir.path()));
    let v = wait_done(&c, &server.base, &id, WAIT);
    assert_eq!(v["status"], "failed", "{v}");
    assert!(v["reason"].as_str().is_some_and(|r| r.contains("mesh")), "{v}");
    assert!(v.get("descriptor").is_none(), "{v}");
    let (s, j) = get_json(&c, &server.url(&format!("/v1/jobs/{job}")));
    assert_eq!(s, 200);
    assert_eq!(j["state"], "failed", "{j}");
    assert!(j["reason"].is_string());
    let (s, e) = get_json(&c, &server.url(&format!("/v1/shapes/{id}/similar")));
    assert_eq!(s, 409, "{e}");
    assert!(e["error"]["message"].as_str().unwrap().contains("failed"), "{e}");
    let m = c.get(server.url("/metrics")).send().unwrap().text().unwrap();
    assert!(m.contains("tdsearch_jobs_failed_total"), "{m}");
    server.stop();
}

/// Below `store.min_free_bytes` free on the data directory's filesystem the server stops
/// writing before the disk is full (sled can wedge after ENOSPC): uploads answer 507 with
/// nothing stored, `/readyz` answers 503 saying why, reads keep working. A threshold above any
/// real disk's free space makes every filesystem "nearly full".
#[test]
fn nearly_full_disk_refuses_uploads_before_writing() {
    let dir = tempfile::tempdir().unwrap();
    let c = client();
    let env = [("TDSEARCH__STORE__MIN_FREE_BYTES", "9223372036854775807")];
    let server = ChildServer::spawn(dir.path(), &env);
    let (s, r) = get_json(&c, &server.url("/readyz"));
    assert_eq!(s, 503, "{r}");
    assert_eq!(r["disk_ok"].as_bool(), Some(false), "{r}");
    assert!(r["disk_free_bytes"].as_u64().is_some(), "{r}");
    let mesh = &mesh_family(1)[0].1;
    let (s, v) = upload(&c, &server.base, "", "application/octet-stream", to_off(mesh));
    assert_eq!(s, 507, "{v}");
    assert_error(&v, "insufficient_storage");
    let (s, list) = get_json(&c, &server.url("/v1/shapes"));
    assert_eq!(s, 200);
    assert_eq!(list["items"].as_array().map(Vec::len), Some(0), "nothing stored: {list}");
    server.terminate(Duration::from_secs(10));

    // With the default threshold the same directory takes the upload.
    let server = ChildServer::spawn(dir.path(), &[]);
    let (s, r) = get_json(&c, &server.url("/readyz"));
    assert_eq!(s, 200, "{r}");
    assert_eq!(r["disk_ok"].as_bool(), Some(true), "{r}");
    let (s, v) = upload(&c, &server.base, "", "application/octet-stream", to_off(mesh));
    assert_eq!(s, 202, "{v}");
    server.terminate(Duration::from_secs(10));
}

/// `Content-Encoding: gzip` bodies are inflated before parsing, and the body limit bounds the
/// inflated bytes: a small gzip bomb is refused with 413, a broken stream with 400, another
/// encoding with 415.
#[test]
fn gzip_uploads_are_inflated_and_bounded() {
    use flate2::{write::GzEncoder, Compression};
    let gz = |bytes: &[u8]| {
        let mut e = GzEncoder::new(Vec::new(), Compression::default());
        e.write_all(bytes).unwrap();
        e.finish().unwrap()
    };
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = test_config(dir.path());
    cfg.workers.enabled = false;
    cfg.server.max_body_bytes = 200_000;
    let server = TestServer::start(cfg);
    let c = client();
    let post = |body: Vec<u8>, encoding: &str| {
        let r = c
            .post(server.url("/v1/shapes?format=off"))
            .header("content-type", "application/octet-stream")
            .header("content-encoding", encoding)
            .body(body)
            .send()
            .unwrap();
        let s = r.status().as_u16();
        (s, r.json::<Value>().unwrap_or(Value::Null))
    };
    let mesh = to_off(&mesh_family(1)[0].1);
    let (s, v) = post(gz(&mesh), "gzip");
    assert_eq!(s, 202, "a gzip upload is accepted: {v}");
    let (s, v) = get_json(&c, &server.url(&format!("/v1/shapes/{}", id_of(&v))));
    assert_eq!(s, 200);
    assert_eq!(v["n_vertices"].as_u64().unwrap() as usize, mesh_family(1)[0].1.n_vertices());
    // 10 MB of spaces compress to about 10 KB: under the limit compressed, far over inflated.
    let bomb = gz(&vec![b' '; 10_000_000]);
    assert!(bomb.len() < 200_000);
    let (s, v) = post(bomb, "gzip");
    assert_eq!(s, 413, "the limit bounds the inflated body: {v}");
    let (s, v) = post(b"\x1f\x8b\x08\x00 definitely not deflate".to_vec(), "gzip");
    assert_eq!(s, 400, "a broken gzip stream: {v}");
    let (s, v) = post(mesh.clone(), "br");
    assert_eq!(s, 415, "an encoding we do not decode: {v}");
    server.stop();
}

/// The formats people have reach the same index: a GLB of a stored mesh (moved and scaled by
/// its node) and a point cloud of its vertices (a PLY without faces) are described, and the
/// stored mesh is among their nearest neighbours; a mesh without area is refused at once with
/// a 422 that says why.
#[test]
fn glb_and_point_cloud_uploads_find_their_mesh() {
    let dir = tempfile::tempdir().unwrap();
    let c = client();
    let server = TestServer::start(test_config(dir.path()));
    let family = mesh_family(9);
    let mut ids = Vec::new();
    for (i, (label, m)) in family.iter().enumerate() {
        let (s, v) =
            upload(&c, &server.base, &format!("?name=m{i}&label={label}"), "model/off", to_off(m));
        assert_eq!(s, 202, "{v}");
        ids.push(id_of(&v));
    }
    let target = &family[0].1;
    let (s, glb) = upload(
        &c,
        &server.base,
        "?name=glb",
        "model/gltf-binary",
        to_glb(target, [3.0, -1.0, 2.0], 2.5),
    );
    assert_eq!(s, 202, "{glb}");
    let (s, cloud) =
        upload(&c, &server.base, "?name=cloud", "application/octet-stream", to_ply_points(target));
    assert_eq!(s, 202, "{cloud}");
    for id in ids.iter().chain([&id_of(&glb), &id_of(&cloud)]) {
        let v = wait_done(&c, &server.base, id, WAIT);
        assert_eq!(v["status"], "ready", "{v}");
    }
    let (_, v) = get_json(&c, &server.url(&format!("/v1/shapes/{}", id_of(&cloud))));
    assert_eq!(
        (v["n_vertices"].as_u64(), v["n_faces"].as_u64()),
        (Some(target.n_vertices() as u64), Some(0)),
        "{v}"
    );
    for (what, up) in [("glb", &glb), ("point cloud", &cloud)] {
        let (s, sim) = get_json(&c, &server.url(&format!("/v1/shapes/{}/similar?k=3", id_of(up))));
        assert_eq!(s, 200, "{sim}");
        let hits: Vec<&str> =
            sim["hits"].as_array().unwrap().iter().map(|h| h["id"].as_str().unwrap()).collect();
        let names: Vec<&str> = sim["hits"]
            .as_array()
            .unwrap()
            .iter()
            .map(|h| h["name"].as_str().unwrap_or(""))
            .collect();
        assert!(
            hits[..2].contains(&ids[0].as_str()),
            "{what}: the source mesh is not among the 2 nearest: {names:?}"
        );
    }
    // The point cloud's field is one value per point, with no faces.
    let (s, f) = get_json(&c, &server.url(&format!("/v1/shapes/{}/field", id_of(&cloud))));
    assert_eq!(s, 200, "{f}");
    assert_eq!(f["faces"].as_array().map(Vec::len), Some(0), "{f}");
    assert_eq!(f["avg_t"].as_array().map(Vec::len), Some(target.n_vertices()));
    // No area: refused at upload, not failed later.
    let flat = b"OFF\n4 2 0\n0 0 0\n1 0 0\n2 0 0\n3 0 0\n3 0 1 2\n3 1 2 3\n".to_vec();
    let (s, v) = upload(&c, &server.base, "", "model/off", flat);
    assert_eq!(s, 422, "{v}");
    assert_error(&v, "undescribable_mesh");
    server.stop();
}

/// Above `index.approximate_min_vectors` the HNSW graph answers `/similar` and `/search`
/// (`"search": "approximate"`), `?exact=true` the full scan, both over real HTTP; a deleted
/// shape is never returned by either.
#[test]
fn approximate_index_over_http() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = test_config(dir.path());
    cfg.index.approximate_min_vectors = 8;
    let server = TestServer::start(cfg);
    let c = client();
    let mut ids = Vec::new();
    let mut descriptor = Value::Null;
    for (i, (label, mesh)) in mesh_family(10).iter().enumerate() {
        let q = format!("?wait=60&name=m{i}&label={label}");
        let (s, v) = upload(&c, &server.base, &q, "application/octet-stream", to_off(mesh));
        assert_eq!(s, 201, "{v}");
        if i == 0 {
            descriptor = v["shape"]["descriptor"]["values"].clone();
        }
        ids.push(id_of(&v));
    }
    let get = |path: &str| -> Value {
        let r = c.get(server.url(path)).send().unwrap();
        assert_eq!(r.status().as_u16(), 200, "{path}");
        r.json().unwrap()
    };
    let start = Instant::now();
    let approx = loop {
        let v = get(&format!("/v1/shapes/{}/similar?k=5", ids[0]));
        if v["search"] == "approximate" {
            break v;
        }
        assert_eq!(v["search"], "exact", "{v}");
        assert!(start.elapsed() < WAIT, "the graph never answered");
        std::thread::sleep(Duration::from_millis(50));
    };
    let exact = get(&format!("/v1/shapes/{}/similar?k=5&exact=true", ids[0]));
    assert_eq!(exact["search"], "exact");
    let hit_ids = |v: &Value| -> Vec<String> {
        v["hits"]
            .as_array()
            .unwrap()
            .iter()
            .map(|h| h["id"].as_str().unwrap().to_string())
            .collect()
    };
    // Ten shapes: the graph finds the nearest and at least four of the true five. (Not all
    // five every time: HNSW's neighbour pruning can leave a node of a graph built by two
    // threads unreachable, which CI hit once in 24 runs under load; recall at scale is the
    // benchmark's, docs/INDEX.md.)
    let (a, e) = (hit_ids(&approx), hit_ids(&exact));
    assert_eq!(a.first(), e.first(), "approximate {approx}\nexact {exact}");
    assert!(
        a.iter().filter(|id| e.contains(id)).count() >= 4,
        "approximate {approx}\nexact {exact}"
    );

    assert!(descriptor.is_array(), "{descriptor}");
    let search = |q: &str| -> Value {
        let r = c
            .post(server.url(&format!("/v1/search?k=5{q}")))
            .json(&json!({ "descriptor": descriptor }))
            .send()
            .unwrap();
        assert_eq!(r.status().as_u16(), 200);
        r.json().unwrap()
    };
    assert_eq!(search("")["search"], "approximate");
    assert_eq!(search("&exact=true")["search"], "exact");

    let nearest = hit_ids(&approx)[0].clone();
    let r = c.delete(server.url(&format!("/v1/shapes/{nearest}"))).send().unwrap();
    assert_eq!(r.status().as_u16(), 204);
    for q in ["", "&exact=true"] {
        let v = get(&format!("/v1/shapes/{}/similar?k=9{q}", ids[0]));
        assert!(!hit_ids(&v).contains(&nearest), "a deleted shape came back: {v}");
        let n = v["hits"].as_array().unwrap().len();
        assert!(if q.is_empty() { n >= 7 } else { n == 8 }, "{n} hits: {v}");
        assert!(!hit_ids(&search(q)).contains(&nearest));
    }
}

/// What a client sees of a store: every shape's record, neighbours and label-filtered
/// neighbours.
fn visible(c: &reqwest::blocking::Client, base: &str, ids: &[String]) -> Vec<Value> {
    ids.iter()
        .flat_map(|id| {
            [
                format!("/v1/shapes/{id}"),
                format!("/v1/shapes/{id}/similar?k=10"),
                format!("/v1/shapes/{id}/similar?k=10&label=even"),
            ]
        })
        .map(|path| get_json(c, &format!("{base}{path}")))
        .map(|(s, mut v)| {
            // How long the computation took differs when it ran again after a crash.
            if let Some(d) = v.get_mut("descriptor").and_then(Value::as_object_mut) {
                d.remove("compute_ms");
            }
            json!({ "status": s, "body": v })
        })
        .collect()
}

fn warm_start_gauge(c: &reqwest::blocking::Client, base: &str) -> String {
    let text = c.get(format!("{base}/metrics")).send().unwrap().text().unwrap();
    text.lines().find(|l| l.starts_with("tdsearch_warm_start ")).unwrap_or("").to_owned()
}

/// A graceful stop writes the warm-start file; the next start reads it instead of the
/// records (`tdsearch_warm_start 1`), removes it and answers exactly as before. A SIGKILL
/// leaves none: the start after it reads the store and keeps what was uploaded meanwhile.
#[test]
fn a_graceful_restart_reads_the_warm_start_file_and_answers_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let c = client();
    let warm_file = dir.path().join("warm-start");
    let server = ChildServer::spawn(dir.path(), &[]);
    let mut ids = Vec::new();
    for (i, (name, mesh)) in mesh_family(6).into_iter().enumerate() {
        let label = if i % 2 == 0 { "even" } else { "odd" };
        let q = format!("?name={name}&label={label}");
        let (s, v) = upload(&c, &server.base, &q, "application/octet-stream", to_off(&mesh));
        assert_eq!(s, 202, "{v}");
        ids.push(id_of(&v));
    }
    for id in &ids {
        assert_eq!(wait_done(&c, &server.base, id, WAIT)["status"], "ready");
    }
    assert_eq!(warm_start_gauge(&c, &server.base), "tdsearch_warm_start 0");
    let before = visible(&c, &server.base, &ids);
    assert!(server.terminate(Duration::from_secs(30)).is_some_and(|s| s.success()));
    assert!(warm_file.exists(), "a graceful stop writes the warm-start file");

    let server = ChildServer::spawn(dir.path(), &[]);
    assert!(!warm_file.exists(), "the start took it");
    assert_eq!(warm_start_gauge(&c, &server.base), "tdsearch_warm_start 1");
    assert_eq!(visible(&c, &server.base, &ids), before);
    // A write, then a crash: no file, and the next start reads the store.
    let (_, mesh) = mesh_family(7).pop().unwrap();
    let (s, v) = upload(&c, &server.base, "?label=even", "application/octet-stream", to_off(&mesh));
    assert_eq!(s, 202, "{v}");
    let new = id_of(&v);
    assert_eq!(wait_done(&c, &server.base, &new, WAIT)["status"], "ready");
    ids.push(new.clone());
    let after = visible(&c, &server.base, &ids);
    server.kill9();
    assert!(!warm_file.exists());
    let server = ChildServer::spawn(dir.path(), &[]);
    assert_eq!(warm_start_gauge(&c, &server.base), "tdsearch_warm_start 0");
    // (A completion the kill caught before its flush runs again: wait for it.)
    assert_eq!(wait_done(&c, &server.base, &new, WAIT)["status"], "ready");
    assert_eq!(visible(&c, &server.base, &ids), after);
    assert!(server.terminate(Duration::from_secs(30)).is_some_and(|s| s.success()));
}
