//! Who may call what: API keys with scopes, and rate limits. One middleware
//! ([`authorize`]) decides every request from its method and route template alone
//! ([`rule_of`]), before any handler runs or any body is read; the OpenAPI document takes
//! its security requirements and its 401/403/429 responses from the same [`rule_of`], so the
//! two cannot disagree.
//!
//! Scopes nest: `admin` ⊃ `write` ⊃ `read`. Without any configured key everything is open
//! (a development server). With keys: writes need `write`; `/metrics` needs `admin` (unless
//! `server.metrics_access = "open"`); reads need `read` only with `server.read_access =
//! "key"`. `/healthz`, `/readyz` and the OpenAPI document are always open.
//!
//! Rate limits (`[rate_limit]`) are token buckets per API key, or per client address for
//! requests without one, for the CPU-heavy requests: uploads and searches. Over the limit
//! answers 429 with `Retry-After`.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use axum::extract::{ConnectInfo, MatchedPath, Request, State};
use axum::http::{HeaderMap, Method};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};

use crate::error::ApiError;
use crate::state::AppState;

/// What a key may do; each scope includes the ones before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Scope {
    /// Read shapes and jobs, search.
    Read,
    /// Upload, edit, delete, retry, cancel (and read).
    Write,
    /// Metrics and operations (and write, and read).
    Admin,
}

impl Scope {
    /// `read`, `write` or `admin`.
    pub fn as_str(self) -> &'static str {
        match self {
            Scope::Read => "read",
            Scope::Write => "write",
            Scope::Admin => "admin",
        }
    }
}

/// Which rate limit a request counts against.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub(crate) enum RateClass {
    /// `POST /v1/search`, `POST /v1/search/batch`.
    Search,
    /// `POST /v1/shapes`.
    Upload,
}

/// What a route requires: a scope (`None`: always open) and a rate class.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Rule {
    pub(crate) scope: Option<Scope>,
    pub(crate) rate: Option<RateClass>,
}

/// The rule of a route (`path` is the route template without the base path, as in the
/// OpenAPI document: `/v1/shapes/{id}`). Reads carry [`Scope::Read`] whether or not reads
/// are keyed: [`Access::required`] decides.
pub(crate) fn rule_of(method: &Method, path: &str) -> Rule {
    let open = Rule { scope: None, rate: None };
    match path {
        "/healthz" | "/readyz" | "/v1/openapi.json" => return open,
        "/metrics" => return Rule { scope: Some(Scope::Admin), rate: None },
        p if p.starts_with("/v1/snapshots") || p == "/v1/reindex" => {
            return Rule { scope: Some(Scope::Admin), rate: None }
        }
        // Making and deleting collections changes what the service is.
        "/v1/collections" | "/v1/collections/{collection}" if *method != Method::GET => {
            return Rule { scope: Some(Scope::Admin), rate: None }
        }
        _ => {}
    }
    // A scoped route is its unscoped twin's (`/v1/collections/{collection}/shapes` is
    // `/v1/shapes`'s).
    let path = path.strip_prefix("/v1/collections/{collection}").map_or(path, |rest| {
        crate::routes::collections::SCOPED.into_iter().find(|p| &p[3..] == rest).unwrap_or(path)
    });
    let read = *method == Method::GET || *method == Method::HEAD;
    match (read, path) {
        (true, _) => Rule { scope: Some(Scope::Read), rate: None },
        (false, "/v1/search" | "/v1/search/batch") => {
            Rule { scope: Some(Scope::Read), rate: Some(RateClass::Search) }
        }
        (false, "/v1/shapes") => Rule { scope: Some(Scope::Write), rate: Some(RateClass::Upload) },
        (false, _) => Rule { scope: Some(Scope::Write), rate: None },
    }
}

/// The configured keys (as blake3 hashes, compared in constant time) and access settings.
#[derive(Debug, Default)]
pub(crate) struct Access {
    keys: Vec<([u8; 32], Scope)>,
    keyed_reads: bool,
    open_metrics: bool,
    limiter: Option<RateLimiter>,
}

/// Who made a request, for rate limiting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum Client {
    Key([u8; 32]),
    Addr(IpAddr),
    Unknown,
}

impl Access {
    /// From the configuration (keys already read from their files).
    pub(crate) fn new(keys: &[(String, Scope)], config: &crate::config::Config) -> Self {
        let s = &config.server;
        let r = &config.rate_limit;
        let limiter = (r.search_per_sec > 0.0 || r.upload_per_sec > 0.0).then(|| {
            RateLimiter::new([
                (RateClass::Search, r.search_per_sec, r.search_burst),
                (RateClass::Upload, r.upload_per_sec, r.upload_burst),
            ])
        });
        Access {
            keys: keys.iter().map(|(k, s)| (*blake3::hash(k.as_bytes()).as_bytes(), *s)).collect(),
            keyed_reads: s.read_access == crate::config::ReadAccess::Key,
            open_metrics: s.metrics_access == crate::config::MetricsAccess::Open,
            limiter,
        }
    }

    /// The scope a request under `rule` needs here, `None` when it is open.
    pub(crate) fn required(&self, rule: Rule) -> Option<Scope> {
        if self.keys.is_empty() {
            return None;
        }
        match rule.scope? {
            Scope::Read if !self.keyed_reads => None,
            Scope::Admin if self.open_metrics => None,
            s => Some(s),
        }
    }

    /// The scope of the key in `headers` (`Authorization: Bearer KEY` or `X-Api-Key: KEY`)
    /// and its hash; `None` without a key. Every configured key is compared, in constant
    /// time. [`ApiError::Forbidden`] for a key that is not configured.
    fn key_scope(&self, headers: &HeaderMap) -> Result<Option<([u8; 32], Scope)>, ApiError> {
        let given = headers
            .get(axum::http::header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer ").or_else(|| v.strip_prefix("bearer ")))
            .or_else(|| headers.get("x-api-key").and_then(|v| v.to_str().ok()))
            .map(str::trim)
            .filter(|g| !g.is_empty());
        let Some(given) = given else { return Ok(None) };
        let h = *blake3::hash(given.as_bytes()).as_bytes();
        let mut found: Option<Scope> = None;
        for (k, scope) in &self.keys {
            if constant_time_eq(&h, k) == 1 {
                found = found.max(Some(*scope));
            }
        }
        match found {
            Some(s) => Ok(Some((h, s))),
            None if self.keys.is_empty() => Ok(None),
            None => Err(ApiError::Forbidden),
        }
    }

    /// Checks a request against `rule`: its key's scope, then its rate limit.
    fn check(&self, rule: Rule, headers: &HeaderMap, peer: Option<IpAddr>) -> Result<(), ApiError> {
        let needed = self.required(rule);
        let key = if needed.is_some() || self.limiter.is_some() {
            self.key_scope(headers)?
        } else {
            None
        };
        if let Some(needed) = needed {
            match key {
                None => return Err(ApiError::Unauthorized),
                Some((_, have)) if have < needed => {
                    return Err(ApiError::InsufficientScope(needed.as_str()))
                }
                Some(_) => {}
            }
        }
        if let (Some(limiter), Some(class)) = (&self.limiter, rule.rate) {
            let client = match (key, peer) {
                (Some((h, _)), _) => Client::Key(h),
                (None, Some(ip)) => Client::Addr(ip),
                (None, None) => Client::Unknown,
            };
            if let Err(wait) = limiter.take(class, client) {
                return Err(ApiError::RateLimited {
                    retry_after_secs: wait.as_secs_f64().ceil().max(1.0) as u64,
                });
            }
        }
        Ok(())
    }
}

/// 1 when equal, 0 otherwise, without data-dependent branches.
fn constant_time_eq(a: &[u8; 32], b: &[u8; 32]) -> u8 {
    let mut diff = 0u8;
    for (x, y) in a.iter().zip(b) {
        diff |= x ^ y;
    }
    u8::from(diff == 0)
}

/// Middleware (a route layer, so the matched route is known): the key and rate checks of
/// [`rule_of`] for this route, before the handler. A method the route does not serve passes
/// (to its 405), as does anything outside the API document.
pub(crate) async fn authorize(
    State((state, contract)): State<(AppState, std::sync::Arc<crate::contract::Contract>)>,
    req: Request,
    next: Next,
) -> Response {
    let base = &state.config().server.base_path;
    let Some(matched) = req.extensions().get::<MatchedPath>() else { return next.run(req).await };
    if !contract.has_operation(req.method().as_str(), matched.as_str()) {
        return next.run(req).await;
    }
    let m = matched.as_str();
    let route = m.strip_prefix(base.as_str()).unwrap_or(m).to_string();
    let peer = req.extensions().get::<ConnectInfo<SocketAddr>>().map(|c| c.0.ip());
    let rule = rule_of(req.method(), &route);
    if let Err(e) = state.access().check(rule, req.headers(), peer) {
        return e.into_response();
    }
    if state.engine().is_replica() && primary_only(req.method(), &route) {
        let to = state.primary_url().map_or_else(String::new, |u| format!(" at {u}"));
        return ApiError::ReadReplica(format!(
            "this server is a read replica: send writes (and job requests) to the primary{to}"
        ))
        .into_response();
    }
    next.run(req).await
}

/// Whether a read replica refuses the request with 421: every write (the primary's shapes
/// are the only ones), and the job routes (jobs live on the primary). Searches with a body,
/// reads, health, metrics and snapshots (a replica's own backups) are answered.
pub(crate) fn primary_only(method: &Method, path: &str) -> bool {
    if path.starts_with("/v1/jobs") {
        return true;
    }
    if path.starts_with("/v1/snapshots")
        || matches!(path, "/healthz" | "/readyz" | "/metrics" | "/v1/openapi.json")
    {
        return false;
    }
    let read = *method == Method::GET || *method == Method::HEAD;
    !read && rule_of(method, path).rate != Some(RateClass::Search)
}

/// Token buckets per (class, client).
#[derive(Debug)]
struct RateLimiter {
    /// Tokens per second and bucket size of each class (0 per second: unlimited).
    classes: HashMap<RateClass, (f64, f64)>,
    buckets: Mutex<HashMap<(RateClass, Client), Bucket>>,
}

#[derive(Debug, Clone, Copy)]
struct Bucket {
    tokens: f64,
    at: Instant,
}

/// Buckets kept before full ones are forgotten (a full bucket is the same as none).
const MAX_BUCKETS: usize = 100_000;

impl RateLimiter {
    fn new(classes: [(RateClass, f64, u32); 2]) -> Self {
        RateLimiter {
            classes: classes
                .into_iter()
                .filter(|(_, per_sec, _)| *per_sec > 0.0)
                .map(|(c, per_sec, burst)| (c, (per_sec, f64::from(burst.max(1)))))
                .collect(),
            buckets: Mutex::new(HashMap::new()),
        }
    }

    /// Takes one token, or says how long until one is there.
    fn take(&self, class: RateClass, client: Client) -> Result<(), Duration> {
        let Some(&(rate, burst)) = self.classes.get(&class) else { return Ok(()) };
        let now = Instant::now();
        let mut buckets = self.buckets.lock().unwrap_or_else(|e| e.into_inner());
        if buckets.len() >= MAX_BUCKETS {
            buckets.retain(|(c, _), b| {
                let (rate, burst) = self.classes.get(c).copied().unwrap_or((1.0, 1.0));
                b.tokens + now.duration_since(b.at).as_secs_f64() * rate < burst
            });
        }
        let b = buckets.entry((class, client)).or_insert(Bucket { tokens: burst, at: now });
        b.tokens = (b.tokens + now.duration_since(b.at).as_secs_f64() * rate).min(burst);
        b.at = now;
        if b.tokens >= 1.0 {
            b.tokens -= 1.0;
            Ok(())
        } else {
            Err(Duration::from_secs_f64((1.0 - b.tokens) / rate))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rules_by_route() {
        let r = |m: Method, p: &str| rule_of(&m, p);
        assert_eq!(r(Method::GET, "/healthz").scope, None);
        assert_eq!(r(Method::GET, "/v1/openapi.json").scope, None);
        assert_eq!(r(Method::GET, "/metrics").scope, Some(Scope::Admin));
        assert_eq!(r(Method::GET, "/v1/shapes/{id}").scope, Some(Scope::Read));
        assert_eq!(
            r(Method::POST, "/v1/search"),
            Rule { scope: Some(Scope::Read), rate: Some(RateClass::Search) }
        );
        assert_eq!(r(Method::POST, "/v1/shapes").rate, Some(RateClass::Upload));
        assert_eq!(r(Method::PATCH, "/v1/shapes/{id}").scope, Some(Scope::Write));
        assert_eq!(r(Method::POST, "/v1/jobs/{id}/cancel").scope, Some(Scope::Write));
        assert_eq!(r(Method::DELETE, "/v1/shapes/{id}").scope, Some(Scope::Write));
        assert_eq!(r(Method::GET, "/v1/snapshots/{name}").scope, Some(Scope::Admin));
        assert_eq!(r(Method::POST, "/v1/snapshots").scope, Some(Scope::Admin));
        assert_eq!(r(Method::POST, "/v1/reindex").scope, Some(Scope::Admin));
        assert_eq!(r(Method::GET, "/v1/collections").scope, Some(Scope::Read));
        assert_eq!(r(Method::POST, "/v1/collections").scope, Some(Scope::Admin));
        assert_eq!(r(Method::DELETE, "/v1/collections/{collection}").scope, Some(Scope::Admin));
        assert_eq!(r(Method::GET, "/v1/collections/{collection}").scope, Some(Scope::Read));
        // The scoped routes are their unscoped twins'.
        assert_eq!(
            r(Method::POST, "/v1/collections/{collection}/shapes"),
            r(Method::POST, "/v1/shapes")
        );
        assert_eq!(
            r(Method::POST, "/v1/collections/{collection}/search/batch"),
            r(Method::POST, "/v1/search/batch")
        );
        assert_eq!(r(Method::GET, "/v1/collections/{collection}/shapes").scope, Some(Scope::Read));
    }

    #[test]
    fn buckets_refill_at_their_rate() {
        let l = RateLimiter::new([(RateClass::Search, 10.0, 3), (RateClass::Upload, 0.0, 1)]);
        let c = Client::Unknown;
        for _ in 0..3 {
            assert!(l.take(RateClass::Search, c).is_ok());
        }
        let wait = l.take(RateClass::Search, c).unwrap_err();
        assert!(wait <= Duration::from_millis(100) && wait > Duration::ZERO, "{wait:?}");
        assert!(
            l.take(RateClass::Search, Client::Addr([127, 0, 0, 2].into())).is_ok(),
            "per client"
        );
        for _ in 0..100 {
            assert!(l.take(RateClass::Upload, c).is_ok(), "0 per second: unlimited");
        }
        std::thread::sleep(Duration::from_millis(150));
        assert!(l.take(RateClass::Search, c).is_ok(), "refilled");
    }
}
