//! [`EngineError`]: what the engine's operations can fail with, without any HTTP meaning. The
//! server maps each variant to a status in one `From` impl.

use tdsearch_mesh::MeshError;
use tdsearch_queue::QueueError;
use tdsearch_store::StoreError;

/// Every error an [`crate::Engine`] operation returns.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EngineError {
    /// The upload is not a mesh we can read (malformed, unsupported, over the limits); the
    /// [`MeshError`]'s kind says which.
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// The upload parses but has nothing a descriptor can be computed on (no surface area,
    /// points on one line); the message says why in words a person understands.
    #[error("{0}")]
    Undescribable(String),
    /// No such shape or job.
    #[error("{0}")]
    NotFound(String),
    /// The shape exists but has no descriptor (queued, running or failed).
    #[error("{0}")]
    NotReady(String),
    /// The shape or job is not in a state that allows the operation (cancelling a running or
    /// finished job, retrying a shape that has not failed).
    #[error("{0}")]
    Conflict(String),
    /// A request parameter is invalid (a query vector of the wrong length, an unknown
    /// descriptor id, ...).
    #[error("{0}")]
    InvalidParameter(String),
    /// A write sent to a read replica (the primary takes every write).
    #[error("{0}")]
    ReadOnly(String),
    /// The configuration cannot be used (an unparsable descriptor spec, a locked store).
    #[error("{0}")]
    Config(String),
    /// The caller stopped waiting before the search's turn came ([`crate::Interest`]): it
    /// was not run.
    #[error("{0}")]
    Abandoned(String),
    /// The approximate index failed (usearch: out of memory, an internal error).
    #[error("{0}")]
    Index(String),
    /// The store failed; [`StoreError::is_full_disk`] and [`StoreError::is_read_only`] tell the
    /// conditions a caller may report specially.
    #[error("{context}: {source}")]
    Store {
        /// What the engine was doing.
        context: String,
        /// The store's error.
        #[source]
        source: StoreError,
    },
    /// The queue failed.
    #[error("{context}: {source}")]
    Queue {
        /// What the engine was doing.
        context: String,
        /// The queue's error.
        #[source]
        source: QueueError,
    },
}

impl EngineError {
    /// A store error with what the engine was doing.
    pub(crate) fn store(context: impl Into<String>, source: StoreError) -> Self {
        Self::Store { context: context.into(), source }
    }

    /// A queue error with what the engine was doing.
    pub(crate) fn queue(context: impl Into<String>, source: QueueError) -> Self {
        Self::Queue { context: context.into(), source }
    }

    /// The store error underneath, if any (a queue error wrapping one included).
    pub fn store_error(&self) -> Option<&StoreError> {
        match self {
            Self::Store { source, .. } | Self::Queue { source: QueueError::Store(source), .. } => {
                Some(source)
            }
            _ => None,
        }
    }
}
