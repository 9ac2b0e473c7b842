//! Durable storage for tdsearch: shapes, mesh blobs, descriptors and jobs, on sled 0.34.7.
//!
//! The principal type is [`Store`], opened on a data directory with [`Store::open`]. It keeps
//! [`ShapeRecord`]s (keyed by random [`ShapeId`]s), mesh files as content-addressed blobs
//! (named by [`ContentHash`]), [`StoredDescriptor`]s keyed by (shape id, descriptor id), and the
//! job primitives ([`JobRecord`], [`Store::submit`], [`Store::claim_job`],
//! [`Store::complete_job`], [`Store::recover_jobs`], ...) that `tdsearch-queue` wraps. Errors are
//! [`StoreError`], with [`StoreError::is_full_disk`], [`StoreError::is_read_only`],
//! [`StoreError::is_corruption`] and [`StoreError::is_locked`] for callers that map them to
//! statuses. This is the only crate that knows sled; no sled type appears in its API.
//!
//! # Durability
//! - A mesh blob is written to a temporary file, fsynced, renamed into `DIR/meshes/ab/ab...`,
//!   and its directory fsynced, before [`Store::put_mesh_blob`] returns.
//! - [`Store::submit`] writes the shape record, hash and label entries, job record and pending
//!   entry in ONE multi-tree transaction, after checking the blob exists. Nothing is durable
//!   until [`Store::flush`] / [`Store::flush_async`] returns: call it before acknowledging.
//! - Completion (descriptor, field, shape `Ready`, job `Done`, queue entries removed) is one
//!   transaction too. "Running" is never a persisted status: a claimed job sits in the
//!   `inflight` tree and [`Store::recover_jobs`] puts it back in `pending` at start-up.
//! - Replays are idempotent: completing or failing a finished job, a superseded job, or a job
//!   of a deleted shape changes nothing ([`Finish::Dropped`]).
//!
//! Trees, key layout and the durability argument in full: `crates/store/README.md`. Schema
//! versions: [`SCHEMA_VERSION`], `migrations/README.md`.
//!
//! # Example
//! ```
//! use tdsearch_store::{ContentHash, ShapeId, ShapeRecord, ShapeStatus, Store, Submitted};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let dir = tempfile::tempdir()?;
//! let store = Store::open(dir.path())?;
//! let bytes = b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
//! let hash = ContentHash::of(bytes);
//! store.put_mesh_blob(&hash, bytes)?;
//! let shape = ShapeRecord {
//!     id: ShapeId::random(),
//!     name: Some("triangle".into()),
//!     label: None,
//!     metadata: Default::default(),
//!     external_id: None,
//!     collection: tdsearch_store::DEFAULT_COLLECTION.into(),
//!     mesh_hash: hash,
//!     format: "off".into(),
//!     n_vertices: 3,
//!     n_faces: 1,
//!     created_at_ms: 0,
//!     status: ShapeStatus::Queued,
//!     job_id: None,
//!     descriptor_id: "td-v1".into(),
//! };
//! let Submitted::Enqueued { shape_id, .. } = store.submit(shape)? else { unreachable!() };
//! store.flush()?; // durable: now it may be acknowledged
//! assert_eq!(store.shape(shape_id)?.unwrap().status, ShapeStatus::Queued);
//! # Ok(()) }
//! ```

mod blobs;
mod codec;
mod error;
mod ids;
mod jobs;
mod records;
mod replication;
mod seal;
mod snapshot;
mod store;
mod upgrade;

pub use crate::{
    codec::MAX_EXTERNAL_ID_BYTES,
    error::{DbError, ParseIdError, StoreError},
    ids::{ContentHash, JobId, ShapeId},
    jobs::invalid_external_id,
    records::{
        invalid_collection_name, merge_metadata, Cancelled, Claimed, CollectionRecord, Finish,
        JobRecord, JobState, Metadata, Recovered, Retried, ShapeEdit, ShapeRecord, ShapeStatus,
        ShapeSummary, StoredDescriptor, Submitted, DEFAULT_COLLECTION, MAX_COLLECTION_NAME_BYTES,
    },
    replication::{decode_collection_state, encode_collection_state, Changed, ShapeState},
    seal::DbSeal,
    snapshot::SnapshotInfo,
    store::{now_ms, Store, UnsyncedDirs, LOCK_PATIENCE},
    upgrade::SCHEMA_VERSION,
};
