//! The core of tdsearch, without HTTP: the store, the job queue, the in-memory vector indexes
//! and the descriptor pipeline, shared by the HTTP service, its worker pool and the command
//! line.
//!
//! The principal type is [`Engine`], opened on an [`EngineOptions`] with [`Engine::open`]: it
//! takes prepared uploads ([`prepare_mesh`] parses and cleans bytes into a [`PreparedMesh`]
//! whose canonical bytes identify the shape) with [`Engine::ingest`], runs jobs with
//! [`Engine::process_next`] (the [`WorkerPool`] loops it on dedicated threads), and answers
//! [`Engine::similar`] and [`Engine::search`] from the indexes of each descriptor id: the exact
//! scan, and an HNSW graph built in the background once a collection reaches
//! [`AnnOptions::min_vectors`] ([`tier`]). Errors are [`EngineError`], which knows nothing of HTTP statuses.
//!
//! Everything here is synchronous and blocking: async callers use `spawn_blocking`.
//!
//! # Example
//! ```
//! use tdsearch_engine::{prepare_mesh, Engine, EngineOptions, Ingested, UploadMeta};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let dir = tempfile::tempdir()?;
//! let engine = Engine::open(&EngineOptions::new(dir.path()).with_spec("d2/pairs=20000")?)?;
//! let off = tdsearch_mesh::write_off(&tdsearch_mesh::primitives::torus(24, 12));
//! let prepared = prepare_mesh(&off, None, engine.limits())?;
//! let Ingested::Queued { shape_id, .. } = engine.ingest(&prepared, UploadMeta::default())? else {
//!     unreachable!()
//! };
//! engine.store().flush()?;
//! let (done, failed) = engine.drain(|_| {})?;
//! assert_eq!((done, failed), (1, 0));
//! let (_, hits) = engine.similar(shape_id, 5)?;
//! assert!(hits.is_empty()); // the only shape is itself
//! # Ok(()) }
//! ```

mod coalesce;
mod engine;
mod error;
mod gate;
pub mod isolate;
mod prepare;
mod replica;
pub mod tier;
mod wake;
mod warm;
mod worker;

pub use crate::{
    engine::{
        compute_job, Answer, CollectionDeletion, CollectionInfo, Engine, EngineOptions, Hit,
        HitFilter, Ingested, Processed, QueueBackend, UploadMeta,
    },
    error::EngineError,
    gate::{Interest, InterestGuard},
    prepare::{prepare_mesh, read_canonical, PreparedMesh},
    replica::ReplicaStatus,
    tier::{search_ef, AnnOptions, SearchPath, EF_BASE_VECTORS},
    worker::{RemoteWorkers, WorkerPool},
};
pub use tdsearch_nats::NatsOptions;
