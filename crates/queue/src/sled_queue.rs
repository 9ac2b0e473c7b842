//! [`SledQueue`]: the embedded [`JobQueue`], on the store's sled trees.

use tdsearch_store::{
    Cancelled, Claimed, ContentHash, Finish, JobId, JobRecord, Recovered, Retried, ShapeId,
    ShapeRecord, Store, StoredDescriptor, Submitted,
};

use crate::error::{map_store, QueueError};
use crate::queue::{run_once, JobFailure, JobQueue, Outcome, DEFAULT_MAX_ATTEMPTS};

/// The embedded job queue: jobs live in the same sled database as the shapes, and each step of
/// the lifecycle is one multi-tree transaction of the [`Store`] (`tdsearch-store`'s
/// `jobs.rs`). Cheap to clone.
#[derive(Clone, Debug)]
pub struct SledQueue {
    store: Store,
    max_attempts: u32,
    isolated: bool,
}

impl SledQueue {
    /// A queue over `store` with [`DEFAULT_MAX_ATTEMPTS`].
    pub fn new(store: &Store) -> SledQueue {
        SledQueue { store: store.clone(), max_attempts: DEFAULT_MAX_ATTEMPTS, isolated: false }
    }

    /// Sets how many claims a job gets before [`JobQueue::recover`] fails it (at least 1).
    pub fn with_max_attempts(mut self, max_attempts: u32) -> SledQueue {
        self.max_attempts = max_attempts.max(1);
        self
    }

    /// Declares that every computation runs in a child process (crashes are reported with
    /// [`JobQueue::crashed`]), so recovery never blames the death of this process on a job:
    /// every claim in flight is refunded ([`Store::recover_jobs_isolated`]).
    pub fn with_isolation(mut self, isolated: bool) -> SledQueue {
        self.isolated = isolated;
        self
    }

    /// The store underneath.
    pub fn store(&self) -> &Store {
        &self.store
    }

    /// [`run_once`] on this queue.
    pub fn run_once(
        &self,
        compute: impl FnOnce(&ShapeRecord, &[u8]) -> Result<StoredDescriptor, JobFailure>,
    ) -> Result<Outcome, QueueError> {
        run_once(self, compute)
    }
}

impl JobQueue for SledQueue {
    fn put_mesh(&self, hash: &ContentHash, bytes: &[u8]) -> Result<(), QueueError> {
        self.store.put_mesh_blob(hash, bytes).map_err(map_store)
    }

    fn mesh_bytes(&self, shape: &ShapeRecord) -> Result<Vec<u8>, QueueError> {
        self.store.mesh_blob(&shape.mesh_hash).map_err(map_store)
    }

    fn submit(&self, shape: ShapeRecord) -> Result<Submitted, QueueError> {
        self.store.submit(shape).map_err(map_store)
    }

    fn claim(&self) -> Result<Option<Claimed>, QueueError> {
        self.store.claim_job().map_err(map_store)
    }

    fn complete(
        &self,
        job: JobId,
        shape: ShapeId,
        descriptor: StoredDescriptor,
    ) -> Result<Finish, QueueError> {
        self.store.complete_job(job, shape, &descriptor).map_err(map_store)
    }

    fn fail(&self, job: JobId, shape: ShapeId, reason: &str) -> Result<Finish, QueueError> {
        self.store.fail_job(job, shape, reason).map_err(map_store)
    }

    fn release(&self, job: JobId) -> Result<bool, QueueError> {
        self.store.release_job(job).map_err(map_store)
    }

    fn recover(&self) -> Result<Recovered, QueueError> {
        if self.isolated {
            return self.store.recover_jobs_isolated().map_err(map_store);
        }
        self.store.recover_jobs(self.max_attempts).map_err(map_store)
    }

    fn crashed(&self, job: JobId, reason: &str) -> Result<bool, QueueError> {
        self.store.crash_job(job, self.max_attempts, reason).map_err(map_store)
    }

    fn requeue_all(&self, descriptor_id: &str) -> Result<usize, QueueError> {
        self.store.requeue_all(descriptor_id).map_err(map_store)
    }

    fn cancel(&self, job: JobId, reason: &str) -> Result<Cancelled, QueueError> {
        self.store.cancel_job(job, reason).map_err(map_store)
    }

    fn retry(&self, shape: ShapeId) -> Result<Option<Retried>, QueueError> {
        self.store.retry_shape(shape).map_err(map_store)
    }

    fn job(&self, id: JobId) -> Result<Option<JobRecord>, QueueError> {
        self.store.job(id).map_err(map_store)
    }

    fn jobs(&self, after: Option<JobId>, limit: usize) -> Result<Vec<JobRecord>, QueueError> {
        self.store.list_jobs(after, limit).map_err(map_store)
    }

    fn depth(&self) -> Result<usize, QueueError> {
        Ok(self.store.pending_count())
    }

    fn in_flight(&self) -> usize {
        self.store.inflight_count()
    }

    fn flush(&self) -> Result<(), QueueError> {
        self.store.flush().map_err(map_store)
    }
}
