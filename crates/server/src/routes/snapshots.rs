//! `/v1/snapshots`: consistent snapshots of the running service (records, descriptors, jobs,
//! mesh files) in one file each, to download and restore with `tdsearch restore`. Admin only.
//!
//! A snapshot is written in the background to `NAME.tdsnap.partial` in `store.snapshot_dir`,
//! fsynced, and renamed to `NAME.tdsnap` when complete; a failure leaves `NAME.failed` with the
//! reason. The directory is the state: a restart forgets nothing (a `.partial` left by a
//! crash is reported as failed).

use std::path::{Path, PathBuf};

use axum::body::Body;
use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::error::{ApiError, ApiPath, ErrorBody};
use crate::routes::extract::blocking;
use crate::state::AppState;

/// The routes of this module.
pub(crate) fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(create_snapshot, list_snapshots))
        .routes(routes!(download_snapshot, delete_snapshot))
}

/// Where a snapshot is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum SnapshotState {
    /// Being written.
    Writing,
    /// Complete: it can be downloaded.
    Ready,
    /// It could not be written (`reason`).
    Failed,
}

/// A snapshot.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct SnapshotView {
    /// Its name (`GET /v1/snapshots/{name}`).
    pub name: String,
    /// `writing`, `ready` or `failed`.
    pub state: SnapshotState,
    /// Size of the file so far.
    pub bytes: u64,
    /// Why it failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// The snapshots, newest first.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct SnapshotList {
    /// The snapshots.
    pub items: Vec<SnapshotView>,
}

const READY: &str = ".tdsnap";
const PARTIAL: &str = ".tdsnap.partial";
const FAILED: &str = ".failed";

/// Names are made here (`snapshot-<ms since epoch>-<8 hex>`); anything else names none, so a
/// path can never leave the directory.
fn valid_name(name: &str) -> bool {
    name.len() <= 64
        && name.starts_with("snapshot-")
        && name.bytes().all(|b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'-')
}

fn view(dir: &Path, name: &str, in_progress: bool) -> Option<SnapshotView> {
    let size = |p: PathBuf| std::fs::metadata(p).map(|m| m.len()).ok();
    if let Some(bytes) = size(dir.join(format!("{name}{READY}"))) {
        return Some(SnapshotView {
            name: name.into(),
            state: SnapshotState::Ready,
            bytes,
            reason: None,
        });
    }
    if let Ok(reason) = std::fs::read_to_string(dir.join(format!("{name}{FAILED}"))) {
        return Some(SnapshotView {
            name: name.into(),
            state: SnapshotState::Failed,
            bytes: 0,
            reason: Some(reason),
        });
    }
    let bytes = size(dir.join(format!("{name}{PARTIAL}")))?;
    Some(if in_progress {
        SnapshotView { name: name.into(), state: SnapshotState::Writing, bytes, reason: None }
    } else {
        SnapshotView {
            name: name.into(),
            state: SnapshotState::Failed,
            bytes,
            reason: Some("the service stopped while writing it".into()),
        }
    })
}

fn write_snapshot(state: &AppState, dir: &Path, name: &str) -> Result<u64, String> {
    let partial = dir.join(format!("{name}{PARTIAL}"));
    let file = std::fs::File::create(&partial).map_err(|e| format!("creating the file: {e}"))?;
    let mut w = std::io::BufWriter::with_capacity(1 << 20, file);
    let info = state.engine().store().snapshot(&mut w).map_err(|e| e.to_string())?;
    let file = w.into_inner().map_err(|e| format!("writing: {e}"))?;
    file.sync_all().map_err(|e| format!("fsync: {e}"))?;
    std::fs::rename(&partial, dir.join(format!("{name}{READY}")))
        .map_err(|e| format!("renaming: {e}"))?;
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
    Ok(info.shapes)
}

/// Start a snapshot of the whole service (records, descriptors, jobs, mesh files): `202` with
/// its name; poll `GET /v1/snapshots` until it is `ready`, then download it. Writes wait while
/// the records are copied (reads never do); deletes wait until the mesh files are copied.
#[utoipa::path(
    post, path = "/v1/snapshots", tag = "operations",
    responses((status = 202, description = "Being written", body = SnapshotView),
        (status = 507, description = "Too little free disk space", body = ErrorBody))
)]
pub(crate) async fn create_snapshot(State(state): State<AppState>) -> Result<Response, ApiError> {
    let s = state.clone();
    if let (false, free) = blocking(move || Ok(s.disk_ok())).await? {
        return Err(ApiError::InsufficientStorage(format!(
            "the server's disk is nearly full ({} bytes free): no snapshot was started",
            free.unwrap_or(0)
        )));
    }
    let dir = state.config().snapshot_dir();
    let stamp = tdsearch_store::now_ms();
    let nonce = tdsearch_store::ShapeId::random().to_string();
    let name = format!("snapshot-{stamp}-{}", &nonce[..8]);
    {
        let dir = dir.clone();
        let name = name.clone();
        blocking(move || {
            std::fs::create_dir_all(&dir).map_err(ApiError::internal)?;
            std::fs::File::create(dir.join(format!("{name}{PARTIAL}")))
                .map_err(ApiError::internal)?;
            Ok(())
        })
        .await?;
    }
    state.snapshots_in_progress(|set| set.insert(name.clone()));
    let (s, d, n) = (state.clone(), dir, name.clone());
    tokio::task::spawn_blocking(move || {
        let outcome = write_snapshot(&s, &d, &n);
        match &outcome {
            Ok(shapes) => tracing::info!(snapshot = %n, shapes, "snapshot written"),
            Err(why) => {
                tracing::error!(snapshot = %n, error = %why, "snapshot failed");
                let _ = std::fs::remove_file(d.join(format!("{n}{PARTIAL}")));
                let _ = std::fs::write(d.join(format!("{n}{FAILED}")), why);
            }
        }
        s.snapshots_in_progress(|set| set.remove(&n));
    });
    let body =
        SnapshotView { name: name.clone(), state: SnapshotState::Writing, bytes: 0, reason: None };
    let location = state.url(&format!("/v1/snapshots/{name}"));
    Ok((StatusCode::ACCEPTED, [(header::LOCATION, location)], Json(body)).into_response())
}

/// The snapshots in `store.snapshot_dir`, newest first.
#[utoipa::path(
    get, path = "/v1/snapshots", tag = "operations",
    responses((status = 200, body = SnapshotList))
)]
pub(crate) async fn list_snapshots(
    State(state): State<AppState>,
) -> Result<Json<SnapshotList>, ApiError> {
    let dir = state.config().snapshot_dir();
    blocking(move || {
        let mut names: Vec<String> = match std::fs::read_dir(&dir) {
            Ok(entries) => entries
                .flatten()
                .filter_map(|e| e.file_name().into_string().ok())
                .filter_map(|f| {
                    [PARTIAL, READY, FAILED]
                        .iter()
                        .find_map(|suffix| f.strip_suffix(suffix).map(String::from))
                })
                .filter(|n| valid_name(n))
                .collect(),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
            Err(e) => return Err(ApiError::internal(e)),
        };
        names.sort_unstable_by(|a, b| b.cmp(a));
        names.dedup();
        let items = names
            .iter()
            .filter_map(|n| view(&dir, n, state.snapshots_in_progress(|s| s.contains(n))))
            .collect();
        Ok(Json(SnapshotList { items }))
    })
    .await
}

/// Download a ready snapshot (one file; restore it with `tdsearch restore FILE --data DIR`).
/// `409` while it is being written, or if it failed.
#[utoipa::path(
    get, path = "/v1/snapshots/{name}", tag = "operations",
    params(("name" = String, Path, description = "Snapshot name")),
    responses((status = 200, description = "The snapshot file", content_type = "application/octet-stream", body = Vec<u8>),
        (status = 404, body = ErrorBody),
        (status = 409, description = "Being written, or failed", body = ErrorBody))
)]
pub(crate) async fn download_snapshot(
    State(state): State<AppState>,
    ApiPath(name): ApiPath<String>,
) -> Result<Response, ApiError> {
    let dir = state.config().snapshot_dir();
    let v = {
        let (dir, name, state) = (dir.clone(), name.clone(), state.clone());
        blocking(move || {
            Ok(valid_name(&name)
                .then(|| view(&dir, &name, state.snapshots_in_progress(|s| s.contains(&name))))
                .flatten())
        })
        .await?
    };
    let v = v.ok_or_else(|| ApiError::NotFound("no such snapshot".into()))?;
    match v.state {
        SnapshotState::Ready => {}
        SnapshotState::Writing => {
            return Err(ApiError::Conflict(format!("snapshot `{name}` is still being written")))
        }
        SnapshotState::Failed => {
            return Err(ApiError::Conflict(format!(
                "snapshot `{name}` failed: {}",
                v.reason.unwrap_or_default()
            )))
        }
    }
    let file = tokio::fs::File::open(dir.join(format!("{name}{READY}")))
        .await
        .map_err(ApiError::internal)?;
    let body = Body::from_stream(tokio_util::io::ReaderStream::with_capacity(file, 1 << 16));
    Ok((
        [
            (header::CONTENT_TYPE, "application/octet-stream".to_string()),
            (header::CONTENT_LENGTH, v.bytes.to_string()),
            (header::CONTENT_DISPOSITION, format!("attachment; filename=\"{name}{READY}\"")),
        ],
        body,
    )
        .into_response())
}

/// Delete a snapshot (its file, or its failure note). `409` while it is being written.
#[utoipa::path(
    delete, path = "/v1/snapshots/{name}", tag = "operations",
    params(("name" = String, Path, description = "Snapshot name")),
    responses((status = 204), (status = 404, body = ErrorBody),
        (status = 409, description = "Being written", body = ErrorBody))
)]
pub(crate) async fn delete_snapshot(
    State(state): State<AppState>,
    ApiPath(name): ApiPath<String>,
) -> Result<StatusCode, ApiError> {
    let dir = state.config().snapshot_dir();
    blocking(move || {
        if !valid_name(&name) {
            return Err(ApiError::NotFound("no such snapshot".into()));
        }
        if state.snapshots_in_progress(|s| s.contains(&name)) {
            return Err(ApiError::Conflict(format!("snapshot `{name}` is being written")));
        }
        let mut found = false;
        for suffix in [READY, FAILED, PARTIAL] {
            match std::fs::remove_file(dir.join(format!("{name}{suffix}"))) {
                Ok(()) => found = true,
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(ApiError::internal(e)),
            }
        }
        if found {
            Ok(StatusCode::NO_CONTENT)
        } else {
            Err(ApiError::NotFound("no such snapshot".into()))
        }
    })
    .await
}
