//! Read-only JSON views. They carry no secrets (robots are listed without tokens) and are open to
//! the store LAN, like the dock's other operator pages.

use std::collections::BTreeMap;
use std::sync::Arc;

use axum::extract::{Path, Query, State};
use axum::Json;
use rusqlite::{Connection, OptionalExtension};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::error::ApiError;
use super::frames::parse_id;
use super::AppState;
use crate::auth::{self, RobotInfo};
use crate::jobs::semantic::SEMANTIC;

/// Jobs of one kind for one run, by state.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct JobCounts {
    pub pending: i64,
    pub running: i64,
    pub done: i64,
    pub dead: i64,
}

/// A robot's run.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct RunInfo {
    pub id: i64,
    pub robot: String,
    /// The run id of its log header.
    pub name: String,
    /// The store id of its log header (null until the first segment is ingested).
    pub store: Option<String>,
    /// receiving (segments still to come or to ingest), processing, processed or failed.
    pub status: String,
    /// Why the run failed: the first dead job's kind, id and last error.
    pub failure: Option<String>,
    pub created_ms: i64,
    /// Segments stored (complete and verified).
    pub segments: i64,
    /// Job counts per kind.
    pub jobs: BTreeMap<String, JobCounts>,
}

/// A stored segment.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct SegmentInfo {
    pub id: i64,
    pub robot: String,
    pub run: String,
    pub name: String,
    pub size: i64,
    pub sha256: String,
    pub stored_ms: i64,
}

/// A job of the queue.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct JobInfo {
    pub id: i64,
    pub kind: String,
    /// pending, running, done or dead.
    pub state: String,
    pub attempts: i64,
    pub max_attempts: i64,
    pub last_error: Option<String>,
    pub created_ms: i64,
    /// When a pending job may next run (after its backoff).
    pub run_after_ms: i64,
    pub finished_ms: Option<i64>,
}

/// Filter of the job list.
#[derive(Debug, Deserialize, IntoParams)]
pub struct JobFilter {
    /// Only jobs in this state.
    pub state: Option<String>,
    /// Only jobs of this kind.
    pub kind: Option<String>,
}

#[utoipa::path(get, path = "/api/v1/robots", tag = "views",
    responses((status = 200, body = Vec<RobotInfo>)))]
pub async fn robots(State(s): State<Arc<AppState>>) -> Result<Json<Vec<RobotInfo>>, ApiError> {
    Ok(Json(
        s.db.call(|c| auth::list_robots(c).map_err(ApiError::from))
            .await?,
    ))
}

/// A run's status from its segments and jobs: failed once any of its jobs died; processed when
/// its semantic job is done and nothing is left to run; processing once every segment up to the
/// log's end is ingested; receiving before.
fn status(complete: bool, jobs: &BTreeMap<String, JobCounts>) -> &'static str {
    let busy = jobs.values().any(|c| c.pending + c.running > 0);
    if jobs.values().any(|c| c.dead > 0) {
        "failed"
    } else if jobs.get(SEMANTIC).is_some_and(|c| c.done > 0) && !busy {
        "processed"
    } else if complete {
        "processing"
    } else {
        "receiving"
    }
}

fn query_runs(c: &Connection, only: Option<i64>) -> Result<Vec<RunInfo>, ApiError> {
    let mut st = c.prepare(
        "SELECT r.id, b.name, r.name, r.store, r.created_ms,
                (SELECT COUNT(*) FROM segments s WHERE s.run_id = r.id),
                r.last_segment_index IS NOT NULL AND r.last_segment_index + 1 =
                  (SELECT COUNT(DISTINCT log_index) FROM segments s
                    WHERE s.run_id = r.id AND s.log_index IS NOT NULL)
         FROM runs r JOIN robots b ON b.id = r.robot_id
         WHERE ?1 IS NULL OR r.id = ?1 ORDER BY r.id",
    )?;
    let rows = st.query_map([only], |r| {
        Ok((
            RunInfo {
                id: r.get(0)?,
                robot: r.get(1)?,
                name: r.get(2)?,
                store: r.get(3)?,
                status: String::new(),
                failure: None,
                created_ms: r.get(4)?,
                segments: r.get(5)?,
                jobs: BTreeMap::new(),
            },
            r.get::<_, bool>(6)?,
        ))
    })?;
    let mut runs = rows.collect::<Result<Vec<_>, _>>()?;
    let mut counts =
        c.prepare("SELECT kind, state, COUNT(*) FROM jobs WHERE run_id = ?1 GROUP BY kind, state")?;
    let mut dead = c.prepare(
        "SELECT kind, id, last_error FROM jobs WHERE run_id = ?1 AND state = 'dead'
         ORDER BY id LIMIT 1",
    )?;
    for (run, complete) in &mut runs {
        let rows = counts.query_map([run.id], |r| {
            Ok((
                r.get::<_, String>(0)?,
                r.get::<_, String>(1)?,
                r.get::<_, i64>(2)?,
            ))
        })?;
        for row in rows {
            let (kind, state, n) = row?;
            let e = run.jobs.entry(kind).or_default();
            match state.as_str() {
                "pending" => e.pending = n,
                "running" => e.running = n,
                "done" => e.done = n,
                _ => e.dead = n,
            }
        }
        run.failure = dead
            .query_row([run.id], |r| {
                Ok(format!(
                    "{} job {}: {}",
                    r.get::<_, String>(0)?,
                    r.get::<_, i64>(1)?,
                    r.get::<_, Option<String>>(2)?.unwrap_or_default()
                ))
            })
            .optional()?;
        run.status = status(*complete, &run.jobs).to_string();
    }
    Ok(runs.into_iter().map(|(r, _)| r).collect())
}

/// One run, as listed.
pub fn query_run(c: &Connection, id: i64) -> Result<RunInfo, ApiError> {
    query_runs(c, Some(id))?
        .into_iter()
        .next()
        .ok_or_else(|| ApiError::not_found("run"))
}

#[utoipa::path(get, path = "/api/v1/runs", tag = "views",
    responses((status = 200, body = Vec<RunInfo>)))]
pub async fn runs(State(s): State<Arc<AppState>>) -> Result<Json<Vec<RunInfo>>, ApiError> {
    Ok(Json(s.db.call(|c| query_runs(c, None)).await?))
}

#[utoipa::path(get, path = "/api/v1/runs/{id}", tag = "views",
    params(("id" = i64, Path, description = "Run id")),
    responses((status = 200, body = RunInfo), (status = 400, body = shared::upload::ErrorBody), (status = 404, body = shared::upload::ErrorBody)))]
pub async fn run(
    State(s): State<Arc<AppState>>,
    Path(raw): Path<String>,
) -> Result<Json<RunInfo>, ApiError> {
    let id = parse_id(&raw, "run")?;
    Ok(Json(s.db.call(move |c| query_run(c, id)).await?))
}

fn query_segments(c: &Connection, run: Option<i64>) -> Result<Vec<SegmentInfo>, ApiError> {
    let mut st = c.prepare(
        "SELECT s.id, b.name, r.name, s.name, s.size, s.sha256, s.stored_ms
         FROM segments s JOIN runs r ON r.id = s.run_id JOIN robots b ON b.id = r.robot_id
         WHERE ?1 IS NULL OR s.run_id = ?1 ORDER BY s.id",
    )?;
    let rows = st.query_map([run], |r| {
        Ok(SegmentInfo {
            id: r.get(0)?,
            robot: r.get(1)?,
            run: r.get(2)?,
            name: r.get(3)?,
            size: r.get(4)?,
            sha256: r.get(5)?,
            stored_ms: r.get(6)?,
        })
    })?;
    Ok(rows.collect::<Result<_, _>>()?)
}

#[utoipa::path(get, path = "/api/v1/segments", tag = "views",
    responses((status = 200, body = Vec<SegmentInfo>)))]
pub async fn segments(State(s): State<Arc<AppState>>) -> Result<Json<Vec<SegmentInfo>>, ApiError> {
    Ok(Json(s.db.call(|c| query_segments(c, None)).await?))
}

#[utoipa::path(get, path = "/api/v1/runs/{id}/segments", tag = "views",
    params(("id" = i64, Path, description = "Run id")),
    responses((status = 200, body = Vec<SegmentInfo>), (status = 400, body = shared::upload::ErrorBody), (status = 404, body = shared::upload::ErrorBody)))]
pub async fn run_segments(
    State(s): State<Arc<AppState>>,
    Path(raw): Path<String>,
) -> Result<Json<Vec<SegmentInfo>>, ApiError> {
    let id = parse_id(&raw, "run")?;
    Ok(Json(
        s.db.call(move |c| {
            let exists: Option<i64> = c
                .query_row("SELECT id FROM runs WHERE id = ?1", [id], |r| r.get(0))
                .optional()?;
            exists.ok_or_else(|| ApiError::not_found("run"))?;
            query_segments(c, Some(id))
        })
        .await?,
    ))
}

const JOB_COLUMNS: &str =
    "id, kind, state, attempts, max_attempts, last_error, created_ms, run_after_ms, finished_ms";

fn job_row(r: &rusqlite::Row<'_>) -> rusqlite::Result<JobInfo> {
    Ok(JobInfo {
        id: r.get(0)?,
        kind: r.get(1)?,
        state: r.get(2)?,
        attempts: r.get(3)?,
        max_attempts: r.get(4)?,
        last_error: r.get(5)?,
        created_ms: r.get(6)?,
        run_after_ms: r.get(7)?,
        finished_ms: r.get(8)?,
    })
}

#[utoipa::path(get, path = "/api/v1/jobs", tag = "views", params(JobFilter),
    responses((status = 200, body = Vec<JobInfo>)))]
pub async fn jobs(
    State(s): State<Arc<AppState>>,
    Query(f): Query<JobFilter>,
) -> Result<Json<Vec<JobInfo>>, ApiError> {
    Ok(Json(
        s.db.call(move |c| {
            let mut st = c.prepare(&format!(
                "SELECT {JOB_COLUMNS} FROM jobs
                 WHERE (?1 IS NULL OR state = ?1) AND (?2 IS NULL OR kind = ?2) ORDER BY id"
            ))?;
            let rows = st.query_map((f.state, f.kind), job_row)?;
            Ok::<_, ApiError>(rows.collect::<Result<Vec<_>, _>>()?)
        })
        .await?,
    ))
}

#[utoipa::path(get, path = "/api/v1/jobs/{id}", tag = "views",
    params(("id" = i64, Path, description = "Job id")),
    responses((status = 200, body = JobInfo), (status = 400, body = shared::upload::ErrorBody), (status = 404, body = shared::upload::ErrorBody)))]
pub async fn job(
    State(s): State<Arc<AppState>>,
    Path(raw): Path<String>,
) -> Result<Json<JobInfo>, ApiError> {
    let id = parse_id(&raw, "job")?;
    Ok(Json(
        s.db.call(move |c| {
            c.query_row(
                &format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?1"),
                [id],
                job_row,
            )
            .optional()?
            .ok_or_else(|| ApiError::not_found("job"))
        })
        .await?,
    ))
}
