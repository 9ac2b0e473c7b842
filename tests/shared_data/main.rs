//! End-to-end tests on real third-party meshes of `../shared/data` (academic-use data, not in
//! this repository). Each is `#[ignore]`d with that reason, so a plain `cargo test` lists it as
//! ignored; `scripts/test.sh` runs them whenever the data is present (CI has it). Inside, a
//! missing file is a failure, never a silent pass.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use serde_json::Value;
use tdsearch_e2e::*;

/// `<workspace>/../shared/data/<rel>`, which must exist.
fn shared(rel: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data").join(rel);
    assert!(p.exists(), "{} is missing: this test needs ../shared/data", p.display());
    p
}

/// Every mesh of `psb_train` (151 messy web and CAD meshes: holes, non-manifold edges, many
/// pieces, repeated vertices, slivers) uploaded over real HTTP to a real server: none is
/// refused, every job ends, and none fails (with the cotan Laplacian 16 failed: zero-mass
/// vertices, and non-converging solves on meshes of many pieces; the default's `L=auto`
/// describes every mesh that passes validation). The failures are printed.
#[test]
#[ignore = "reads ../shared/data (academic-use meshes); scripts/test.sh runs it"]
fn shared_data_psb_train_every_upload_becomes_ready() {
    let labels = std::fs::read_to_string(shared("psb_train/labels.csv")).expect("labels.csv");
    let files: Vec<(String, String)> = labels
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let (f, c) = l.split_once(',').expect("file,class");
            (f.to_string(), c.to_string())
        })
        .collect();
    assert_eq!(files.len(), 151, "psb_train lists 151 meshes");
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = test_config(dir.path());
    cfg.workers.count = 2;
    cfg.workers.max_queue_depth = 10_000;
    let server = TestServer::start(cfg);
    let c = client();
    let mut ids = Vec::new();
    let mut refused = Vec::new();
    for (file, class) in &files {
        let bytes = std::fs::read(shared(&format!("psb_train/{file}"))).expect("read mesh");
        let (s, v) = upload(&c, &server.base, &format!("?label={class}"), "model/x-off", bytes);
        match s {
            200..=202 => ids.push((file.clone(), v["shape_id"].as_str().unwrap().to_string())),
            _ => refused.push(format!("{file}: {s} {v}")),
        }
    }
    assert!(refused.is_empty(), "{} uploads refused:\n{}", refused.len(), refused.join("\n"));
    let start = Instant::now();
    let mut failed = Vec::new();
    for (file, id) in &ids {
        let v: Value = wait_done(&c, &server.base, id, Duration::from_secs(900));
        if v["status"] != "ready" {
            failed.push(format!("{file}: {}", v["reason"]));
        }
    }
    eprintln!("{} shapes ready after {:.1} s of waiting", ids.len(), start.elapsed().as_secs_f64());
    eprintln!("{} of {} failed:\n{}", failed.len(), ids.len(), failed.join("\n"));
    assert!(failed.is_empty(), "{} of {} failed:\n{}", failed.len(), ids.len(), failed.join("\n"));
    server.stop();
}
