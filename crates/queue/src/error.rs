//! The queue's error type.

use tdsearch_store::{JobId, StoreError};

/// What can go wrong in the queue.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum QueueError {
    /// The store failed (see [`StoreError`]'s classification methods).
    #[error(transparent)]
    Store(#[from] StoreError),
    /// The job id is not known.
    #[error("job {0} does not exist")]
    UnknownJob(JobId),
    /// The backend that carries jobs between processes (a message broker) failed or cannot be
    /// reached; the message says which step.
    #[error("job transport: {0}")]
    Transport(String),
    /// A job's mesh is not where the workers read it (deleted with its shape, or lost): the
    /// job cannot be computed, unlike a [`QueueError::Transport`] error, which passes.
    #[error("the mesh is missing: {0}")]
    MeshMissing(String),
    /// This queue cannot answer: a worker-side queue of a distributed backend holds no records
    /// (the primary does).
    #[error("not available on this queue: {0}")]
    Unsupported(&'static str),
}

impl QueueError {
    /// The disk is full (see [`StoreError::is_full_disk`]).
    pub fn is_full_disk(&self) -> bool {
        matches!(self, QueueError::Store(e) if e.is_full_disk())
    }

    /// The data directory is read-only (see [`StoreError::is_read_only`]).
    pub fn is_read_only(&self) -> bool {
        matches!(self, QueueError::Store(e) if e.is_read_only())
    }

    /// The failure may pass: the transport could not be reached or timed out (a broker
    /// restarting, a leader election). A job that meets one is given back, not failed.
    pub fn is_transient(&self) -> bool {
        matches!(self, QueueError::Transport(_))
    }

    /// Stored data is corrupt (see [`StoreError::is_corruption`]).
    pub fn is_corruption(&self) -> bool {
        matches!(self, QueueError::Store(e) if e.is_corruption())
    }
}

pub(crate) fn map_store(e: StoreError) -> QueueError {
    match e {
        StoreError::UnknownJob(j) => QueueError::UnknownJob(j),
        e => QueueError::Store(e),
    }
}
