//! The distributed mode: `tdsearch serve` with `queue.url` (jobs through a real NATS JetStream
//! server started here) and `tdsearch worker` processes (the real binary) computing them.
//! `#[ignore]`d in a plain `cargo test` (they need nats-server); `scripts/test.sh` runs them.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use tdsearch_e2e::*;
use tdsearch_mesh::{primitives, TriMesh};
use tdsearch_nats::testing::NatsServer;

/// A `tdsearch worker --queue URL --threads 1` process, started once it says it runs.
fn spawn_worker(url: &str) -> Child {
    let bin = tdsearch_binary().expect("the tdsearch binary (scripts/test.sh builds it)");
    let mut child = Command::new(bin)
        .args(["worker", "--queue", url, "--threads", "1"])
        .env("TDSEARCH__QUEUE__ACK_WAIT_SECS", "2")
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn tdsearch worker");
    let mut line = String::new();
    BufReader::new(child.stdout.take().expect("stdout")).read_line(&mut line).expect("read");
    assert!(line.starts_with("tdsearch worker: 1 threads"), "worker said: {line:?}");
    child
}

fn count(c: &reqwest::blocking::Client, base: &str, ids: &[String], status: &str) -> usize {
    ids.iter()
        .filter(|id| get_json(c, &format!("{base}/v1/shapes/{id}")).1["status"] == status)
        .count()
}

/// An API node that computes nothing (`workers.enabled = false`), jobs through JetStream, and
/// worker processes: every acknowledged upload becomes ready although the first worker is
/// killed with SIGKILL while it computes (its job is redelivered after `ack_wait`), and
/// `/similar` answers from the primary's index.
#[test]
#[ignore = "needs nats-server (scripts/test.sh runs it)"]
fn nats_remote_workers_compute_every_acknowledged_upload_through_a_kill() {
    let nats = NatsServer::start();
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    config.workers.enabled = false;
    config.queue.url = nats.url();
    config.queue.ack_wait_secs = 2.0;
    let server = TestServer::start(config);
    let c = client();
    // A larger mesh first (about a second to describe), then small ones behind it.
    let big = {
        let s = primitives::geodesic_sphere(6);
        let p = s.positions().iter().map(|p| [p[0] * 1.3, p[1], p[2]]).collect();
        f32_exact(&TriMesh::from_raw(p, s.faces().to_vec()).unwrap())
    };
    let mut meshes = vec![big];
    meshes.extend(mesh_family(8).into_iter().map(|(_, m)| m));
    let mut ids = Vec::new();
    for m in &meshes {
        let (s, v) = upload(&c, &server.base, "", "application/octet-stream", to_off(m));
        assert_eq!(s, 202, "{v}");
        ids.push(v["shape_id"].as_str().expect("shape_id").to_string());
    }
    let (_, ready) = get_json(&c, &server.url("/readyz"));
    assert_eq!(ready["queue_depth"], meshes.len(), "every job waits in JetStream: {ready}");
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(count(&c, &server.base, &ids, "ready"), 0, "the API node computes nothing");

    let mut first = spawn_worker(&nats.url());
    std::thread::sleep(Duration::from_millis(300));
    first.kill().expect("SIGKILL the first worker");
    let _ = first.wait();
    let mut second = spawn_worker(&nats.url());
    for id in &ids {
        let v = wait_done(&c, &server.base, id, Duration::from_secs(120));
        assert_eq!(v["status"], "ready", "{v}");
    }
    assert_eq!(count(&c, &server.base, &ids, "ready"), ids.len());
    let (s, v) = get_json(&c, &server.url(&format!("/v1/shapes/{}/similar?k=3", ids[1])));
    assert_eq!(s, 200, "{v}");
    assert_eq!(v["hits"].as_array().map(Vec::len), Some(3), "{v}");
    let (_, ready) = get_json(&c, &server.url("/readyz"));
    assert_eq!(ready["queue_depth"], 0, "{ready}");
    assert_eq!(ready["indexed"], ids.len(), "{ready}");
    let _ = second.kill();
    let _ = second.wait();
    server.stop();
}
