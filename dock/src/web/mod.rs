//! The semantic-map web viewer (paper V-B, Figs. 17–18): the runs of each store, and per run the
//! store map with its department sections, their products and the changes since the store's
//! previous processed run. Server-rendered HTML with one small script and style sheet compiled
//! in, so it works on a store network without internet.

pub mod images;
pub mod page;
pub mod results;

use std::sync::Arc;

use axum::extract::{Path, State};
use axum::http::header::{CACHE_CONTROL, CONTENT_DISPOSITION, CONTENT_TYPE};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use semantic::changes::{changes_csv, compare, ChangeTolerances, Changes};
use serde::Serialize;

use crate::api::error::ApiError;
use crate::api::frames::parse_id;
use crate::api::{views, AppState};
use results::RunRow;

const SCRIPT: &str = include_str!("viewer.js");
const STYLE: &str = include_str!("viewer.css");

/// The viewer's routes (pages, assets, images and the changes API).
pub fn routes() -> Router<Arc<AppState>> {
    Router::new()
        .route("/", get(index))
        .route("/runs/{id}", get(run))
        .route("/viewer/viewer.js", get(script))
        .route("/viewer/viewer.css", get(style))
        .route(
            "/api/v1/runs/{id}/store_map.png",
            get(images::store_map_png),
        )
        .route("/api/v1/frames/{id}/crop", get(images::crop))
        .route("/api/v1/runs/{id}/changes", get(changes_json))
        .route("/api/v1/runs/{id}/changes.csv", get(changes_csv_route))
}

async fn script() -> Response {
    (
        [
            (CONTENT_TYPE, "text/javascript; charset=utf-8"),
            (CACHE_CONTROL, "no-cache"),
        ],
        SCRIPT,
    )
        .into_response()
}

async fn style() -> Response {
    (
        [
            (CONTENT_TYPE, "text/css; charset=utf-8"),
            (CACHE_CONTROL, "no-cache"),
        ],
        STYLE,
    )
        .into_response()
}

/// Off the async threads: reading results means file I/O and JSON parsing.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, ApiError> + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| ApiError::internal(format!("viewer task: {e}")))?
}

async fn index(State(s): State<Arc<AppState>>) -> Result<Html<String>, ApiError> {
    // The runs view as the API serves it, so fields it gains (store, status, jobs) show here.
    let Json(items) = views::runs(State(s.clone())).await?;
    let items =
        serde_json::to_value(&items).map_err(|e| ApiError::internal(format!("runs view: {e}")))?;
    let rows = s.db.call(|c| results::all_runs(c)).await?;
    let data_dir = s.data_dir.clone();
    blocking(move || {
        let list: Vec<page::ListedRun> = items
            .as_array()
            .map(|a| a.as_slice())
            .unwrap_or_default()
            .iter()
            .map(|item| {
                let id = item.get("id").and_then(serde_json::Value::as_i64);
                let semantic_store =
                    rows.iter().find(|r| Some(r.id) == id).and_then(
                        |r| match results::load_semantic(&data_dir, r) {
                            Ok(m) => m.map(|m| m.store),
                            Err(_) => None,
                        },
                    );
                page::ListedRun {
                    item: item.clone(),
                    semantic_store,
                }
            })
            .collect();
        Ok(Html(page::index_page(&list)))
    })
    .await
}

async fn run_and_all(s: &AppState, raw: &str) -> Result<(RunRow, Vec<RunRow>), ApiError> {
    let id = parse_id(raw, "run")?;
    s.db.call(move |c| {
        let run = results::run_row(c, id)?.ok_or_else(|| ApiError::not_found("run"))?;
        Ok((run, results::all_runs(c)?))
    })
    .await
}

/// The run's semantic map and, when there is one, the previous processed run's changes.
fn with_changes(
    data_dir: &std::path::Path,
    run: &RunRow,
    all: &[RunRow],
) -> Result<(semantic::SemanticMap, Option<(RunRow, Changes)>), ApiError> {
    let map = results::load_semantic(data_dir, run)?
        .ok_or_else(|| ApiError::not_found("semantic map of this run (not processed yet)"))?;
    let changes = match results::previous_processed(data_dir, all, run, &map.store) {
        Some((prev, before)) => {
            let c = compare(&before, &map, &ChangeTolerances::default())
                .map_err(|e| ApiError::internal(format!("changes: {e}")))?;
            Some((prev, c))
        }
        None => None,
    };
    Ok((map, changes))
}

async fn run(
    State(s): State<Arc<AppState>>,
    Path(raw): Path<String>,
) -> Result<Response, ApiError> {
    let (run, all) = run_and_all(&s, &raw).await?;
    let id = run.id;
    let path = s.db.call(move |c| results::driven_path(c, id)).await?;
    let data_dir = s.data_dir.clone();
    let html = blocking(move || {
        let (map, changes) = with_changes(&data_dir, &run, &all)?;
        let store_map = results::store_map(&data_dir, &map.store);
        let products = results::product_names(&data_dir, &map.store);
        page::run_page(&page::RunPage {
            run: &run,
            map: &map,
            store_map: store_map.as_ref(),
            path: &path,
            products: &products,
            changes: changes.as_ref().map(|(r, c)| (r, c)),
        })
        .map_err(|e| ApiError::internal(format!("run page: {e}")))
    })
    .await?;
    Ok(Html(html).into_response())
}

/// The changes of a run against the previous processed run of its store.
#[derive(Debug, Serialize)]
pub struct RunChanges {
    pub run_id: i64,
    pub previous_run_id: i64,
    #[serde(flatten)]
    pub changes: Changes,
}

async fn run_changes(s: &AppState, raw: &str) -> Result<RunChanges, ApiError> {
    let (run, all) = run_and_all(s, raw).await?;
    let data_dir = s.data_dir.clone();
    blocking(move || {
        let (map, changes) = with_changes(&data_dir, &run, &all)?;
        let (prev, changes) = changes.ok_or_else(|| {
            ApiError::not_found(&format!(
                "earlier processed run of store {:?} to compare with",
                map.store
            ))
        })?;
        Ok(RunChanges {
            run_id: run.id,
            previous_run_id: prev.id,
            changes,
        })
    })
    .await
}

/// `GET /api/v1/runs/{id}/changes`.
#[utoipa::path(get, path = "/api/v1/runs/{id}/changes", tag = "results",
    params(("id" = i64, Path, description = "Run id")),
    responses(
        (status = 200, description = "What changed against the store's previous processed run: per side and store-wide, departments grown, shrunk, appeared, disappeared or moved (docs/viewer.md)", content_type = "application/json"),
        (status = 404, description = "No such run, not processed, or no earlier processed run of its store", body = shared::upload::ErrorBody),
    ))]
pub async fn changes_json(
    State(s): State<Arc<AppState>>,
    Path(raw): Path<String>,
) -> Result<Json<RunChanges>, ApiError> {
    Ok(Json(run_changes(&s, &raw).await?))
}

/// `GET /api/v1/runs/{id}/changes.csv`.
#[utoipa::path(get, path = "/api/v1/runs/{id}/changes.csv", tag = "results",
    params(("id" = i64, Path, description = "Run id")),
    responses(
        (status = 200, description = "The changes, one row per change", content_type = "text/csv"),
        (status = 404, description = "No such run, not processed, or no earlier processed run of its store", body = shared::upload::ErrorBody),
    ))]
pub async fn changes_csv_route(
    State(s): State<Arc<AppState>>,
    Path(raw): Path<String>,
) -> Result<Response, ApiError> {
    let c = run_changes(&s, &raw).await?;
    let disposition = format!("attachment; filename=\"changes-run-{}.csv\"", c.run_id);
    Ok((
        [
            (CONTENT_TYPE, "text/csv; charset=utf-8".to_string()),
            (CONTENT_DISPOSITION, disposition),
        ],
        changes_csv(&c.changes),
    )
        .into_response())
}
