//! [`WorkerPool`]: dedicated threads that claim jobs and compute descriptors off any async
//! runtime (and, when the queue has remote workers, the thread that records their results);
//! [`RemoteWorkers`]: the same loop in a `tdsearch worker` process, with no store.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tdsearch_descriptor::DescriptorSpec;
use tdsearch_mesh::Limits;
use tdsearch_nats::{NatsOptions, NatsQueue};
use tdsearch_queue::{run_once, Outcome};

use crate::engine::Engine;
use crate::error::EngineError;
use crate::isolate::{abort_hook, compute_stored};
use crate::replica::FeedRole;

/// How long an idle worker sleeps before polling the queue again (it is also woken on submit).
const POLL_INTERVAL: Duration = Duration::from_millis(500);
/// How often the feed publisher looks at an empty change log (it is woken by every entry
/// logged; this is the fallback).
const FEED_POLL: Duration = Duration::from_millis(50);
/// How long a stopping primary keeps publishing what its change log still holds.
const FEED_FINAL_DRAIN: Duration = Duration::from_secs(2);
/// When the primary first sweeps the workers' mesh bucket after it starts.
const MESH_SWEEP_FIRST: Duration = Duration::from_secs(60);
/// How often it sweeps then: a deleted shape's mesh stays in the bucket at most this long
/// (plus the grace). Each sweep lists the bucket once (its metadata, not the meshes).
const MESH_SWEEP_EVERY: Duration = Duration::from_secs(3600);
/// Meshes put less than this long ago are not swept, whatever the store says: it covers an
/// upload racing the deletion of another shape with the same geometry.
const MESH_SWEEP_GRACE: Duration = Duration::from_secs(600);
/// How long a worker waits after a store error before trying again.
const ERROR_BACKOFF: Duration = Duration::from_millis(500);

/// A fixed number of worker threads looping claim -> compute -> complete/fail.
#[derive(Debug)]
pub struct WorkerPool {
    engine: Engine,
    threads: Vec<JoinHandle<()>>,
}

impl WorkerPool {
    /// Starts `n` worker threads (none when `n` is 0: jobs then stay queued).
    /// With a queue that has remote workers, one more thread records their results.
    pub fn start(engine: Engine, n: usize) -> std::io::Result<Self> {
        let mut threads = Vec::with_capacity(n + 1);
        for i in 0..n {
            let engine = engine.clone();
            let handle = std::thread::Builder::new()
                .name(format!("tdsearch-worker-{i}"))
                .spawn(move || work(&engine))?;
            threads.push(handle);
        }
        if engine.queue().has_remote_workers() {
            let engine = engine.clone();
            let handle = std::thread::Builder::new()
                .name("tdsearch-results".into())
                .spawn(move || record_remote_results(&engine))?;
            threads.push(handle);
        }
        match engine.feed_role() {
            FeedRole::None => {}
            FeedRole::Primary(_) => {
                let engine = engine.clone();
                threads.push(
                    std::thread::Builder::new()
                        .name("tdsearch-feed".into())
                        .spawn(move || publish_feed(&engine))?,
                );
            }
            FeedRole::Replica(..) => {
                let engine = engine.clone();
                threads.push(
                    std::thread::Builder::new()
                        .name("tdsearch-follow".into())
                        .spawn(move || follow_feed(&engine))?,
                );
            }
        }
        tracing::info!(workers = n, "worker pool started");
        Ok(Self { engine, threads })
    }

    /// Number of threads (the results thread included).
    pub fn len(&self) -> usize {
        self.threads.len()
    }

    /// True when the pool has no threads.
    pub fn is_empty(&self) -> bool {
        self.threads.is_empty()
    }

    /// Asks every worker to stop after its current job and waits up to `grace` for them.
    /// Returns false if some worker was still computing then (its job stays in flight in the
    /// store and is requeued by recovery at the next start).
    pub fn stop(self, grace: Duration) -> bool {
        self.engine.request_stop();
        let deadline = Instant::now() + grace;
        let mut all = true;
        for t in self.threads {
            while !t.is_finished() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(20));
            }
            if t.is_finished() {
                let _ = t.join();
            } else {
                all = false;
            }
        }
        all
    }
}

fn work(engine: &Engine) {
    while !engine.stopping() {
        match engine.process_next() {
            Ok(Some(p)) => match &p.outcome {
                Ok(secs) => {
                    metrics::counter!("tdsearch_jobs_completed_total").increment(1);
                    tracing::debug!(shape = %p.shape_id, secs, "descriptor computed");
                }
                Err(_) => metrics::counter!("tdsearch_jobs_failed_total").increment(1),
            },
            Ok(None) => engine.wait_for_work(POLL_INTERVAL),
            Err(e) => {
                tracing::error!(error = %e, "worker: store error");
                std::thread::sleep(ERROR_BACKOFF);
            }
        }
    }
}

/// Records what remote workers computed until the engine stops; between rounds, every
/// [`MESH_SWEEP_EVERY`] (the first a minute after the start), deletes the remote workers'
/// copies of meshes no shape has any more ([`tdsearch_queue::JobQueue::sweep_meshes`]).
///
/// A panic in a round is logged and the thread goes on (as [`guarded_round`]): a primary whose
/// result thread died would stay ready and record nothing again.
fn record_remote_results(engine: &Engine) {
    let mut next_sweep = Instant::now() + MESH_SWEEP_FIRST;
    while !engine.stopping() {
        guarded_round("recording remote results", || engine.apply_remote_results(POLL_INTERVAL));
        if Instant::now() >= next_sweep {
            next_sweep = Instant::now() + MESH_SWEEP_EVERY;
            let sweep = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                engine.queue().sweep_meshes(MESH_SWEEP_GRACE)
            }));
            match sweep {
                Ok(Ok(s)) if s.deleted > 0 => tracing::info!(
                    deleted = s.deleted,
                    bytes = s.bytes,
                    kept = s.meshes - s.deleted,
                    "meshes of deleted shapes removed from the workers' bucket"
                ),
                Ok(Ok(_)) => {}
                Ok(Err(e)) => tracing::warn!(error = %e, "sweeping the workers' mesh bucket"),
                Err(_) => tracing::error!("sweeping the workers' mesh bucket panicked"),
            }
        }
    }
}

/// The primary's feed publisher: drains the change log until the engine stops, then once
/// more (for at most [`FEED_FINAL_DRAIN`]) so a graceful stop leaves nothing unpublished.
fn publish_feed(engine: &Engine) {
    while !engine.stopping() {
        // Read before the round: a change logged during it does not wait for the poll.
        let generation = engine.store().log_generation();
        if guarded_round("publishing the feed", || engine.publish_changes()) == Some(0) {
            engine.store().wait_for_logged_change(generation, FEED_POLL);
        }
    }
    let deadline = Instant::now() + FEED_FINAL_DRAIN;
    while Instant::now() < deadline {
        match engine.publish_changes() {
            Ok(0) | Err(_) => break,
            Ok(_) => {}
        }
    }
}

/// A replica's feed reader: applies the primary's feed until the engine stops. A panic in a
/// round is logged and the round retried (a replica whose reader died would stay ready and
/// fall behind for good).
fn follow_feed(engine: &Engine) {
    while !engine.stopping() {
        guarded_round("following the primary's feed", || engine.follow_feed(POLL_INTERVAL));
    }
}

/// One round of a background thread (the feed's, the remote results'): its value, or `None`
/// after an error or a panic (logged, then [`ERROR_BACKOFF`]), so the thread goes on either
/// way.
fn guarded_round(what: &str, round: impl FnOnce() -> Result<usize, EngineError>) -> Option<usize> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(round)) {
        Ok(Ok(n)) => return Some(n),
        Ok(Err(e)) => tracing::error!(error = %e, "{what}"),
        Err(_) => tracing::error!("{what} panicked; retrying"),
    }
    std::thread::sleep(ERROR_BACKOFF);
    None
}

/// The descriptor workers of a `tdsearch worker` process: threads that claim jobs from
/// JetStream, compute the descriptor each job names, and publish the result (the job is
/// acknowledged once the result is stored). No store, no index: the primary records results.
///
/// With `isolate` (the `tdsearch` binary), each computation runs in a child process
/// ([`crate::isolate`]): a child that dies is a crash of the job ([`tdsearch_queue::JobQueue::crashed`]), and
/// only crashes fail a job, so killing the worker from outside never does.
#[derive(Debug)]
pub struct RemoteWorkers {
    queue: NatsQueue,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl RemoteWorkers {
    /// Connects to the queue and starts `n` threads (at least 1), computing in child
    /// processes of `isolate` when given.
    ///
    /// # Errors
    /// [`EngineError::Queue`] when NATS cannot be reached; [`EngineError::Config`] when a
    /// thread cannot start.
    pub fn start(
        opts: NatsOptions,
        n: usize,
        limits: Limits,
        isolate: Option<&Path>,
    ) -> Result<Self, EngineError> {
        let queue = NatsQueue::worker(opts)
            .map_err(|e| EngineError::queue("connecting to the queue", e))?;
        let stop = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::new();
        for i in 0..n.max(1) {
            let (queue, stop) = (queue.clone(), stop.clone());
            let isolate: Option<PathBuf> = isolate.map(Path::to_path_buf);
            let handle = std::thread::Builder::new()
                .name(format!("tdsearch-worker-{i}"))
                .spawn(move || remote_work(&queue, &stop, &limits, isolate.as_deref()))
                .map_err(|e| EngineError::Config(format!("cannot start a worker thread: {e}")))?;
            threads.push(handle);
        }
        tracing::info!(workers = threads.len(), "remote workers started");
        Ok(Self { queue, stop, threads })
    }

    /// Number of threads.
    pub fn len(&self) -> usize {
        self.threads.len()
    }

    /// True when there are no threads.
    pub fn is_empty(&self) -> bool {
        self.threads.is_empty()
    }

    /// Stops claiming, waits up to `grace` for the jobs being computed, and gives back (to
    /// the queue, attempt refunded) those still running then. Returns whether all finished.
    pub fn stop(self, grace: Duration) -> bool {
        self.stop.store(true, Ordering::SeqCst);
        let deadline = Instant::now() + grace;
        while self.threads.iter().any(|t| !t.is_finished()) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        let all = self.threads.iter().all(JoinHandle::is_finished);
        if !all {
            let given_back = self.queue.release_held();
            tracing::info!(given_back, "jobs still computing at shutdown were given back");
        }
        all
    }
}

fn remote_work(queue: &NatsQueue, stop: &AtomicBool, limits: &Limits, isolate: Option<&Path>) {
    let default = DescriptorSpec::default();
    while !stop.load(Ordering::SeqCst) {
        let outcome = run_once(queue, |shape, bytes| {
            let abort = isolate.is_some() && abort_hook(shape.name.as_deref());
            compute_stored(isolate, bytes, &shape.descriptor_id, &default, limits, abort)
                .map(|(d, _)| d)
        });
        match outcome {
            Ok(Outcome::Empty) => std::thread::sleep(REMOTE_POLL),
            Ok(Outcome::Completed { shape, .. }) => {
                metrics::counter!("tdsearch_jobs_completed_total").increment(1);
                tracing::debug!(%shape, "descriptor computed and published");
            }
            Ok(Outcome::Failed { shape, reason, .. }) => {
                metrics::counter!("tdsearch_jobs_failed_total").increment(1);
                tracing::warn!(%shape, %reason, "descriptor job failed");
            }
            Ok(Outcome::Crashed { shape, failed, .. }) => {
                tracing::warn!(%shape, failed, "descriptor computation crashed; counted");
            }
            Ok(Outcome::Dropped { .. }) => {}
            Err(e) => {
                tracing::error!(error = %e, "worker: queue error");
                std::thread::sleep(ERROR_BACKOFF);
            }
        }
    }
}

/// How long an idle remote worker waits before asking JetStream again.
const REMOTE_POLL: Duration = Duration::from_millis(200);
