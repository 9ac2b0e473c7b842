//! Layered configuration: embedded defaults, then a TOML file, then environment variables,
//! then command-line flags (applied by the caller on the typed [`Config`]).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

/// The defaults, `config/default.toml`, embedded at build time.
pub const DEFAULT_CONFIG_TOML: &str = include_str!("../../../config/default.toml");

/// Prefix of environment variables that override configuration keys:
/// `TDSEARCH__SECTION__KEY=value`.
pub const ENV_PREFIX: &str = "TDSEARCH__";

/// The whole service configuration. Every section and key is documented in
/// `config/default.toml` and `docs/API.md`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// HTTP listener, limits and access control.
    pub server: ServerConfig,
    /// The descriptor worker pool and queue bounds.
    pub workers: WorkersConfig,
    /// Where data lives.
    pub store: StoreConfig,
    /// Which descriptor is computed.
    pub descriptor: DescriptorConfig,
    /// Mesh size limits.
    pub limits: LimitsConfig,
    /// Which queue carries the descriptor jobs (embedded, or NATS JetStream).
    pub queue: QueueConfig,
    /// The search indexes: exact scan, and an HNSW graph for large collections.
    pub index: IndexConfig,
    /// Rate limits of searches and uploads.
    pub rate_limit: RateLimitConfig,
}

/// `[rate_limit]`: token buckets per API key, or per client address without one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RateLimitConfig {
    /// Sustained `POST /v1/search` and `/v1/search/batch` requests per second (0: unlimited).
    pub search_per_sec: f64,
    /// Searches allowed at once above the sustained rate.
    pub search_burst: u32,
    /// Sustained uploads per second (0: unlimited).
    pub upload_per_sec: f64,
    /// Uploads allowed at once above the sustained rate.
    pub upload_burst: u32,
}

/// `server.read_access`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReadAccess {
    /// Reads need no key.
    Open,
    /// Reads need a key (any scope) when keys are configured.
    Key,
}

/// `server.metrics_access`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MetricsAccess {
    /// `/metrics` needs an admin key when keys are configured.
    Admin,
    /// `/metrics` never needs a key.
    Open,
}

/// `index.hnsw_vectors`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GraphVectors {
    /// Quantised to one byte a dimension, re-ranked exactly.
    I8,
    /// As computed.
    F32,
}

/// `[index]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IndexConfig {
    /// Shapes (of one descriptor id) from which an HNSW graph is built in the background and
    /// answers queries; below it, and with `?exact=true`, the exact scan answers. 0: never.
    pub approximate_min_vectors: usize,
    /// HNSW neighbours per node (`M`).
    pub hnsw_connectivity: usize,
    /// HNSW candidate list while inserting (`ef_construction`).
    pub hnsw_ef_construction: usize,
    /// HNSW candidate list while searching (`ef`; at least `k` is used), up to 100K vectors.
    pub hnsw_ef_search: usize,
    /// Whether `ef` grows above 100K vectors: `hnsw_ef_search` more per tenfold (192 at 1M
    /// from 96), since a fixed `ef` loses recall as the graph grows. False: fixed.
    pub hnsw_ef_grows: bool,
    /// How the graph stores its vectors: `i8` (one byte a dimension, one affine map; its
    /// candidates re-ranked with the exact f32 vectors) or `f32`.
    pub hnsw_vectors: GraphVectors,
    /// Threads that build a graph.
    pub build_threads: usize,
    /// A label filter admitting less than this fraction of the shapes is answered by the exact
    /// scan of those shapes.
    pub exact_filter_fraction: f64,
    /// Concurrent unfiltered exact searches of one descriptor that share one pass over the
    /// vectors, at most (1: every search scans alone).
    pub exact_batch_max: usize,
    /// Searches that run at once, at most (the others wait in arrival order); 0: twice the
    /// CPUs.
    pub search_threads: usize,
}

/// `[queue]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QueueConfig {
    /// NATS server URLs, comma-separated (`nats://host:4222,nats://other:4222`); empty: the
    /// embedded queue in the store.
    pub url: String,
    /// Prefix of the streams, subjects and bucket on NATS.
    pub prefix: String,
    /// Seconds a worker may hold a job without a sign of life before it is redelivered.
    pub ack_wait_secs: f64,
    /// Replicas of the streams and the bucket (3 on a 3-node cluster).
    pub replicas: usize,
    /// Crashes of its computation before a job is failed as one that kills its workers.
    pub max_attempts: u32,
    /// NATS server URLs of a primary's feed, comma-separated: set, this process is a read
    /// replica of that primary (`url` must then be empty).
    pub follow: String,
    /// A read replica's primary, as clients reach it (`https://api.example.com`): named in
    /// the 421 answer to a write sent to the replica.
    pub primary_url: String,
}

/// `[server]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerConfig {
    /// Listen address; port 0 picks a free port.
    pub listen: SocketAddr,
    /// Path prefix behind a reverse proxy ("" or "/prefix").
    pub base_path: String,
    /// Whole-request timeout in seconds.
    pub request_timeout_secs: f64,
    /// Deadline for receiving a request body in seconds.
    pub upload_deadline_secs: f64,
    /// Largest request body in bytes.
    pub max_body_bytes: usize,
    /// CORS origins allowed; empty means no CORS headers.
    pub cors_origins: Vec<String>,
    /// Admin keys (every scope). Any configured key turns access control on.
    pub api_keys: Vec<String>,
    /// Keys with the read scope only.
    pub read_keys: Vec<String>,
    /// Keys with the read and write scopes.
    pub write_keys: Vec<String>,
    /// A file of more admin keys, one per line ("" = none).
    pub api_keys_file: String,
    /// A file of more read keys ("" = none).
    pub read_keys_file: String,
    /// A file of more write keys ("" = none).
    pub write_keys_file: String,
    /// Whether reads need a key when keys are configured.
    pub read_access: ReadAccess,
    /// Whether `/metrics` needs an admin key when keys are configured.
    pub metrics_access: MetricsAccess,
    /// Largest `?wait=` in seconds.
    pub max_wait_secs: u64,
    /// Largest `k` for similarity queries.
    pub max_k: usize,
    /// Largest mesh (vertices) the field endpoint returns.
    pub field_max_vertices: usize,
}

/// `[workers]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkersConfig {
    /// False: no worker threads (jobs stay queued).
    pub enabled: bool,
    /// Worker threads; 0 means the number of available cores.
    pub count: usize,
    /// Pending jobs beyond which uploads are refused with 503.
    pub max_queue_depth: usize,
    /// Seconds advertised in `Retry-After` when the queue is full.
    pub retry_after_secs: u64,
    /// Compute each descriptor in a child process of the `tdsearch` binary, so a crash of the
    /// numerical code fails (after `queue.max_attempts` crashes) only its job, and killing the
    /// service never counts against one. Needs [`WorkersConfig::exe`].
    pub isolate: bool,
    /// The `tdsearch` binary for `isolate` (set by `tdsearch serve` from its own path; not a
    /// configuration key). `None`: descriptors are computed on the worker threads.
    #[serde(skip)]
    pub exe: Option<PathBuf>,
}

/// `[store]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StoreConfig {
    /// Data directory (sled database and mesh files).
    pub data_dir: PathBuf,
    /// Free bytes on the data directory's filesystem below which uploads answer 507 before
    /// writing anything and `/readyz` answers 503 (sled 0.34 can wedge after hitting ENOSPC,
    /// so the service stops writing before the disk is full). 0 disables the check.
    pub min_free_bytes: u64,
    /// Where `POST /v1/snapshots` writes snapshots ("" = `data_dir/snapshots`).
    pub snapshot_dir: PathBuf,
}

/// `[descriptor]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DescriptorConfig {
    /// Descriptor parameter identifier; empty means the descriptor crate's default.
    pub spec: String,
}

/// `[limits]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsConfig {
    /// Largest accepted vertex count.
    pub max_vertices: usize,
    /// Largest accepted face count.
    pub max_faces: usize,
}

/// Why a configuration could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The configuration file could not be read.
    #[error("cannot read configuration file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A layer is not valid TOML.
    #[error("{origin} is not valid TOML: {message}")]
    Syntax {
        /// Which layer.
        origin: String,
        /// The parser's message.
        message: String,
    },
    /// An environment variable names no known key or has an unusable value.
    #[error("environment variable {name}: {message}")]
    Env {
        /// The variable.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// The merged configuration does not have the expected shape.
    #[error("invalid configuration: {0}")]
    Invalid(String),
}

impl Default for Config {
    fn default() -> Self {
        Self::load(None, std::iter::empty::<(String, String)>())
            .expect("the embedded default configuration is valid")
    }
}

impl Config {
    /// Loads the defaults, then `file` (if any), then the `TDSEARCH__SECTION__KEY` variables in
    /// `env` (pass `std::env::vars()`); other variables are ignored.
    pub fn load<I, K, V>(file: Option<&Path>, env: I) -> Result<Self, ConfigError>
    where
        I: IntoIterator<Item = (K, V)>,
        K: AsRef<str>,
        V: AsRef<str>,
    {
        let mut merged = parse_table(DEFAULT_CONFIG_TOML, "the embedded default configuration")?;
        if let Some(path) = file {
            let text = std::fs::read_to_string(path)
                .map_err(|source| ConfigError::Read { path: path.to_path_buf(), source })?;
            let overlay = parse_table(&text, &path.display().to_string())?;
            merge(&mut merged, overlay);
        }
        for (name, value) in env {
            let name = name.as_ref();
            let Some(rest) = name.strip_prefix(ENV_PREFIX) else { continue };
            apply_env(&mut merged, name, rest, value.as_ref())?;
        }
        let config: Config = toml::Value::Table(merged)
            .try_into()
            .map_err(|e: toml::de::Error| ConfigError::Invalid(e.message().to_string()))?;
        config.validate()?;
        Ok(config)
    }

    /// Checks values that the types alone do not constrain.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |m: &str| Err(ConfigError::Invalid(m.to_string()));
        let s = &self.server;
        if !s.base_path.is_empty() && (!s.base_path.starts_with('/') || s.base_path.ends_with('/'))
        {
            return bad("server.base_path must be empty or start with '/' and not end with '/'");
        }
        if !(s.request_timeout_secs > 0.0 && s.request_timeout_secs.is_finite()) {
            return bad("server.request_timeout_secs must be positive");
        }
        if !(s.upload_deadline_secs > 0.0 && s.upload_deadline_secs.is_finite()) {
            return bad("server.upload_deadline_secs must be positive");
        }
        if s.max_body_bytes == 0 {
            return bad("server.max_body_bytes must be positive");
        }
        if s.max_k == 0 {
            return bad("server.max_k must be positive");
        }
        self.access_keys()?;
        let r = &self.rate_limit;
        let rate_ok = |v: f64| v.is_finite() && v >= 0.0;
        if !(rate_ok(r.search_per_sec) && rate_ok(r.upload_per_sec)) {
            return bad("rate_limit.*_per_sec must be 0 (unlimited) or positive");
        }
        for origin in &s.cors_origins {
            if !valid_origin(origin) {
                return Err(ConfigError::Invalid(format!(
                    "server.cors_origins: `{origin}` is not an origin (`*` or scheme://host[:port], \
                     no path)"
                )));
            }
        }
        if self.workers.max_queue_depth == 0 {
            return bad("workers.max_queue_depth must be positive");
        }
        if self.limits.max_vertices == 0 || self.limits.max_faces == 0 {
            return bad("limits.max_vertices and limits.max_faces must be positive");
        }
        if !(self.queue.ack_wait_secs.is_finite() && self.queue.ack_wait_secs >= 0.3) {
            return bad("queue.ack_wait_secs must be at least 0.3");
        }
        if self.nats_options().is_some() && self.follow_options().is_some() {
            return bad(
                "queue.url and queue.follow: a process is a primary or a read replica, not both",
            );
        }
        if self.queue.max_attempts == 0 {
            return bad("queue.max_attempts must be positive");
        }
        let ix = &self.index;
        if ix.hnsw_connectivity < 2 || ix.hnsw_ef_construction == 0 || ix.hnsw_ef_search == 0 {
            return bad("index.hnsw_connectivity must be at least 2 and the hnsw_ef_* positive");
        }
        if ix.build_threads == 0 {
            return bad("index.build_threads must be positive");
        }
        if !(0.0..=1.0).contains(&ix.exact_filter_fraction) {
            return bad("index.exact_filter_fraction must be between 0 and 1");
        }
        if !(1..=1024).contains(&ix.exact_batch_max) {
            return bad("index.exact_batch_max must be between 1 and 1024");
        }
        if ix.search_threads > 1024 {
            return bad("index.search_threads must be between 0 (the CPUs) and 1024");
        }
        Ok(())
    }

    /// Every configured API key with its scope: `server.api_keys` (admin), `read_keys`,
    /// `write_keys`, and the keys of the `*_keys_file` files (one per line; blank lines and
    /// lines starting with `#` are skipped).
    ///
    /// # Errors
    /// A key file that cannot be read, or a key shorter than 8 characters.
    pub fn access_keys(&self) -> Result<Vec<(String, crate::access::Scope)>, ConfigError> {
        use crate::access::Scope;
        let s = &self.server;
        let mut out = Vec::new();
        for (name, keys, file, scope) in [
            ("api_keys", &s.api_keys, &s.api_keys_file, Scope::Admin),
            ("write_keys", &s.write_keys, &s.write_keys_file, Scope::Write),
            ("read_keys", &s.read_keys, &s.read_keys_file, Scope::Read),
        ] {
            let mut all: Vec<String> = keys.iter().map(|k| k.trim().to_string()).collect();
            if !file.trim().is_empty() {
                let path = Path::new(file.trim());
                let text = std::fs::read_to_string(path)
                    .map_err(|source| ConfigError::Read { path: path.to_path_buf(), source })?;
                all.extend(
                    text.lines()
                        .map(str::trim)
                        .filter(|l| !l.is_empty() && !l.starts_with('#'))
                        .map(String::from),
                );
            }
            if all.iter().any(|k| k.len() < 8) {
                return Err(ConfigError::Invalid(format!(
                    "server.{name}: every key needs at least 8 characters"
                )));
            }
            out.extend(all.into_iter().map(|k| (k, scope)));
        }
        Ok(out)
    }

    /// What the engine needs of this configuration: the data directory, the descriptor and the
    /// mesh limits (the byte limit is the body limit).
    pub fn engine_options(&self) -> Result<tdsearch_engine::EngineOptions, ConfigError> {
        let opts = tdsearch_engine::EngineOptions {
            data_dir: self.store.data_dir.clone(),
            spec: tdsearch_descriptor::DescriptorSpec::default(),
            limits: tdsearch_mesh::Limits {
                max_bytes: self.server.max_body_bytes,
                max_vertices: self.limits.max_vertices,
                max_faces: self.limits.max_faces,
            },
            compute_exe: if self.workers.isolate { self.workers.exe.clone() } else { None },
            max_attempts: self.queue.max_attempts,
            ann: tdsearch_engine::AnnOptions {
                min_vectors: self.index.approximate_min_vectors,
                params: tdsearch_index::HnswParams {
                    connectivity: self.index.hnsw_connectivity,
                    expansion_add: self.index.hnsw_ef_construction,
                    expansion_search: self.index.hnsw_ef_search,
                    scalar: match self.index.hnsw_vectors {
                        GraphVectors::I8 => tdsearch_index::GraphScalar::I8,
                        GraphVectors::F32 => tdsearch_index::GraphScalar::F32,
                    },
                },
                build_threads: self.index.build_threads,
                exact_filter_fraction: self.index.exact_filter_fraction,
                exact_batch_max: self.index.exact_batch_max,
                ef_grows: self.index.hnsw_ef_grows,
                search_threads: self.index.search_threads,
            },
            queue: match (self.nats_options(), self.follow_options()) {
                (_, Some(f)) => tdsearch_engine::QueueBackend::Follow(f),
                (Some(n), None) => tdsearch_engine::QueueBackend::Nats(n),
                (None, None) => tdsearch_engine::QueueBackend::Embedded,
            },
        };
        opts.with_spec(&self.descriptor.spec)
            .map_err(|e| ConfigError::Invalid(format!("descriptor.spec: {e}")))
    }

    /// The NATS queue of `[queue]`, or `None` when `queue.url` is empty (the embedded queue).
    pub fn nats_options(&self) -> Option<tdsearch_engine::NatsOptions> {
        self.nats_at(&self.queue.url)
    }

    /// The primary's feed a read replica follows (`queue.follow`), or `None`.
    pub fn follow_options(&self) -> Option<tdsearch_engine::NatsOptions> {
        self.nats_at(&self.queue.follow)
    }

    /// Whether this process is a read replica (`queue.follow` is set).
    pub fn is_replica(&self) -> bool {
        self.follow_options().is_some()
    }

    fn nats_at(&self, urls: &str) -> Option<tdsearch_engine::NatsOptions> {
        let urls: Vec<String> =
            urls.split(',').map(str::trim).filter(|u| !u.is_empty()).map(String::from).collect();
        if urls.is_empty() {
            return None;
        }
        let mut o = tdsearch_engine::NatsOptions::new(urls);
        o.prefix = self.queue.prefix.clone();
        o.ack_wait = Duration::from_secs_f64(self.queue.ack_wait_secs);
        o.replicas = self.queue.replicas;
        o.max_attempts = self.queue.max_attempts;
        Some(o)
    }

    /// The number of worker threads (`workers.count`, or the available cores when 0).
    pub fn worker_count(&self) -> usize {
        match self.workers.count {
            0 => std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            n => n,
        }
    }

    /// The configuration as TOML (what `tdsearch serve --print-config` shows), with every
    /// API key replaced by `<redacted: N characters>`: the printout goes to terminals, logs and
    /// bug reports, and the keys are the one secret in it.
    pub fn to_toml_string(&self) -> String {
        let mut shown = self.clone();
        let s = &mut shown.server;
        for key in s.api_keys.iter_mut().chain(&mut s.read_keys).chain(&mut s.write_keys) {
            *key = format!("<redacted: {} characters>", key.chars().count());
        }
        toml::to_string_pretty(&shown).unwrap_or_else(|e| format!("# cannot print: {e}\n"))
    }

    /// The snapshot directory (`store.snapshot_dir`, or `data_dir/snapshots`).
    pub fn snapshot_dir(&self) -> PathBuf {
        if self.store.snapshot_dir.as_os_str().is_empty() {
            self.store.data_dir.join("snapshots")
        } else {
            self.store.snapshot_dir.clone()
        }
    }

    /// `server.request_timeout_secs` as a duration.
    pub fn request_timeout(&self) -> Duration {
        Duration::from_secs_f64(self.server.request_timeout_secs)
    }

    /// `server.upload_deadline_secs` as a duration.
    pub fn upload_deadline(&self) -> Duration {
        Duration::from_secs_f64(self.server.upload_deadline_secs)
    }
}

/// `*`, or `scheme://host[:port]` with nothing after the authority, as a header value.
fn valid_origin(origin: &str) -> bool {
    if origin == "*" {
        return true;
    }
    let Some((scheme, rest)) = origin.split_once("://") else { return false };
    !scheme.is_empty()
        && scheme.chars().all(|c| c.is_ascii_alphanumeric() || "+-.".contains(c))
        && !rest.is_empty()
        && !rest.contains(['/', '?', '#', ' '])
        && axum::http::HeaderValue::from_str(origin).is_ok()
}

fn parse_table(text: &str, origin: &str) -> Result<toml::Table, ConfigError> {
    text.parse::<toml::Table>()
        .map_err(|e| ConfigError::Syntax { origin: origin.to_string(), message: e.to_string() })
}

/// Recursively merges `overlay` into `base`: tables merge key by key, other values replace.
fn merge(base: &mut toml::Table, overlay: toml::Table) {
    for (key, value) in overlay {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(key, v);
            }
        }
    }
}

/// Applies `TDSEARCH__SECTION__KEY=value`. The value is read as a TOML value when it parses as
/// one of the same type as the default (`8080`, `true`, `["a", "b"]`), as a comma-separated list
/// when the key is a list, else as a string.
fn apply_env(
    merged: &mut toml::Table,
    name: &str,
    rest: &str,
    raw: &str,
) -> Result<(), ConfigError> {
    let err = |message: String| ConfigError::Env { name: name.to_string(), message };
    let parts: Vec<String> = rest.split("__").map(str::to_ascii_lowercase).collect();
    let [section, key] = parts.as_slice() else {
        return Err(err("expected TDSEARCH__SECTION__KEY".to_string()));
    };
    let Some(toml::Value::Table(table)) = merged.get_mut(section.as_str()) else {
        return Err(err(format!("unknown section `{section}`")));
    };
    let Some(current) = table.get(key.as_str()) else {
        return Err(err(format!("unknown key `{key}` in section `{section}`")));
    };
    let parsed = format!("v = {raw}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .filter(|v| v.same_type(current) || (current.is_float() && v.is_integer()));
    let value = match (parsed, current) {
        (Some(v), _) => v,
        (None, toml::Value::Array(_)) => toml::Value::Array(
            raw.split(',')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(|s| toml::Value::String(s.to_string()))
                .collect(),
        ),
        (None, toml::Value::String(_)) => toml::Value::String(raw.to_string()),
        (None, other) => {
            return Err(err(format!("`{raw}` is not a valid {}", other.type_str())));
        }
    };
    table.insert(key.clone(), value);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(pairs: &[(&str, &str)]) -> Vec<(String, String)> {
        pairs.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect()
    }

    #[test]
    fn defaults_load_and_validate() {
        let c = Config::default();
        assert_eq!(c.server.listen.port(), 8080);
        assert!(c.server.api_keys.is_empty());
        assert!(c.server.cors_origins.is_empty());
        assert!(c.worker_count() >= 1);
    }

    #[test]
    fn file_then_env_override_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.toml");
        std::fs::write(
            &path,
            "[server]\nlisten = \"127.0.0.1:9000\"\nmax_k = 7\n[workers]\ncount = 3\n",
        )
        .unwrap();
        let c = Config::load(
            Some(&path),
            env(&[
                ("TDSEARCH__SERVER__MAX_K", "11"),
                ("TDSEARCH__SERVER__CORS_ORIGINS", "http://a.test, http://b.test"),
                ("TDSEARCH__SERVER__REQUEST_TIMEOUT_SECS", "5"),
                ("TDSEARCH__STORE__DATA_DIR", "/tmp/x"),
                ("UNRELATED", "1"),
            ]),
        )
        .unwrap();
        assert_eq!(c.server.listen.port(), 9000);
        assert_eq!(c.server.max_k, 11);
        assert_eq!(c.workers.count, 3);
        assert_eq!(c.server.cors_origins, vec!["http://a.test", "http://b.test"]);
        assert_eq!(c.server.request_timeout_secs, 5.0);
        assert_eq!(c.store.data_dir, PathBuf::from("/tmp/x"));
        // untouched keys keep their defaults
        assert_eq!(c.workers.max_queue_depth, Config::default().workers.max_queue_depth);
    }

    #[test]
    fn env_list_as_toml_array() {
        let c =
            Config::load(None, env(&[("TDSEARCH__SERVER__API_KEYS", "[\"0123456789\"]")])).unwrap();
        assert_eq!(c.server.api_keys, vec!["0123456789"]);
        // --print-config shows that there is a key, never the key.
        let printed = c.to_toml_string();
        assert!(!printed.contains("0123456789"), "{printed}");
        assert!(printed.contains("<redacted: 10 characters>"), "{printed}");
    }

    #[test]
    fn keys_of_every_scope_from_lists_and_files_redacted_in_print() {
        use crate::access::Scope;
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("keys");
        std::fs::write(&file, "# one per line\n\n  file-key-0001  \n").unwrap();
        let c = Config::load(
            None,
            env(&[
                ("TDSEARCH__SERVER__WRITE_KEYS_FILE", file.to_str().unwrap()),
                ("TDSEARCH__SERVER__READ_KEYS", "[\"reader-0001\"]"),
                ("TDSEARCH__SERVER__API_KEYS", "[\"admin-0001\"]"),
            ]),
        )
        .unwrap();
        assert_eq!(
            c.access_keys().unwrap(),
            vec![
                ("admin-0001".to_string(), Scope::Admin),
                ("file-key-0001".to_string(), Scope::Write),
                ("reader-0001".to_string(), Scope::Read),
            ]
        );
        let printed = c.to_toml_string();
        assert!(!printed.contains("reader-0001") && !printed.contains("admin-0001"), "{printed}");
        assert!(printed.contains(file.to_str().unwrap()), "a file path is not a secret");
        // A missing file and a short key are configuration errors, not open access.
        let missing = dir.path().join("nope");
        assert!(matches!(
            Config::load(
                None,
                env(&[("TDSEARCH__SERVER__API_KEYS_FILE", missing.to_str().unwrap())])
            ),
            Err(ConfigError::Read { .. })
        ));
        std::fs::write(&file, "short\n").unwrap();
        assert!(matches!(
            Config::load(
                None,
                env(&[("TDSEARCH__SERVER__READ_KEYS_FILE", file.to_str().unwrap())])
            ),
            Err(ConfigError::Invalid(_))
        ));
        assert!(
            Config::load(None, env(&[("TDSEARCH__SERVER__READ_ACCESS", "\"sometimes\"")])).is_err()
        );
    }

    #[test]
    fn unknown_keys_and_bad_values_are_errors() {
        assert!(matches!(
            Config::load(None, env(&[("TDSEARCH__SERVER__LISTN", "x")])),
            Err(ConfigError::Env { .. })
        ));
        assert!(matches!(
            Config::load(None, env(&[("TDSEARCH__NOPE__X", "1")])),
            Err(ConfigError::Env { .. })
        ));
        assert!(matches!(
            Config::load(None, env(&[("TDSEARCH__WORKERS__COUNT", "many")])),
            Err(ConfigError::Env { .. })
        ));
        assert!(Config::load(None, env(&[("TDSEARCH__SERVER__LISTEN", "nonsense")])).is_err());
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.toml");
        std::fs::write(&path, "[server]\ntypo = 1\n").unwrap();
        assert!(matches!(Config::load(Some(&path), env(&[])), Err(ConfigError::Invalid(_))));
        std::fs::write(&path, "[server\n").unwrap();
        assert!(matches!(Config::load(Some(&path), env(&[])), Err(ConfigError::Syntax { .. })));
        assert!(matches!(
            Config::load(None, env(&[("TDSEARCH__SERVER__BASE_PATH", "x/")])),
            Err(ConfigError::Invalid(_))
        ));
    }

    #[test]
    fn cors_origins_are_validated_at_load() {
        for bad in ["example.com", "https://a.example/path", "https://a b", "://x", "https://"] {
            let e = Config::load(
                None,
                env(&[("TDSEARCH__SERVER__CORS_ORIGINS", &format!("[\"{bad}\"]"))]),
            );
            assert!(
                matches!(e, Err(ConfigError::Invalid(ref m)) if m.contains("cors_origins")),
                "{bad}: {e:?}"
            );
        }
        for good in ["*", "https://a.example", "http://127.0.0.1:5173"] {
            let c = Config::load(
                None,
                env(&[("TDSEARCH__SERVER__CORS_ORIGINS", &format!("[\"{good}\"]"))]),
            );
            assert!(c.is_ok(), "{good}: {c:?}");
        }
    }
}
