//! `GET /v1/jobs`, `GET /v1/jobs/{id}`, `POST /v1/jobs/{id}/cancel` and `POST /v1/reindex`.

use axum::extract::State;
use axum::Json;
use tdsearch_queue::JobId;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::dto::{job_status_of, JobList, JobListQuery, JobView};
use crate::error::{ApiError, ApiPath, ApiQuery, ErrorBody};
use crate::routes::extract::{blocking, page_limit};
use crate::state::AppState;

/// The routes of this module.
pub(crate) fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new()
        .routes(routes!(get_job))
        .routes(routes!(list_jobs))
        .routes(routes!(cancel_job))
        .routes(routes!(reindex))
}

/// What `POST /v1/reindex` did.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize, utoipa::ToSchema)]
pub struct Reindexed {
    /// The descriptor every shape is now (to be) described with: the service's configured one.
    pub descriptor_id: String,
    /// Jobs queued (shapes without a descriptor under it); 0 when every shape has one.
    pub queued: usize,
    /// Shapes stored.
    pub shapes: usize,
}

/// Describe every stored shape with the service's configured descriptor, without stopping
/// it (what `tdsearch reindex` does to a stopped service's data directory): after the
/// configured `descriptor.spec` changed, shapes uploaded before keep their old descriptor
/// until this runs. A shape that has a descriptor under the configured id becomes ready under
/// it; every other gets a job (`202`, with how many; the queue's depth, `/readyz`, shows the
/// progress, and `/readyz` is 503 while the depth is at `workers.max_queue_depth`). A shape
/// waiting for its new descriptor is `queued` and its `/similar` answers `409`; searches see
/// each one as its job completes. Descriptors under other ids are kept. Admin only.
#[utoipa::path(
    post, path = "/v1/reindex", tag = "operations",
    responses((status = 202, description = "Every shape without a descriptor under the configured id is queued", body = Reindexed),
        (status = 507, description = "Too little free disk space", body = ErrorBody))
)]
pub(crate) async fn reindex(
    State(state): State<AppState>,
) -> Result<(axum::http::StatusCode, Json<Reindexed>), ApiError> {
    let engine = state.engine().clone();
    let e = engine.clone();
    let queued = blocking(move || Ok(e.reindex()?)).await?;
    engine.store().flush_async().await.map_err(ApiError::from)?;
    let shapes = engine.store().shape_count().map_err(ApiError::from)?;
    let descriptor_id = engine.spec_id().to_owned();
    Ok((axum::http::StatusCode::ACCEPTED, Json(Reindexed { descriptor_id, queued, shapes })))
}

/// Most jobs one `GET /v1/jobs?status=` looks at: a rare status costs bounded work per page;
/// the answer's `next` resumes the scan.
const MAX_SCAN: usize = 10_000;

/// Jobs in submission order, a page at a time (`next` is the cursor), optionally only those in
/// one state. A status filter looks at up to 10,000 jobs per request: a page can then be short
/// (or empty) with a `next` to continue from.
#[utoipa::path(
    get, path = "/v1/jobs", tag = "jobs", params(JobListQuery),
    responses((status = 200, body = JobList), (status = 422, body = ErrorBody))
)]
pub(crate) async fn list_jobs(
    State(state): State<AppState>,
    ApiQuery(q): ApiQuery<JobListQuery>,
) -> Result<Json<JobList>, ApiError> {
    let limit = page_limit(q.limit)?;
    let mut after = match q.after.as_deref().filter(|a| !a.is_empty()) {
        None => None,
        Some(a) => Some(a.parse::<JobId>().map_err(|_| {
            ApiError::InvalidParameter(format!(
                "`after` is not a job id: `{}`",
                a.chars().take(64).collect::<String>()
            ))
        })?),
    };
    let engine = state.engine().clone();
    blocking(move || {
        let mut items = Vec::new();
        let mut scanned = 0;
        let mut exhausted = false;
        while items.len() < limit && scanned < MAX_SCAN {
            let batch = limit.max(256).min(MAX_SCAN - scanned);
            let jobs = engine.queue().jobs(after, batch).map_err(ApiError::from)?;
            exhausted = jobs.len() < batch;
            for job in jobs {
                scanned += 1;
                after = Some(job.id);
                let view = view_of(&engine, job);
                if q.status.is_some_and(|want| want != view.state) {
                    continue;
                }
                items.push(view);
                if items.len() == limit {
                    break;
                }
            }
            if exhausted {
                break;
            }
        }
        let next =
            (!exhausted || items.len() == limit).then(|| after.map(|a| a.to_string())).flatten();
        Ok(Json(JobList { items, next }))
    })
    .await
}

/// The wire view of a job record.
pub(crate) fn view_of(engine: &tdsearch_engine::Engine, job: tdsearch_queue::JobRecord) -> JobView {
    let (state, reason) = job_status_of(engine, job.shape_id, &job.state);
    JobView {
        id: job.id.to_string(),
        shape_id: job.shape_id.to_string(),
        descriptor_id: job.descriptor_id,
        state,
        reason,
        attempts: job.attempts,
        created_at_ms: job.created_at_ms,
        finished_at_ms: job.finished_at_ms,
    }
}

/// A descriptor job: `pending`, `running`, `done` or `failed` with the reason.
#[utoipa::path(
    get, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, body = JobView), (status = 404, body = ErrorBody))
)]
pub(crate) async fn get_job(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Json<JobView>, ApiError> {
    let job_id = job_id_of(&id)?;
    let engine = state.engine().clone();
    blocking(move || {
        let job = engine
            .queue()
            .job(job_id)
            .map_err(ApiError::from)?
            .ok_or_else(|| ApiError::NotFound(format!("no job `{job_id}`")))?;
        Ok(Json(view_of(&engine, job)))
    })
    .await
}

/// Cancel a pending job: it ends `failed` with the reason "cancelled by a client", and so
/// does its shape, which `POST /v1/shapes/{id}/retry` can queue again. A job a worker is
/// computing, or one that has finished, answers `409`.
#[utoipa::path(
    post, path = "/v1/jobs/{id}/cancel", tag = "jobs",
    params(("id" = String, Path, description = "Job id")),
    security((), ("bearer" = []), ("api_key" = [])),
    responses((status = 200, description = "Cancelled", body = JobView),
        (status = 401, body = ErrorBody), (status = 403, body = ErrorBody),
        (status = 404, body = ErrorBody),
        (status = 409, description = "Running or finished", body = ErrorBody))
)]
pub(crate) async fn cancel_job(
    State(state): State<AppState>,
    ApiPath(id): ApiPath<String>,
) -> Result<Json<JobView>, ApiError> {
    let job_id = job_id_of(&id)?;
    let engine = state.engine().clone();
    let job = {
        let e = engine.clone();
        blocking(move || Ok(e.cancel_job(job_id)?)).await?
    };
    engine.store().flush_async().await.map_err(ApiError::from)?;
    Ok(Json(view_of(&engine, job)))
}

/// A job id from the path; anything else is no job (404).
fn job_id_of(id: &str) -> Result<JobId, ApiError> {
    id.parse().map_err(|_| {
        ApiError::NotFound(format!("no job `{}`", id.chars().take(64).collect::<String>()))
    })
}
