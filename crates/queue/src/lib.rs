//! The job lifecycle of tdsearch: one trait, [`JobQueue`], and its embedded implementation on
//! the store's sled trees, [`SledQueue`].
//!
//! A job is born with [`JobQueue::submit`] (the shape record and its job in one durable step,
//! after [`JobQueue::put_mesh`] stored the mesh), handed to exactly one worker by
//! [`JobQueue::claim`], and ends with [`JobQueue::complete`] or [`JobQueue::fail`] (idempotent:
//! a replay or a result for a deleted or superseded shape is [`Finish::Dropped`]).
//! [`JobQueue::release`] gives a claimed job back (graceful shutdown); [`JobQueue::recover`]
//! requeues, at start-up, the jobs a dead process held, and fails a job that killed its worker
//! [`DEFAULT_MAX_ATTEMPTS`] times. [`run_once`] is the one driver of that cycle (claim, read the
//! mesh, compute, record) for every implementation; [`suite`] is the behaviour every
//! implementation must show, run by each implementation's tests. Errors are [`QueueError`].
//! Synchronous, no tokio: call it from worker threads or `spawn_blocking`.
//!
//! The record and id types are `tdsearch-store`'s, re-exported here so a server needs only this
//! crate for the queue: [`JobId`], [`JobRecord`], [`JobState`], [`Claimed`], [`Submitted`],
//! [`Finish`].
//!
//! Durability contract: after `submit`, `complete` or `fail` returns, the change is committed
//! but not yet on disk; call [`JobQueue::flush`] (or await the store's `flush_async`) before
//! acknowledging it. "Running" is never persisted: a claimed job's shape is `Queued` on disk.

mod error;
mod queue;
mod sled_queue;
pub mod suite;

pub use crate::{
    error::QueueError,
    queue::{
        run_claimed, run_once, Applied, JobFailure, JobQueue, MeshSweep, Outcome,
        DEFAULT_MAX_ATTEMPTS,
    },
    sled_queue::SledQueue,
};
pub use tdsearch_store::{
    Cancelled, Claimed, ContentHash, Finish, JobId, JobRecord, JobState, Recovered, Retried,
    ShapeId, ShapeRecord, ShapeStatus, Store, StoredDescriptor, Submitted,
};
