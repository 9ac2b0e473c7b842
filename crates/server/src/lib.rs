//! The tdsearch HTTP retrieval service: upload a mesh, queue its descriptor durably, compute it
//! on a worker pool, answer top-k similarity queries.
//!
//! The main types are [`Application`] (build from a [`Config`], then
//! [`Application::run_until_stopped`]), [`AppState`] (what the handlers share: the
//! configuration and the [`tdsearch_engine::Engine`]) and [`ApiError`], the one place where
//! errors (the engine's [`tdsearch_engine::EngineError`] among them) become HTTP statuses.
//! [`router`] builds the axum router for in-process (`oneshot`) tests. Everything that is not
//! HTTP (store, queue, indexes, workers, the descriptor pipeline) is `tdsearch-engine`'s.

mod access;
mod config;
mod contract;
mod dto;
mod error;
mod metrics;
mod routes;
mod startup;
mod state;
mod web;

pub use crate::access::Scope;
pub use crate::config::{
    Config, ConfigError, DescriptorConfig, GraphVectors, LimitsConfig, MetricsAccess,
    RateLimitConfig, ReadAccess, ServerConfig, StoreConfig, WorkersConfig, DEFAULT_CONFIG_TOML,
    ENV_PREFIX,
};
pub use crate::dto::{
    BatchItem, BatchQuery, BatchSearchRequest, BatchSearchResponse, BatchSearchResult,
    BatchUploadResponse, CollectionList, CollectionView, DescriptorQuery, DescriptorView,
    FieldView, Hit, JobList, JobView, NewCollection, Readiness, ShapeList, ShapeView,
    SimilarResponse, UploadResponse,
};
pub use crate::error::{ApiError, ErrorBody, ErrorDetail};
pub use crate::routes::jobs::Reindexed;
pub use crate::routes::openapi::{document as openapi_document, ApiDoc};
pub use crate::routes::router;
pub use crate::routes::snapshots::{SnapshotList, SnapshotState, SnapshotView};
pub use crate::startup::{wait_for_signal, Application, ShutdownHandle};
pub use crate::state::AppState;
