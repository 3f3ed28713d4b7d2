//! The dock's HTTP API: the upload protocol and JSON views of robots, runs, segments, frames and
//! jobs.

pub mod error;
pub mod frames;
pub mod reports;
pub mod results;
pub mod views;

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use axum::http::HeaderMap;
use axum::routing::{get, post};
use axum::Router;

use crate::auth::{self, Robot};
use crate::db::Db;
use crate::upload::routes;
use error::ApiError;

/// Limits on what clients may send.
#[derive(Debug, Clone)]
pub struct Limits {
    pub max_segment_bytes: u64,
    pub max_chunk_bytes: u64,
    /// Longest wait for the next piece of a request body.
    pub idle_timeout: Duration,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_segment_bytes: 4 << 30,
            max_chunk_bytes: 16 << 20,
            idle_timeout: Duration::from_secs(30),
        }
    }
}

/// What the handlers share.
pub struct AppState {
    pub db: Db,
    pub data_dir: PathBuf,
    pub limits: Limits,
    /// Attempts of the jobs the API queues.
    pub max_attempts: u32,
    locks: Mutex<HashMap<i64, Arc<tokio::sync::Mutex<()>>>>,
}

impl AppState {
    pub fn new(db: Db, data_dir: PathBuf, limits: Limits, max_attempts: u32) -> Self {
        Self {
            db,
            data_dir,
            limits,
            max_attempts,
            locks: Mutex::new(HashMap::new()),
        }
    }

    pub(crate) fn upload_lock(&self, id: i64) -> Arc<tokio::sync::Mutex<()>> {
        match self.locks.lock() {
            Ok(mut m) => m.entry(id).or_default().clone(),
            // A poisoned map still serialises nothing wrongly: hand out a private lock.
            Err(_) => Arc::new(tokio::sync::Mutex::new(())),
        }
    }

    pub(crate) fn release_upload_lock(&self, id: i64) {
        if let Ok(mut m) = self.locks.lock() {
            m.remove(&id);
        }
    }
}

/// The robot behind the request's bearer token.
pub async fn authenticate(state: &AppState, headers: &HeaderMap) -> Result<Robot, ApiError> {
    let token = headers
        .get(axum::http::header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .map(|t| t.trim().to_string())
        .ok_or_else(ApiError::unauthorized)?;
    state
        .db
        .call(move |c| auth::authenticate(c, &token).map_err(ApiError::from))
        .await?
        .ok_or_else(ApiError::unauthorized)
}

/// All routes.
pub fn router(state: Arc<AppState>) -> Router {
    Router::new()
        .route("/api/v1/uploads", post(routes::create))
        .route(
            "/api/v1/uploads/{id}",
            get(routes::status)
                .head(routes::offset)
                .patch(routes::append),
        )
        .route("/api/v1/robots", get(views::robots))
        .route("/api/v1/robots/self/reports", post(reports::create))
        .route("/api/v1/reports", get(reports::list))
        .route("/api/v1/runs", get(views::runs))
        .route("/api/v1/runs/{id}", get(views::run))
        .route("/api/v1/runs/{id}/semantic", get(results::semantic))
        .route("/api/v1/runs/{id}/sections.csv", get(results::sections_csv))
        .route(
            "/api/v1/runs/{id}/semantic_map.png",
            get(results::semantic_map_png),
        )
        .route("/api/v1/runs/{id}/segments", get(views::run_segments))
        .route("/api/v1/runs/{id}/frames", get(frames::run_frames))
        .route("/api/v1/frames/{id}/image", get(frames::frame_image))
        .route("/api/v1/segments", get(views::segments))
        .route("/api/v1/jobs", get(views::jobs))
        .route("/api/v1/jobs/{id}", get(views::job))
        .route("/api/v1/openapi.json", get(crate::openapi::serve))
        // C4 (viewer): the web viewer's pages, images and changes.
        .merge(crate::web::routes())
        .with_state(state)
}
