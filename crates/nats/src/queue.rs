//! [`NatsQueue`]: the [`JobQueue`] whose jobs travel through NATS JetStream, so workers on any
//! host compute them.

use std::collections::HashMap;
use std::future::Future;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use async_nats::jetstream::{
    self,
    consumer::{pull, AckPolicy, PullConsumer},
    message::PublishMessage,
    object_store::ObjectStore,
    stream::{RetentionPolicy, Stream},
    AckKind,
};
use futures_util::StreamExt;
use tdsearch_queue::{
    Applied, Cancelled, Claimed, ContentHash, Finish, JobId, JobQueue, JobRecord, MeshSweep,
    QueueError, Recovered, Retried, ShapeId, ShapeRecord, SledQueue, Store, StoredDescriptor,
    Submitted, DEFAULT_MAX_ATTEMPTS,
};
use tokio::io::AsyncReadExt;

use crate::wire::{JobMsg, ResultMsg};

/// Header of a result message whose bytes were too large for one message: the object (in the
/// mesh bucket) that holds them.
const BLOB_HEADER: &str = "Tdsearch-Result-Object";
/// Results taken per [`JobQueue::apply_remote_results`] round.
const RESULT_BATCH: usize = 64;
/// How long a claim waits for a job before answering that none is pending.
const CLAIM_WAIT: Duration = Duration::from_millis(100);
/// How long a no-wait fetch of results may take before it is given up (it answers within a
/// round trip; a message it delivered meanwhile is redelivered after `ack_wait`).
const FETCH_TIMEOUT: Duration = Duration::from_secs(5);
/// How long the mesh sweep may take to list the bucket (it runs between result rounds).
const SWEEP_LIST_TIMEOUT: Duration = Duration::from_secs(120);
/// How often an empty result consumer is asked again while waiting.
const RESULT_POLL: Duration = Duration::from_millis(50);
/// How long a bucket object read may wait for its first answer, and then for its bytes beyond
/// one second per [`OBJECT_READ_RATE`] (a timeout is a transport error: the job is given back).
const OBJECT_READ_TIMEOUT: Duration = Duration::from_secs(30);
/// The slowest transfer rate (bytes a second) an object read is allowed before it times out.
const OBJECT_READ_RATE: usize = 4 << 20;
/// Pending jobs read per page when reconciling the records with the streams.
const RECONCILE_PAGE: usize = 256;
/// Deliveries, as a multiple of `max_attempts`, after which a job is failed although no crash
/// was attributed to it: the backstop against a job whose workers die each time in a way
/// nobody sees (the machine, not the compute process).
const DELIVERY_BACKSTOP: u32 = 10;

/// Where the JetStream queue lives and how it treats jobs.
#[derive(Debug, Clone, PartialEq)]
pub struct NatsOptions {
    /// Server URLs (`nats://host:4222`; several for a cluster).
    pub urls: Vec<String>,
    /// Names everything this deployment creates: streams `PREFIX_JOBS` and `PREFIX_RESULTS`
    /// (upper case), subjects `prefix.jobs.<job>` and `prefix.results.<job>`, the object
    /// bucket `prefix-meshes`. Letters, digits, `-` and `_` only.
    pub prefix: String,
    /// How long a worker may hold a job without a sign of life before JetStream redelivers it.
    /// Workers send progress every third of it while they compute.
    pub ack_wait: Duration,
    /// Replicas of the streams and the bucket (1 on a single server, 3 on a cluster).
    pub replicas: usize,
    /// Crashes of its computation after which a job is failed as one that kills its workers
    /// (and a tenth of the deliveries without a result after which it is failed anyway).
    pub max_attempts: u32,
    /// Connection timeout.
    pub connect_timeout: Duration,
    /// How long a worker keeps trying to read a job's mesh, or to publish its result, through
    /// transport errors (a leader election takes seconds) before it gives the job back.
    pub patience: Duration,
    /// How often the primary audits JetStream against its records. Every unfinished job has
    /// a message in one of the two streams (the job, or its result) except while `submit`
    /// publishes it; if the streams hold fewer messages than the records have unfinished
    /// jobs, one may have been lost, and the jobs older than `audit_min_age` that neither
    /// stream holds are published again.
    pub audit_every: Duration,
    /// How old an unfinished job must be before an audit republishes it (younger ones are
    /// left to the `submit` still publishing them, whose wait is bounded by a few seconds).
    pub audit_min_age: Duration,
}

impl NatsOptions {
    /// Defaults for `urls`: prefix `tdsearch`, 30 s ack wait, 1 replica, the queue crate's
    /// [`DEFAULT_MAX_ATTEMPTS`], 60 s patience, an audit every 30 s of jobs 30 s old.
    pub fn new(urls: Vec<String>) -> NatsOptions {
        NatsOptions {
            urls,
            prefix: "tdsearch".into(),
            ack_wait: Duration::from_secs(30),
            replicas: 1,
            max_attempts: DEFAULT_MAX_ATTEMPTS,
            connect_timeout: Duration::from_secs(5),
            patience: Duration::from_secs(60),
            audit_every: Duration::from_secs(30),
            audit_min_age: Duration::from_secs(30),
        }
    }

    pub(crate) fn validate(&self) -> Result<(), String> {
        if self.urls.is_empty() {
            return Err("queue.url: no NATS server given".into());
        }
        let ok = |c: char| c.is_ascii_alphanumeric() || c == '-' || c == '_';
        if self.prefix.is_empty() || self.prefix.len() > 32 || !self.prefix.chars().all(ok) {
            return Err(format!(
                "queue prefix `{}`: 1-32 letters, digits, `-` or `_`",
                self.prefix.chars().take(40).collect::<String>()
            ));
        }
        if self.ack_wait < Duration::from_millis(300) {
            return Err("queue.ack_wait_secs must be at least 0.3".into());
        }
        if !(1..=5).contains(&self.replicas) {
            return Err("queue.replicas must be 1 to 5".into());
        }
        Ok(())
    }

    fn jobs_subject(&self, job: &str) -> String {
        format!("{}.jobs.{job}", self.prefix)
    }

    fn results_subject(&self, job: &str) -> String {
        format!("{}.results.{job}", self.prefix)
    }

    pub(crate) fn feed_subject(&self, entity: &str) -> String {
        format!("{}.feed.{entity}", self.prefix)
    }

    pub(crate) fn stream_name(&self, what: &str) -> String {
        format!("{}_{what}", self.prefix.to_ascii_uppercase().replace('-', "_"))
    }
}

/// The small runtime a NATS client of ours runs on (its synchronous methods block on it).
pub(crate) fn client_runtime(thread: &str) -> Result<tokio::runtime::Runtime, QueueError> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .thread_name(thread)
        .enable_all()
        .build()
        .map_err(tr("starting the NATS client runtime"))
}

/// A JetStream context on `o.urls` under the client name `name`, and the server's largest
/// message.
pub(crate) async fn connect_jetstream(
    o: &NatsOptions,
    name: &str,
) -> Result<(jetstream::Context, usize), QueueError> {
    let client = async_nats::ConnectOptions::new()
        .name(name)
        .connection_timeout(o.connect_timeout)
        .connect(o.urls.clone())
        .await
        .map_err(tr("connecting to NATS"))?;
    let max_payload = client.server_info().max_payload;
    Ok((jetstream::new(client), max_payload))
}

/// The mesh bucket (`prefix-meshes`), created if missing.
pub(crate) async fn mesh_bucket(
    js: &jetstream::Context,
    o: &NatsOptions,
) -> Result<ObjectStore, QueueError> {
    let bucket = format!("{}-meshes", o.prefix);
    match js.get_object_store(&bucket).await {
        Ok(b) => Ok(b),
        Err(_) => js
            .create_object_store(jetstream::object_store::Config {
                bucket: bucket.clone(),
                num_replicas: o.replicas,
                ..Default::default()
            })
            .await
            .map_err(tr("creating the mesh bucket")),
    }
}

/// An object of `bucket`, whole, or an error within [`OBJECT_READ_TIMEOUT`] plus a second per
/// [`OBJECT_READ_RATE`] bytes: every reader of the bucket (workers, the primary's results, a
/// replica's meshes). The bound matters: an object read is a consumer on the bucket's stream,
/// and one whose server died mid-read could wait for chunks that never come, while a held
/// job's progress signs keep JetStream from redelivering it.
pub(crate) async fn read_whole(
    bucket: &ObjectStore,
    name: &str,
) -> Result<Vec<u8>, async_nats::Error> {
    use tokio::time::timeout;
    let mut o = timeout(OBJECT_READ_TIMEOUT, bucket.get(name))
        .await
        .map_err(|_| format!("no answer for {name} within {OBJECT_READ_TIMEOUT:?}"))??;
    let size = o.info.size;
    let allowed = OBJECT_READ_TIMEOUT + Duration::from_secs((size / OBJECT_READ_RATE) as u64);
    let mut buf = Vec::with_capacity(size);
    timeout(allowed, o.read_to_end(&mut buf))
        .await
        .map_err(|_| format!("{name} ({size} bytes) not read within {allowed:?}"))??;
    Ok(buf)
}

/// The name of a mesh's object in the bucket.
pub(crate) fn mesh_object(hash: &ContentHash) -> String {
    hash.to_string()
}

/// A job this process claimed and has not finished: the message to acknowledge, what it said,
/// and the attempt this claim is.
#[derive(Debug)]
struct Held {
    msg: jetstream::Message,
    job: JobMsg,
    attempts: u32,
}

type HeldMap = Arc<Mutex<HashMap<JobId, Held>>>;

/// The job queue on NATS JetStream.
///
/// Two roles, one type:
/// - **primary** ([`NatsQueue::primary`], the API node): the shape and job records stay in the
///   local sled store (a [`SledQueue`]), the source of truth for which jobs are unfinished;
///   `submit` records the job, then publishes it (`prefix.jobs.<job>` on a work-queue stream,
///   acknowledged by the server before `submit` returns) after `put_mesh` put the mesh in the
///   object store. Results of other processes come back on `prefix.results.<job>` and are
///   recorded by [`JobQueue::apply_remote_results`] (durable first, consumed after). At
///   `recover` every unfinished job that neither stream holds is published again, so a
///   publish that failed, or a job queued by the embedded queue, is not stranded.
/// - **worker** ([`NatsQueue::worker`], `tdsearch worker` on any host): claims jobs, reads
///   meshes from the object store, publishes results, and holds no records (`job`, `jobs`,
///   `submit`, `requeue_all` answer [`QueueError::Unsupported`]).
///
/// In both, a claim is a JetStream delivery held with progress signs every third of
/// `ack_wait`; the job message is acknowledged only after its result is stored (in the
/// results stream, or in the primary's records). A worker that dies stops the progress and
/// JetStream redelivers the job after `ack_wait`. A job's attempts are the deliveries of its
/// message plus those of earlier messages (a job given back is republished with its count,
/// so `release` refunds exactly). What fails a job as one that kills its workers is its
/// **crashes**, not its deliveries: a worker that computes in a child process reports the
/// child's death ([`JobQueue::crashed`]) and the job is republished with the crash counted,
/// failed at `max_attempts`; a worker killed from outside (a deploy, the OOM killer, a lost
/// host) costs a delivery only, so external kills never fail an acknowledged upload. A job
/// delivered `10 x max_attempts` times without a result is failed all the same (a backstop).
/// A released, crashed or recovered job goes to the back of the queue.
///
/// The synchronous methods block on the queue's own small tokio runtime: call them from
/// worker threads or `spawn_blocking`, never from async code.
#[derive(Clone)]
pub struct NatsQueue {
    inner: Arc<Inner>,
}

struct Inner {
    rt: Option<tokio::runtime::Runtime>,
    handle: tokio::runtime::Handle,
    jet: Jet,
    local: Option<SledQueue>,
    held: HeldMap,
    opts: NatsOptions,
    needs_reconcile: AtomicBool,
    /// When the next audit ([`NatsOptions::audit_every`]) is due (primary).
    next_audit: Mutex<Instant>,
    progress: tokio::task::JoinHandle<()>,
}

/// What the queue uses on the server, set up once by [`NatsQueue::connect`].
struct Jet {
    js: jetstream::Context,
    /// The workers' consumer of the jobs stream.
    jobs: PullConsumer,
    /// The primary's consumer of the results stream.
    results: PullConsumer,
    jobs_stream: Stream,
    results_stream: Stream,
    /// The mesh bucket (also holds results too large for one message).
    meshes: ObjectStore,
    /// The server's largest message.
    max_payload: usize,
}

impl Drop for Inner {
    fn drop(&mut self) {
        self.progress.abort();
        if let Some(rt) = self.rt.take() {
            // Also fine when the last handle is dropped on an async thread.
            rt.shutdown_background();
        }
    }
}

impl std::fmt::Debug for NatsQueue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NatsQueue")
            .field("urls", &self.inner.opts.urls)
            .field("prefix", &self.inner.opts.prefix)
            .field("primary", &self.inner.local.is_some())
            .finish_non_exhaustive()
    }
}

fn tr<E: std::fmt::Display>(step: &'static str) -> impl Fn(E) -> QueueError {
    move |e| QueueError::Transport(format!("{step}: {e}"))
}

/// Milliseconds since the Unix epoch (the clock of `JobRecord::created_at_ms`).
fn unix_ms() -> u64 {
    let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH);
    now.map_or(0, |d| d.as_millis() as u64)
}

/// The failure reason of a job whose computation crashed `crashes` times.
fn crashed_reason(crashes: u32, last: &str) -> String {
    format!(
        "the descriptor computation of this mesh crashed {crashes} times (the process computing \
         it died: {last}); not retried"
    )
}

/// The failure reason of a job delivered `deliveries` times without a result.
fn undelivered_reason(deliveries: u32) -> String {
    format!(
        "the worker computing it died {deliveries} times without a result (killed or crashed \
         while this mesh was being described); not retried"
    )
}

impl NatsQueue {
    /// The API node's queue: records in `store`, jobs and results through JetStream at
    /// `opts.urls`. Creates the streams, consumers and bucket if missing.
    ///
    /// # Errors
    /// [`QueueError::Transport`] when the server cannot be reached or refuses the setup.
    pub fn primary(store: &Store, opts: NatsOptions) -> Result<NatsQueue, QueueError> {
        let local = SledQueue::new(store).with_max_attempts(opts.max_attempts);
        NatsQueue::connect(opts, Some(local))
    }

    /// A worker's queue (no records): claims, computes elsewhere, publishes results.
    ///
    /// # Errors
    /// As [`NatsQueue::primary`].
    pub fn worker(opts: NatsOptions) -> Result<NatsQueue, QueueError> {
        NatsQueue::connect(opts, None)
    }

    fn connect(opts: NatsOptions, local: Option<SledQueue>) -> Result<NatsQueue, QueueError> {
        opts.validate().map_err(QueueError::Transport)?;
        let rt = client_runtime("tdsearch-nats")?;
        let handle = rt.handle().clone();
        let o = opts.clone();
        let jet = rt.block_on(async move {
            let (js, max_payload) = connect_jetstream(&o, "tdsearch").await?;
            let stream = |what: &str, subject: String| jetstream::stream::Config {
                name: o.stream_name(what),
                subjects: vec![subject],
                retention: RetentionPolicy::WorkQueue,
                storage: jetstream::stream::StorageType::File,
                num_replicas: o.replicas,
                ..Default::default()
            };
            let jobs_stream = js
                .get_or_create_stream(stream("JOBS", o.jobs_subject(">")))
                .await
                .map_err(tr("creating the jobs stream"))?;
            let results_stream = js
                .get_or_create_stream(stream("RESULTS", o.results_subject(">")))
                .await
                .map_err(tr("creating the results stream"))?;
            let consumer = |name: &str, filter: String| pull::Config {
                durable_name: Some(name.to_string()),
                ack_policy: AckPolicy::Explicit,
                ack_wait: o.ack_wait,
                max_deliver: -1,
                max_ack_pending: 10_000,
                filter_subject: filter,
                ..Default::default()
            };
            let jobs: PullConsumer = jobs_stream
                .get_or_create_consumer("workers", consumer("workers", o.jobs_subject(">")))
                .await
                .map_err(tr("creating the workers' consumer"))?;
            let results: PullConsumer = results_stream
                .get_or_create_consumer("primary", consumer("primary", o.results_subject(">")))
                .await
                .map_err(tr("creating the primary's consumer"))?;
            let meshes = mesh_bucket(&js, &o).await?;
            Ok::<_, QueueError>(Jet {
                js,
                jobs,
                results,
                jobs_stream,
                results_stream,
                meshes,
                max_payload,
            })
        })?;
        let held: HeldMap = Arc::default();
        let progress = rt.spawn(send_progress(held.clone(), opts.ack_wait / 3));
        let first_audit = Instant::now() + opts.audit_every;
        Ok(NatsQueue {
            inner: Arc::new(Inner {
                rt: Some(rt),
                handle,
                jet,
                local,
                held,
                opts,
                needs_reconcile: AtomicBool::new(false),
                next_audit: Mutex::new(first_audit),
                progress,
            }),
        })
    }

    /// Gives back every job this process holds (republished with the attempt refunded, as
    /// [`JobQueue::release`]): for a worker that stops before its jobs finish. A thread still
    /// computing one then finds its result dropped. Returns how many were given back.
    pub fn release_held(&self) -> usize {
        let ids: Vec<JobId> = self.held().keys().copied().collect();
        ids.into_iter().filter(|&id| self.release(id).unwrap_or(false)).count()
    }

    /// The options it was opened with.
    pub fn options(&self) -> &NatsOptions {
        &self.inner.opts
    }

    fn run<F: Future>(&self, f: F) -> F::Output {
        self.inner.handle.block_on(f)
    }

    fn held(&self) -> MutexGuard<'_, HashMap<JobId, Held>> {
        self.inner.held.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn local(&self, what: &'static str) -> Result<&SledQueue, QueueError> {
        self.inner.local.as_ref().ok_or(QueueError::Unsupported(what))
    }

    /// Publishes a job and waits for the server's acknowledgement (it is stored then).
    fn publish_job(&self, job: &JobMsg, msg_id: &str) -> Result<(), QueueError> {
        let subject = self.inner.opts.jobs_subject(&job.job);
        let publish = PublishMessage::build().payload(job.encode().into()).message_id(msg_id);
        self.run(async {
            let ack = self.inner.jet.js.send_publish(subject, publish).await?;
            ack.await.map(|_| ())
        })
        .map_err(tr("publishing a job"))
    }

    /// [`NatsQueue::publish_result`], tried again through transport errors: a computed result
    /// is worth keeping through a leader election rather than computing the job again.
    fn publish_result_patiently(&self, result: &ResultMsg) -> Result<(), QueueError> {
        self.patiently("publishing a result", || self.publish_result(result))
    }

    /// `op`, tried again while it fails on the transport ([`QueueError::is_transient`]) for up
    /// to [`NatsOptions::patience`], with pauses from 0.1 s doubling to 2 s.
    fn patiently<T>(
        &self,
        what: &str,
        mut op: impl FnMut() -> Result<T, QueueError>,
    ) -> Result<T, QueueError> {
        let deadline = Instant::now() + self.inner.opts.patience;
        let mut pause = Duration::from_millis(100);
        loop {
            match op() {
                Err(e) if e.is_transient() && Instant::now() + pause < deadline => {
                    tracing::warn!(error = %e, "{what}; trying again");
                    std::thread::sleep(pause);
                    pause = (pause * 2).min(Duration::from_secs(2));
                }
                other => return other,
            }
        }
    }

    /// Publishes a worker's result and waits until it is stored; results larger than one
    /// message go to the bucket first.
    fn publish_result(&self, result: &ResultMsg) -> Result<(), QueueError> {
        let job = result.job.to_string();
        let subject = self.inner.opts.results_subject(&job);
        let bytes = result.encode();
        let publish = if bytes.len() + 1024 > self.inner.jet.max_payload {
            let object = format!("result-{job}");
            self.run(self.inner.jet.meshes.put(object.as_str(), &mut bytes.as_slice()))
                .map_err(tr("storing a large result"))?;
            PublishMessage::build().header(BLOB_HEADER, object.as_str())
        } else {
            PublishMessage::build().payload(bytes.into())
        };
        self.run(async {
            let ack = self.inner.jet.js.send_publish(subject, publish).await?;
            ack.await.map(|_| ())
        })
        .map_err(tr("publishing a result"))
    }

    /// Acknowledges a job message (its result is stored). A lost acknowledgement only means
    /// a redelivery, whose result is then dropped as a replay.
    fn ack(&self, msg: &jetstream::Message, kind: AckKind) {
        if let Err(e) = self.run(msg.ack_with(kind)) {
            tracing::warn!(error = %e, "acknowledging a job message failed; it will be redelivered");
        }
    }

    fn crashed_held(&self, id: JobId, mut h: Held, reason: &str) -> Result<bool, QueueError> {
        h.job.crashes = h.job.crashes.saturating_add(1);
        if h.job.crashes >= self.inner.opts.max_attempts {
            let shape = h.msg_shape()?;
            let why = crashed_reason(h.job.crashes, reason);
            self.finish(Some(h), id, shape, Err(why))?;
            return Ok(true);
        }
        self.republish(&h, h.attempts)?;
        Ok(false)
    }

    /// Publishes `held`'s job again with `attempts_before` attempts, then acknowledges the
    /// old message.
    fn republish(&self, held: &Held, attempts_before: u32) -> Result<(), QueueError> {
        let mut job = held.job.clone();
        job.attempts_before = attempts_before;
        let id = format!("{}.{attempts_before}.{}", job.job, uuid::Uuid::new_v4().simple());
        self.publish_job(&job, &id)?;
        self.ack(&held.msg, AckKind::Ack);
        Ok(())
    }

    /// Records a job's outcome: in the primary's records, or as a result message. Then
    /// acknowledges the job's message if this process held it.
    fn finish(
        &self,
        held: Option<Held>,
        job: JobId,
        shape: ShapeId,
        outcome: Result<StoredDescriptor, String>,
    ) -> Result<Finish, QueueError> {
        let finish = if let Some(local) = &self.inner.local {
            let f = match outcome {
                Ok(d) => local.complete(job, shape, d)?,
                Err(reason) => local.fail(job, shape, &reason)?,
            };
            if let Some(h) = &held {
                local.store().record_attempts(job, h.attempts)?;
            }
            f
        } else {
            let Some(h) = held else { return Ok(Finish::Dropped) };
            let descriptor_id = h.job.descriptor_id.clone();
            let result = ResultMsg { job, shape, descriptor_id, outcome, attempts: h.attempts };
            // Held again while the result is published, so its progress signs go on and a
            // publish retried through a leader election does not make JetStream hand the job
            // to another worker meanwhile.
            self.held().insert(job, h);
            let published = self.publish_result_patiently(&result);
            let held = self.held().remove(&job);
            if let Err(e) = published {
                // Asked to redeliver now rather than after ack_wait (if the transport still
                // fails, it is redelivered then anyway).
                if let Some(h) = held {
                    self.ack(&h.msg, AckKind::Nak(None));
                }
                return Err(e);
            }
            if let Some(h) = held {
                self.ack(&h.msg, AckKind::Ack);
            }
            return Ok(Finish::Applied { shape_updated: false });
        };
        if let Some(h) = held {
            self.ack(&h.msg, AckKind::Ack);
        }
        Ok(finish)
    }

    /// Puts a mesh in the bucket the workers read, unless it is there.
    fn put_in_bucket(&self, hash: &ContentHash, bytes: &[u8]) -> Result<(), QueueError> {
        use async_nats::jetstream::object_store::InfoErrorKind;
        let name = mesh_object(hash);
        self.run(async {
            match self.inner.jet.meshes.info(&name).await {
                Ok(info) if !info.deleted => return Ok(()),
                Ok(_) => {}
                Err(e) if e.kind() == InfoErrorKind::NotFound => {}
                Err(e) => return Err(e.to_string()),
            }
            let put = self.inner.jet.meshes.put(name.as_str(), &mut &bytes[..]).await;
            put.map(|_| ()).map_err(|e| e.to_string())
        })
        .map_err(tr("storing the mesh in the bucket"))
    }

    /// Whether `stream` holds a message on `subject`.
    fn in_stream(&self, stream: &Stream, subject: &str) -> Result<bool, QueueError> {
        use async_nats::jetstream::stream::LastRawMessageErrorKind;
        match self.run(stream.get_last_raw_message_by_subject(subject)) {
            Ok(_) => Ok(true),
            Err(e) if e.kind() == LastRawMessageErrorKind::NoMessageFound => Ok(false),
            Err(e) => Err(QueueError::Transport(format!("looking up {subject}: {e}"))),
        }
    }

    /// Publishes every unfinished job of the records that neither stream holds (its publish
    /// failed, or it was queued while no NATS was configured), of those at least `min_age`
    /// old when given. Returns how many.
    fn reconcile(&self, min_age: Option<Duration>) -> Result<usize, QueueError> {
        let Some(local) = &self.inner.local else { return Ok(0) };
        let store = local.store();
        let newest = min_age.map(|age| unix_ms().saturating_sub(age.as_millis() as u64));
        let (mut after, mut published) = (None, 0);
        loop {
            let page = store.pending_jobs(after, RECONCILE_PAGE)?;
            for &id in &page {
                let Some(job) = store.job(id)? else { continue };
                if newest.is_some_and(|newest| job.created_at_ms > newest) {
                    continue;
                }
                let key = id.to_string();
                let jobs = &self.inner.jet.jobs_stream;
                let results = &self.inner.jet.results_stream;
                if self.in_stream(jobs, &self.inner.opts.jobs_subject(&key))?
                    || self.in_stream(results, &self.inner.opts.results_subject(&key))?
                {
                    continue;
                }
                let Some(shape) = store.shape(job.shape_id)? else { continue };
                // It may have been queued without the bucket (the embedded queue).
                self.put_in_bucket(&shape.mesh_hash, &local.mesh_bytes(&shape)?)?;
                let msg = JobMsg::new(&job, &shape, job.attempts);
                // An audit's copy is never deduplicated away: the message it replaces may have
                // been lost within JetStream's duplicate window of an earlier copy's id.
                let msg_id = match min_age {
                    None => format!("{key}.{}", job.attempts),
                    Some(_) => format!("{key}.{}.{}", job.attempts, uuid::Uuid::new_v4().simple()),
                };
                self.publish_job(&msg, &msg_id)?;
                published += 1;
            }
            if page.len() < RECONCILE_PAGE {
                if published > 0 {
                    tracing::info!(
                        published,
                        "unfinished jobs missing from JetStream were published"
                    );
                }
                return Ok(published);
            }
            after = page.last().copied();
        }
    }

    /// The audit ([`NatsOptions::audit_every`]), when due: counts first (two stream infos),
    /// the per-job [`NatsQueue::reconcile`] only when the streams hold fewer messages than the
    /// records have unfinished jobs. Errors are logged; the next audit tries again.
    fn audit_if_due(&self, local: &SledQueue) {
        {
            let mut next = self.inner.next_audit.lock().unwrap_or_else(|e| e.into_inner());
            if Instant::now() < *next {
                return;
            }
            *next = Instant::now() + self.inner.opts.audit_every;
        }
        // Unfinished jobs first: one submitted after this count only makes the streams hold
        // more.
        let unfinished = local.store().pending_count() as u64;
        let held = self.run(async {
            let jobs = self.inner.jet.jobs_stream.get_info().await?;
            let results = self.inner.jet.results_stream.get_info().await?;
            Ok::<_, async_nats::Error>(jobs.state.messages + results.state.messages)
        });
        match held {
            Ok(held) if held >= unfinished => {}
            Ok(held) => match self.reconcile(Some(self.inner.opts.audit_min_age)) {
                Ok(0) => {}
                Ok(published) => tracing::warn!(
                    unfinished,
                    held,
                    published,
                    "unfinished jobs that JetStream no longer held were published again"
                ),
                Err(e) => tracing::warn!(error = %e, "auditing JetStream against the records"),
            },
            Err(e) => tracing::warn!(error = %e, "auditing JetStream against the records"),
        }
    }

    /// An object of the bucket, whole ([`read_whole`]).
    fn read_object(&self, name: &str) -> Result<Vec<u8>, async_nats::Error> {
        self.run(read_whole(&self.inner.jet.meshes, name))
    }

    /// One result message: decoded (from the bucket when it was too large) and recorded.
    fn apply_one(
        &self,
        local: &SledQueue,
        msg: &jetstream::Message,
    ) -> Result<Applied, ApplyError> {
        let bytes = match result_object(msg) {
            Some(name) => self
                .read_object(&name)
                .map_err(|e| ApplyError::Retry(format!("reading result object {name}: {e}")))?,
            None => msg.payload.to_vec(),
        };
        let r = ResultMsg::decode(&bytes).map_err(ApplyError::Unreadable)?;
        let (finish, outcome) = match r.outcome {
            Ok(d) => {
                let values = d.values.clone();
                (local.complete(r.job, r.shape, d), Ok(values))
            }
            Err(reason) => (local.fail(r.job, r.shape, &reason), Err(reason)),
        };
        let finish = match finish {
            Ok(f) => f,
            Err(QueueError::UnknownJob(_)) => Finish::Dropped,
            Err(e) => return Err(ApplyError::Retry(format!("recording a result: {e}"))),
        };
        if let Err(e) = local.store().record_attempts(r.job, r.attempts) {
            return Err(ApplyError::Retry(format!("recording a result's attempts: {e}")));
        }
        Ok(Applied { job: r.job, shape: r.shape, descriptor_id: r.descriptor_id, outcome, finish })
    }
}

/// Why a result message was not recorded.
enum ApplyError {
    /// The message cannot be read: discarded.
    Unreadable(String),
    /// The bucket or the store failed: left for redelivery.
    Retry(String),
}

/// The bucket object holding a result too large for its message, if it is one.
fn result_object(msg: &jetstream::Message) -> Option<String> {
    msg.headers.as_ref().and_then(|h| h.get(BLOB_HEADER)).map(|v| v.as_str().to_string())
}

/// Sends a progress sign for every held job each `every`, so JetStream does not redeliver a
/// job whose worker is alive and computing.
async fn send_progress(held: HeldMap, every: Duration) {
    let mut tick = tokio::time::interval(every);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tick.tick().await;
        let msgs: Vec<jetstream::Message> = {
            let g = held.lock().unwrap_or_else(|e| e.into_inner());
            g.values().map(|h| h.msg.clone()).collect()
        };
        for m in msgs {
            if let Err(e) = m.ack_with(AckKind::Progress).await {
                tracing::warn!(error = %e, "progress sign for a held job failed");
            }
        }
    }
}

impl JobQueue for NatsQueue {
    /// Deletes the bucket's meshes that no shape of the primary's store has any more (its
    /// shapes were deleted; the store deletes a mesh blob with the last shape that has that
    /// geometry), unless the object is younger than `grace`. Primary only. Other objects
    /// (large results, the feed's large states) are left alone: their owners delete them.
    ///
    /// Safe against uploads: `put_mesh` stores the blob locally before it puts the object, so
    /// an object whose blob is missing belongs to no live or arriving shape, and `grace`
    /// covers an upload of a geometry being deleted at that moment. A job of a deleted shape
    /// still queued then fails at its worker with [`QueueError::MeshMissing`], and its result
    /// is dropped by the primary (the shape is gone).
    ///
    /// # Errors
    /// [`QueueError::Unsupported`] on a worker; [`QueueError::Transport`] when the bucket
    /// cannot be listed (deletions that fail are logged and retried by the next sweep).
    fn sweep_meshes(&self, grace: Duration) -> Result<MeshSweep, QueueError> {
        let store = self.local("sweep_meshes: the primary holds the shapes")?.store().clone();
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH);
        let cutoff = now.unwrap_or_default().saturating_sub(grace).as_secs() as i64;
        let bucket = &self.inner.jet.meshes;
        let mut sweep = MeshSweep::default();
        let mut doomed = Vec::new();
        // Bounded: the sweep runs on the primary's result thread, which must not wait for ever
        // on a listing whose server died (see `FETCH_TIMEOUT`). The timer is made inside the
        // runtime (`run`), not here: outside it, tokio's timers panic.
        let listed = self.run(async {
            tokio::time::timeout(SWEEP_LIST_TIMEOUT, async {
                let mut list = bucket.list().await?;
                while let Some(info) = list.next().await {
                    let info = info?;
                    let Ok(hash) = info.name.parse::<ContentHash>() else { continue };
                    if info.deleted {
                        continue;
                    }
                    sweep.meshes += 1;
                    if info.modified.is_some_and(|m| m.unix_timestamp() > cutoff) {
                        continue;
                    }
                    doomed.push((info.name, hash, info.size));
                }
                Ok::<_, async_nats::Error>(())
            })
            .await
        });
        listed
            .map_err(|_| format!("no end within {SWEEP_LIST_TIMEOUT:?}"))
            .and_then(|r| r.map_err(|e| e.to_string()))
            .map_err(tr("listing the mesh bucket"))?;
        for (name, hash, size) in doomed {
            // Asked now, not at listing time: an upload since then may have brought it back.
            if store.has_mesh_blob(&hash)? {
                continue;
            }
            match self.run(bucket.delete(&name)) {
                Ok(()) => {
                    sweep.deleted += 1;
                    sweep.bytes += size as u64;
                }
                Err(e) => {
                    tracing::warn!(error = %e, object = %name, "a swept mesh was not deleted")
                }
            }
        }
        Ok(sweep)
    }

    fn put_mesh(&self, hash: &ContentHash, bytes: &[u8]) -> Result<(), QueueError> {
        if let Some(local) = &self.inner.local {
            local.put_mesh(hash, bytes)?;
        }
        self.put_in_bucket(hash, bytes)
    }

    fn mesh_bytes(&self, shape: &ShapeRecord) -> Result<Vec<u8>, QueueError> {
        if let Some(local) = &self.inner.local {
            return local.mesh_bytes(shape);
        }
        use async_nats::jetstream::object_store::{GetError, GetErrorKind};
        // Tried again through transport errors (the claim is held meanwhile, its progress
        // signs going on), so a leader election costs a pause, not a redelivery.
        self.patiently("reading a mesh", || {
            self.read_object(&mesh_object(&shape.mesh_hash)).map_err(|e| {
                match e.downcast_ref::<GetError>().map(GetError::kind) {
                    // Deleted with its shape (the bucket sweep) or never put: not worth a retry.
                    Some(GetErrorKind::NotFound) => QueueError::MeshMissing(format!(
                        "mesh {} is not in the bucket {}-meshes",
                        shape.mesh_hash, self.inner.opts.prefix
                    )),
                    _ => QueueError::Transport(format!("reading the mesh from the bucket: {e}")),
                }
            })
        })
    }

    fn submit(&self, shape: ShapeRecord) -> Result<Submitted, QueueError> {
        let local = self.local("submit: jobs are queued by the primary")?;
        let submitted = local.submit(shape.clone())?;
        if let Submitted::Enqueued { job_id, shape_id } = submitted {
            let job = local.job(job_id)?.ok_or(QueueError::UnknownJob(job_id))?;
            let shape = ShapeRecord { id: shape_id, job_id: Some(job_id), ..shape };
            if let Err(e) = self.publish_job(&JobMsg::new(&job, &shape, 0), &job_id.to_string()) {
                // Recorded but not published: the next result round publishes it.
                self.inner.needs_reconcile.store(true, Ordering::SeqCst);
                return Err(e);
            }
        }
        Ok(submitted)
    }

    fn claim(&self) -> Result<Option<Claimed>, QueueError> {
        loop {
            // A pull that waits briefly: a no-wait fetch right after a publish can miss the
            // new message (the consumer learns of it asynchronously). The batch ends after one
            // message or at expiry, so no request is left pending at the server.
            let msg = self.run(async {
                let mut batch = self
                    .inner
                    .jet
                    .jobs
                    .batch()
                    .max_messages(1)
                    .expires(CLAIM_WAIT)
                    .messages()
                    .await?;
                batch.next().await.transpose()
            });
            let Some(msg) = msg.map_err(tr("asking for a job"))? else { return Ok(None) };
            let delivered = msg.info().map_or(1, |i| i.delivered.max(1) as u32);
            let decoded = JobMsg::decode(&msg.payload).and_then(|job| {
                job.claimed(job.attempts_before.saturating_add(delivered)).map(|c| (job, c))
            });
            let (job, claimed) = match decoded {
                Ok(x) => x,
                Err(why) => {
                    tracing::error!(%why, "a job message that cannot be read was discarded");
                    self.ack(&msg, AckKind::Term);
                    continue;
                }
            };
            let attempts = claimed.job.attempts;
            let max = self.inner.opts.max_attempts;
            let backstop = attempts > max.saturating_mul(DELIVERY_BACKSTOP);
            let held = Held { msg, job, attempts };
            if held.job.crashes >= max || backstop {
                let (id, shape) = (claimed.job.id, claimed.shape.id);
                let reason = if backstop {
                    undelivered_reason(attempts - 1)
                } else {
                    crashed_reason(held.job.crashes, "earlier deliveries")
                };
                self.finish(Some(held), id, shape, Err(reason))?;
                continue;
            }
            self.held().insert(claimed.job.id, held);
            return Ok(Some(claimed));
        }
    }

    fn complete(
        &self,
        job: JobId,
        shape: ShapeId,
        descriptor: StoredDescriptor,
    ) -> Result<Finish, QueueError> {
        let held = self.held().remove(&job);
        self.finish(held, job, shape, Ok(descriptor))
    }

    fn fail(&self, job: JobId, shape: ShapeId, reason: &str) -> Result<Finish, QueueError> {
        let held = self.held().remove(&job);
        self.finish(held, job, shape, Err(reason.to_string()))
    }

    /// The job is published again with the crash counted (or failed at `max_attempts`
    /// crashes); `Ok(false)` too when this process does not hold it.
    fn crashed(&self, job: JobId, reason: &str) -> Result<bool, QueueError> {
        let Some(h) = self.held().remove(&job) else { return Ok(false) };
        self.crashed_held(job, h, reason)
    }

    fn release(&self, job: JobId) -> Result<bool, QueueError> {
        let Some(held) = self.held().remove(&job) else { return Ok(false) };
        self.republish(&held, held.attempts.saturating_sub(1))?;
        Ok(true)
    }

    fn recover(&self) -> Result<Recovered, QueueError> {
        let held: Vec<(JobId, Held)> = self.held().drain().collect();
        let mut r = Recovered::default();
        for (id, h) in held {
            // The process holding them died while computing them: a crash of each.
            if self.crashed_held(id, h, "the process holding it died")? {
                r.failed += 1;
            } else {
                r.requeued += 1;
            }
        }
        r.requeued += self.reconcile(None)?;
        Ok(r)
    }

    fn requeue_all(&self, descriptor_id: &str) -> Result<usize, QueueError> {
        let n =
            self.local("requeue_all: the primary holds the records")?.requeue_all(descriptor_id)?;
        self.reconcile(None)?;
        Ok(n)
    }

    /// Cancelled in the primary's records, then its message is deleted from the jobs stream
    /// so no worker is handed it. A worker of another process already computing it is not
    /// told: its result arrives for a finished job and is dropped.
    fn cancel(&self, job: JobId, reason: &str) -> Result<Cancelled, QueueError> {
        if self.held().contains_key(&job) {
            return Ok(Cancelled::Running);
        }
        let out = self.local("cancel: the primary holds the records")?.cancel(job, reason)?;
        if out == Cancelled::Cancelled {
            let subject = self.inner.opts.jobs_subject(&job.to_string());
            let stream = &self.inner.jet.jobs_stream;
            let deleted = self.run(async {
                let msg = stream.get_last_raw_message_by_subject(&subject).await?;
                stream.delete_message(msg.sequence).await.map_err(async_nats::Error::from)
            });
            if let Err(e) = deleted {
                // Harmless: a worker computes it and its result is dropped.
                tracing::debug!(job = %job, error = %e, "cancelled job's message not deleted");
            }
        }
        Ok(out)
    }

    fn retry(&self, shape: ShapeId) -> Result<Option<Retried>, QueueError> {
        let local = self.local("retry: the primary holds the records")?;
        let out = local.retry(shape)?;
        if let Some(Retried::Queued(job_id)) = out {
            let job = local.job(job_id)?.ok_or(QueueError::UnknownJob(job_id))?;
            let Some(rec) = local.store().shape(shape)? else { return Ok(None) };
            if let Err(e) = self.publish_job(&JobMsg::new(&job, &rec, 0), &job_id.to_string()) {
                // Recorded but not published: the next result round publishes it.
                self.inner.needs_reconcile.store(true, Ordering::SeqCst);
                return Err(e);
            }
        }
        Ok(out)
    }

    fn job(&self, id: JobId) -> Result<Option<JobRecord>, QueueError> {
        self.local("job: the primary holds the records")?.job(id)
    }

    fn jobs(&self, after: Option<JobId>, limit: usize) -> Result<Vec<JobRecord>, QueueError> {
        self.local("jobs: the primary holds the records")?.jobs(after, limit)
    }

    fn depth(&self) -> Result<usize, QueueError> {
        let info =
            self.run(self.inner.jet.jobs.get_info()).map_err(tr("reading the queue depth"))?;
        Ok(usize::try_from(info.num_pending).unwrap_or(usize::MAX))
    }

    fn in_flight(&self) -> usize {
        self.held().len()
    }

    fn flush(&self) -> Result<(), QueueError> {
        match &self.inner.local {
            Some(local) => local.flush(),
            None => Ok(()),
        }
    }

    fn has_remote_workers(&self) -> bool {
        self.inner.local.is_some()
    }

    fn apply_remote_results(&self, wait: Duration) -> Result<Vec<Applied>, QueueError> {
        let Some(local) = &self.inner.local else { return Ok(Vec::new()) };
        if self.inner.needs_reconcile.swap(false, Ordering::SeqCst) {
            if let Err(e) = self.reconcile(None) {
                self.inner.needs_reconcile.store(true, Ordering::SeqCst);
                tracing::warn!(error = %e, "publishing unpublished jobs failed; will retry");
            }
        }
        self.audit_if_due(local);
        let deadline = Instant::now() + wait;
        let msgs = self.run(async {
            loop {
                let mut msgs = Vec::new();
                // Bounded: a no-wait fetch has no expiry, so one whose request or final status
                // was lost with a server (a JetStream leader killed) waits for ever otherwise,
                // and with it every result of the cluster (seen in the leader-kill test).
                let fetched = tokio::time::timeout(FETCH_TIMEOUT, async {
                    let results = &self.inner.jet.results;
                    let mut batch = results.fetch().max_messages(RESULT_BATCH).messages().await?;
                    while let Some(m) = batch.next().await {
                        msgs.push(m?);
                    }
                    Ok::<_, async_nats::Error>(())
                })
                .await;
                match fetched {
                    Ok(Ok(())) => {}
                    // What arrived before the error is recorded; the rest is redelivered.
                    Ok(Err(e)) if msgs.is_empty() => return Err(e),
                    Ok(Err(_)) => {}
                    Err(_) => tracing::warn!(
                        taken = msgs.len(),
                        "a results fetch got no final answer within {FETCH_TIMEOUT:?}; asking again"
                    ),
                }
                if !msgs.is_empty() || Instant::now() >= deadline {
                    return Ok(msgs);
                }
                tokio::time::sleep(RESULT_POLL.min(deadline - Instant::now())).await;
            }
        });
        let msgs = msgs.map_err(tr("taking results"))?;
        let mut applied = Vec::with_capacity(msgs.len());
        let mut consumed = Vec::with_capacity(msgs.len());
        for m in msgs {
            match self.apply_one(local, &m) {
                Ok(a) => {
                    applied.push(a);
                    consumed.push((m, AckKind::Ack));
                }
                Err(ApplyError::Retry(why)) => {
                    // Not the message's fault: left for redelivery.
                    tracing::error!(%why, "a result could not be recorded");
                }
                Err(ApplyError::Unreadable(why)) => {
                    tracing::error!(%why, "a result that cannot be read was discarded");
                    consumed.push((m, AckKind::Term));
                }
            }
        }
        // Durable before consumed: a crash here replays the results, which changes nothing.
        local.flush()?;
        for (m, kind) in consumed {
            let object = result_object(&m);
            self.ack(&m, kind);
            if let Some(object) = object {
                if let Err(e) = self.run(self.inner.jet.meshes.delete(&object)) {
                    tracing::warn!(error = %e, %object, "a consumed result object was not deleted");
                }
            }
        }
        Ok(applied)
    }
}

impl Held {
    fn msg_shape(&self) -> Result<ShapeId, QueueError> {
        self.job
            .shape
            .parse()
            .map_err(|_| QueueError::Transport(format!("bad shape id in job {}", self.job.job)))
    }
}
