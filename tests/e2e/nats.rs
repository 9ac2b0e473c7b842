//! The distributed mode: `tdsearch serve` with `queue.url` (jobs through a real NATS JetStream
//! server started here) and `tdsearch worker` processes (the real binary) computing them, under
//! the faults of issue 14: workers SIGKILLed mid-job, a poison mesh that crashes its compute
//! process, the API node SIGKILLed with jobs in flight. Each ends with every acknowledged
//! upload ready (or the poison one failed) exactly once, with the descriptors a clean
//! computation gives, bit for bit. `#[ignore]`d in a plain `cargo test` (they need
//! nats-server); `scripts/test.sh` runs them.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;
use tdsearch_descriptor::DescriptorSpec;
use tdsearch_e2e::*;
use tdsearch_mesh::{primitives, Limits, TriMesh};
use tdsearch_nats::testing::NatsServer;

const ACK_WAIT: &str = "1";

/// A worker process, SIGKILLed when dropped (also when a test fails: an orphan would hold
/// the test's output open).
struct Worker(Child);

impl Drop for Worker {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A `tdsearch worker --queue URL --threads 1` process, returned once it says it runs.
fn spawn_worker(url: &str, env: &[(&str, &str)]) -> Worker {
    let bin = tdsearch_binary().expect("the tdsearch binary (scripts/test.sh builds it)");
    let mut child = Command::new(bin)
        .args(["worker", "--queue", url, "--threads", "1"])
        .env("TDSEARCH__QUEUE__ACK_WAIT_SECS", ACK_WAIT)
        .env("RUST_LOG", "error")
        .envs(env.iter().copied())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn tdsearch worker");
    let mut line = String::new();
    BufReader::new(child.stdout.take().expect("stdout")).read_line(&mut line).expect("read");
    assert!(line.starts_with("tdsearch worker: 1 threads"), "worker said: {line:?}");
    Worker(child)
}

fn kill9(worker: Worker) {
    drop(worker);
}

/// `n` distinct geodesic spheres of frequency `freq` (`10 freq^2 + 2` vertices: 4 gives 162,
/// a few ms to describe; 20 gives 4,002; 40 gives 16,002, about half a second), as OFF bytes.
fn spheres(freq: usize, n: usize) -> Vec<Vec<u8>> {
    let s = primitives::geodesic_sphere(freq);
    (0..n)
        .map(|i| {
            let (a, b) = (1.0 + 0.04 * i as f64, 1.0 + 0.015 * (i % 5) as f64);
            let p = s.positions().iter().map(|p| [p[0] * a, p[1] * b, p[2]]).collect();
            to_off(&f32_exact(&TriMesh::from_raw(p, s.faces().to_vec()).unwrap()))
        })
        .collect()
}

/// The default descriptor of `off`, computed here in-process: what every stored one must equal.
fn clean_descriptor(off: &[u8]) -> Vec<f32> {
    let limits = Limits::default();
    let p = tdsearch_engine::prepare_mesh(off, None, &limits).expect("a valid mesh");
    let spec = DescriptorSpec::default();
    tdsearch_engine::compute_job(&p.canonical, &spec.id(), &spec, &limits)
        .expect("computes")
        .0
        .values
}

fn upload_all(
    c: &reqwest::blocking::Client,
    base: &str,
    meshes: &[(String, Vec<u8>)],
) -> Vec<String> {
    meshes
        .iter()
        .map(|(name, off)| {
            let (s, v) =
                upload(c, base, &format!("?name={name}"), "application/octet-stream", off.clone());
            assert_eq!(s, 202, "{v}");
            v["shape_id"].as_str().expect("shape_id").to_string()
        })
        .collect()
}

/// Every upload is one shape and one job (nothing duplicated), each shape `ready` with the
/// clean descriptor, except `failed_names`, which are `failed` with a reason containing
/// `reason`.
fn assert_exactly_once(
    c: &reqwest::blocking::Client,
    base: &str,
    meshes: &[(String, Vec<u8>)],
    ids: &[String],
    failed_names: &[&str],
    reason: &str,
) {
    let (_, list) = get_json(c, &format!("{base}/v1/shapes?limit=500"));
    assert_eq!(list["items"].as_array().map(Vec::len), Some(ids.len()), "one shape per upload");
    let (_, jobs) = get_json(c, &format!("{base}/v1/jobs?limit=500"));
    assert_eq!(jobs["items"].as_array().map(Vec::len), Some(ids.len()), "one job per upload");
    for ((name, off), id) in meshes.iter().zip(ids) {
        let v = wait_done(c, base, id, Duration::from_secs(180));
        if failed_names.contains(&name.as_str()) {
            assert_eq!(v["status"], "failed", "{v}");
            let why = v["reason"].as_str().or(v["error"].as_str()).unwrap_or_default();
            assert!(v.to_string().contains(reason), "{name}: reason {why:?} in {v}");
            continue;
        }
        assert_eq!(v["status"], "ready", "{name}: {v}");
        let stored: Vec<f32> = v["descriptor"]["values"]
            .as_array()
            .expect("values")
            .iter()
            .map(|x| x.as_f64().expect("number") as f32)
            .collect();
        assert!(stored == clean_descriptor(off), "{name}: the descriptor differs from a clean run");
    }
}

fn primary_config(dir: &std::path::Path, nats: &NatsServer) -> tdsearch_server::Config {
    let mut config = test_config(dir);
    config.workers.enabled = false;
    config.queue.url = nats.url();
    config.queue.ack_wait_secs = 1.0;
    config
}

/// Workers SIGKILLed from outside mid-job, 20 times: kills are not crashes, so no job fails;
/// each killed job is redelivered after `ack_wait`, and every acknowledged upload ends ready
/// exactly once with the clean descriptor. The API node computes nothing; `/readyz` counts
/// the jobs waiting in JetStream; `/similar` answers from the primary's index.
#[test]
#[ignore = "needs nats-server (scripts/test.sh runs it)"]
fn nats_workers_sigkilled_20_times_lose_and_fail_nothing() {
    let nats = NatsServer::start();
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(primary_config(dir.path(), &nats));
    let c = client();
    let meshes: Vec<(String, Vec<u8>)> =
        spheres(40, 10).into_iter().enumerate().map(|(i, m)| (format!("s{i}"), m)).collect();
    let ids = upload_all(&c, &server.base, &meshes);
    let (_, ready) = get_json(&c, &server.url("/readyz"));
    assert_eq!(ready["queue_depth"], meshes.len(), "every job waits in JetStream: {ready}");

    for kill in 0..20u64 {
        let w = spawn_worker(&nats.url(), &[]);
        // 120-410 ms in: connected, claimed, computing in its child.
        std::thread::sleep(Duration::from_millis(120 + (kill * 53) % 300));
        kill9(w);
    }
    let last = spawn_worker(&nats.url(), &[]);
    assert_exactly_once(&c, &server.base, &meshes, &ids, &[], "");
    let deliveries = tdsearch_nats::testing::worker_deliveries(&nats.url(), "tdsearch");
    eprintln!("{} jobs, {deliveries} deliveries", ids.len());
    assert!(
        deliveries >= ids.len() as u64 + 10,
        "at least half of the 20 kills must hit a job being computed ({deliveries} deliveries)"
    );
    let (s, v) = get_json(&c, &server.url(&format!("/v1/shapes/{}/similar?k=3", ids[1])));
    assert_eq!(s, 200, "{v}");
    assert_eq!(v["hits"].as_array().map(Vec::len), Some(3), "{v}");
    let (_, ready) = get_json(&c, &server.url("/readyz"));
    assert_eq!(
        (ready["queue_depth"].clone(), ready["indexed"].clone()),
        (0.into(), ids.len().into())
    );
    kill9(last);
    server.stop();
}

/// A mesh whose computation crashes (the test hook aborts its compute process) is failed
/// after `max_attempts` (3) crashes with that reason, while one worker process, which
/// survives every crash, completes the others.
#[test]
#[ignore = "needs nats-server (scripts/test.sh runs it)"]
fn nats_a_poison_mesh_fails_after_three_crashes_the_rest_complete() {
    let nats = NatsServer::start();
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start(primary_config(dir.path(), &nats));
    let c = client();
    let mut meshes: Vec<(String, Vec<u8>)> =
        spheres(4, 6).into_iter().enumerate().map(|(i, m)| (format!("s{i}"), m)).collect();
    meshes.insert(2, ("poison".into(), spheres(4, 7).pop().unwrap()));
    let ids = upload_all(&c, &server.base, &meshes);
    let mut worker = spawn_worker(&nats.url(), &[("TDSEARCH_TEST_ABORT_ON_NAME", "poison")]);
    assert_exactly_once(&c, &server.base, &meshes, &ids, &["poison"], "crashed 3 times");
    assert!(worker.0.try_wait().unwrap().is_none(), "the worker survived its child's crashes");
    kill9(worker);
    server.stop();
}

/// The API node SIGKILLed while workers compute: the results published meanwhile wait in
/// their stream, the restarted node records them, and every upload is ready exactly once.
#[test]
#[ignore = "needs nats-server (scripts/test.sh runs it)"]
fn nats_api_node_sigkilled_with_jobs_in_flight_loses_nothing() {
    let nats = NatsServer::start();
    let dir = tempfile::tempdir().unwrap();
    let url = nats.url();
    let env = [
        ("TDSEARCH__QUEUE__URL", url.as_str()),
        ("TDSEARCH__QUEUE__ACK_WAIT_SECS", ACK_WAIT),
        ("TDSEARCH__WORKERS__ENABLED", "false"),
    ];
    let primary = ChildServer::spawn(dir.path(), &env);
    let c = client();
    let meshes: Vec<(String, Vec<u8>)> =
        spheres(20, 16).into_iter().enumerate().map(|(i, m)| (format!("s{i}"), m)).collect();
    let ids = upload_all(&c, &primary.base, &meshes);
    let worker = spawn_worker(&url, &[]);
    // Kill the primary once a few results are recorded and more are being computed.
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let ready = ids
            .iter()
            .filter(|id| {
                get_json(&c, &primary.url(&format!("/v1/shapes/{id}"))).1["status"] == "ready"
            })
            .count();
        if ready >= 3 {
            break;
        }
        assert!(Instant::now() < deadline, "no results within 120 s");
        std::thread::sleep(Duration::from_millis(20));
    }
    primary.kill9();
    std::thread::sleep(Duration::from_millis(1500));
    let primary = ChildServer::spawn(dir.path(), &env);
    assert_exactly_once(&c, &primary.base, &meshes, &ids, &[], "");
    let (_, m): (u16, Value) = get_json(&c, &primary.url("/readyz"));
    assert_eq!(m["indexed"], ids.len(), "{m}");
    kill9(worker);
    drop(primary);
}
