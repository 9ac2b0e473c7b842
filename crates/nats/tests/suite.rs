//! The shared job-queue contract ([`tdsearch_queue::suite`]) run against the JetStream queue
//! on a real `nats-server` (started here; see `tdsearch_nats::testing`). `#[ignore]`d in a
//! plain `cargo test` because it needs the server binary; `scripts/test.sh` installs it and
//! runs every `nats_` test.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use tdsearch_nats::{testing::NatsServer, NatsOptions, NatsQueue};
use tdsearch_queue::{suite, JobQueue, Store};

fn options(server: &NatsServer, prefix: String) -> NatsOptions {
    let mut o = NatsOptions::new(vec![server.url()]);
    o.prefix = prefix;
    o.ack_wait = Duration::from_secs(2);
    o
}

#[test]
#[ignore = "needs nats-server (scripts/test.sh runs it)"]
fn nats_queue_keeps_the_job_queue_contract() {
    let server = NatsServer::start();
    let n = AtomicUsize::new(0);
    suite::run_all(|| {
        // Fresh streams, consumers and bucket for every check.
        let prefix = format!("suite{}", n.fetch_add(1, Ordering::SeqCst));
        let dir = tempfile::tempdir().expect("tempdir");
        let store = Store::open(dir.path()).expect("open");
        (NatsQueue::primary(&store, options(&server, prefix)).expect("connect"), dir)
    });
}

/// A worker process's queue: claims what the primary published, reads the mesh from the
/// bucket, and its result reaches the primary's records through the results stream.
#[test]
#[ignore = "needs nats-server (scripts/test.sh runs it)"]
fn nats_results_of_a_remote_worker_reach_the_primary() {
    let server = NatsServer::start();
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    let primary = NatsQueue::primary(&store, options(&server, "remote".into())).expect("primary");
    let worker = NatsQueue::worker(options(&server, "remote".into())).expect("worker");
    let shape = suite::shape(&primary, 1);
    let bytes = primary.mesh_bytes(&shape).expect("the primary has the mesh");
    let job = match primary.submit(shape).expect("submit") {
        tdsearch_queue::Submitted::Enqueued { job_id, .. } => job_id,
        other => panic!("expected Enqueued, got {other:?}"),
    };
    assert!(worker.job(job).is_err(), "a worker holds no records");
    let c = worker.claim().expect("claim").expect("the published job");
    assert_eq!(c.job.id, job);
    assert_eq!(worker.mesh_bytes(&c.shape).expect("mesh from the bucket"), bytes);
    let d = tdsearch_queue::StoredDescriptor {
        values: vec![0.25, 0.5],
        field: Some(vec![1.0; 3]),
        compute_ms: 3.0,
    };
    worker.complete(job, c.shape.id, d.clone()).expect("publish the result");
    assert_eq!(primary.job(job).unwrap().unwrap().state, tdsearch_queue::JobState::Pending);
    let applied = primary.apply_remote_results(Duration::from_secs(5)).expect("results");
    assert_eq!(applied.len(), 1, "one result");
    assert_eq!(applied[0].outcome, Ok(d.values.clone()));
    assert_eq!(primary.job(job).unwrap().unwrap().state, tdsearch_queue::JobState::Done);
    assert_eq!(store.descriptor(c.shape.id, "suite").unwrap().unwrap(), d);
    assert!(primary.apply_remote_results(Duration::from_millis(200)).unwrap().is_empty());
    assert!(worker.claim().unwrap().is_none(), "the job message was consumed");
}

/// A job whose worker stops answering (killed from outside) is redelivered after `ack_wait`
/// with its attempt counted but is never failed for it; a job whose computation crashes
/// ([`tdsearch_queue::JobQueue::crashed`]) `max_attempts` times is failed as one that kills its workers.
#[test]
#[ignore = "needs nats-server (scripts/test.sh runs it)"]
fn nats_vanished_workers_cost_deliveries_crashes_fail_the_job() {
    let server = NatsServer::start();
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    let mut o = options(&server, "dead".into());
    o.ack_wait = Duration::from_millis(600);
    let primary = NatsQueue::primary(&store, o.clone()).expect("primary");
    let submit = |n| match primary.submit(suite::shape(&primary, n)).unwrap() {
        tdsearch_queue::Submitted::Enqueued { job_id, .. } => job_id,
        other => panic!("expected Enqueued, got {other:?}"),
    };
    let (vanished, poison) = (submit(2), submit(3));
    // Killed from outside, more times than max_attempts: a worker that claims and vanishes
    // (dropped without finishing: no progress signs, no result).
    let mut attempts = Vec::new();
    for _ in 0..=o.max_attempts {
        let worker = NatsQueue::worker(o.clone()).expect("worker");
        let c = worker.claim().unwrap().expect("the job");
        assert_eq!(c.job.id, vanished, "the redelivered job comes first");
        attempts.push(c.job.attempts);
        drop(worker);
        std::thread::sleep(o.ack_wait + Duration::from_millis(400));
    }
    assert_eq!(attempts, [1, 2, 3, 4], "every delivery counts as an attempt");
    let worker = NatsQueue::worker(o.clone()).expect("worker");
    let c = worker.claim().unwrap().expect("still handed out: external kills are not crashes");
    assert_eq!(c.job.id, vanished);
    let d = tdsearch_queue::StoredDescriptor { values: vec![1.0], field: None, compute_ms: 1.0 };
    worker.complete(vanished, c.shape.id, d).unwrap();
    // Crashes of the computation fail the job at max_attempts.
    for crash in 1..=o.max_attempts {
        let c = worker.claim().unwrap().expect("the poison job");
        assert_eq!(c.job.id, poison);
        let failed = worker.crashed(poison, "killed by signal 6 (SIGABRT)").unwrap();
        assert_eq!(failed, crash == o.max_attempts, "crash {crash}");
    }
    assert!(worker.claim().unwrap().is_none(), "a poison job is not handed out again");
    let mut applied = Vec::new();
    while applied.len() < 2 {
        let got = primary.apply_remote_results(Duration::from_secs(5)).unwrap();
        assert!(!got.is_empty(), "the results arrive");
        applied.extend(got);
    }
    let state = |j| primary.job(j).unwrap().unwrap().state;
    assert_eq!(state(vanished), tdsearch_queue::JobState::Done);
    match state(poison) {
        tdsearch_queue::JobState::Failed { reason } => {
            assert!(reason.contains("crashed 3 times") && reason.contains("SIGABRT"), "{reason}");
        }
        other => panic!("the poison job must fail, is {other:?}"),
    }
}

/// A job recorded while the transport was not there (queued by the embedded queue, or its
/// publish failed) is published by the primary's recovery.
#[test]
#[ignore = "needs nats-server (scripts/test.sh runs it)"]
fn nats_recovery_publishes_jobs_missing_from_the_stream() {
    let server = NatsServer::start();
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    let embedded = tdsearch_queue::SledQueue::new(&store);
    let shape = suite::shape(&embedded, 3);
    embedded.submit(shape).unwrap();
    let primary = NatsQueue::primary(&store, options(&server, "late".into())).expect("primary");
    assert_eq!(primary.depth().unwrap(), 0, "not published yet");
    let r = primary.recover().unwrap();
    assert_eq!(r.requeued, 1, "the unpublished job is published");
    assert_eq!(primary.depth().unwrap(), 1);
    assert_eq!(primary.recover().unwrap().requeued, 0, "published once");
    let worker = NatsQueue::worker(options(&server, "late".into())).expect("worker");
    let c = worker.claim().unwrap().expect("the job");
    let bytes = worker.mesh_bytes(&c.shape).expect("its mesh reached the bucket too");
    assert_eq!(bytes, embedded.mesh_bytes(&c.shape).unwrap());
}

/// A job message that JetStream acknowledged and then lost (deleted here behind the
/// primary's back) is published again by the primary's audit, once: the records have an
/// unfinished job that neither stream holds. Until then no worker is handed it.
#[test]
#[ignore = "needs nats-server (scripts/test.sh runs it)"]
fn nats_the_audit_republishes_a_job_jetstream_lost() {
    let server = NatsServer::start();
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    let mut o = options(&server, "audit".into());
    o.audit_every = Duration::from_millis(300);
    o.audit_min_age = Duration::from_millis(600);
    let primary = NatsQueue::primary(&store, o.clone()).expect("primary");
    let (_, kept) = enqueue(&primary, 1);
    let (_, lost) = enqueue(&primary, 2);
    let url = server.url();
    assert!(tdsearch_nats::testing::lose_message(
        &url,
        "AUDIT_JOBS",
        &format!("audit.jobs.{lost}")
    ));
    assert_eq!(primary.depth().unwrap(), 1, "only the kept job is in the stream");
    // Audits for a few seconds: the lost job comes back once, the kept one is not doubled.
    let start = std::time::Instant::now();
    while start.elapsed() < Duration::from_secs(3) {
        assert!(primary.apply_remote_results(Duration::from_millis(100)).unwrap().is_empty());
    }
    assert_eq!(primary.depth().unwrap(), 2, "the lost job is back, once");
    let worker = NatsQueue::worker(o).expect("worker");
    let mut claimed = Vec::new();
    while let Some(c) = worker.claim().unwrap() {
        claimed.push(c.job.id);
        worker.complete(c.job.id, c.shape.id, descriptor()).unwrap();
    }
    assert_eq!(claimed, [kept, lost]);
    wait_until_done(&primary, lost);
    wait_until_done(&primary, kept);
}

fn enqueue(q: &NatsQueue, n: u64) -> (tdsearch_queue::ShapeId, tdsearch_queue::JobId) {
    match q.submit(suite::shape(q, n)).expect("submit") {
        tdsearch_queue::Submitted::Enqueued { shape_id, job_id } => (shape_id, job_id),
        other => panic!("expected Enqueued, got {other:?}"),
    }
}

/// Records the primary's remote results until `job` is done (30 s at most).
fn wait_until_done(primary: &NatsQueue, job: tdsearch_queue::JobId) {
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    while primary.job(job).unwrap().unwrap().state != tdsearch_queue::JobState::Done {
        assert!(std::time::Instant::now() < deadline, "the result never reached the primary");
        let _ = primary.apply_remote_results(Duration::from_millis(500));
    }
}

fn descriptor() -> tdsearch_queue::StoredDescriptor {
    tdsearch_queue::StoredDescriptor { values: vec![0.5], field: None, compute_ms: 1.0 }
}

/// A worker that cannot read a job's mesh because the transport is down (the server died
/// after the claim: what a JetStream leader election looks like to a worker) gives the job
/// back instead of failing it, and the job completes once the server is back. Before this,
/// `run_once` failed such a job with "cannot read the mesh: ... timed out", which the
/// three-node leader-kill test hit in half its runs.
#[test]
#[ignore = "needs nats-server (scripts/test.sh runs it)"]
fn nats_a_mesh_read_that_fails_on_the_transport_requeues_the_job() {
    let mut server = NatsServer::start();
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    let mut o = options(&server, "blip".into());
    o.patience = Duration::from_secs(2);
    let primary = NatsQueue::primary(&store, o.clone()).expect("primary");
    let (shape, job) = enqueue(&primary, 7);
    let worker = NatsQueue::worker(o.clone()).expect("worker");
    let claimed = worker.claim().unwrap().expect("the job");
    server.kill();
    let computed = std::cell::Cell::new(false);
    let err = tdsearch_queue::run_claimed(&worker, claimed, |_, _| {
        computed.set(true);
        Ok(descriptor())
    })
    .expect_err("the mesh cannot be read while the server is down");
    assert!(err.is_transient(), "a transport error, not the job's fault: {err}");
    // Not "publishing a result": the job was not failed (that publish would have met the
    // same dead server, so only the message tells the two apart here).
    assert!(err.to_string().contains("reading the mesh"), "{err}");
    assert!(!computed.get(), "nothing to compute without the mesh");
    server.restart();
    // The give-back failed with the server down, so JetStream redelivers after ack_wait.
    let deadline = std::time::Instant::now() + Duration::from_secs(30);
    let outcome = loop {
        match tdsearch_queue::run_once(&worker, |_, _| Ok(descriptor())) {
            Ok(tdsearch_queue::Outcome::Empty) | Err(_) => {
                assert!(std::time::Instant::now() < deadline, "the job never came back");
                std::thread::sleep(Duration::from_millis(200));
            }
            Ok(other) => break other,
        }
    };
    assert!(
        matches!(outcome, tdsearch_queue::Outcome::Completed { job: j, .. } if j == job),
        "{outcome:?}"
    );
    wait_until_done(&primary, job);
    assert_eq!(store.descriptor(shape, "suite").unwrap().unwrap(), descriptor());
}

/// The primary's sweep deletes from the bucket the meshes no shape has any more, keeps the
/// others and the young ones; a job of a deleted shape then fails at its worker as
/// `MeshMissing` (a reason, not a retry loop) while the others complete.
#[test]
#[ignore = "needs nats-server (scripts/test.sh runs it)"]
fn nats_the_mesh_sweep_deletes_the_meshes_of_deleted_shapes_only() {
    let server = NatsServer::start();
    let dir = tempfile::tempdir().expect("tempdir");
    let store = Store::open(dir.path()).expect("open");
    let o = options(&server, "sweep".into());
    let primary = NatsQueue::primary(&store, o.clone()).expect("primary");
    let (kept, kept_job) = enqueue(&primary, 1);
    let (gone, gone_job) = enqueue(&primary, 2);
    let hour = Duration::from_secs(3600);
    let nothing = primary.sweep_meshes(Duration::ZERO).unwrap();
    assert_eq!((nothing.meshes, nothing.deleted), (2, 0), "every mesh has its shape");
    assert!(store.delete_shape(gone).unwrap());
    let young = primary.sweep_meshes(hour).unwrap();
    assert_eq!((young.meshes, young.deleted), (2, 0), "younger than the grace: kept");
    let swept = primary.sweep_meshes(Duration::ZERO).unwrap();
    assert_eq!((swept.meshes, swept.deleted), (2, 1), "the deleted shape's mesh goes");
    assert!(swept.bytes > 0);
    assert_eq!(primary.sweep_meshes(Duration::ZERO).unwrap().meshes, 1, "gone from the bucket");
    let worker = NatsQueue::worker(o).expect("worker");
    let mut outcomes = std::collections::HashMap::new();
    for _ in 0..2 {
        match tdsearch_queue::run_once(&worker, |_, _| Ok(descriptor())).unwrap() {
            tdsearch_queue::Outcome::Completed { job, .. } => {
                outcomes.insert(job, "completed".to_string());
            }
            tdsearch_queue::Outcome::Failed { job, reason, .. } => {
                outcomes.insert(job, reason);
            }
            other => panic!("{other:?}"),
        }
    }
    assert_eq!(outcomes[&kept_job], "completed");
    let reason = &outcomes[&gone_job];
    assert!(reason.contains("mesh is missing") && reason.contains("not in the bucket"), "{reason}");
    wait_until_done(&primary, kept_job);
    assert_eq!(store.descriptor(kept, "suite").unwrap().unwrap(), descriptor());
}

/// The feed says when a state was superseded: `latest_seq` of an entity is its newest
/// message's sequence (a tombstone included), so a replica holding an older state whose mesh
/// was swept since skips it instead of retrying it for ever.
#[test]
#[ignore = "needs nats-server (scripts/test.sh runs it)"]
fn nats_the_feed_tells_a_superseded_state_from_the_latest() {
    use tdsearch_nats::{Feed, FeedSubject};
    let server = NatsServer::start();
    let feed = Feed::connect(options(&server, "stale".into())).expect("feed");
    let shape = FeedSubject::Shape(tdsearch_queue::ShapeId::random());
    assert_eq!(feed.latest_seq(&shape).unwrap(), None, "nothing published yet");
    let first = feed.publish(&shape, Some(b"state one"), None).unwrap();
    assert_eq!(feed.latest_seq(&shape).unwrap(), Some(first));
    let other = FeedSubject::Shape(tdsearch_queue::ShapeId::random());
    let unrelated = feed.publish(&other, Some(b"another shape"), None).unwrap();
    assert_eq!(feed.latest_seq(&shape).unwrap(), Some(first), "another entity's message");
    let tombstone = feed.publish(&shape, None, None).unwrap();
    assert!(tombstone > unrelated && unrelated > first);
    assert_eq!(feed.latest_seq(&shape).unwrap(), Some(tombstone), "the tombstone supersedes");
}
