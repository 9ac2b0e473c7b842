//! [`ApiError`]: the one place where errors become HTTP statuses.

use axum::extract::rejection::{JsonRejection, PathRejection, QueryRejection};
use axum::extract::{FromRequest, FromRequestParts};
use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use serde::Serialize;

/// Every error the API answers with. The body is always
/// `{"error": {"code": "...", "message": "..."}}`; the status comes from [`ApiError::status`].
#[derive(Debug, thiserror::Error)]
pub enum ApiError {
    /// A request that cannot be understood (bad JSON, bad multipart, ...).
    #[error("{0}")]
    BadRequest(String),
    /// The body is not a valid mesh; the message is the parser's.
    #[error("{0}")]
    MalformedMesh(String),
    /// The body or the mesh is larger than the configured limits.
    #[error("{0}")]
    TooLarge(String),
    /// The mesh parses but cannot be described (no surface area, points on one line).
    #[error("{0}")]
    Undescribable(String),
    /// The mesh format is unknown or could not be detected.
    #[error("{0}")]
    UnsupportedFormat(String),
    /// No such shape, job or route.
    #[error("{0}")]
    NotFound(String),
    /// The method is not allowed on this route.
    #[error("method not allowed")]
    MethodNotAllowed,
    /// The resource is not in a state that allows the request (e.g. not ready yet).
    #[error("{0}")]
    Conflict(String),
    /// A parameter is out of range or has the wrong type.
    #[error("{0}")]
    InvalidParameter(String),
    /// No API key was given and writes require one.
    #[error("an API key is required: send `Authorization: Bearer KEY` or `X-Api-Key: KEY`")]
    Unauthorized,
    /// The API key is not one of the configured keys.
    #[error("the API key is not valid")]
    Forbidden,
    /// The API key is valid but lacks the scope the request needs.
    #[error("the API key lacks the `{0}` scope this request needs")]
    InsufficientScope(&'static str),
    /// Over the rate limit of this client; retry after the given seconds.
    #[error("too many requests; retry in {retry_after_secs} s")]
    RateLimited {
        /// Seconds for `Retry-After`.
        retry_after_secs: u64,
    },
    /// The request took longer than the configured timeout.
    #[error("{0}")]
    Timeout(String),
    /// The job queue is full; retry after the given seconds.
    #[error("the job queue is full ({depth} pending); retry later")]
    QueueFull {
        /// Pending jobs.
        depth: usize,
        /// Seconds for `Retry-After`.
        retry_after_secs: u64,
    },
    /// The disk is full: nothing was stored.
    #[error("{0}")]
    InsufficientStorage(String),
    /// A write sent to a read replica: 421, the message names the primary.
    #[error("{0}")]
    ReadReplica(String),
    /// The service is starting or shutting down.
    #[error("{0}")]
    Unavailable(String),
    /// Anything else: logged with its cause chain, shown as "internal error".
    #[error("internal error")]
    Internal(#[source] anyhow::Error),
}

/// The JSON error body.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct ErrorBody {
    /// The error.
    pub error: ErrorDetail,
}

/// `error` inside [`ErrorBody`].
#[derive(Debug, Clone, Serialize, serde::Deserialize, utoipa::ToSchema)]
pub struct ErrorDetail {
    /// Stable machine-readable code, e.g. `malformed_mesh`, `not_found`, `queue_full`.
    pub code: String,
    /// Human-readable message.
    pub message: String,
}

impl ApiError {
    /// Wraps any error as an internal error.
    pub fn internal(err: impl Into<anyhow::Error>) -> Self {
        Self::Internal(err.into())
    }

    /// The status and machine code of this error.
    pub fn status_and_code(&self) -> (StatusCode, &'static str) {
        match self {
            Self::BadRequest(_) => (StatusCode::BAD_REQUEST, "bad_request"),
            Self::MalformedMesh(_) => (StatusCode::BAD_REQUEST, "malformed_mesh"),
            Self::TooLarge(_) => (StatusCode::PAYLOAD_TOO_LARGE, "too_large"),
            Self::Undescribable(_) => (StatusCode::UNPROCESSABLE_ENTITY, "undescribable_mesh"),
            Self::UnsupportedFormat(_) => {
                (StatusCode::UNSUPPORTED_MEDIA_TYPE, "unsupported_format")
            }
            Self::NotFound(_) => (StatusCode::NOT_FOUND, "not_found"),
            Self::MethodNotAllowed => (StatusCode::METHOD_NOT_ALLOWED, "method_not_allowed"),
            Self::Conflict(_) => (StatusCode::CONFLICT, "conflict"),
            Self::InvalidParameter(_) => (StatusCode::UNPROCESSABLE_ENTITY, "invalid_parameter"),
            Self::Unauthorized => (StatusCode::UNAUTHORIZED, "unauthorized"),
            Self::Forbidden | Self::InsufficientScope(_) => (StatusCode::FORBIDDEN, "forbidden"),
            Self::RateLimited { .. } => (StatusCode::TOO_MANY_REQUESTS, "rate_limited"),
            Self::Timeout(_) => (StatusCode::REQUEST_TIMEOUT, "timeout"),
            Self::QueueFull { .. } => (StatusCode::SERVICE_UNAVAILABLE, "queue_full"),
            Self::InsufficientStorage(_) => {
                (StatusCode::INSUFFICIENT_STORAGE, "insufficient_storage")
            }
            Self::Unavailable(_) => (StatusCode::SERVICE_UNAVAILABLE, "unavailable"),
            Self::ReadReplica(_) => (StatusCode::MISDIRECTED_REQUEST, "read_replica"),
            Self::Internal(_) => (StatusCode::INTERNAL_SERVER_ERROR, "internal"),
        }
    }

    /// The HTTP status of this error.
    pub fn status(&self) -> StatusCode {
        self.status_and_code().0
    }

    /// An error of the same shape for a bare status produced by a middleware (timeouts, body
    /// limits, unknown routes).
    pub fn from_status(status: StatusCode) -> Self {
        match status {
            StatusCode::PAYLOAD_TOO_LARGE => {
                Self::TooLarge("the request body is larger than the configured limit".into())
            }
            StatusCode::REQUEST_TIMEOUT => Self::Timeout("the request took too long".into()),
            StatusCode::NOT_FOUND => Self::NotFound("no such route".into()),
            StatusCode::METHOD_NOT_ALLOWED => Self::MethodNotAllowed,
            StatusCode::UNSUPPORTED_MEDIA_TYPE => {
                Self::UnsupportedFormat("unsupported media type".into())
            }
            StatusCode::UNPROCESSABLE_ENTITY => Self::InvalidParameter("invalid request".into()),
            StatusCode::UNAUTHORIZED => Self::Unauthorized,
            StatusCode::FORBIDDEN => Self::Forbidden,
            StatusCode::TOO_MANY_REQUESTS => Self::RateLimited { retry_after_secs: 1 },
            StatusCode::SERVICE_UNAVAILABLE => Self::Unavailable("service unavailable".into()),
            s if s.is_server_error() => Self::Internal(anyhow::anyhow!("middleware answered {s}")),
            s => Self::BadRequest(s.canonical_reason().unwrap_or("bad request").to_string()),
        }
    }

    /// An error for a failure to read the request body (limit, deadline or transport).
    pub fn from_body_error(err: &(dyn std::error::Error + 'static)) -> Self {
        let mut cur: Option<&(dyn std::error::Error + 'static)> = Some(err);
        while let Some(e) = cur {
            if e.is::<http_body_util::LengthLimitError>() {
                return Self::TooLarge(
                    "the request body is larger than the configured limit".into(),
                );
            }
            if e.is::<tower_http::timeout::TimeoutError>() {
                return Self::Timeout("the request body was not received in time".into());
            }
            cur = e.source();
        }
        Self::BadRequest(format!("could not read the request body: {err}"))
    }
}

impl ApiError {
    /// The message a client sees: the error's own, except "internal error" for a fault
    /// (whose cause is logged, never sent).
    pub fn public_message(&self) -> String {
        match self {
            Self::Internal(_) => "internal error".to_string(),
            other => other.to_string(),
        }
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let (status, code) = self.status_and_code();
        if let Self::Internal(err) = &self {
            tracing::error!(error = format!("{err:#}"), "internal error");
        }
        let message = self.public_message();
        let body = ErrorBody { error: ErrorDetail { code: code.to_string(), message } };
        let mut response = (status, axum::Json(body)).into_response();
        if let Self::QueueFull { retry_after_secs, .. } | Self::RateLimited { retry_after_secs } =
            self
        {
            if let Ok(v) = HeaderValue::from_str(&retry_after_secs.to_string()) {
                response.headers_mut().insert(header::RETRY_AFTER, v);
            }
        }
        response
    }
}

impl From<tdsearch_engine::EngineError> for ApiError {
    fn from(e: tdsearch_engine::EngineError) -> Self {
        use tdsearch_engine::EngineError as E;
        if let Some(special) = e.store_error().and_then(store_condition) {
            return special;
        }
        match e {
            E::Mesh(m) => m.into(),
            E::Undescribable(m) => Self::Undescribable(m),
            E::NotFound(m) => Self::NotFound(m),
            E::NotReady(m) | E::Conflict(m) => Self::Conflict(m),
            E::InvalidParameter(m) => Self::InvalidParameter(m),
            E::ReadOnly(m) => Self::ReadReplica(m),
            // Only a dropped request loses its interest: this answer reaches no one.
            E::Abandoned(m) => Self::Timeout(m),
            E::Queue { context, source: tdsearch_queue::QueueError::Transport(m) } => {
                tracing::error!(%context, error = %m, "job queue unavailable");
                Self::Unavailable(format!("the job queue is unavailable ({context}); retry later"))
            }
            other => Self::Internal(other.into()),
        }
    }
}

/// The store conditions a client is told about (full disk 507, read-only 503, invalid input
/// 422, an external id that names another shape 409); `None` for the rest, which are internal errors.
fn store_condition(e: &tdsearch_store::StoreError) -> Option<ApiError> {
    if e.is_full_disk() {
        tracing::error!(error = %e, "disk full");
        return Some(ApiError::InsufficientStorage(
            "the server's disk is full; nothing was stored".into(),
        ));
    }
    if e.is_read_only() {
        tracing::error!(error = %e, "data directory is read-only");
        return Some(ApiError::Unavailable("the server's data directory is read-only".into()));
    }
    match e {
        tdsearch_store::StoreError::Invalid(m) => Some(ApiError::InvalidParameter(m.clone())),
        tdsearch_store::StoreError::ExternalIdTaken { .. } => {
            Some(ApiError::Conflict(e.to_string()))
        }
        _ => None,
    }
}

impl From<tdsearch_store::StoreError> for ApiError {
    fn from(e: tdsearch_store::StoreError) -> Self {
        store_condition(&e).unwrap_or_else(|| Self::Internal(e.into()))
    }
}

impl From<tdsearch_queue::QueueError> for ApiError {
    fn from(e: tdsearch_queue::QueueError) -> Self {
        match e {
            tdsearch_queue::QueueError::Store(s) => s.into(),
            tdsearch_queue::QueueError::Transport(m) => {
                tracing::error!(error = %m, "job queue unavailable");
                Self::Unavailable("the job queue is unavailable; retry later".into())
            }
            other => Self::Internal(other.into()),
        }
    }
}

impl From<tdsearch_mesh::MeshError> for ApiError {
    fn from(e: tdsearch_mesh::MeshError) -> Self {
        use tdsearch_mesh::MeshErrorKind as K;
        let message = e.to_string();
        match e.kind() {
            K::UnknownFormat | K::Unsupported => Self::UnsupportedFormat(message),
            K::LimitExceeded => Self::TooLarge(message),
            // Parsed, but nothing is left to describe (no faces, every face degenerate).
            K::Empty => Self::Undescribable(message),
            _ => Self::MalformedMesh(message),
        }
    }
}

impl From<JsonRejection> for ApiError {
    fn from(rejection: JsonRejection) -> Self {
        let text = rejection.body_text();
        match rejection.status() {
            StatusCode::UNSUPPORTED_MEDIA_TYPE => Self::UnsupportedFormat(text),
            StatusCode::PAYLOAD_TOO_LARGE => Self::TooLarge(text),
            StatusCode::UNPROCESSABLE_ENTITY => Self::InvalidParameter(text),
            _ => Self::BadRequest(text),
        }
    }
}

impl From<QueryRejection> for ApiError {
    fn from(rejection: QueryRejection) -> Self {
        Self::InvalidParameter(rejection.body_text())
    }
}

impl From<PathRejection> for ApiError {
    fn from(rejection: PathRejection) -> Self {
        Self::NotFound(rejection.body_text())
    }
}

/// `axum::Json` whose rejections are [`ApiError`]s.
#[derive(Debug, FromRequest)]
#[from_request(via(axum::Json), rejection(ApiError))]
pub(crate) struct ApiJson<T>(pub(crate) T);

/// `axum::extract::Query` whose rejections are [`ApiError`]s (422).
#[derive(Debug, FromRequestParts)]
#[from_request(via(axum::extract::Query), rejection(ApiError))]
pub(crate) struct ApiQuery<T>(pub(crate) T);

/// `axum::extract::Path` whose rejections are [`ApiError`]s (404).
#[derive(Debug, FromRequestParts)]
#[from_request(via(axum::extract::Path), rejection(ApiError))]
pub(crate) struct ApiPath<T>(pub(crate) T);

/// Middleware: any error response that is not already our JSON shape (from tower-http layers
/// or axum's router) is rewritten into it, keeping the status and headers.
pub(crate) async fn normalize_error_responses(
    req: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let has_body = req.headers().get(header::CONTENT_LENGTH).is_some_and(|v| v.as_bytes() != b"0")
        || req.headers().contains_key(header::TRANSFER_ENCODING);
    let mut response = next.run(req).await;
    let status = response.status();
    if !(status.is_client_error() || status.is_server_error()) {
        return response;
    }
    // An error answered before the request body was read (401, 413, 503, ...): close the
    // connection, so the client does not send its next request on a connection whose unread
    // body bytes the server would take for that request.
    if has_body {
        response.headers_mut().insert(header::CONNECTION, HeaderValue::from_static("close"));
    }
    let is_json = response
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if is_json {
        return response;
    }
    let (parts, _) = response.into_parts();
    let mut fresh = ApiError::from_status(status).into_response();
    *fresh.status_mut() = status;
    for (name, value) in &parts.headers {
        if name != header::CONTENT_TYPE
            && name != header::CONTENT_LENGTH
            && name != header::CONTENT_ENCODING
        {
            fresh.headers_mut().insert(name, value.clone());
        }
    }
    fresh
}

/// A handler panicked (a bug): log it and answer 500 `internal` in the usual shape, so a
/// panic never drops the connection without an answer.
#[allow(clippy::needless_pass_by_value)] // the signature CatchPanicLayer::custom requires
pub(crate) fn panic_response(panic: Box<dyn std::any::Any + Send + 'static>) -> Response {
    let msg = panic
        .downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| panic.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".to_string());
    ApiError::Internal(anyhow::anyhow!("handler panicked: {msg}")).into_response()
}
