//! `/v1/collections`: named sets of shapes, each described with its own descriptor (fixed at
//! creation), searched on their own. The `default` collection always exists: it holds the
//! shapes of the unscoped routes (`/v1/shapes`, `/v1/search`) and follows the configured
//! descriptor. The scoped routes (`/v1/collections/{collection}/shapes`, `.../search`,
//! `.../search/batch`) are the unscoped handlers with a [`Collection`] from the path; their
//! OpenAPI operations are derived from the unscoped ones ([`scoped_paths`]).

use axum::extract::State;
use axum::http::{header, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::post;
use axum::Json;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::dto::{CollectionList, CollectionView, NewCollection};
use crate::error::{ApiError, ApiJson, ApiPath, ErrorBody};
use crate::routes::extract::blocking;
use crate::state::AppState;

/// The routes of this module, the scoped shape and search routes included.
pub(crate) fn router() -> OpenApiRouter<AppState> {
    use crate::routes::{search, shapes};
    OpenApiRouter::new()
        .routes(routes!(list_collections, create_collection))
        .routes(routes!(get_collection, delete_collection))
        .route("/v1/collections/{collection}/shapes", post(shapes::upload).get(shapes::list_shapes))
        .route("/v1/collections/{collection}/search", post(search::search))
        .route("/v1/collections/{collection}/search/batch", post(search::search_batch))
}

/// The unscoped paths that have a scoped twin under `/v1/collections/{collection}`.
pub(crate) const SCOPED: [&str; 3] = ["/v1/shapes", "/v1/search", "/v1/search/batch"];

/// Adds to the document, for each path of [`SCOPED`], its twin under
/// `/v1/collections/{collection}`: the same operations with the `collection` path parameter,
/// a 404 for an unknown collection, their own operation ids and the `collections` tag.
pub(crate) fn scoped_paths(doc: &mut utoipa::openapi::OpenApi) {
    use utoipa::openapi::path::{ParameterBuilder, ParameterIn};
    use utoipa::openapi::{Object, Required, Type};
    for path in SCOPED {
        let Some(mut item) = doc.paths.paths.get(path).cloned() else { continue };
        for op in
            [&mut item.get, &mut item.post, &mut item.patch, &mut item.delete].into_iter().flatten()
        {
            let param = ParameterBuilder::new()
                .name("collection")
                .parameter_in(ParameterIn::Path)
                .required(Required::True)
                .description(Some("Collection name (`default` is the unscoped routes' own)"))
                .schema(Some(Object::with_type(Type::String)))
                .build();
            op.parameters.get_or_insert_with(Vec::new).insert(0, param);
            op.operation_id = op.operation_id.take().map(|id| format!("{id}_in_collection"));
            op.tags = Some(vec!["collections".to_owned()]);
            op.responses
                .responses
                .entry("404".into())
                .or_insert_with(|| crate::routes::openapi::error("No such collection").into());
        }
        doc.paths.paths.insert(format!("/v1/collections/{{collection}}{}", &path[3..]), item);
    }
}

/// Every collection, `default` first.
#[utoipa::path(
    get, path = "/v1/collections", tag = "collections",
    responses((status = 200, body = CollectionList))
)]
pub(crate) async fn list_collections(State(state): State<AppState>) -> Json<CollectionList> {
    let items = state.engine().collections().into_iter().map(Into::into).collect();
    Json(CollectionList { items })
}

/// Create a collection with its descriptor (admin). Its shapes are uploaded to
/// `POST /v1/collections/{collection}/shapes` and searched among themselves.
#[utoipa::path(
    post, path = "/v1/collections", tag = "collections",
    request_body(content = NewCollection, content_type = "application/json"),
    responses((status = 201, body = CollectionView), (status = 400, body = ErrorBody),
        (status = 409, body = ErrorBody), (status = 415, body = ErrorBody), (status = 422, body = ErrorBody))
)]
pub(crate) async fn create_collection(
    State(state): State<AppState>,
    ApiJson(body): ApiJson<NewCollection>,
) -> Result<Response, ApiError> {
    let engine = state.engine().clone();
    let created = blocking(move || {
        let descriptor = body.descriptor.unwrap_or_else(|| engine.spec_id().to_owned());
        let c = engine.create_collection(&body.name, &descriptor)?;
        engine.store().flush().map_err(ApiError::from)?;
        Ok(c)
    })
    .await?;
    let location = state.url(&format!("/v1/collections/{}", created.name));
    let view = CollectionView::from(created);
    Ok((StatusCode::CREATED, [(header::LOCATION, location)], Json(view)).into_response())
}

/// One collection.
#[utoipa::path(
    get, path = "/v1/collections/{collection}", tag = "collections",
    params(("collection" = String, Path, description = "Collection name")),
    responses((status = 200, body = CollectionView), (status = 404, body = ErrorBody))
)]
pub(crate) async fn get_collection(
    State(state): State<AppState>,
    ApiPath(name): ApiPath<String>,
) -> Result<Json<CollectionView>, ApiError> {
    Ok(Json(state.engine().collection(&name)?.into()))
}

/// Delete a collection and every shape in it (admin). `default` cannot be deleted (409).
/// Answered once the collection is gone (404 from then on, uploads into it refused, no search
/// returns its shapes); its shapes' records and mesh files are removed after the answer, on a
/// thread of their own (a collection of a million shapes takes minutes), and a collection of
/// the same name cannot be made until they are (409).
#[utoipa::path(
    delete, path = "/v1/collections/{collection}", tag = "collections",
    params(("collection" = String, Path, description = "Collection name")),
    responses((status = 204), (status = 404, body = ErrorBody), (status = 409, body = ErrorBody))
)]
pub(crate) async fn delete_collection(
    State(state): State<AppState>,
    ApiPath(name): ApiPath<String>,
) -> Result<StatusCode, ApiError> {
    let engine = state.engine().clone();
    blocking(move || {
        let deletion = engine.start_collection_delete(&name)?;
        engine.store().flush().map_err(ApiError::from)?;
        tracing::info!(collection = %name, shapes = deletion.shapes(), "collection deleted");
        deletion.finish_in_background().map_err(|e| ApiError::Internal(e.into()))?;
        Ok(StatusCode::NO_CONTENT)
    })
    .await
}
