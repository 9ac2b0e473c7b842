//! [`JobQueue`], the job lifecycle every queue backend implements, and [`run_once`], its one
//! driver.

use tdsearch_store::{
    Cancelled, Claimed, ContentHash, Finish, JobId, JobRecord, Recovered, Retried, ShapeId,
    ShapeRecord, StoredDescriptor, Submitted,
};

use crate::error::QueueError;

/// How many times a job may be claimed without finishing (the process died while computing it)
/// before [`JobQueue::recover`] fails it instead of requeuing it.
pub const DEFAULT_MAX_ATTEMPTS: u32 = 3;

/// A result computed by a worker of another process and applied to this queue's records by
/// [`JobQueue::apply_remote_results`]: what the caller's index needs.
#[derive(Debug, Clone, PartialEq)]
pub struct Applied {
    /// The job.
    pub job: JobId,
    /// Its shape.
    pub shape: ShapeId,
    /// The descriptor id the job computed.
    pub descriptor_id: String,
    /// The descriptor values, or the failure reason.
    pub outcome: Result<Vec<f32>, String>,
    /// What recording it did ([`Finish::Dropped`] for a replay or a deleted shape).
    pub finish: Finish,
}

/// Why a job's computation gave no descriptor.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum JobFailure {
    /// The descriptor cannot be computed (the reason is recorded; the job fails).
    Failed(String),
    /// The process computing it died (how): [`JobQueue::crashed`] counts it against the job.
    Crashed(String),
}

impl From<String> for JobFailure {
    fn from(reason: String) -> Self {
        JobFailure::Failed(reason)
    }
}

impl From<&str> for JobFailure {
    fn from(reason: &str) -> Self {
        JobFailure::Failed(reason.to_owned())
    }
}

/// What [`run_once`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// A job ran and its descriptor was stored.
    Completed {
        /// The job.
        job: JobId,
        /// Its shape (now `Ready` unless it had moved on to a newer job).
        shape: ShapeId,
    },
    /// A job ran and failed; the reason is recorded on the job and the shape.
    Failed {
        /// The job.
        job: JobId,
        /// Its shape.
        shape: ShapeId,
        /// The compute function's message.
        reason: String,
    },
    /// A job ran but its result was dropped: the shape was deleted or the job superseded while
    /// it computed.
    Dropped {
        /// The job.
        job: JobId,
        /// Its shape.
        shape: ShapeId,
    },
    /// The computation crashed; the crash was counted ([`JobQueue::crashed`]).
    Crashed {
        /// The job.
        job: JobId,
        /// Its shape.
        shape: ShapeId,
        /// How the process computing it died.
        reason: String,
        /// Whether that was its last crash allowed, so it is failed now.
        failed: bool,
    },
    /// Nothing was pending.
    Empty,
}

/// The life of a descriptor job, whatever holds it. Every method is synchronous and may block
/// on I/O; implementations are safe to share between threads (each pending job is claimed by
/// exactly one caller).
///
/// Life of a job: [`JobQueue::put_mesh`] + [`JobQueue::submit`] (then [`JobQueue::flush`]
/// before acknowledging) -> [`JobQueue::claim`] -> compute -> [`JobQueue::complete`] or
/// [`JobQueue::fail`] (then flush). At start-up [`JobQueue::recover`] requeues what a dead
/// process held. [`crate::suite`] states the required behaviour as tests.
pub trait JobQueue: Send + Sync + std::fmt::Debug {
    /// Stores the mesh bytes a job will read, under their content hash (idempotent).
    fn put_mesh(&self, hash: &ContentHash, bytes: &[u8]) -> Result<(), QueueError>;

    /// The mesh bytes of a shape, as given to [`JobQueue::put_mesh`].
    fn mesh_bytes(&self, shape: &ShapeRecord) -> Result<Vec<u8>, QueueError>;

    /// Registers the shape and its job in one step; the mesh must be stored first.
    /// [`Submitted::Duplicate`] (nothing written) when a shape with the same hash exists.
    fn submit(&self, shape: ShapeRecord) -> Result<Submitted, QueueError>;

    /// Takes the oldest pending job, with its shape, counting the attempt; `None` when nothing
    /// is pending.
    fn claim(&self) -> Result<Option<Claimed>, QueueError>;

    /// Stores the descriptor and marks the shape ready and the job done, in one step.
    /// Idempotent: a finished or superseded job, or a deleted shape, gives [`Finish::Dropped`].
    fn complete(
        &self,
        job: JobId,
        shape: ShapeId,
        descriptor: StoredDescriptor,
    ) -> Result<Finish, QueueError>;

    /// Marks the shape and the job failed with `reason`, in one step. Idempotent.
    fn fail(&self, job: JobId, shape: ShapeId, reason: &str) -> Result<Finish, QueueError>;

    /// Gives a claimed job back without counting the attempt (graceful shutdown, or a storage
    /// problem that is not the job's fault). Returns whether it was in flight.
    fn release(&self, job: JobId) -> Result<bool, QueueError>;

    /// The computation of a claimed job crashed (the child process computing it died; `reason`
    /// says how): the job is pending again with the crash counted, or failed with the reason
    /// once `max_attempts` crashes are reached. Returns whether it failed (`false` also for a
    /// job not claimed here).
    fn crashed(&self, job: JobId, reason: &str) -> Result<bool, QueueError>;

    /// Start-up recovery: jobs claimed by a process that died are pending again, or failed
    /// after too many attempts. Call once, before workers start.
    fn recover(&self) -> Result<Recovered, QueueError>;

    /// Queues every shape lacking a descriptor under `descriptor_id` (reindex). Returns the
    /// number queued.
    fn requeue_all(&self, descriptor_id: &str) -> Result<usize, QueueError>;

    /// Cancels a pending job: it and its shape are failed with `reason` and no worker will
    /// compute it (one already holding it is not stopped: [`Cancelled::Running`], and a result
    /// it publishes later is dropped). [`QueueError::UnknownJob`] for an unknown id.
    fn cancel(&self, job: JobId, reason: &str) -> Result<Cancelled, QueueError>;

    /// Queues a failed shape again under its descriptor id (a new job, attempts from 0);
    /// `None` for an unknown shape.
    fn retry(&self, shape: ShapeId) -> Result<Option<Retried>, QueueError>;

    /// The job with this id.
    fn job(&self, id: JobId) -> Result<Option<JobRecord>, QueueError>;

    /// Up to `limit` jobs in submission order, starting after `after`.
    fn jobs(&self, after: Option<JobId>, limit: usize) -> Result<Vec<JobRecord>, QueueError>;

    /// Pending jobs (in-flight ones not included).
    fn depth(&self) -> Result<usize, QueueError>;

    /// Jobs claimed and not yet finished.
    fn in_flight(&self) -> usize;

    /// Makes every change so far durable.
    fn flush(&self) -> Result<(), QueueError>;

    /// Whether workers of other processes compute this queue's jobs, so their results arrive
    /// through [`JobQueue::apply_remote_results`] (false: every result is recorded by a
    /// [`run_once`] in this process).
    fn has_remote_workers(&self) -> bool {
        false
    }

    /// Takes the results that workers of other processes published, records each (a
    /// [`JobQueue::complete`] or [`JobQueue::fail`], so a result seen twice changes nothing),
    /// makes them durable, and only then consumes them: a crash in between replays them.
    /// Waits up to `wait` for the first. The caller indexes what is returned. A queue without
    /// remote workers has none and returns at once.
    fn apply_remote_results(&self, wait: std::time::Duration) -> Result<Vec<Applied>, QueueError> {
        let _ = wait;
        Ok(Vec::new())
    }

    /// Deletes the meshes kept where workers of other processes read them (a broker's object
    /// store) that no shape has any more, except those younger than `grace`. A queue whose
    /// workers read the store's own mesh blobs has nothing to sweep (the store deletes a
    /// blob with its last shape) and returns at once.
    fn sweep_meshes(&self, grace: std::time::Duration) -> Result<MeshSweep, QueueError> {
        let _ = grace;
        Ok(MeshSweep::default())
    }
}

/// What [`JobQueue::sweep_meshes`] found and did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MeshSweep {
    /// Meshes in the bucket before the sweep.
    pub meshes: usize,
    /// Meshes deleted: no shape has them any more.
    pub deleted: usize,
    /// Their bytes.
    pub bytes: u64,
}

/// Claims one job of `queue`, runs `compute` on its shape (whose `descriptor_id` is the job's)
/// and mesh bytes, and records the result: the one driver of the job cycle, for every
/// [`JobQueue`]. A [`JobFailure::Crashed`] is counted with [`JobQueue::crashed`]. A mesh that
/// cannot be read fails the job with that reason, except when the cause is not the job's: a
/// full or read-only disk, or a transport error that may pass ([`QueueError::is_transient`]:
/// a broker restarting, a leader election). Then the job is given back with its attempt
/// refunded and the error returned (for a transport error, the read's error even if giving
/// the job back fails too: the broker then redelivers the unacknowledged claim). Does not
/// flush.
pub fn run_once<Q, F>(queue: &Q, compute: F) -> Result<Outcome, QueueError>
where
    Q: JobQueue + ?Sized,
    F: FnOnce(&ShapeRecord, &[u8]) -> Result<StoredDescriptor, JobFailure>,
{
    let Some(claimed) = queue.claim()? else { return Ok(Outcome::Empty) };
    run_claimed(queue, claimed, compute)
}

/// The rest of [`run_once`] for a job already claimed from `queue`: reads its mesh, computes,
/// records. (A test that needs the transport to fail between the claim and the mesh read
/// claims first and stops the broker.)
pub fn run_claimed<Q, F>(queue: &Q, claimed: Claimed, compute: F) -> Result<Outcome, QueueError>
where
    Q: JobQueue + ?Sized,
    F: FnOnce(&ShapeRecord, &[u8]) -> Result<StoredDescriptor, JobFailure>,
{
    let Claimed { job, mut shape } = claimed;
    let (job_id, shape_id) = (job.id, shape.id);
    // The shape as this job sees it: the descriptor to compute is the job's.
    shape.descriptor_id = job.descriptor_id;
    let result = match queue.mesh_bytes(&shape) {
        Ok(bytes) => compute(&shape, &bytes),
        Err(e) if e.is_full_disk() || e.is_read_only() => {
            queue.release(job_id)?;
            return Err(e);
        }
        Err(e) if e.is_transient() => {
            // Given back now, or, when the transport is down for that too, redelivered by the
            // broker once the claim's ack wait passes: either way the job comes back.
            let _ = queue.release(job_id);
            return Err(e);
        }
        Err(e) => Err(JobFailure::Failed(format!("cannot read the mesh: {e}"))),
    };
    let finish = match result {
        Ok(d) => queue.complete(job_id, shape_id, d)?,
        Err(JobFailure::Crashed(reason)) => {
            let failed = queue.crashed(job_id, &reason)?;
            return Ok(Outcome::Crashed { job: job_id, shape: shape_id, reason, failed });
        }
        Err(JobFailure::Failed(reason)) => {
            return Ok(match queue.fail(job_id, shape_id, &reason)? {
                Finish::Applied { .. } => Outcome::Failed { job: job_id, shape: shape_id, reason },
                Finish::Dropped => Outcome::Dropped { job: job_id, shape: shape_id },
            })
        }
    };
    Ok(match finish {
        Finish::Applied { .. } => Outcome::Completed { job: job_id, shape: shape_id },
        Finish::Dropped => Outcome::Dropped { job: job_id, shape: shape_id },
    })
}
