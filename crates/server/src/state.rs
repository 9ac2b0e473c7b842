//! [`AppState`]: what every handler shares.

use std::sync::Arc;

use metrics_exporter_prometheus::PrometheusHandle;
use tokio_util::sync::CancellationToken;

use crate::config::Config;
use crate::error::ApiError;
use tdsearch_engine::Engine;

/// Shared state of the HTTP handlers: configuration, the engine, the metrics handle.
#[derive(Clone)]
pub struct AppState {
    inner: Arc<StateInner>,
}

struct StateInner {
    config: Config,
    engine: Engine,
    metrics: PrometheusHandle,
    /// Bounds concurrent CPU work on the blocking pool: parsing uploads and computing
    /// descriptors of `POST /v1/search` mesh bodies.
    cpu_permits: Arc<tokio::sync::Semaphore>,
    /// API keys, scopes, rate limits.
    access: crate::access::Access,
    /// Names of the snapshots being written by this process.
    snapshots: std::sync::Mutex<std::collections::HashSet<String>>,
    shutdown: CancellationToken,
}

impl std::fmt::Debug for AppState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AppState").field("engine", &self.inner.engine).finish_non_exhaustive()
    }
}

impl AppState {
    /// Builds the state for a router.
    ///
    /// # Errors
    /// A key file of the configuration cannot be read, or a key is too short
    /// ([`Config::access_keys`]).
    pub fn new(
        config: Config,
        engine: Engine,
        shutdown: CancellationToken,
    ) -> Result<Self, crate::config::ConfigError> {
        let access = crate::access::Access::new(&config.access_keys()?, &config);
        let permits = 2 * config.worker_count().max(1);
        Ok(Self {
            inner: Arc::new(StateInner {
                metrics: crate::metrics::handle(),
                cpu_permits: Arc::new(tokio::sync::Semaphore::new(permits)),
                access,
                snapshots: std::sync::Mutex::default(),
                config,
                engine,
                shutdown,
            }),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.inner.config
    }

    /// A read replica's primary as clients reach it (`queue.primary_url`), if configured.
    pub(crate) fn primary_url(&self) -> Option<String> {
        let u = self.inner.config.queue.primary_url.trim();
        (!u.is_empty()).then(|| u.to_owned())
    }

    /// Whether the data directory's filesystem has at least `store.min_free_bytes` free, and
    /// the free bytes (`None` when the check is off or the filesystem cannot tell).
    pub(crate) fn disk_ok(&self) -> (bool, Option<u64>) {
        let min = self.config().store.min_free_bytes;
        if min == 0 {
            return (true, None);
        }
        match fs2::available_space(&self.config().store.data_dir) {
            Ok(free) => (free >= min, Some(free)),
            // Unknown: do not refuse work on a filesystem that cannot report its space.
            Err(_) => (true, None),
        }
    }

    /// The engine.
    pub fn engine(&self) -> &Engine {
        &self.inner.engine
    }

    /// The Prometheus handle.
    pub(crate) fn metrics(&self) -> &PrometheusHandle {
        &self.inner.metrics
    }

    /// A permit for CPU work on the blocking pool (upload parsing, search-time descriptors).
    /// Owned, so that it moves into the blocking task and is held until the work ends even if
    /// the request is dropped (timeout, client gone) meanwhile.
    pub(crate) async fn cpu_permit(&self) -> Result<tokio::sync::OwnedSemaphorePermit, ApiError> {
        Arc::clone(&self.inner.cpu_permits).acquire_owned().await.map_err(ApiError::internal)
    }

    /// Cancelled when the service begins to shut down.
    pub(crate) fn shutdown(&self) -> &CancellationToken {
        &self.inner.shutdown
    }

    /// The public URL of a path under the API (with `server.base_path`).
    pub(crate) fn url(&self, path: &str) -> String {
        format!("{}{path}", self.inner.config.server.base_path)
    }

    /// Runs `f` on the names of the snapshots this process is writing.
    pub(crate) fn snapshots_in_progress<T>(
        &self,
        f: impl FnOnce(&mut std::collections::HashSet<String>) -> T,
    ) -> T {
        f(&mut self.inner.snapshots.lock().unwrap_or_else(|e| e.into_inner()))
    }

    /// Keys, scopes and rate limits ([`crate::access`]).
    pub(crate) fn access(&self) -> &crate::access::Access {
        &self.inner.access
    }
}
