//! What the handlers share to read a request: ids from paths, `k`, mesh bodies (raw or
//! multipart) with their format hint and metadata, and [`blocking`] to run CPU or store work
//! off the executor.

use axum::body::Bytes;
use axum::extract::{FromRequest, Multipart, Request};
use axum::http::{header, HeaderMap, StatusCode};
use tdsearch_engine::UploadMeta;
use tdsearch_engine::{HitFilter, Interest, InterestGuard};
use tdsearch_mesh::Format;
use tdsearch_store::ShapeId;

use crate::dto::UploadQuery;
use crate::error::ApiError;
use crate::state::AppState;

/// Longest accepted name or label.
const MAX_NAME_LEN: usize = 256;
/// Largest accepted metadata object (JSON bytes).
const MAX_METADATA_BYTES: usize = 64 * 1024;
/// Default `k`.
pub(crate) const DEFAULT_K: usize = 10;

/// Parses a shape id from a path; anything that is not an id names no shape (404).
pub(crate) fn parse_shape_id(s: &str) -> Result<ShapeId, ApiError> {
    s.parse::<ShapeId>().map_err(|_| ApiError::NotFound(format!("no shape `{}`", truncate(s))))
}

pub(crate) fn truncate(s: &str) -> String {
    s.chars().take(64).collect()
}

/// `filter` with an interest that lasts as long as the returned guard: a handler keeps the
/// guard in its future, which hyper drops when the client closes the connection (and the
/// timeout layer when the request runs too long), so a search still in line then is not run.
pub(crate) fn while_waited(filter: HitFilter) -> (HitFilter, InterestGuard) {
    let (interest, guard) = Interest::guarded();
    (HitFilter { interest, ..filter }, guard)
}

/// Runs blocking work off the executor; a panic there becomes an internal error.
pub(crate) async fn blocking<T, F>(f: F) -> Result<T, ApiError>
where
    F: FnOnce() -> Result<T, ApiError> + Send + 'static,
    T: Send + 'static,
{
    tokio::task::spawn_blocking(f).await.map_err(ApiError::internal)?
}

/// Resolves the format of an upload: `?format=`, then the Content-Type (unless generic), then
/// the file name's extension; `None` lets the reader detect it from the bytes.
pub(crate) fn format_hint(
    explicit: Option<&str>,
    content_type: Option<&str>,
    file_name: Option<&str>,
) -> Result<Option<Format>, ApiError> {
    if let Some(f) = explicit.map(str::trim).filter(|f| !f.is_empty()) {
        return Format::from_extension(f).map(Some).ok_or_else(|| {
            ApiError::UnsupportedFormat(format!("unknown mesh format `{}`", truncate(f)))
        });
    }
    if let Some(ct) = content_type {
        let essence = ct.split(';').next().unwrap_or("").trim().to_ascii_lowercase();
        let generic = essence.is_empty()
            || essence == "application/octet-stream"
            || essence == "text/plain"
            || essence == "application/x-www-form-urlencoded";
        if !generic {
            return Format::from_mime(&essence).map(Some).ok_or_else(|| {
                ApiError::UnsupportedFormat(format!(
                    "unsupported Content-Type `{}`: send a mesh (PLY, OFF, OBJ, STL) or set ?format=",
                    truncate(&essence)
                ))
            });
        }
    }
    if let Some(ext) = file_name.and_then(|n| n.rsplit_once('.')).map(|(_, e)| e) {
        if let Some(f) = Format::from_extension(ext) {
            return Ok(Some(f));
        }
    }
    Ok(None)
}

pub(crate) fn check_text(field: &str, v: Option<String>) -> Result<Option<String>, ApiError> {
    match v {
        Some(s) if s.chars().count() > MAX_NAME_LEN => Err(ApiError::InvalidParameter(format!(
            "`{field}` is longer than {MAX_NAME_LEN} characters"
        ))),
        Some(s) if s.is_empty() => Ok(None),
        other => Ok(other),
    }
}

fn parse_metadata(
    raw: Option<&str>,
) -> Result<serde_json::Map<String, serde_json::Value>, ApiError> {
    let Some(raw) = raw.map(str::trim).filter(|r| !r.is_empty()) else {
        return Ok(serde_json::Map::new());
    };
    if raw.len() > MAX_METADATA_BYTES {
        return Err(ApiError::InvalidParameter(format!(
            "`metadata` is larger than {MAX_METADATA_BYTES} bytes"
        )));
    }
    match serde_json::from_str::<serde_json::Value>(raw) {
        Ok(serde_json::Value::Object(m)) => Ok(m),
        Ok(_) => Err(ApiError::InvalidParameter("`metadata` must be a JSON object".into())),
        Err(e) => Err(ApiError::InvalidParameter(format!("`metadata` is not valid JSON: {e}"))),
    }
}

/// A mesh body with its format hint and metadata.
pub(crate) struct MeshUpload {
    pub(crate) bytes: Bytes,
    pub(crate) hint: Option<Format>,
    pub(crate) meta: UploadMeta,
}

/// Most `file` parts of one multipart upload.
pub(crate) const MAX_BATCH_FILES: usize = 256;

/// One file of an upload: its part's file name, and the mesh or why this file cannot be
/// taken (empty, unknown format) while the others can.
pub(crate) struct UploadPart {
    pub(crate) file_name: Option<String>,
    pub(crate) upload: Result<MeshUpload, ApiError>,
}

/// Reads a raw or multipart mesh body that must hold exactly one mesh.
pub(crate) async fn read_mesh_body(
    state: &AppState,
    query: &UploadQuery,
    headers: &HeaderMap,
    req: Request,
) -> Result<MeshUpload, ApiError> {
    let mut parts = read_mesh_parts(state, query, headers, req).await?;
    if parts.len() > 1 {
        return Err(ApiError::BadRequest(
            "several `file` parts: this endpoint takes one mesh".into(),
        ));
    }
    parts.pop().map_or_else(
        || Err(ApiError::BadRequest("multipart upload without a `file` field".into())),
        |p| p.upload,
    )
}

/// Reads a raw body (one mesh) or a multipart form with one or more `file` parts (at most
/// [`MAX_BATCH_FILES`]), in order. The form's `label`, `metadata` and `format` fields (or the
/// query's) apply to every file; `name` names a single file, and with several files each is
/// named after its file name. A problem of the whole request is an `Err`; one of a single file
/// (empty, unknown format) is that part's `upload`.
pub(crate) async fn read_mesh_parts(
    state: &AppState,
    query: &UploadQuery,
    headers: &HeaderMap,
    req: Request,
) -> Result<Vec<UploadPart>, ApiError> {
    let content_type = headers.get(header::CONTENT_TYPE).and_then(|v| v.to_str().ok());
    let is_multipart = content_type
        .is_some_and(|ct| ct.trim().to_ascii_lowercase().starts_with("multipart/form-data"));
    if !is_multipart {
        let bytes = axum::body::to_bytes(req.into_body(), state.config().server.max_body_bytes)
            .await
            .map_err(|e| ApiError::from_body_error(&e))?;
        if bytes.is_empty() {
            return Err(ApiError::MalformedMesh("the request body is empty".into()));
        }
        let hint = format_hint(query.format.as_deref(), content_type, query.name.as_deref())?;
        let meta = UploadMeta {
            name: check_text("name", query.name.clone())?,
            label: check_text("label", query.label.clone())?,
            metadata: parse_metadata(query.metadata.as_deref())?,
            external_id: check_external_id(query.external_id.clone())?,
            collection: None,
        };
        return Ok(vec![UploadPart {
            file_name: None,
            upload: Ok(MeshUpload { bytes, hint, meta }),
        }]);
    }
    let mut multipart = Multipart::from_request(req, state)
        .await
        .map_err(|e| ApiError::BadRequest(e.body_text()))?;
    let mut files: Vec<(Bytes, Option<String>, Option<String>)> = Vec::new();
    let (mut name, mut label, mut metadata, mut format) =
        (query.name.clone(), query.label.clone(), query.metadata.clone(), query.format.clone());
    let mut external_id = query.external_id.clone();
    loop {
        let field = match multipart.next_field().await {
            Ok(Some(f)) => f,
            Ok(None) => break,
            Err(e) => return Err(multipart_error(&e)),
        };
        let field_name = field.name().unwrap_or("").to_string();
        match field_name.as_str() {
            "file" | "mesh" => {
                if files.len() == MAX_BATCH_FILES {
                    return Err(ApiError::InvalidParameter(format!(
                        "at most {MAX_BATCH_FILES} files in one upload"
                    )));
                }
                let file_name = field.file_name().map(str::to_string);
                let ct = field.content_type().map(str::to_string);
                let data = field.bytes().await.map_err(|e| multipart_error(&e))?;
                files.push((data, file_name, ct));
            }
            "name" | "label" | "metadata" | "format" | "external_id" => {
                let text = field.text().await.map_err(|e| multipart_error(&e))?;
                if text.len() > MAX_METADATA_BYTES {
                    return Err(ApiError::InvalidParameter(format!(
                        "field `{field_name}` is too long"
                    )));
                }
                let slot = match field_name.as_str() {
                    "name" => &mut name,
                    "label" => &mut label,
                    "metadata" => &mut metadata,
                    "external_id" => &mut external_id,
                    _ => &mut format,
                };
                *slot = Some(text);
            }
            _ => {
                // Drain and ignore unknown fields (browsers may add some).
                let _ = field.bytes().await.map_err(|e| multipart_error(&e))?;
            }
        }
    }
    if files.is_empty() {
        return Err(ApiError::BadRequest("multipart upload without a `file` field".into()));
    }
    if files.len() > 1 && name.as_deref().is_some_and(|n| !n.is_empty()) {
        return Err(ApiError::InvalidParameter(
            "`name` names one file: with several files each is named after its file name".into(),
        ));
    }
    if files.len() > 1 && external_id.is_some() {
        return Err(ApiError::InvalidParameter(
            "`external_id` names one shape: upload the files of a batch one by one to give each its own".into(),
        ));
    }
    let label = check_text("label", label)?;
    let metadata = parse_metadata(metadata.as_deref())?;
    let name = check_text("name", name)?;
    let external_id = check_external_id(external_id)?;
    Ok(files
        .into_iter()
        .map(|(bytes, file_name, part_ct)| {
            let upload = (|| {
                if bytes.is_empty() {
                    return Err(ApiError::MalformedMesh("the uploaded file is empty".into()));
                }
                let hint =
                    format_hint(format.as_deref(), part_ct.as_deref(), file_name.as_deref())?;
                let stem = file_name.as_deref().map(|n| {
                    n.rsplit_once('.')
                        .map_or(n, |(stem, _)| stem)
                        .chars()
                        .take(MAX_NAME_LEN)
                        .collect()
                });
                let meta = UploadMeta {
                    name: name.clone().or(check_text("name", stem)?),
                    label: label.clone(),
                    metadata: metadata.clone(),
                    external_id: external_id.clone(),
                    collection: None,
                };
                Ok(MeshUpload { bytes, hint, meta })
            })();
            UploadPart { file_name, upload }
        })
        .collect())
}

/// An external id as given (`None` when absent), or a 422 saying why it cannot be one.
pub(crate) fn check_external_id(v: Option<String>) -> Result<Option<String>, ApiError> {
    match v {
        None => Ok(None),
        Some(x) => match tdsearch_store::invalid_external_id(&x) {
            Some(e) => Err(ApiError::InvalidParameter(format!("`external_id`: {e}"))),
            None => Ok(Some(x)),
        },
    }
}

fn multipart_error(e: &axum::extract::multipart::MultipartError) -> ApiError {
    match e.status() {
        StatusCode::PAYLOAD_TOO_LARGE => {
            ApiError::TooLarge("the request body is larger than the configured limit".into())
        }
        _ => {
            if let Some(src) = std::error::Error::source(e) {
                let mapped = ApiError::from_body_error(src);
                if !matches!(mapped, ApiError::BadRequest(_)) {
                    return mapped;
                }
            }
            ApiError::BadRequest(e.body_text())
        }
    }
}

/// Checks `k` against `server.max_k`.
pub(crate) fn check_k(state: &AppState, k: Option<usize>) -> Result<usize, ApiError> {
    let max = state.config().server.max_k;
    match k.unwrap_or(DEFAULT_K) {
        k if (1..=max).contains(&k) => Ok(k),
        _ => Err(ApiError::InvalidParameter(format!("`k` must be between 1 and {max}"))),
    }
}

/// Most `label` values of one query ([`label_filter`]).
const MAX_FILTER_LABELS: usize = 64;

/// The `label` query parameters (repeatable: a shape with any of them matches) as a
/// [`HitFilter`]; the other parameters are the typed query's. Too many labels, or a label
/// longer than a stored one can be, is a 422.
pub(crate) fn label_filter(raw_query: Option<&str>) -> Result<HitFilter, ApiError> {
    let pairs = || form_urlencoded::parse(raw_query.unwrap_or("").as_bytes());
    let labels = pairs()
        .filter(|(key, _)| key == "label")
        .take(MAX_FILTER_LABELS + 1)
        .map(|(_, value)| value.into_owned())
        .collect();
    let metadata: Vec<(String, String)> = pairs()
        .filter_map(|(key, value)| {
            key.strip_prefix("meta.").map(|k| (k.to_string(), value.into_owned()))
        })
        .take(MAX_FILTER_METADATA + 1)
        .collect();
    if metadata.len() > MAX_FILTER_METADATA {
        return Err(ApiError::InvalidParameter(format!(
            "at most {MAX_FILTER_METADATA} `meta.KEY` parameters"
        )));
    }
    for (k, v) in &metadata {
        if k.is_empty() || k.len() > MAX_NAME_LEN || v.len() > MAX_FILTER_VALUE_BYTES {
            return Err(ApiError::InvalidParameter(format!(
                "`meta.KEY=VALUE`: KEY must be 1 to {MAX_NAME_LEN} bytes and VALUE at most \
                 {MAX_FILTER_VALUE_BYTES}"
            )));
        }
    }
    Ok(HitFilter { labels: check_labels(labels)?, metadata, ..HitFilter::default() })
}

/// Most `meta.KEY=VALUE` filter parameters of one request.
const MAX_FILTER_METADATA: usize = 16;
/// Longest `meta.KEY=VALUE` value, bytes.
const MAX_FILTER_VALUE_BYTES: usize = 1024;

/// A label filter's labels: at most [`MAX_FILTER_LABELS`], none longer than a stored label
/// can be (422).
pub(crate) fn check_labels(labels: Vec<String>) -> Result<Vec<String>, ApiError> {
    if labels.len() > MAX_FILTER_LABELS {
        return Err(ApiError::InvalidParameter(format!(
            "at most {MAX_FILTER_LABELS} `label` parameters"
        )));
    }
    labels.into_iter().map(|l| Ok(check_text("label", Some(l))?.unwrap_or_default())).collect()
}

/// Default page size of the list endpoints (`GET /v1/shapes`, `GET /v1/jobs`).
const DEFAULT_PAGE: usize = 50;
/// Largest page of the list endpoints.
const MAX_PAGE: usize = 500;

/// A list endpoint's `limit` (default [`DEFAULT_PAGE`]), or 422 outside `1..=MAX_PAGE`.
pub(crate) fn page_limit(limit: Option<usize>) -> Result<usize, ApiError> {
    let limit = limit.unwrap_or(DEFAULT_PAGE);
    if limit == 0 || limit > MAX_PAGE {
        return Err(ApiError::InvalidParameter(format!(
            "`limit` must be between 1 and {MAX_PAGE}"
        )));
    }
    Ok(limit)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What hyper does to a handler whose client closes the connection, and the timeout
    /// layer to one that runs too long: drop its future while its search waits in line. The
    /// search then finds its caller gone.
    #[tokio::test]
    async fn a_dropped_request_loses_the_interest_of_its_search() {
        let (seen_tx, seen_rx) = std::sync::mpsc::channel();
        let (go_tx, go_rx) = std::sync::mpsc::channel::<()>();
        let handler = async move {
            let (filter, _waited) = while_waited(HitFilter::default());
            blocking(move || {
                assert!(!filter.interest.is_lost(), "wanted while the request lives");
                go_rx.recv().ok();
                seen_tx.send(filter.interest.is_lost()).ok();
                Ok(())
            })
            .await
        };
        let dropped = tokio::time::timeout(std::time::Duration::from_millis(50), handler).await;
        assert!(dropped.is_err(), "the work was still waiting");
        go_tx.send(()).unwrap();
        assert!(seen_rx.recv().unwrap(), "the search saw its caller gone");
    }

    #[test]
    fn format_hint_precedence() {
        assert_eq!(
            format_hint(Some("off"), Some("model/stl"), Some("a.obj")).unwrap(),
            Some(Format::Off)
        );
        assert!(matches!(
            format_hint(Some("xyz"), None, None),
            Err(ApiError::UnsupportedFormat(_))
        ));
        assert_eq!(
            format_hint(None, Some("application/octet-stream"), Some("a.stl")).unwrap(),
            Some(Format::Stl)
        );
        assert_eq!(format_hint(None, None, None).unwrap(), None);
        assert!(matches!(
            format_hint(None, Some("image/png"), None),
            Err(ApiError::UnsupportedFormat(_))
        ));
    }

    #[test]
    fn metadata_must_be_an_object() {
        assert!(parse_metadata(Some("{\"a\": 1}")).unwrap().contains_key("a"));
        assert!(parse_metadata(None).unwrap().is_empty());
        assert!(matches!(parse_metadata(Some("[1]")), Err(ApiError::InvalidParameter(_))));
        assert!(matches!(parse_metadata(Some("{")), Err(ApiError::InvalidParameter(_))));
    }
}

/// The collection a request is scoped to: the `{collection}` segment of the
/// `/v1/collections/{collection}/...` routes, `default` on the routes without one (`/v1/shapes`,
/// `/v1/search`), so one handler serves both. Whether it exists is the engine's to say (404).
#[derive(Debug, Clone)]
pub(crate) struct Collection(pub(crate) String);

impl<S: Send + Sync> axum::extract::FromRequestParts<S> for Collection {
    type Rejection = std::convert::Infallible;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        state: &S,
    ) -> Result<Self, Self::Rejection> {
        let params = axum::extract::RawPathParams::from_request_parts(parts, state).await;
        let named = params
            .ok()
            .and_then(|p| p.iter().find(|(k, _)| *k == "collection").map(|(_, v)| v.to_owned()));
        Ok(Collection(named.unwrap_or_else(|| tdsearch_store::DEFAULT_COLLECTION.to_owned())))
    }
}
