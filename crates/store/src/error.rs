//! Typed errors of the store.

use std::io;
use std::path::PathBuf;

use crate::ids::{ContentHash, ShapeId};

/// A string that is not a valid id or hash.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid {kind}: expected {expected_len} hexadecimal digits")]
pub struct ParseIdError {
    pub(crate) kind: &'static str,
    pub(crate) expected_len: usize,
}

/// An error of the embedded database (sled). Opaque: sled's types stay inside this crate.
#[derive(Debug, thiserror::Error)]
#[error(transparent)]
pub struct DbError(pub(crate) sled::Error);

impl DbError {
    fn io(&self) -> Option<&io::Error> {
        match &self.0 {
            sled::Error::Io(e) => Some(e),
            _ => None,
        }
    }
}

/// Everything that can go wrong in the store.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StoreError {
    /// A file-system operation on a path failed (mesh blobs, the data directory).
    #[error("{op} {}: {source}", path.display())]
    Io {
        /// What was being done ("create", "write", "fsync", "rename", "read", ...).
        op: &'static str,
        /// The file or directory.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: io::Error,
    },
    /// The database failed (I/O underneath, corruption it detected, or a bug of sled).
    #[error("database error: {0}")]
    Db(#[from] DbError),
    /// A stored record could not be decoded: the data is corrupt or was written by other code.
    #[error("corrupt record in {tree}: {detail}")]
    Corrupt {
        /// The tree (or file kind) holding the record.
        tree: &'static str,
        /// What is wrong.
        detail: String,
    },
    /// The database was written by a newer tdsearch with a schema this binary does not know.
    #[error(
        "database schema version {found} is newer than this binary supports ({supported}); \
         upgrade tdsearch or use a different data directory"
    )]
    SchemaTooNew {
        /// The version found in the `meta` tree.
        found: u32,
        /// The newest version this binary knows.
        supported: u32,
    },
    /// An upgrade step failed.
    #[error("schema upgrade from v{from} ({description}) failed: {source}")]
    Upgrade {
        /// The version being upgraded from.
        from: u32,
        /// The step's description.
        description: &'static str,
        /// Why.
        #[source]
        source: Box<StoreError>,
    },
    /// `put_mesh_blob` was given bytes whose hash is not the given hash.
    #[error("mesh bytes hash to {actual}, not {expected}")]
    HashMismatch {
        /// The hash the caller gave.
        expected: ContentHash,
        /// The hash of the bytes.
        actual: ContentHash,
    },
    /// A mesh blob on disk does not exist.
    #[error("mesh blob {0} is missing")]
    BlobMissing(ContentHash),
    /// A mesh blob on disk no longer hashes to its name.
    #[error("mesh blob {0} is corrupt (its bytes no longer hash to its name)")]
    BlobCorrupt(ContentHash),
    /// The external id names a stored shape with other geometry.
    #[error("external id `{external_id}` is shape {shape}, which has other geometry: delete it first, or use another external id")]
    ExternalIdTaken {
        /// The external id asked for.
        external_id: String,
        /// The shape that has it.
        shape: ShapeId,
    },
    /// A shape with this id already exists (ids are random: only a caller reusing an id sees this).
    #[error("shape {0} already exists")]
    ShapeExists(ShapeId),
    /// The job id is not known.
    #[error("job {0} does not exist")]
    UnknownJob(crate::ids::JobId),
    /// The job belongs to another shape than the one given.
    #[error("job {job} belongs to shape {actual}, not {given}")]
    JobShapeMismatch {
        /// The job.
        job: crate::ids::JobId,
        /// The shape the caller named.
        given: ShapeId,
        /// The shape of the job.
        actual: ShapeId,
    },
    /// No collection has this name.
    #[error("no collection `{0}`")]
    UnknownCollection(String),
    /// A collection with this name exists already.
    #[error("collection `{0}` exists already")]
    CollectionExists(String),
    /// A value is too large to store (a string or vector over the record limits).
    #[error("invalid record: {0}")]
    Invalid(String),
}

impl StoreError {
    pub(crate) fn io(op: &'static str, path: impl Into<PathBuf>, source: io::Error) -> Self {
        StoreError::Io { op, path: path.into(), source }
    }

    pub(crate) fn corrupt(tree: &'static str, detail: impl Into<String>) -> Self {
        StoreError::Corrupt { tree, detail: detail.into() }
    }

    fn io_source(&self) -> Option<&io::Error> {
        match self {
            StoreError::Io { source, .. } => Some(source),
            StoreError::Db(d) => d.io(),
            StoreError::Upgrade { source, .. } => source.io_source(),
            _ => None,
        }
    }

    /// The disk (or the user's quota) is full. Nothing acknowledged was lost. sled keeps failing
    /// after a failed flush, even once space is freed: reopen the store (restart the process).
    pub fn is_full_disk(&self) -> bool {
        self.io_source().is_some_and(|e| {
            e.kind() == io::ErrorKind::StorageFull
                || e.kind() == io::ErrorKind::QuotaExceeded
                || matches!(e.raw_os_error(), Some(28 /* ENOSPC */ | 122 /* EDQUOT */))
        })
    }

    /// The data directory is read-only or not writable by this process.
    pub fn is_read_only(&self) -> bool {
        self.io_source().is_some_and(|e| {
            e.kind() == io::ErrorKind::ReadOnlyFilesystem
                || e.kind() == io::ErrorKind::PermissionDenied
                || matches!(
                    e.raw_os_error(),
                    Some(30 /* EROFS */ | 13 /* EACCES */ | 1 /* EPERM */)
                )
        })
    }

    /// Stored data is corrupt (a record, a blob, or the database's own files).
    pub fn is_corruption(&self) -> bool {
        match self {
            StoreError::Corrupt { .. } | StoreError::BlobCorrupt(_) => true,
            StoreError::Db(DbError(sled::Error::Corruption { .. })) => true,
            StoreError::Upgrade { source, .. } => source.is_corruption(),
            _ => false,
        }
    }

    /// Another process holds the database open (sled's directory lock).
    pub fn is_locked(&self) -> bool {
        self.io_source().is_some_and(|e| e.to_string().contains("could not acquire lock"))
    }
}

impl From<sled::Error> for StoreError {
    fn from(e: sled::Error) -> Self {
        StoreError::Db(DbError(e))
    }
}
