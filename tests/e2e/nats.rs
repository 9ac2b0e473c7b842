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
        .env("RUST_LOG", test_log_filter())
        .envs(env.iter().copied())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn tdsearch worker");
    // Into the test's captured output (printed when it fails), not the terminal.
    let stderr = child.stderr.take().expect("stderr");
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            eprintln!("[worker] {line}");
        }
    });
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
    // The job view shows JetStream's deliveries as the attempts.
    let (_, jobs) = get_json(&c, &server.url("/v1/jobs?limit=500"));
    let attempts: Vec<u64> = jobs["items"]
        .as_array()
        .expect("jobs")
        .iter()
        .map(|j| j["attempts"].as_u64().expect("attempts"))
        .collect();
    assert!(attempts.iter().all(|&a| a >= 1), "every job was delivered: {attempts:?}");
    let total: u64 = attempts.iter().sum();
    assert!(
        total >= ids.len() as u64 + 10 && total <= deliveries,
        "the attempts are JetStream's deliveries: {total} of {deliveries} ({attempts:?})"
    );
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

/// Every shape of `base` (all collections' unscoped listing is the default's; `path` picks),
/// page by page.
fn list_all(c: &reqwest::blocking::Client, base: &str, path: &str) -> Vec<Value> {
    let mut out = Vec::new();
    let mut after = String::new();
    loop {
        let (s, v) = get_json(c, &format!("{base}{path}?limit=200{after}"));
        assert_eq!(s, 200, "{v}");
        out.extend(v["items"].as_array().expect("items").iter().cloned());
        match v["next"].as_str() {
            Some(n) => after = format!("&after={n}"),
            None => return out,
        }
    }
}

fn replica_status(c: &reqwest::blocking::Client, base: &str) -> (u16, Value) {
    let (s, v) = get_json(c, &format!("{base}/readyz"));
    (s, v["replica"].clone())
}

/// Waits until the replica's `/readyz` says it has applied everything the feed holds and
/// `check` holds on it.
fn wait_replica(
    c: &reqwest::blocking::Client,
    base: &str,
    timeout: Duration,
    check: impl Fn() -> bool,
) -> Value {
    let deadline = Instant::now() + timeout;
    loop {
        let (s, r) = replica_status(c, base);
        if s == 200 && r["behind"] == 0 && check() {
            return r;
        }
        assert!(Instant::now() < deadline, "the replica did not catch up in {timeout:?}: {r}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// What `/similar` answers for `id`: the neighbours' ids and distances.
fn neighbours(c: &reqwest::blocking::Client, base: &str, path: &str) -> Vec<(String, f64)> {
    let (s, v) = get_json(c, &format!("{base}{path}"));
    assert_eq!(s, 200, "{path}: {v}");
    v["hits"]
        .as_array()
        .expect("hits")
        .iter()
        .map(|h| (h["id"].as_str().expect("id").to_owned(), h["distance"].as_f64().unwrap()))
        .collect()
}

/// A read replica (`serve --follow`, the real binary, its own data directory) started after
/// 1,000 shapes (and a `d2` collection) exist catches up from the primary's feed and answers
/// the listings, `/similar`, `POST /v1/search` and the mesh downloads exactly as the primary;
/// every write (and the jobs) gets 421 naming the primary; uploads, an edit and a delete on
/// the primary reach it within a second or two; SIGKILLed and restarted on its directory, it
/// resumes from its position instead of reading the feed again.
#[test]
#[ignore = "needs nats-server (scripts/test.sh runs it)"]
fn nats_a_replica_started_after_1000_shapes_answers_like_the_primary() {
    let nats = NatsServer::start();
    let (pdir, rdir) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let mut config = primary_config(pdir.path(), &nats);
    config.workers.enabled = true;
    config.workers.count = 2;
    config.workers.isolate = false;
    let primary = TestServer::start(config);
    let c = client();
    let n = 1000;
    let meshes: Vec<(String, Vec<u8>)> = spheres(3, n)
        .into_iter()
        .enumerate()
        .map(|(i, m)| (format!("s{i}&label=class-{}", i % 7), m))
        .collect();
    let start = Instant::now();
    let ids = upload_all(&c, &primary.base, &meshes);
    let r = c
        .post(primary.url("/v1/collections"))
        .json(&serde_json::json!({"name": "parts", "descriptor": "d2"}))
        .send()
        .unwrap();
    assert_eq!(r.status().as_u16(), 201);
    let parts: Vec<String> = spheres(5, 3)
        .into_iter()
        .map(|m| {
            let r = c
                .post(primary.url("/v1/collections/parts/shapes?name=part"))
                .header("content-type", "application/octet-stream")
                .body(m)
                .send()
                .unwrap();
            assert_eq!(r.status().as_u16(), 202);
            r.json::<Value>().unwrap()["shape_id"].as_str().unwrap().to_owned()
        })
        .collect();
    for id in ids.iter().chain(&parts) {
        assert_eq!(wait_done(&c, &primary.base, id, Duration::from_secs(300))["status"], "ready");
    }
    eprintln!("{} shapes uploaded and described in {:?}", n + 3, start.elapsed());

    let url = nats.url();
    let env = [
        ("TDSEARCH__QUEUE__FOLLOW", url.as_str()),
        ("TDSEARCH__QUEUE__PRIMARY_URL", primary.base.as_str()),
    ];
    let started = Instant::now();
    let replica = ChildServer::spawn(rdir.path(), &env);
    let total = list_all(&c, &primary.base, "/v1/shapes").len();
    let st = wait_replica(&c, &replica.base, Duration::from_secs(120), || {
        list_all(&c, &replica.base, "/v1/shapes").len() == total
    });
    eprintln!("replica caught up with {total} shapes in {:?}: {st}", started.elapsed());
    assert_eq!(st["caught_up"], true, "{st}");

    let same = |replica: &str, path: &str| {
        let (a, b) = (list_all(&c, &primary.base, path), list_all(&c, replica, path));
        assert_eq!(a.len(), b.len(), "{path}: as many shapes");
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x, y, "{path}: the primary's shape, then the replica's");
        }
    };
    same(&replica.base, "/v1/shapes");
    same(&replica.base, "/v1/collections/parts/shapes");
    assert_eq!(
        get_json(&c, &primary.url("/v1/collections")).1,
        get_json(&c, &replica.url("/v1/collections")).1
    );
    for id in ids.iter().step_by(41).chain(&parts) {
        let p = format!("/v1/shapes/{id}/similar?k=10");
        let (a, b) = (neighbours(&c, &primary.base, &p), neighbours(&c, &replica.base, &p));
        assert_eq!(a, b, "{p}");
        assert_eq!(a.len(), if parts.contains(id) { 2 } else { 10 }, "{p}");
        let p = format!("/v1/shapes/{id}");
        assert_eq!(get_json(&c, &primary.url(&p)).1, get_json(&c, &replica.url(&p)).1, "{p}");
    }
    let mesh = |base: &str| c.get(format!("{base}/v1/shapes/{}/mesh", ids[7])).send().unwrap();
    assert_eq!(mesh(&primary.base).bytes().unwrap(), mesh(&replica.base).bytes().unwrap());
    let query = spheres(3, n + 1).pop().unwrap();
    let search = |base: &str| {
        let r = c
            .post(format!("{base}/v1/search?k=5"))
            .header("content-type", "application/octet-stream")
            .body(query.clone())
            .send()
            .unwrap();
        assert_eq!(r.status().as_u16(), 200);
        r.json::<Value>().unwrap()["hits"].clone()
    };
    assert_eq!(search(&primary.base), search(&replica.base), "search with a mesh body");

    // Writes go to the primary.
    let refused = [
        c.post(replica.url("/v1/shapes")).body(query.clone()),
        c.patch(replica.url(&format!("/v1/shapes/{}", ids[0])))
            .json(&serde_json::json!({"label": "x"})),
        c.delete(replica.url(&format!("/v1/shapes/{}", ids[0]))),
        c.post(replica.url(&format!("/v1/shapes/{}/retry", ids[0]))),
        c.post(replica.url("/v1/collections"))
            .json(&serde_json::json!({"name": "x", "descriptor": "d2"})),
        c.delete(replica.url("/v1/collections/parts")),
        c.post(replica.url("/v1/collections/parts/shapes")).body(query.clone()),
        c.post(replica.url("/v1/reindex")),
        c.get(replica.url("/v1/jobs")),
    ];
    for req in refused {
        let r = req.send().unwrap();
        let status = r.status().as_u16();
        let v: Value = r.json().unwrap();
        assert_eq!(status, 421, "{v}");
        assert_error(&v, "read_replica");
        assert!(v["error"]["message"].as_str().unwrap().contains(&primary.base), "{v}");
    }

    // Changes on the primary reach the replica.
    let fresh: Vec<(String, Vec<u8>)> =
        spheres(4, 3).into_iter().enumerate().map(|(i, m)| (format!("new{i}"), m)).collect();
    let changed_at = Instant::now();
    let new_ids = upload_all(&c, &primary.base, &fresh);
    let r = c
        .patch(primary.url(&format!("/v1/shapes/{}", ids[1])))
        .json(&serde_json::json!({"label": "relabelled"}))
        .send()
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    assert_eq!(
        c.delete(primary.url(&format!("/v1/shapes/{}", ids[2]))).send().unwrap().status(),
        204
    );
    for id in &new_ids {
        wait_done(&c, &primary.base, id, Duration::from_secs(60));
    }
    let st = wait_replica(&c, &replica.base, Duration::from_secs(30), || {
        let (gone, _) = get_json(&c, &replica.url(&format!("/v1/shapes/{}", ids[2])));
        let (_, relabelled) = get_json(&c, &replica.url(&format!("/v1/shapes/{}", ids[1])));
        let ready = new_ids.iter().all(|id| {
            get_json(&c, &replica.url(&format!("/v1/shapes/{id}"))).1["status"] == "ready"
        });
        gone == 404 && relabelled["label"] == "relabelled" && ready
    });
    eprintln!(
        "changes on the primary visible on the replica after {:?}: {st}",
        changed_at.elapsed()
    );
    same(&replica.base, "/v1/shapes");
    let p = format!("/v1/shapes/{}/similar?k=10&label=class-3", new_ids[0]);
    assert_eq!(neighbours(&c, &primary.base, &p), neighbours(&c, &replica.base, &p), "{p}");

    // A restart resumes from the replica's position.
    let position = st["position"].as_u64().unwrap();
    replica.kill9();
    let replica = ChildServer::spawn(rdir.path(), &env);
    let st = wait_replica(&c, &replica.base, Duration::from_secs(60), || true);
    assert!(st["position"].as_u64().unwrap() >= position, "{st}");
    assert!(st["applied"].as_u64().unwrap() < 20, "re-read the feed after a restart: {st}");
    same(&replica.base, "/v1/shapes");
    let p = format!("/v1/shapes/{}/similar?k=10", ids[5]);
    assert_eq!(neighbours(&c, &primary.base, &p), neighbours(&c, &replica.base, &p));
    assert_contract_held(&c, &replica.base, None);
    assert_contract_held(&c, &primary.base, None);
    drop(replica);
    primary.stop();
}

/// Uploads `off` until the primary acknowledges it (202, or 200 for a mesh it already has):
/// while JetStream elects a new leader an upload can answer 503, and a client retries.
fn upload_until_acknowledged(
    c: &reqwest::blocking::Client,
    base: &str,
    name: &str,
    off: &[u8],
) -> String {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let (s, v) =
            upload(c, base, &format!("?name={name}"), "application/octet-stream", off.to_vec());
        match s {
            200 | 202 => return v["shape_id"].as_str().expect("shape_id").to_string(),
            503 => {}
            other => panic!("upload {name}: {other} {v}"),
        }
        assert!(Instant::now() < deadline, "{name} not acknowledged within 60 s: {v}");
        std::thread::sleep(Duration::from_millis(200));
    }
}

/// A three-node JetStream cluster with replicated streams (R3): the JetStream leader of the
/// jobs stream SIGKILLed while uploads go on, a worker computing throughout. Every
/// acknowledged upload ends ready exactly once with the clean descriptor; nothing is lost or
/// duplicated; the primary and the worker fail over to the surviving servers by themselves.
#[test]
#[ignore = "needs nats-server (scripts/test.sh runs it)"]
fn nats_the_jetstream_leader_sigkilled_during_uploads_loses_nothing() {
    let mut cluster = tdsearch_nats::testing::NatsCluster::start(3);
    let dir = tempfile::tempdir().unwrap();
    let mut config = test_config(dir.path());
    config.workers.enabled = false;
    config.queue.url = cluster.urls();
    config.queue.replicas = 3;
    config.queue.ack_wait_secs = 2.0;
    let primary = TestServer::start(config);
    let urls = cluster.urls();
    let worker = spawn_worker(
        &urls,
        &[("TDSEARCH__QUEUE__ACK_WAIT_SECS", "2"), ("TDSEARCH__QUEUE__REPLICAS", "3")],
    );
    let c = client();
    let meshes: Vec<(String, Vec<u8>)> =
        spheres(12, 30).into_iter().enumerate().map(|(i, m)| (format!("s{i}"), m)).collect();
    let mut ids = Vec::new();
    let mut killed = None;
    for (i, (name, off)) in meshes.iter().enumerate() {
        if i == 10 {
            let leader = cluster.stream_leader("TDSEARCH_JOBS");
            eprintln!("SIGKILL of cluster member {leader}, the jobs stream's leader");
            cluster.kill(leader);
            killed = Some((leader, Instant::now()));
        }
        ids.push(upload_until_acknowledged(&c, &primary.base, name, off));
    }
    let (leader, at) = killed.expect("killed");
    eprintln!("30 uploads acknowledged, the last {:?} after the kill", at.elapsed());
    let survivor = cluster.stream_leader("TDSEARCH_JOBS");
    assert_ne!(survivor, leader, "a new leader was elected");
    let checked = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        assert_exactly_once(&c, &primary.base, &meshes, &ids, &[], "")
    }));
    if let Err(panic) = checked {
        let (_, jobs) = get_json(&c, &format!("{}/v1/jobs?limit=500", primary.base));
        let unfinished: Vec<&Value> = jobs["items"]
            .as_array()
            .into_iter()
            .flatten()
            .filter(|j| j["state"] != "done")
            .collect();
        eprintln!("unfinished jobs in the primary's records: {unfinished:#?}");
        eprintln!("{}", tdsearch_nats::testing::describe_queue(&urls, "tdsearch"));
        std::panic::resume_unwind(panic);
    }
    drop(worker);
    assert_contract_held(&c, &primary.base, None);
    primary.stop();
}
