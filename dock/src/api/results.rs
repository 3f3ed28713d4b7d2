//! A processed run's results: the files its semantic job wrote under `DIR/runs/<run id>/`,
//! served as they are (the job writes them atomically, so a reader never sees half a file).

use std::sync::Arc;

use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};

use super::error::ApiError;
use super::frames::parse_id;
use super::AppState;
use crate::jobs::semantic::run_dir;

async fn serve_file(
    s: &AppState,
    raw: &str,
    name: &'static str,
    content_type: &'static str,
) -> Result<Response, ApiError> {
    let id = parse_id(raw, "run")?;
    s.db.call(move |c| super::views::query_run(c, id).map(drop))
        .await?;
    let path = run_dir(&s.data_dir, id).join(name);
    match tokio::fs::read(&path).await {
        Ok(bytes) => Ok(([(header::CONTENT_TYPE, content_type)], bytes).into_response()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(ApiError::new(
            axum::http::StatusCode::NOT_FOUND,
            "not_processed",
            format!("run {id} has no {name} yet (see its status)"),
        )),
        Err(e) => Err(e.into()),
    }
}

/// The run's semantic map (`semantic::SemanticMap`, docs/dock-processing.md).
#[utoipa::path(get, path = "/api/v1/runs/{id}/semantic", tag = "results",
    params(("id" = i64, Path, description = "Run id")),
    responses(
        (status = 200, description = "semantic.json: sides, department sections, objects with evidence", content_type = "application/json"),
        (status = 404, description = "No such run, or not processed yet", body = shared::upload::ErrorBody),
    ))]
pub async fn semantic(
    State(s): State<Arc<AppState>>,
    Path(raw): Path<String>,
) -> Result<Response, ApiError> {
    serve_file(&s, &raw, "semantic.json", "application/json").await
}

/// One row per department section (store, run, shelf, side, department, start_m, end_m, length_m).
#[utoipa::path(get, path = "/api/v1/runs/{id}/sections.csv", tag = "results",
    params(("id" = i64, Path, description = "Run id")),
    responses(
        (status = 200, description = "sections.csv", content_type = "text/csv"),
        (status = 404, description = "No such run, or not processed yet", body = shared::upload::ErrorBody),
    ))]
pub async fn sections_csv(
    State(s): State<Arc<AppState>>,
    Path(raw): Path<String>,
) -> Result<Response, ApiError> {
    serve_file(&s, &raw, "sections.csv", "text/csv; charset=utf-8").await
}

/// The store map with each shelf side coloured by department and a legend of lengths.
#[utoipa::path(get, path = "/api/v1/runs/{id}/semantic_map.png", tag = "results",
    params(("id" = i64, Path, description = "Run id")),
    responses(
        (status = 200, description = "semantic_map.png", content_type = "image/png"),
        (status = 404, description = "No such run, or not processed yet", body = shared::upload::ErrorBody),
    ))]
pub async fn semantic_map_png(
    State(s): State<Arc<AppState>>,
    Path(raw): Path<String>,
) -> Result<Response, ApiError> {
    serve_file(&s, &raw, "semantic_map.png", "image/png").await
}
