//! Backups over real HTTP (issue 16): a snapshot of the running service, downloaded, restored
//! with the real `tdsearch restore` into a new data directory, answers exactly as the service
//! did when it was taken.

use std::time::{Duration, Instant};

use serde_json::{json, Value};
use tdsearch_e2e::*;

const ADMIN: &str = "admin-key-0001";
const WRITER: &str = "write-key-0001";

fn get(c: &reqwest::blocking::Client, url: &str) -> (u16, Value) {
    let r = c.get(url).bearer_auth(ADMIN).send().expect("get");
    let s = r.status().as_u16();
    (s, r.json().unwrap_or(Value::Null))
}

/// What a client sees of a service: every shape, its neighbours and its mesh.
fn answers(c: &reqwest::blocking::Client, base: &str) -> Vec<Value> {
    let (s, list) = get(c, &format!("{base}/v1/shapes?limit=500"));
    assert_eq!(s, 200, "{list}");
    let mut out = vec![list.clone()];
    for shape in list["items"].as_array().unwrap() {
        let id = shape["id"].as_str().unwrap();
        out.push(get(c, &format!("{base}/v1/shapes/{id}")).1);
        out.push(get(c, &format!("{base}/v1/shapes/{id}/similar?k=10")).1);
        let mesh = c.get(format!("{base}/v1/shapes/{id}/mesh")).send().unwrap().bytes().unwrap();
        out.push(json!(String::from_utf8_lossy(&mesh)));
    }
    out.push(get(c, &format!("{base}/v1/jobs?limit=500")).1);
    out
}

#[test]
fn a_snapshot_restored_answers_as_the_service_did() {
    let bin =
        tdsearch_binary().expect("the tdsearch binary (cargo build --profile ci -p tdsearch)");
    let dir = tempfile::tempdir().unwrap();
    let c = client();
    let keyed = |d: &std::path::Path| {
        let mut cfg = test_config(d);
        cfg.server.api_keys = vec![ADMIN.into()];
        cfg.server.write_keys = vec![WRITER.into()];
        cfg
    };
    let server = TestServer::start(keyed(dir.path()));
    let family = mesh_family(5);
    let mut ids = Vec::new();
    for (i, (label, mesh)) in family.iter().enumerate() {
        let r = c
            .post(server.url(&format!("/v1/shapes?wait=60&label={label}&name=m{i}")))
            .bearer_auth(WRITER)
            .header("content-type", "model/x-off")
            .body(to_off(mesh))
            .send()
            .unwrap();
        assert_eq!(r.status().as_u16(), 201);
        ids.push(r.json::<Value>().unwrap()["shape_id"].as_str().unwrap().to_string());
    }
    let r = c
        .patch(server.url(&format!("/v1/shapes/{}", ids[0])))
        .bearer_auth(WRITER)
        .json(&json!({"metadata": {"reviewed": true}}))
        .send()
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);

    // Admin only.
    let post = || c.post(server.url("/v1/snapshots"));
    assert_eq!(post().send().unwrap().status().as_u16(), 401);
    assert_eq!(post().bearer_auth(WRITER).send().unwrap().status().as_u16(), 403);
    assert_eq!(
        c.get(server.url("/v1/snapshots")).bearer_auth(WRITER).send().unwrap().status().as_u16(),
        403
    );
    let r = post().bearer_auth(ADMIN).send().unwrap();
    assert_eq!(r.status().as_u16(), 202);
    let name = r.json::<Value>().unwrap()["name"].as_str().unwrap().to_string();
    let before = answers(&c, &server.base);
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let (_, list) = get(&c, &server.url("/v1/snapshots"));
        let item = list["items"].as_array().unwrap().iter().find(|i| i["name"] == name).cloned();
        let item = item.unwrap_or_else(|| panic!("{name} not listed: {list}"));
        if item["state"] == "ready" {
            assert!(item["bytes"].as_u64().unwrap() > 1000, "{item}");
            break;
        }
        assert_eq!(item["state"], "writing", "{item}");
        assert!(Instant::now() < deadline, "snapshot not ready: {item}");
        std::thread::sleep(Duration::from_millis(50));
    }
    for bad in ["nope", "snapshot-1-..%2F..%2Fdb", "..%2Fconf"] {
        let (s, _) = get(&c, &server.url(&format!("/v1/snapshots/{bad}")));
        assert_eq!(s, 404, "{bad}");
    }
    let r = c.get(server.url(&format!("/v1/snapshots/{name}"))).bearer_auth(ADMIN).send().unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let file = dir.path().join("download.tdsnap");
    std::fs::write(&file, r.bytes().unwrap()).unwrap();
    // A shape uploaded after the snapshot is not in it.
    let r = c
        .post(server.url("/v1/shapes?wait=60"))
        .bearer_auth(WRITER)
        .header("content-type", "model/x-off")
        .body(to_off(&mesh_family(7)[6].1))
        .send()
        .unwrap();
    assert_eq!(r.status().as_u16(), 201);
    assert_contract_held(&c, &server.base, Some(ADMIN));
    server.stop();

    // Restore with the real binary into a new directory; a non-empty one is refused (exit 1).
    let restored = tempfile::tempdir().unwrap();
    let target = restored.path().join("data");
    let run = |to: &std::path::Path| {
        std::process::Command::new(&bin)
            .args(["restore", file.to_str().unwrap(), "--data", to.to_str().unwrap()])
            .output()
            .unwrap()
    };
    let out = run(&target);
    assert!(out.status.success(), "restore: {}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("restored 5 shapes"), "{out:?}");
    let again = run(&target);
    assert_eq!(again.status.code(), Some(1), "{again:?}");
    let mut damaged = std::fs::read(&file).unwrap();
    let at = damaged.len() / 2;
    damaged[at] ^= 1;
    std::fs::write(&file, &damaged).unwrap();
    let other = restored.path().join("other");
    assert_eq!(run(&other).status.code(), Some(1), "a damaged snapshot is refused");
    assert!(!other.exists(), "nothing left of a refused restore");

    let server = TestServer::start(keyed(&target));
    assert_eq!(answers(&c, &server.base), before, "the restored service answers the same");
    // Snapshot files are not part of a snapshot: the restored service has none.
    let (_, list) = get(&c, &server.url("/v1/snapshots"));
    assert_eq!(list["items"], json!([]));
    server.stop();

    // Deleting a snapshot.
    let server = TestServer::start(keyed(dir.path()));
    let del = || {
        c.delete(server.url(&format!("/v1/snapshots/{name}"))).bearer_auth(ADMIN).send().unwrap()
    };
    assert_eq!(del().status().as_u16(), 204);
    assert_eq!(del().status().as_u16(), 404);
    assert_contract_held(&c, &server.base, Some(ADMIN));
    server.stop();
}

/// Drops what an import cannot keep: job ids (the new directory has its own jobs).
fn without_jobs(mut v: Value) -> Value {
    match &mut v {
        Value::Object(m) => {
            m.remove("job_id");
            for x in m.values_mut() {
                *x = without_jobs(x.take());
            }
        }
        Value::Array(a) => {
            for x in a.iter_mut() {
                *x = without_jobs(x.take());
            }
        }
        _ => {}
    }
    v
}

/// `tdsearch export` then `tdsearch import` into a new directory: a service on it answers
/// every shape, neighbour list and mesh as the first did (job ids aside); importing again
/// changes nothing; a line whose mesh was altered is refused (exit 3) and named.
#[test]
fn export_then_import_answers_as_the_service_did() {
    let bin =
        tdsearch_binary().expect("the tdsearch binary (cargo build --profile ci -p tdsearch)");
    let dir = tempfile::tempdir().unwrap();
    let c = client();
    let keyed = |d: &std::path::Path| {
        let mut cfg = test_config(d);
        cfg.server.api_keys = vec![ADMIN.into()];
        cfg
    };
    let server = TestServer::start(keyed(dir.path()));
    for (i, (label, mesh)) in mesh_family(5).iter().enumerate() {
        let r = c
            .post(server.url(&format!("/v1/shapes?wait=60&label={label}&name=m{i}")))
            .bearer_auth(ADMIN)
            .header("content-type", "model/x-off")
            .body(to_off(mesh))
            .send()
            .unwrap();
        assert_eq!(r.status().as_u16(), 201);
    }
    let before = answers(&c, &server.base);
    server.stop();

    let run = |args: &[&str]| {
        let out = std::process::Command::new(&bin).args(args).output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        (out.status.code(), stdout, stderr)
    };
    let file = dir.path().join("shapes.jsonl");
    let (code, _, err) =
        run(&["export", "--data", dir.path().to_str().unwrap(), "--out", file.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("exported 5 shapes"), "{err}");
    let text = std::fs::read_to_string(&file).unwrap();
    assert_eq!(text.lines().count(), 5);
    let first: Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    assert_eq!(first["status"], "ready", "{first}");
    assert!(first["descriptors"][0]["values"].as_array().is_some_and(|v| !v.is_empty()));

    let target = tempfile::tempdir().unwrap();
    let t = target.path().to_str().unwrap();
    let (code, out, err) = run(&["import", file.to_str().unwrap(), "--data", t]);
    assert_eq!(code, Some(0), "{out}\n{err}");
    assert!(out.contains("imported 5 shapes (0 already there, 0 refused)"), "{out}");
    let (code, out, _) = run(&["import", file.to_str().unwrap(), "--data", t]);
    assert_eq!(code, Some(0));
    assert!(out.contains("imported 0 shapes (5 already there, 0 refused)"), "{out}");
    // An altered mesh: refused by its hash, the line named, exit 3.
    let mut line: Value = serde_json::from_str(text.lines().nth(1).unwrap()).unwrap();
    line["id"] = json!("0123456789abcdef0123456789abcdef");
    line["mesh"] = json!(base64_of(b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n"));
    let bad = dir.path().join("bad.jsonl");
    std::fs::write(&bad, format!("{line}\nnot json\n")).unwrap();
    let (code, out, err) = run(&["import", bad.to_str().unwrap(), "--data", t]);
    assert_eq!(code, Some(3), "{out}\n{err}");
    assert!(err.contains("line 1") && err.contains("hash") && err.contains("line 2"), "{err}");

    let server = TestServer::start(keyed(target.path()));
    let after = answers(&c, &server.base);
    // The jobs list (last) is the new directory's own.
    let n = before.len() - 1;
    assert_eq!(
        without_jobs(Value::Array(after[..n].to_vec())),
        without_jobs(Value::Array(before[..n].to_vec()))
    );
    server.stop();
}

fn base64_of(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::new();
    for chunk in bytes.chunks(3) {
        let b = [chunk[0], *chunk.get(1).unwrap_or(&0), *chunk.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for i in 0..4 {
            if i <= chunk.len() {
                out.push(A[((n >> (18 - 6 * i)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}
