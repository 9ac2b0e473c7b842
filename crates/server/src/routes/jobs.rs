//! `GET /v1/jobs/{id}`.

use axum::extract::State;
use axum::Json;
use tdsearch_queue::JobId;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::dto::{job_status_of, JobView};
use crate::error::{ApiError, ApiPath, ErrorBody};
use crate::routes::extract::blocking;
use crate::state::AppState;

/// The routes of this module.
pub(crate) fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(get_job))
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
    let job_id: JobId = id.parse().map_err(|_| {
        ApiError::NotFound(format!("no job `{}`", id.chars().take(64).collect::<String>()))
    })?;
    let engine = state.engine().clone();
    blocking(move || {
        let job = engine
            .queue()
            .job(job_id)
            .map_err(ApiError::internal)?
            .ok_or_else(|| ApiError::NotFound(format!("no job `{job_id}`")))?;
        let (state, reason) = job_status_of(&engine, job.shape_id, &job.state);
        Ok(Json(JobView {
            id: job.id.to_string(),
            shape_id: job.shape_id.to_string(),
            descriptor_id: job.descriptor_id,
            state,
            reason,
            attempts: job.attempts,
            created_at_ms: job.created_at_ms,
            finished_at_ms: job.finished_at_ms,
        }))
    })
    .await
}
