//! `--server URL`: `ingest`, `similar` and `reindex` against a running service through its HTTP API, so
//! neither needs the service stopped (sled opens a data directory in one process only).
//!
//! Plain `http://` (put TLS in a proxy in front, as for the service itself). A refusal of one
//! file (4xx) is that file's; 429 and 503 are waited out (`Retry-After`) and retried; a
//! refused key (401, 403) and anything that is not an answer (connection refused, 5xx) end the
//! command with exit code 1.

use std::path::Path;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use serde_json::Value;

/// Tries of one request that the service answers 429 or 503 (it is busy or its queue is full).
const BUSY_TRIES: usize = 30;

/// A running service.
pub(crate) struct Remote {
    base: String,
    key: Option<String>,
    http: reqwest::blocking::Client,
}

/// What the service did with one upload.
pub(crate) enum Uploaded {
    /// Stored and queued (202) or already described (201): the shape id.
    New(String),
    /// The same geometry was stored already (200).
    Duplicate,
    /// Refused (4xx): the service's message.
    Refused(String),
}

/// The `error.message` of an error body, else the status and the body's start.
fn message(status: u16, body: &str) -> String {
    serde_json::from_str::<Value>(body)
        .ok()
        .and_then(|v| {
            let code = v["error"]["code"].as_str()?.to_string();
            let msg = v["error"]["message"].as_str()?.to_string();
            Some(format!("{status} {code}: {msg}"))
        })
        .unwrap_or_else(|| format!("{status}: {}", body.chars().take(200).collect::<String>()))
}

fn content_type(path: &Path) -> &'static str {
    match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
        Some("ply") => "model/x-ply",
        Some("off") => "model/x-off",
        Some("obj") => "model/obj",
        Some("stl") => "model/stl",
        Some("glb") => "model/gltf-binary",
        Some("gltf") => "model/gltf+json",
        _ => "application/octet-stream",
    }
}

impl Remote {
    /// A client of the service at `url` (`http://host:port`, with or without a trailing `/`),
    /// sending `key` as `X-API-Key` when given. Checks that the service answers `/readyz`.
    pub(crate) fn connect(url: &str, key: Option<String>) -> anyhow::Result<Remote> {
        let base = url.trim_end_matches('/').to_string();
        if !base.starts_with("http://") {
            anyhow::bail!(
                "--server takes an http:// URL (got `{url}`); put TLS in a proxy in front"
            );
        }
        let http = reqwest::blocking::Client::builder()
            .timeout(Duration::from_secs(300))
            .connect_timeout(Duration::from_secs(10))
            .build()
            .context("building the HTTP client")?;
        let remote = Remote { base, key, http };
        let r = remote
            .http
            .get(format!("{}/readyz", remote.base))
            .send()
            .with_context(|| format!("no answer from {}", remote.base))?;
        if !r.status().is_success() {
            let s = r.status().as_u16();
            anyhow::bail!(
                "{} is not ready: {}",
                remote.base,
                message(s, &r.text().unwrap_or_default())
            );
        }
        Ok(remote)
    }

    fn with_key(&self, b: reqwest::blocking::RequestBuilder) -> reqwest::blocking::RequestBuilder {
        match &self.key {
            Some(k) => b.header("X-API-Key", k),
            None => b,
        }
    }

    /// Sends the request `make` builds, waiting out 429/503 (`Retry-After`, else 1 s) up to
    /// [`BUSY_TRIES`] times. Returns the status and body.
    fn send(
        &self,
        make: impl Fn() -> reqwest::blocking::RequestBuilder,
    ) -> anyhow::Result<(u16, String)> {
        for _ in 0..BUSY_TRIES {
            let r = self
                .with_key(make())
                .send()
                .with_context(|| format!("no answer from {}", self.base))?;
            let status = r.status().as_u16();
            if status == 429 || status == 503 {
                let wait = r
                    .headers()
                    .get("retry-after")
                    .and_then(|v| v.to_str().ok())
                    .and_then(|v| v.trim().parse::<u64>().ok())
                    .unwrap_or(1);
                std::thread::sleep(Duration::from_secs(wait.clamp(1, 30)));
                continue;
            }
            let body = r.text().context("reading the answer")?;
            return Ok((status, body));
        }
        anyhow::bail!("{} stayed busy (429/503) for {BUSY_TRIES} tries", self.base)
    }

    /// Uploads one mesh file with its name, label and metadata, into a collection (`None`:
    /// the default one).
    pub(crate) fn upload(
        &self,
        collection: Option<&str>,
        path: &Path,
        bytes: &[u8],
        name: Option<&str>,
        label: Option<&str>,
        metadata: &serde_json::Map<String, Value>,
    ) -> anyhow::Result<Uploaded> {
        let mut query: Vec<(&str, String)> = Vec::new();
        if let Some(n) = name {
            query.push(("name", n.to_string()));
        }
        if let Some(l) = label {
            query.push(("label", l.to_string()));
        }
        if !metadata.is_empty() {
            query.push(("metadata", serde_json::to_string(metadata)?));
        }
        if let Some(ext) = path.extension().and_then(|e| e.to_str()) {
            if content_type(path) == "application/octet-stream" {
                query.push(("format", ext.to_ascii_lowercase()));
            }
        }
        let url = match collection {
            Some(c) => format!("{}/v1/collections/{c}/shapes", self.base),
            None => format!("{}/v1/shapes", self.base),
        };
        let (status, body) = self.send(|| {
            self.http
                .post(&url)
                .query(&query)
                .header("content-type", content_type(path))
                .body(bytes.to_vec())
        })?;
        match status {
            200 => Ok(Uploaded::Duplicate),
            201 | 202 => {
                let v: Value =
                    serde_json::from_str(&body).context("reading the upload's answer")?;
                let id = v["shape_id"].as_str().context("no shape_id in the upload's answer")?;
                Ok(Uploaded::New(id.to_string()))
            }
            401 | 403 => anyhow::bail!("the service refused the key: {}", message(status, &body)),
            400..=499 => Ok(Uploaded::Refused(message(status, &body))),
            _ => anyhow::bail!("uploading {}: {}", path.display(), message(status, &body)),
        }
    }

    /// `GET path` as JSON; an answer other than 200 is an error with the service's message.
    pub(crate) fn get(&self, path: &str) -> anyhow::Result<Value> {
        let url = format!("{}{path}", self.base);
        let (status, body) = self.send(|| self.http.get(&url))?;
        if status != 200 {
            anyhow::bail!("GET {path}: {}", message(status, &body));
        }
        serde_json::from_str(&body).with_context(|| format!("reading the answer of GET {path}"))
    }

    /// `POST path` without a body; an answer other than `expect` is an error with the
    /// service's message (401/403 say the key was refused).
    pub(crate) fn post(&self, path: &str, expect: u16) -> anyhow::Result<Value> {
        let url = format!("{}{path}", self.base);
        let (status, body) = self.send(|| self.http.post(&url))?;
        match status {
            s if s == expect => serde_json::from_str(&body)
                .with_context(|| format!("reading the answer of POST {path}")),
            401 | 403 => anyhow::bail!("the service refused the key: {}", message(status, &body)),
            _ => anyhow::bail!("POST {path}: {}", message(status, &body)),
        }
    }

    /// The job queue's depth, from `/readyz` (whose body says it at 200 and 503 alike).
    pub(crate) fn queue_depth(&self) -> anyhow::Result<u64> {
        let url = format!("{}/readyz", self.base);
        let r = self.with_key(self.http.get(&url)).send().context("GET /readyz")?;
        let v: Value = r.json().context("reading the answer of GET /readyz")?;
        v["queue_depth"].as_u64().context("no queue_depth in /readyz")
    }

    /// Waits until every shape of `ids` is `ready` or `failed`; returns (ready, failed),
    /// calling `failed` with each failure's id and reason.
    pub(crate) fn wait_all(
        &self,
        ids: &[String],
        timeout: Duration,
        mut on_done: impl FnMut(&str, Option<&str>),
    ) -> anyhow::Result<(usize, usize)> {
        let start = Instant::now();
        let mut pending: Vec<&String> = ids.iter().collect();
        let (mut ready, mut failed) = (0, 0);
        while !pending.is_empty() {
            let mut still = Vec::new();
            for id in pending {
                let v = self.get(&format!("/v1/shapes/{id}"))?;
                match v["status"].as_str() {
                    Some("ready") => {
                        ready += 1;
                        on_done(id, None);
                    }
                    Some("failed") => {
                        failed += 1;
                        on_done(id, Some(v["reason"].as_str().unwrap_or("failed")));
                    }
                    _ => still.push(id),
                }
            }
            pending = still;
            if pending.is_empty() {
                break;
            }
            if start.elapsed() > timeout {
                anyhow::bail!(
                    "{} shapes were still being computed after {} s",
                    pending.len(),
                    timeout.as_secs()
                );
            }
            std::thread::sleep(Duration::from_millis(250));
        }
        Ok((ready, failed))
    }
}
