//! [`AppState`]: what every handler shares.

use std::sync::Arc;

use axum::http::HeaderMap;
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
    /// Hashes of the configured API keys, compared in constant time.
    key_hashes: Vec<[u8; 32]>,
    shutdown: CancellationToken,
}

impl std::fmt::Debug for AppState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("AppState").field("engine", &self.inner.engine).finish_non_exhaustive()
    }
}

impl AppState {
    /// Builds the state for a router.
    pub fn new(config: Config, engine: Engine, shutdown: CancellationToken) -> Self {
        let key_hashes =
            config.server.api_keys.iter().map(|k| *blake3::hash(k.as_bytes()).as_bytes()).collect();
        let permits = 2 * config.worker_count().max(1);
        Self {
            inner: Arc::new(StateInner {
                metrics: crate::metrics::handle(),
                cpu_permits: Arc::new(tokio::sync::Semaphore::new(permits)),
                key_hashes,
                config,
                engine,
                shutdown,
            }),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &Config {
        &self.inner.config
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

    /// Checks the API key of a write. No configured keys: everything is allowed. Otherwise a key
    /// must be given (401) and be one of the configured ones (403). Keys are compared through
    /// their blake3 hashes with a constant-time comparison over every configured key.
    pub(crate) fn authorize_write(&self, headers: &HeaderMap) -> Result<(), ApiError> {
        if self.inner.key_hashes.is_empty() {
            return Ok(());
        }
        let given = headers
            .get(axum::http::header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer ").or_else(|| v.strip_prefix("bearer ")))
            .or_else(|| headers.get("x-api-key").and_then(|v| v.to_str().ok()))
            .map(str::trim);
        let Some(given) = given.filter(|g| !g.is_empty()) else {
            return Err(ApiError::Unauthorized);
        };
        let h = blake3::hash(given.as_bytes());
        let mut matched = 0u8;
        for k in &self.inner.key_hashes {
            matched |= constant_time_eq(h.as_bytes(), k);
        }
        if matched == 1 {
            Ok(())
        } else {
            Err(ApiError::Forbidden)
        }
    }
}

/// 1 when equal, 0 otherwise, without data-dependent branches.
fn constant_time_eq(a: &[u8; 32], b: &[u8; 32]) -> u8 {
    let mut diff = 0u8;
    for (x, y) in a.iter().zip(b) {
        diff |= x ^ y;
    }
    // diff == 0 -> 1, else 0
    (((u16::from(diff)).wrapping_sub(1) >> 8) & 1) as u8
}

#[cfg(test)]
mod tests {
    use super::constant_time_eq;

    #[test]
    fn constant_time_eq_is_equality() {
        let a = [7u8; 32];
        let mut b = a;
        assert_eq!(constant_time_eq(&a, &b), 1);
        for i in 0..32 {
            for bit in 0..8 {
                b = a;
                b[i] ^= 1 << bit;
                assert_eq!(constant_time_eq(&a, &b), 0);
            }
        }
    }
}
