//! Operations on stored shapes and jobs over real HTTP (issue 16): editing a shape's name,
//! label and metadata (`PATCH`), the duplicate-upload rule, cancelling a pending job,
//! retrying a failed shape, and reading the stored mesh back.

use std::time::Duration;

use serde_json::{json, Value};
use tdsearch_e2e::*;

const WAIT: Duration = Duration::from_secs(120);

fn patch(c: &reqwest::blocking::Client, url: &str, ct: &str, body: &str) -> (u16, Value) {
    let r = c.patch(url).header("content-type", ct).body(body.to_string()).send().expect("patch");
    let s = r.status().as_u16();
    (s, r.json().unwrap_or(Value::Null))
}

fn post(c: &reqwest::blocking::Client, url: &str) -> (u16, Value) {
    let r = c.post(url).send().expect("post");
    let s = r.status().as_u16();
    (s, r.json().unwrap_or(Value::Null))
}

fn ids(list: &Value) -> Vec<String> {
    list["items"]
        .as_array()
        .or_else(|| list["hits"].as_array())
        .expect("a list")
        .iter()
        .map(|v| v["id"].as_str().expect("id").to_string())
        .collect()
}

#[test]
fn edit_cancel_retry_and_read_the_mesh_back() {
    let dir = tempfile::tempdir().unwrap();
    let c = client();
    let meshes = mesh_family(3);
    let off = |i: usize| to_off(&meshes[i].1);

    // Phase 1, no workers: jobs stay pending, so they can be cancelled.
    let mut cfg = test_config(dir.path());
    cfg.workers.enabled = false;
    let server = TestServer::start(cfg);
    let meta = "%7B%22a%22%3A1%2C%22b%22%3A%7B%22c%22%3A2%7D%7D"; // {"a":1,"b":{"c":2}}
    let (s, a) = upload(&c, &server.base, "?name=a&label=x", "model/x-off", off(0));
    assert_eq!(s, 202, "{a}");
    let (s, b) = upload(
        &c,
        &server.base,
        &format!("?name=b&label=x&metadata={meta}"),
        "model/x-off",
        off(1),
    );
    assert_eq!(s, 202, "{b}");
    let (s, third) = upload(&c, &server.base, "?label=x", "model/x-off", off(2));
    assert_eq!(s, 202, "{third}");
    let (a_id, a_job) = (a["shape_id"].as_str().unwrap(), a["job_id"].as_str().unwrap());
    let b_id = b["shape_id"].as_str().unwrap();

    // Cancel: the job and its shape fail with the reason; a second cancel is a conflict.
    let (s, j) = post(&c, &server.url(&format!("/v1/jobs/{a_job}/cancel")));
    assert_eq!(s, 200, "{j}");
    assert_eq!(
        (j["state"].as_str(), j["reason"].as_str()),
        (Some("failed"), Some("cancelled by a client"))
    );
    let (s, v) = get_json(&c, &server.url(&format!("/v1/shapes/{a_id}")));
    assert_eq!((s, v["status"].as_str()), (200, Some("failed")), "{v}");
    assert!(v["reason"].as_str().unwrap().contains("cancelled"), "{v}");
    let (s, e) = post(&c, &server.url(&format!("/v1/jobs/{a_job}/cancel")));
    assert_eq!(s, 409, "{e}");
    assert_error(&e, "conflict");
    let (s, e) = post(&c, &server.url("/v1/jobs/00000000000000000000000000000001/cancel"));
    assert_eq!(s, 404, "{e}");
    let (s, e) = post(&c, &server.url("/v1/jobs/not-a-job/cancel"));
    assert_eq!(s, 404, "{e}");
    let (s, list) = get_json(&c, &server.url("/v1/jobs?status=pending"));
    assert_eq!((s, ids(&list).len()), (200, 2), "two jobs left pending: {list}");

    // Retry: a new pending job, 202 with its Location; a shape that has not failed is 409.
    let r = c.post(server.url(&format!("/v1/shapes/{a_id}/retry"))).send().unwrap();
    assert_eq!(r.status().as_u16(), 202);
    let location = r.headers()["location"].to_str().unwrap().to_string();
    let retried: Value = r.json().unwrap();
    let new_job = retried["id"].as_str().unwrap().to_string();
    assert_ne!(new_job, a_job);
    assert_eq!(location, format!("/v1/jobs/{new_job}"));
    assert_eq!(
        (retried["state"].as_str(), retried["attempts"].as_u64()),
        (Some("pending"), Some(0))
    );
    let (_, v) = get_json(&c, &server.url(&format!("/v1/shapes/{a_id}")));
    assert_eq!(
        (v["status"].as_str(), v["job_id"].as_str()),
        (Some("queued"), Some(new_job.as_str()))
    );
    let (s, e) = post(&c, &server.url(&format!("/v1/shapes/{a_id}/retry")));
    assert_eq!(s, 409, "a queued shape is not retried: {e}");
    let (s, _) = post(&c, &server.url(&format!("/v1/shapes/{}/retry", "f".repeat(32))));
    assert_eq!(s, 404);

    // PATCH: a merge patch of name, label and metadata; unknown fields and non-JSON refused.
    let url_b = server.url(&format!("/v1/shapes/{b_id}"));
    let body = r#"{"label": "y", "metadata": {"b": {"c": null, "d": 3}, "e": "f"}}"#;
    let (s, v) = patch(&c, &url_b, "application/merge-patch+json", body);
    assert_eq!(s, 200, "{v}");
    assert_eq!(v["label"], "y");
    assert_eq!(v["name"], "b", "a field left out stays");
    assert_eq!(v["metadata"], json!({"a": 1, "b": {"d": 3}, "e": "f"}));
    let (s, v) = patch(&c, &url_b, "application/json", r#"{"name": null}"#);
    assert_eq!((s, v["name"].clone()), (200, Value::Null), "null removes: {v}");
    let (s, e) = patch(&c, &url_b, "application/json", r#"{"status": "ready"}"#);
    assert_eq!(s, 422, "only name, label and metadata can be edited: {e}");
    let (s, e) = patch(&c, &url_b, "application/json", r#"{"metadata": [1]}"#);
    assert_eq!(s, 422, "{e}");
    let (s, e) =
        patch(&c, &url_b, "application/json", &json!({"label": "l".repeat(300)}).to_string());
    assert_eq!(s, 422, "{e}");
    let (s, e) = patch(&c, &url_b, "text/plain", r#"{"label": "z"}"#);
    assert_eq!(s, 415, "{e}");
    let (s, e) = patch(&c, &url_b, "application/json", "{not json");
    assert_eq!(s, 400, "{e}");
    let (s, _) =
        patch(&c, &server.url(&format!("/v1/shapes/{}", "0".repeat(32))), "application/json", "{}");
    assert_eq!(s, 404);
    let (_, list) = get_json(&c, &server.url("/v1/shapes?label=y"));
    assert_eq!(ids(&list), vec![b_id.to_string()], "the label index follows the edit");
    let (_, list) = get_json(&c, &server.url("/v1/shapes?label=x"));
    assert_eq!(ids(&list).len(), 2, "{list}");

    // The stored mesh, as the canonical OFF.
    let r = c.get(server.url(&format!("/v1/shapes/{b_id}/mesh"))).send().unwrap();
    assert_eq!(r.status().as_u16(), 200);
    assert_eq!(r.headers()["content-type"], "model/x-off");
    let bytes = r.bytes().unwrap();
    let back = tdsearch_mesh::read_mesh(&bytes, None, &Default::default()).expect("an OFF");
    assert_eq!(back.mesh.n_vertices(), meshes[1].1.n_vertices());
    assert_eq!(back.mesh.n_faces(), meshes[1].1.n_faces());
    let (s, _) = get_json(&c, &server.url(&format!("/v1/shapes/{}/mesh", "0".repeat(32))));
    assert_eq!(s, 404);

    // A duplicate upload changes nothing and says which of its fields it did not apply.
    let (s, d) = upload(&c, &server.base, "?name=b2&label=y", "model/x-off", off(1));
    assert_eq!(s, 200, "{d}");
    assert_eq!((d["duplicate"].as_bool(), d["ignored"].clone()), (Some(true), json!(["name"])));
    let (s, d) = upload(&c, &server.base, "", "model/x-off", off(1));
    assert_eq!(s, 200, "{d}");
    assert!(d.get("ignored").is_none(), "nothing given, nothing ignored: {d}");
    server.stop();

    // Phase 2, with workers: the retried job is computed; the edits survived the restart.
    let server = TestServer::start(test_config(dir.path()));
    for id in [a_id, b_id] {
        let v = wait_done(&c, &server.base, id, WAIT);
        assert_eq!(v["status"], "ready", "{v}");
    }
    let (_, v) = get_json(&c, &server.url(&format!("/v1/shapes/{b_id}")));
    assert_eq!((v["label"].as_str(), v["name"].clone()), (Some("y"), Value::Null), "{v}");
    let (s, e) = post(&c, &server.url(&format!("/v1/jobs/{new_job}/cancel")));
    assert_eq!(s, 409, "a done job is not cancelled: {e}");
    let (s, e) = post(&c, &server.url(&format!("/v1/shapes/{a_id}/retry")));
    assert_eq!(s, 409, "a ready shape is not retried: {e}");
    // Searches filter on the edited label at once.
    let (s, hits) = get_json(&c, &server.url(&format!("/v1/shapes/{a_id}/similar?label=y")));
    assert_eq!(s, 200, "{hits}");
    assert_eq!(ids(&hits), vec![b_id.to_string()]);
    let (_, v) = patch(
        &c,
        &server.url(&format!("/v1/shapes/{b_id}")),
        "application/json",
        r#"{"label": "x"}"#,
    );
    assert_eq!(v["label"], "x");
    let (_, hits) = get_json(&c, &server.url(&format!("/v1/shapes/{a_id}/similar?label=y")));
    assert!(ids(&hits).is_empty(), "{hits}");
    let (_, hits) = get_json(&c, &server.url(&format!("/v1/shapes/{a_id}/similar?label=x")));
    assert_eq!(ids(&hits).len(), 2, "{hits}");
    assert_contract_held(&c, &server.base, None);
    server.stop();

    // With API keys, every write here needs one.
    let mut cfg = test_config(dir.path());
    cfg.server.api_keys = vec!["secret-key-1".into()];
    let server = TestServer::start(cfg);
    let (s, _) = patch(&c, &server.url(&format!("/v1/shapes/{b_id}")), "application/json", "{}");
    assert_eq!(s, 401);
    let (s, _) = post(&c, &server.url(&format!("/v1/shapes/{a_id}/retry")));
    assert_eq!(s, 401);
    let (s, _) = post(&c, &server.url(&format!("/v1/jobs/{new_job}/cancel")));
    assert_eq!(s, 401);
    let r = c
        .patch(server.url(&format!("/v1/shapes/{b_id}")))
        .header("authorization", "Bearer secret-key-1")
        .header("content-type", "application/json")
        .body(r#"{"metadata": null}"#)
        .send()
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    assert_eq!(r.json::<Value>().unwrap()["metadata"], json!({}));
    server.stop();
}

/// Several `file` parts in one upload are several shapes, each answered as its own upload
/// would have been (207); `POST /v1/search/batch` answers many queries in order, each as
/// `/similar` or `/search` would have.
#[test]
fn batch_uploads_and_batch_searches() {
    use reqwest::blocking::multipart::{Form, Part};
    let dir = tempfile::tempdir().unwrap();
    let c = client();
    let server = TestServer::start(test_config(dir.path()));
    let family = mesh_family(6);
    let part = |i: usize| Part::bytes(to_off(&family[i].1)).file_name(format!("m{i}.off"));
    let form = Form::new()
        .text("label", "batch")
        .part("file", part(0))
        .part("file", part(1))
        .part("file", Part::bytes(Vec::new()).file_name("empty.off"))
        .part("file", Part::bytes(b"hello".to_vec()).file_name("notes.txt"))
        .part("file", part(0))
        .part("file", part(2));
    let r = c.post(server.url("/v1/shapes")).multipart(form).send().unwrap();
    assert_eq!(r.status().as_u16(), 207);
    let v: Value = r.json().unwrap();
    let items = v["items"].as_array().unwrap();
    let statuses: Vec<u64> = items.iter().map(|i| i["status"].as_u64().unwrap()).collect();
    assert_eq!(statuses[..3], [202, 202, 400], "{v}");
    assert!(statuses[3] == 400 || statuses[3] == 415, "{v}");
    assert_eq!(statuses[4..], [200, 202], "{v}");
    assert_eq!((v["stored"].as_u64(), v["refused"].as_u64()), (Some(4), Some(2)), "{v}");
    let files: Vec<&str> = items.iter().map(|i| i["file"].as_str().unwrap()).collect();
    assert_eq!(files, ["m0.off", "m1.off", "empty.off", "notes.txt", "m0.off", "m2.off"]);
    assert_eq!(items[4]["shape_id"], items[0]["shape_id"], "the repeat is the first shape");
    assert_eq!(items[4]["duplicate"], true);
    assert!(items[2]["error"]["code"].is_string() && items[2].get("shape_id").is_none());
    let ids: Vec<String> =
        [0, 1, 5].iter().map(|&i| items[i]["shape_id"].as_str().unwrap().to_string()).collect();
    for (id, name) in ids.iter().zip(["m0", "m1", "m2"]) {
        let v = wait_done(&c, &server.base, id, WAIT);
        assert_eq!((v["status"].as_str(), v["name"].as_str()), (Some("ready"), Some(name)));
        assert_eq!(v["label"], "batch", "the form's label applies to every file");
    }
    // Rules of a batch: no `name` (each file has its own), no `wait`.
    let form = Form::new().text("name", "x").part("file", part(3)).part("file", part(4));
    let r = c.post(server.url("/v1/shapes")).multipart(form).send().unwrap();
    assert_eq!(r.status().as_u16(), 422);
    let form = Form::new().part("file", part(3)).part("file", part(4));
    let r = c.post(server.url("/v1/shapes?wait=5")).multipart(form).send().unwrap();
    assert_eq!(r.status().as_u16(), 422);
    // The single-file answer is unchanged by all this.
    let r = c.post(server.url("/v1/shapes")).multipart(Form::new().part("file", part(3))).send();
    let one: Value = r.unwrap().json().unwrap();
    assert!(one["shape_id"].is_string() && one.get("items").is_none(), "{one}");
    let fourth = one["shape_id"].as_str().unwrap().to_string();
    wait_done(&c, &server.base, &fourth, WAIT);

    // Batch search: shape ids and descriptors, in order, each as it would be alone.
    let (_, a) = get_json(&c, &server.url(&format!("/v1/shapes/{}", ids[0])));
    let a_desc = a["descriptor"]["values"].clone();
    let body = json!({
        "k": 3,
        "queries": [
            {"shape_id": ids[0]},
            {"shape_id": ids[1]},
            {"descriptor": a_desc},
            {"shape_id": "0".repeat(32)},
            {},
            {"shape_id": ids[2], "descriptor": a_desc},
            {"descriptor": [1.0, 2.0]},
        ]
    });
    let r = c.post(server.url("/v1/search/batch")).json(&body).send().unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let v: Value = r.json().unwrap();
    let results = v["results"].as_array().unwrap();
    let statuses: Vec<u64> = results.iter().map(|r| r["status"].as_u64().unwrap()).collect();
    assert_eq!(statuses, [200, 200, 200, 404, 422, 422, 422], "{v}");
    for (i, id) in ids[..2].iter().enumerate() {
        let (_, alone) = get_json(&c, &server.url(&format!("/v1/shapes/{id}/similar?k=3")));
        assert_eq!(results[i]["result"]["hits"], alone["hits"], "query {i} as /similar");
        assert_eq!(results[i]["result"]["query"], json!(id));
    }
    let hits = results[2]["result"]["hits"].as_array().unwrap();
    assert_eq!(hits[0]["id"], json!(ids[0]));
    assert_eq!(hits[0]["distance"].as_f64(), Some(0.0));
    let alone = c
        .post(server.url("/v1/search?k=3"))
        .json(&json!({"descriptor": a_desc}))
        .send()
        .unwrap()
        .json::<Value>()
        .unwrap();
    assert_eq!(results[2]["result"]["hits"], alone["hits"], "as /search");
    assert_error(&results[3], "not_found");
    // A label filter and `exact` apply to every query.
    let body = json!({"k": 10, "labels": ["batch"], "exact": true,
        "queries": [{"shape_id": fourth}, {"descriptor": a_desc}]});
    let v: Value =
        c.post(server.url("/v1/search/batch")).json(&body).send().unwrap().json().unwrap();
    for r in v["results"].as_array().unwrap() {
        let hits = r["result"]["hits"].as_array().unwrap();
        assert_eq!(hits.len(), 3, "the three shapes labelled batch: {r}");
        assert!(hits.iter().all(|h| h["label"] == "batch"), "{r}");
        assert_eq!(r["result"]["search"], "exact");
    }
    // Whole-request limits.
    let many: Vec<Value> = (0..257).map(|_| json!({"descriptor": a_desc})).collect();
    for bad in [
        json!({"queries": many}),
        json!({"queries": []}),
        json!({"k": 0, "queries": [{"descriptor": a_desc}]}),
        json!({"queries": [], "extra": 1}),
    ] {
        let r = c.post(server.url("/v1/search/batch")).json(&bad).send().unwrap();
        assert_eq!(r.status().as_u16(), 422, "{bad}");
    }
    assert_contract_held(&c, &server.base, None);
    server.stop();
}

/// Issue 16's descriptor-id bug stays fixed: 1,000 `POST /v1/search` with random
/// `descriptor_id`s each answer 422 at once (no index is built or kept for them), while
/// `/similar` from another connection keeps answering, and the real descriptor id still
/// searches. (The time taken is printed, not asserted: speed is a benchmark's business.)
#[test]
fn random_descriptor_ids_are_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let c = client();
    let server = TestServer::start(test_config(dir.path()));
    let mut ids = Vec::new();
    for (i, (label, m)) in mesh_family(4).iter().enumerate() {
        let (s, v) =
            upload(&c, &server.base, &format!("?name=m{i}&label={label}"), "model/off", to_off(m));
        assert_eq!(s, 202, "{v}");
        ids.push(v["shape_id"].as_str().expect("shape id").to_string());
    }
    for id in &ids {
        assert_eq!(wait_done(&c, &server.base, id, WAIT)["status"], "ready");
    }
    let (s, d) = get_json(&c, &server.url(&format!("/v1/shapes/{}", ids[1])));
    assert_eq!(s, 200, "{d}");
    let real_id = d["descriptor_id"].as_str().expect("descriptor id").to_string();
    let dim = d["descriptor"]["values"].as_array().map_or(128, Vec::len);
    let vector = vec![0.25f32; dim];
    let stop = std::sync::atomic::AtomicBool::new(false);
    let similar_ok = std::sync::atomic::AtomicUsize::new(0);
    let started = std::time::Instant::now();
    std::thread::scope(|s| {
        s.spawn(|| {
            let c = client();
            while !stop.load(std::sync::atomic::Ordering::SeqCst) {
                let (st, v) =
                    get_json(&c, &server.url(&format!("/v1/shapes/{}/similar?k=2", ids[2])));
                assert_eq!(st, 200, "/similar during the random ids: {v}");
                similar_ok.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            }
        });
        let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
        for i in 0..1000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let random_id = format!("td/{x:016x}/{i}");
            let body = json!({"descriptor_id": random_id, "descriptor": vector});
            let r = c.post(server.url("/v1/search?k=3")).json(&body).send().unwrap();
            let st = r.status().as_u16();
            let v: Value = r.json().unwrap_or(Value::Null);
            assert_eq!(st, 422, "{random_id}: {v}");
            assert_error(&v, "invalid_parameter");
        }
        stop.store(true, std::sync::atomic::Ordering::SeqCst);
    });
    eprintln!(
        "1,000 random descriptor ids refused in {:.2} s; {} /similar answered meanwhile",
        started.elapsed().as_secs_f64(),
        similar_ok.load(std::sync::atomic::Ordering::SeqCst)
    );
    assert!(similar_ok.load(std::sync::atomic::Ordering::SeqCst) > 0);
    let body = json!({"descriptor_id": real_id, "descriptor": vector});
    let r = c.post(server.url("/v1/search?k=3")).json(&body).send().unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let v: Value = r.json().unwrap();
    assert_eq!(v["hits"].as_array().map(Vec::len), Some(3), "{v}");
    server.stop();
}

/// `?meta.KEY=VALUE` on `/similar` and `POST /v1/search` (issue 15): only shapes whose metadata
/// holds every pair come back, `k` of them when `k` match, with labels too; numbers and
/// booleans match as JSON writes them; a PATCH of the metadata moves a shape in or out at once;
/// too many pairs are 422.
#[test]
fn metadata_filters_run_inside_the_search() {
    let dir = tempfile::tempdir().unwrap();
    let c = client();
    let server = TestServer::start(test_config(dir.path()));
    let family = mesh_family(8);
    let mut ids = Vec::new();
    for (i, (label, m)) in family.iter().enumerate() {
        let meta = json!({"shop": if i % 2 == 0 { "north" } else { "south" }, "year": 2020 + (i % 3), "ok": i < 4});
        let q = format!("?name=m{i}&label={label}&metadata={}", encode(&meta.to_string()));
        let (s, v) = upload(&c, &server.base, &q, "model/off", to_off(m));
        assert_eq!(s, 202, "{v}");
        ids.push(v["shape_id"].as_str().unwrap().to_string());
    }
    for id in &ids {
        assert_eq!(wait_done(&c, &server.base, id, WAIT)["status"], "ready");
    }
    let hits = |q: &str| -> Vec<String> {
        let (s, v) = get_json(&c, &server.url(&format!("/v1/shapes/{}/similar?k=10&{q}", ids[0])));
        assert_eq!(s, 200, "{q}: {v}");
        ids_of(&v)
    };
    let north: Vec<String> =
        (0..8).filter(|i| i % 2 == 0 && *i != 0).map(|i| ids[i].clone()).collect();
    let mut got = hits("meta.shop=north");
    got.sort();
    let mut want = north.clone();
    want.sort();
    assert_eq!(got, want, "every other north shape, and only those");
    // Two pairs (both must hold), a number, a boolean; with a label too.
    let got = hits("meta.shop=south&meta.year=2021");
    for id in &got {
        let i = ids.iter().position(|x| x == id).unwrap();
        assert!(i % 2 == 1 && 2020 + (i % 3) == 2021, "m{i} does not match");
    }
    assert_eq!(got.len(), (0..8).filter(|i| i % 2 == 1 && i % 3 == 1).count());
    assert_eq!(hits("meta.ok=true").len(), 3, "m1..m3 (m0 is the query)");
    assert!(hits("meta.ok=yes").is_empty(), "a boolean matches only as true/false");
    let label = &family[1].0;
    for id in hits(&format!("meta.ok=false&label={label}")) {
        let i = ids.iter().position(|x| *x == id).unwrap();
        assert!(i >= 4 && &family[i].0 == label, "m{i}");
    }
    // POST /v1/search with the same query string.
    let (_, d) = get_json(&c, &server.url(&format!("/v1/shapes/{}", ids[0])));
    let body = json!({"descriptor": d["descriptor"]["values"]});
    let r = c.post(server.url("/v1/search?k=10&meta.shop=north")).json(&body).send().unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let v: Value = r.json().unwrap();
    let mut got = ids_of(&v);
    got.sort();
    let mut want: Vec<String> = (0..8).filter(|i| i % 2 == 0).map(|i| ids[i].clone()).collect();
    want.sort();
    assert_eq!(got, want, "the query shape itself is stored, so it is among them: {v}");
    // A PATCH moves a shape in at once.
    let (s, v) = patch(
        &c,
        &server.url(&format!("/v1/shapes/{}", ids[1])),
        "application/merge-patch+json",
        r#"{"metadata": {"shop": "north"}}"#,
    );
    assert_eq!(s, 200, "{v}");
    assert!(hits("meta.shop=north").contains(&ids[1]));
    // Bounds.
    let many: Vec<String> = (0..17).map(|i| format!("meta.k{i}=v")).collect();
    let (s, v) =
        get_json(&c, &server.url(&format!("/v1/shapes/{}/similar?{}", ids[0], many.join("&"))));
    assert_eq!(s, 422, "{v}");
    let (s, _) = get_json(&c, &server.url(&format!("/v1/shapes/{}/similar?meta.=x", ids[0])));
    assert_eq!(s, 422);
    assert_contract_held(&c, &server.base, None);
    server.stop();
}

fn ids_of(v: &Value) -> Vec<String> {
    v["hits"]
        .as_array()
        .expect("hits")
        .iter()
        .map(|h| h["id"].as_str().unwrap().to_string())
        .collect()
}

fn encode(s: &str) -> String {
    s.bytes()
        .map(|b| match b {
            b'a'..=b'z' | b'A'..=b'Z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' => {
                (b as char).to_string()
            }
            _ => format!("%{b:02X}"),
        })
        .collect()
}

/// `POST /v1/reindex` after the configured descriptor changed: shapes stored under the old
/// one are queued for the new one and described by the running service's workers; then
/// every shape is ready under the new id and `/similar` searches it. Admin only (401 without
/// a key, 403 with a write key). A second call queues nothing. `tdsearch reindex --server`
/// (admin key, `--wait`) does the same from the command line.
#[test]
fn reindex_a_running_service_after_the_descriptor_changed() {
    let dir = tempfile::tempdir().unwrap();
    let c = client();
    let meshes = mesh_family(4);
    // Phase 1: stored and described under d2.
    let mut cfg = test_config(dir.path());
    cfg.descriptor.spec = "d2".into();
    let server = TestServer::start(cfg);
    let mut shape_ids = Vec::new();
    for (i, (label, mesh)) in meshes.iter().enumerate() {
        let q = format!("?name=m{i}&label={label}");
        let (s, v) = upload(&c, &server.base, &q, "model/x-off", to_off(mesh));
        assert_eq!(s, 202, "{v}");
        shape_ids.push(v["shape_id"].as_str().unwrap().to_string());
    }
    for id in &shape_ids {
        let v = wait_done(&c, &server.base, id, WAIT);
        assert!(v["descriptor_id"].as_str().unwrap().starts_with("d2/"), "{v}");
    }
    server.stop();

    // Phase 2: the service now configured with another descriptor, keys set.
    let mut cfg = test_config(dir.path());
    cfg.descriptor.spec = "shapedna".into();
    cfg.server.api_keys = vec!["admin-key-reindex-1".into()];
    cfg.server.write_keys = vec!["write-key-reindex-1".into()];
    let server = TestServer::start(cfg);
    let (_, before) = get_json(&c, &server.url(&format!("/v1/shapes/{}", shape_ids[0])));
    assert!(before["descriptor_id"].as_str().unwrap().starts_with("d2/"), "{before}");
    let (s, v) = post(&c, &server.url("/v1/reindex"));
    assert_eq!(s, 401, "{v}");
    assert_error(&v, "unauthorized");
    let r = c.post(server.url("/v1/reindex")).header("x-api-key", "write-key-reindex-1");
    let r = r.send().unwrap();
    assert_eq!(r.status().as_u16(), 403, "a write key is not enough");
    let admin = |path: &str| {
        let r = c.post(server.url(path)).header("x-api-key", "admin-key-reindex-1");
        let r = r.send().unwrap();
        (r.status().as_u16(), r.json::<Value>().unwrap())
    };
    let (s, v) = admin("/v1/reindex");
    assert_eq!(s, 202, "{v}");
    assert_eq!(v["queued"], 4, "{v}");
    assert_eq!(v["shapes"], 4, "{v}");
    let new_id = v["descriptor_id"].as_str().unwrap().to_string();
    assert!(new_id.starts_with("shapedna/"), "{v}");
    for id in &shape_ids {
        let v = wait_done(&c, &server.base, id, WAIT);
        assert_eq!(v["status"], "ready", "{v}");
        assert_eq!(v["descriptor_id"], new_id.as_str(), "{v}");
    }
    let (s, sim) = get_json(&c, &server.url(&format!("/v1/shapes/{}/similar?k=3", shape_ids[0])));
    assert_eq!(s, 200, "{sim}");
    assert_eq!(sim["descriptor_id"], new_id.as_str(), "{sim}");
    assert_eq!(sim["hits"].as_array().unwrap().len(), 3, "every other shape is in the new index");
    let (s, v) = admin("/v1/reindex");
    assert_eq!((s, v["queued"].as_u64()), (202, Some(0)), "nothing left to queue: {v}");

    // The command line against the same running service.
    let bin = tdsearch_binary().unwrap_or_else(|why| {
        panic!("reindex_a_running_service_after_the_descriptor_changed: {why}")
    });
    let run = |key: Option<&str>| {
        let mut cmd = std::process::Command::new(&bin);
        cmd.args(["reindex", "--server", &server.base, "--wait"]).env_remove("TDSEARCH_API_KEY");
        if let Some(k) = key {
            cmd.env("TDSEARCH_API_KEY", k);
        }
        let out = cmd.output().expect("run tdsearch");
        let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        (out.status.code(), text(&out.stdout), text(&out.stderr))
    };
    let (code, out, err) = run(Some("write-key-reindex-1"));
    assert_eq!(code, Some(1), "{out}\n{err}");
    assert!(err.contains("403"), "the refusal is shown: {err}");
    let (code, out, err) = run(Some("admin-key-reindex-1"));
    assert_eq!(code, Some(0), "{out}\n{err}");
    assert!(out.contains("queued 0 of 4 shapes for descriptor shapedna/"), "{out}");
    assert!(out.contains("the service's queue is empty"), "{out}");
    assert_contract_held(&c, &server.base, Some("admin-key-reindex-1"));
    server.stop();
}

/// Client-chosen external ids over real HTTP: an upload with `?external_id=` (or a multipart
/// `external_id` field) is found by `GET /v1/shapes?external_id=`; the same upload again is
/// the stored shape (200: a retry is safe); other geometry under a taken id is 409; stored
/// geometry under another id is the stored shape with `external_id` in `ignored`; bad ids and
/// an id for a batch are 422; deleting the shape frees the id; export keeps it.
#[test]
fn external_ids_make_uploads_idempotent() {
    use reqwest::blocking::multipart::{Form, Part};
    let dir = tempfile::tempdir().unwrap();
    let c = client();
    let server = TestServer::start(test_config(dir.path()));
    let family = mesh_family(3);
    let off = |i: usize| to_off(&family[i].1);
    let by_ext = |x: &str| {
        let (s, v) = get_json(&c, &server.url(&format!("/v1/shapes?external_id={x}")));
        assert_eq!(s, 200, "{v}");
        ids(&v)
    };
    let (s, a) = upload(&c, &server.base, "?external_id=sku-1&name=a", "model/x-off", off(0));
    assert_eq!(s, 202, "{a}");
    let a_id = a["shape_id"].as_str().unwrap().to_string();
    assert_eq!(by_ext("sku-1"), vec![a_id.clone()]);
    let (_, shape) = get_json(&c, &server.url(&format!("/v1/shapes/{a_id}")));
    assert_eq!(shape["external_id"], "sku-1", "{shape}");
    assert!(by_ext("sku-2").is_empty());
    // A retried upload: the stored shape, nothing ignored.
    let (s, again) = upload(&c, &server.base, "?external_id=sku-1&name=a", "model/x-off", off(0));
    assert_eq!(s, 200, "{again}");
    assert_eq!(again["shape_id"], a_id.as_str());
    assert!(again["ignored"].as_array().is_none_or(Vec::is_empty), "nothing ignored: {again}");
    // Other geometry under a taken id.
    let (s, v) = upload(&c, &server.base, "?external_id=sku-1", "model/x-off", off(1));
    assert_eq!(s, 409, "{v}");
    assert_error(&v, "conflict");
    assert!(v["error"]["message"].as_str().unwrap().contains(&a_id), "names the holder: {v}");
    // Stored geometry under another id: the stored shape; the id is not applied.
    let (s, v) = upload(&c, &server.base, "?external_id=sku-2", "model/x-off", off(0));
    assert_eq!(s, 200, "{v}");
    assert_eq!(v["shape_id"], a_id.as_str());
    assert_eq!(v["ignored"], serde_json::json!(["external_id"]), "{v}");
    assert!(by_ext("sku-2").is_empty());
    // Bad ids and an id for several files.
    for bad in ["", "a%0Ab", &"x".repeat(257)] {
        let q = format!("?external_id={bad}");
        let (s, v) = upload(&c, &server.base, &q, "model/x-off", off(1));
        assert_eq!(s, 422, "{bad:?}: {v}");
    }
    let part = |i: usize| Part::bytes(off(i)).file_name(format!("m{i}.off"));
    let form = Form::new().text("external_id", "sku-3").part("file", part(1)).part("file", part(2));
    let r = c.post(server.url("/v1/shapes")).multipart(form).send().unwrap();
    assert_eq!(r.status().as_u16(), 422);
    // A multipart field gives one file its id.
    let form = Form::new().text("external_id", "sku-3").part("file", part(1));
    let r = c.post(server.url("/v1/shapes")).multipart(form).send().unwrap();
    assert_eq!(r.status().as_u16(), 202);
    let b: Value = r.json().unwrap();
    assert_eq!(by_ext("sku-3"), vec![b["shape_id"].as_str().unwrap().to_string()]);
    // Deleting frees the id for other geometry.
    let r = c.delete(server.url(&format!("/v1/shapes/{a_id}"))).send().unwrap();
    assert_eq!(r.status().as_u16(), 204);
    assert!(by_ext("sku-1").is_empty());
    let (s, v) = upload(&c, &server.base, "?external_id=sku-1", "model/x-off", off(2));
    assert_eq!(s, 202, "{v}");
    let new_a = v["shape_id"].as_str().unwrap().to_string();
    assert_eq!(by_ext("sku-1"), vec![new_a.clone()]);
    for id in [&new_a, b["shape_id"].as_str().unwrap()] {
        assert_eq!(wait_done(&c, &server.base, id, WAIT)["status"], "ready");
    }
    assert_contract_held(&c, &server.base, None);
    server.stop();

    // `tdsearch export` carries the id and `import` restores it.
    let bin = tdsearch_binary()
        .unwrap_or_else(|why| panic!("external_ids_make_uploads_idempotent: {why}"));
    let out = std::process::Command::new(&bin)
        .args(["export", "--data", dir.path().to_str().unwrap()])
        .output()
        .expect("export");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines = String::from_utf8(out.stdout).unwrap();
    let line = lines.lines().find(|l| l.contains(&new_a)).expect("the shape's line");
    assert_eq!(serde_json::from_str::<Value>(line).unwrap()["external_id"], "sku-1");
    let file = dir.path().join("export.jsonl");
    std::fs::write(&file, &lines).unwrap();
    let into = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(&bin)
        .args(["import", file.to_str().unwrap(), "--data", into.path().to_str().unwrap()])
        .output()
        .expect("import");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let server = TestServer::start(test_config(into.path()));
    let (_, v) = get_json(&c, &server.url("/v1/shapes?external_id=sku-3"));
    assert_eq!(ids(&v), vec![b["shape_id"].as_str().unwrap().to_string()], "{v}");
    server.stop();
}

/// Collections (issue 16): each with its descriptor, its own duplicates, external ids,
/// listing and neighbours; the unscoped routes are the `default` collection; deleting a
/// collection deletes its shapes and nothing else.
#[test]
fn collections_hold_their_own_shapes_descriptor_and_neighbours() {
    let dir = tempfile::tempdir().unwrap();
    let c = client();
    let server = TestServer::start(test_config(dir.path()));
    let post_json = |path: &str, body: Value| {
        let r = c.post(server.url(path)).json(&body).send().unwrap();
        let status = r.status().as_u16();
        let location = r.headers().get("location").map(|v| v.to_str().unwrap().to_owned());
        (status, r.json::<Value>().unwrap_or(Value::Null), location)
    };
    let (s, parts, location) =
        post_json("/v1/collections", serde_json::json!({"name": "parts", "descriptor": "d2"}));
    assert_eq!(s, 201, "{parts}");
    assert!(location.unwrap().ends_with("/v1/collections/parts"));
    let parts_d = parts["descriptor_id"].as_str().unwrap().to_owned();
    assert!(parts_d.starts_with("d2/"), "{parts}");
    for (body, status) in [
        (serde_json::json!({"name": "parts"}), 409),
        (serde_json::json!({"name": "default"}), 409),
        (serde_json::json!({"name": "Bad Name"}), 422),
        (serde_json::json!({"name": "x", "descriptor": "nope"}), 422),
        (serde_json::json!({"name": "x", "other": 1}), 422),
    ] {
        let (s, v, _) = post_json("/v1/collections", body.clone());
        assert_eq!(s, status, "{body}: {v}");
    }
    let (_, list) = get_json(&c, &server.url("/v1/collections"));
    let names: Vec<&str> =
        list["items"].as_array().unwrap().iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["default", "parts"], "{list}");
    let default_d = list["items"][0]["descriptor_id"].as_str().unwrap().to_owned();
    assert_ne!(default_d, parts_d);
    assert_eq!(get_json(&c, &server.url("/v1/collections/nope")).0, 404);

    let family = mesh_family(3);
    let off = |i: usize| to_off(&family[i].1);
    let put = |coll: Option<&str>, i: usize, query: &str| {
        let path = match coll {
            Some(c) => format!("/v1/collections/{c}/shapes{query}"),
            None => format!("/v1/shapes{query}"),
        };
        let r = c
            .post(server.url(&path))
            .header("content-type", "model/x-off")
            .body(off(i))
            .send()
            .unwrap();
        let status = r.status().as_u16();
        (status, r.json::<Value>().unwrap_or(Value::Null))
    };
    assert_eq!(put(Some("nope"), 0, "").0, 404, "an unknown collection takes nothing");
    let id = |v: &Value| v["shape_id"].as_str().unwrap().to_owned();
    let (s, d0) = put(None, 0, "?external_id=sku-1");
    assert_eq!(s, 202, "{d0}");
    let (_, d1) = put(None, 1, "");
    // The same geometry and external id in another collection: another shape.
    let (s, p0) = put(Some("parts"), 0, "?external_id=sku-1&name=p0");
    assert_eq!(s, 202, "not a duplicate of the default collection's: {p0}");
    let (_, p2) = put(Some("parts"), 2, "?name=p2");
    let (s, again) = put(Some("parts"), 0, "");
    assert_eq!((s, id(&again)), (200, id(&p0)), "a duplicate within the collection: {again}");
    for v in [&d0, &d1, &p0, &p2] {
        assert_eq!(wait_done(&c, &server.base, &id(v), WAIT)["status"], "ready");
    }
    let (_, shape) = get_json(&c, &server.url(&format!("/v1/shapes/{}", id(&p0))));
    assert_eq!(
        (shape["collection"].as_str(), shape["descriptor_id"].as_str()),
        (Some("parts"), Some(parts_d.as_str()))
    );
    let listed = |path: &str| {
        let (s, v) = get_json(&c, &server.url(path));
        assert_eq!(s, 200, "{v}");
        let mut ids = ids(&v);
        ids.sort();
        ids
    };
    let sorted = |mut v: Vec<String>| {
        v.sort();
        v
    };
    assert_eq!(listed("/v1/collections/parts/shapes"), sorted(vec![id(&p0), id(&p2)]));
    assert_eq!(listed("/v1/shapes"), sorted(vec![id(&d0), id(&d1)]));
    assert_eq!(listed("/v1/collections/default/shapes"), sorted(vec![id(&d0), id(&d1)]));
    assert_eq!(listed("/v1/collections/parts/shapes?external_id=sku-1"), vec![id(&p0)]);
    assert_eq!(listed("/v1/shapes?external_id=sku-1"), vec![id(&d0)]);

    // Neighbours stay within the collection, under its descriptor.
    let similar = |shape: &str| {
        let (s, v) = get_json(&c, &server.url(&format!("/v1/shapes/{shape}/similar?k=10")));
        assert_eq!(s, 200, "{v}");
        let hits: Vec<String> = v["hits"]
            .as_array()
            .unwrap()
            .iter()
            .map(|h| h["id"].as_str().unwrap().into())
            .collect();
        (v["descriptor_id"].as_str().unwrap().to_owned(), hits)
    };
    assert_eq!(similar(&id(&p0)), (parts_d.clone(), vec![id(&p2)]));
    assert_eq!(similar(&id(&d0)), (default_d.clone(), vec![id(&d1)]));
    let values = shape["descriptor"]["values"].clone();
    let (s, v, _) =
        post_json("/v1/collections/parts/search?k=5", serde_json::json!({"descriptor": values}));
    assert_eq!(s, 200, "{v}");
    assert_eq!(v["hits"][0]["id"], id(&p0).as_str(), "{v}");
    assert_eq!(v["hits"].as_array().unwrap().len(), 2, "the parts only: {v}");
    let (s, v, _) = post_json(
        "/v1/collections/parts/search",
        serde_json::json!({"descriptor": values, "descriptor_id": default_d}),
    );
    assert_eq!(s, 422, "another collection's descriptor: {v}");
    // A mesh body is described with the collection's descriptor.
    let r = c
        .post(server.url("/v1/collections/parts/search?k=1"))
        .header("content-type", "model/x-off")
        .body(off(2))
        .send()
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let v: Value = r.json().unwrap();
    assert_eq!(
        (v["descriptor_id"].as_str(), v["hits"][0]["id"].as_str()),
        (Some(parts_d.as_str()), Some(id(&p2).as_str()))
    );
    let (s, v, _) = post_json(
        "/v1/collections/parts/search/batch",
        serde_json::json!({"queries": [{"shape_id": id(&p0)}, {"shape_id": id(&d0)}]}),
    );
    assert_eq!(s, 200, "{v}");
    assert_eq!(v["results"][0]["result"]["hits"][0]["id"], id(&p2).as_str(), "{v}");
    assert_eq!(v["results"][1]["status"], 422, "a shape of another collection: {v}");
    let (_, info) = get_json(&c, &server.url("/v1/collections/parts"));
    assert_eq!(info["shapes"], 2, "{info}");
    assert_contract_held(&c, &server.base, None);

    // Deleting: not the default; the collection's shapes go, the default's stay (with the
    // mesh file they share).
    let del = |path: &str| c.delete(server.url(path)).send().unwrap().status().as_u16();
    assert_eq!(del("/v1/collections/default"), 409);
    assert_eq!(del("/v1/collections/parts"), 204);
    assert_eq!(del("/v1/collections/parts"), 404);
    assert_eq!(get_json(&c, &server.url(&format!("/v1/shapes/{}", id(&p0)))).0, 404);
    let r = c.get(server.url(&format!("/v1/shapes/{}/mesh", id(&d0)))).send().unwrap();
    assert_eq!(r.status().as_u16(), 200, "the default collection's mesh is kept");
    assert_eq!(similar(&id(&d0)).1, vec![id(&d1)]);
    let (_, list) = get_json(&c, &server.url("/v1/collections"));
    assert_eq!(list["items"].as_array().unwrap().len(), 1, "{list}");
    // The name is taken again once the old shapes have left the store (409 until then; two
    // shapes take milliseconds), and the new collection has none of them.
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    let made = loop {
        let (s, v, _) =
            post_json("/v1/collections", serde_json::json!({"name": "parts", "descriptor": "d2"}));
        if s != 409 || std::time::Instant::now() > deadline {
            break (s, v);
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(made.0, 201, "{}", made.1);
    assert_eq!(made.1["shapes"], 0, "{}", made.1);
    assert_eq!(get_json(&c, &server.url(&format!("/v1/shapes/{}", id(&p2)))).0, 404);
    server.stop();
}
