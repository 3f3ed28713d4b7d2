//! Robots' reports about their day (a failed self-check, a missed start window, a finished run):
//! the robot posts them with its bearer token, operators list them. Without them a robot that
//! never started would look exactly like a quiet day.

use std::sync::Arc;

use axum::body::Bytes;
use axum::extract::{Query, State};
use axum::http::{HeaderMap, StatusCode};
use axum::Json;
use rusqlite::Connection;
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::error::ApiError;
use super::{authenticate, AppState};
use crate::db;

/// The kinds of report a robot sends.
pub const KINDS: [&str; 3] = ["self_check_failed", "missed_window", "run_done"];

/// Longest accepted `detail`: a self-check's findings, not a log file.
const MAX_DETAIL: usize = 64 << 10;
/// Longest accepted `store`/`at`.
const MAX_FIELD: usize = 128;

/// What a robot posts.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewReport {
    /// The robot's id of the report: a report sent again with the same id is stored once.
    #[serde(default)]
    pub id: Option<String>,
    /// The sending robot's name; must be the token's robot.
    pub robot: String,
    pub store: String,
    /// self_check_failed, missed_window or run_done.
    pub kind: String,
    pub detail: String,
    /// When it happened, RFC 3339 as the robot's clock saw it.
    pub at: String,
}

/// A stored report.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ReportInfo {
    pub id: i64,
    /// The robot's id of the report, when it sent one.
    pub report_id: Option<String>,
    pub robot: String,
    pub store: String,
    pub kind: String,
    pub detail: String,
    pub at: String,
    /// When the dock received it (Unix ms).
    pub received_ms: i64,
}

/// Filter of the report list.
#[derive(Debug, Deserialize, IntoParams)]
pub struct ReportFilter {
    /// Only reports of this kind.
    pub kind: Option<String>,
    /// Only reports from this robot.
    pub robot: Option<String>,
}

fn validate(r: &NewReport, robot: &str) -> Result<(), ApiError> {
    if r.robot != robot {
        return Err(ApiError::new(
            StatusCode::FORBIDDEN,
            "forbidden",
            format!(
                "report names robot {:?} but the token is {robot:?}'s",
                r.robot
            ),
        ));
    }
    if !KINDS.contains(&r.kind.as_str()) {
        return Err(ApiError::bad_request(format!(
            "kind {:?} is not one of {}",
            r.kind,
            KINDS.join(", ")
        )));
    }
    if let Some(id) = &r.id {
        if id.is_empty() || id.len() > MAX_FIELD {
            return Err(ApiError::bad_request(format!(
                "id must be 1-{MAX_FIELD} bytes"
            )));
        }
    }
    for (name, value) in [("store", &r.store), ("at", &r.at)] {
        if value.is_empty() || value.len() > MAX_FIELD {
            return Err(ApiError::bad_request(format!(
                "{name} must be 1-{MAX_FIELD} bytes"
            )));
        }
    }
    if r.detail.len() > MAX_DETAIL {
        return Err(ApiError::too_large(format!(
            "detail is {} bytes, more than {MAX_DETAIL}",
            r.detail.len()
        )));
    }
    Ok(())
}

#[utoipa::path(post, path = "/api/v1/robots/self/reports", tag = "reports",
    request_body = NewReport,
    security(("bearer" = [])),
    responses((status = 201, body = ReportInfo, description = "stored"),
               (status = 200, body = ReportInfo, description = "already stored under this id"),
               (status = 400, body = shared::upload::ErrorBody),
              (status = 401, body = shared::upload::ErrorBody), (status = 403, body = shared::upload::ErrorBody)))]
pub async fn create(
    State(s): State<Arc<AppState>>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<(StatusCode, Json<ReportInfo>), ApiError> {
    let robot = authenticate(&s, &headers).await?;
    let report: NewReport = serde_json::from_slice(&body)
        .map_err(|e| ApiError::bad_request(format!("not a report: {e}")))?;
    validate(&report, &robot.name)?;
    let received_ms = db::now_ms();
    let (info, stored) =
        s.db.call(move |c| store(c, robot.id, &robot.name, report, received_ms))
            .await?;
    tracing::info!(robot = %info.robot, kind = %info.kind, stored, "report {}", info.id);
    let status = if stored {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    Ok((status, Json(info)))
}

/// Stores a report unless the robot sent one with its id before; returns the stored row and
/// whether it is new.
fn store(
    c: &Connection,
    robot_id: i64,
    robot: &str,
    report: NewReport,
    received_ms: i64,
) -> Result<(ReportInfo, bool), ApiError> {
    let n = c.execute(
        "INSERT INTO reports (robot_id, report_id, store, kind, detail, at, received_ms)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)
         ON CONFLICT (robot_id, report_id) WHERE report_id IS NOT NULL DO NOTHING",
        (
            robot_id,
            &report.id,
            &report.store,
            &report.kind,
            &report.detail,
            &report.at,
            received_ms,
        ),
    )?;
    if n == 1 {
        let id = c.last_insert_rowid();
        return Ok((
            ReportInfo {
                id,
                report_id: report.id,
                robot: robot.to_string(),
                store: report.store,
                kind: report.kind,
                detail: report.detail,
                at: report.at,
                received_ms,
            },
            true,
        ));
    }
    let first = c.query_row(
        "SELECT id, store, kind, detail, at, received_ms FROM reports
         WHERE robot_id = ?1 AND report_id = ?2",
        (robot_id, &report.id),
        |r| {
            Ok(ReportInfo {
                id: r.get(0)?,
                report_id: report.id.clone(),
                robot: robot.to_string(),
                store: r.get(1)?,
                kind: r.get(2)?,
                detail: r.get(3)?,
                at: r.get(4)?,
                received_ms: r.get(5)?,
            })
        },
    )?;
    Ok((first, false))
}

fn query_reports(c: &Connection, f: &ReportFilter) -> Result<Vec<ReportInfo>, ApiError> {
    let mut st = c.prepare(
        "SELECT p.id, b.name, p.store, p.kind, p.detail, p.at, p.received_ms, p.report_id
         FROM reports p JOIN robots b ON b.id = p.robot_id
         WHERE (?1 IS NULL OR p.kind = ?1) AND (?2 IS NULL OR b.name = ?2) ORDER BY p.id",
    )?;
    let rows = st.query_map((&f.kind, &f.robot), |r| {
        Ok(ReportInfo {
            id: r.get(0)?,
            robot: r.get(1)?,
            store: r.get(2)?,
            kind: r.get(3)?,
            detail: r.get(4)?,
            at: r.get(5)?,
            received_ms: r.get(6)?,
            report_id: r.get(7)?,
        })
    })?;
    Ok(rows.collect::<Result<_, _>>()?)
}

#[utoipa::path(get, path = "/api/v1/reports", tag = "reports", params(ReportFilter),
    responses((status = 200, body = Vec<ReportInfo>)))]
pub async fn list(
    State(s): State<Arc<AppState>>,
    Query(f): Query<ReportFilter>,
) -> Result<Json<Vec<ReportInfo>>, ApiError> {
    Ok(Json(s.db.call(move |c| query_reports(c, &f)).await?))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(robot: &str, kind: &str) -> NewReport {
        NewReport {
            id: None,
            robot: robot.into(),
            store: "s1".into(),
            kind: kind.into(),
            detail: "lidar: no such device".into(),
            at: "2026-12-14T07:00:00+01:00".into(),
        }
    }

    #[test]
    fn reports_are_checked_against_the_token_and_the_kinds() {
        assert!(validate(&report("r1", "missed_window"), "r1").is_ok());
        let e = validate(&report("r2", "missed_window"), "r1").unwrap_err();
        assert_eq!(e.status, StatusCode::FORBIDDEN);
        let e = validate(&report("r1", "lunch"), "r1").unwrap_err();
        assert_eq!(e.status, StatusCode::BAD_REQUEST);
        assert!(
            e.body.message.contains("self_check_failed"),
            "{}",
            e.body.message
        );
        let mut big = report("r1", "run_done");
        big.detail = "x".repeat(MAX_DETAIL + 1);
        assert_eq!(
            validate(&big, "r1").unwrap_err().status,
            StatusCode::PAYLOAD_TOO_LARGE
        );
        let mut empty = report("r1", "run_done");
        empty.store.clear();
        assert!(validate(&empty, "r1").is_err());
        let mut long_id = report("r1", "run_done");
        long_id.id = Some("x".repeat(MAX_FIELD + 1));
        assert!(validate(&long_id, "r1").is_err());
    }

    #[test]
    fn a_report_sent_again_under_its_id_is_stored_once() {
        let dir = tempfile::tempdir().unwrap();
        let conn = db::open(&dir.path().join("d.sqlite")).unwrap();
        crate::auth::add_robot(&conn, "r1").unwrap();
        crate::auth::add_robot(&conn, "r2").unwrap();
        let mut r = report("r1", "run_done");
        r.id = Some("00000000000000000001-run_done".into());
        let (first, new) = store(&conn, 1, "r1", r.clone(), 5).unwrap();
        assert!(new);
        let (again, new) = store(&conn, 1, "r1", r.clone(), 9).unwrap();
        assert!(!new);
        assert_eq!((again.id, again.received_ms), (first.id, 5));
        // The same id from another robot, and reports without an id, are their own rows.
        assert!(store(&conn, 2, "r2", r, 6).unwrap().1);
        let plain = report("r1", "run_done");
        assert!(store(&conn, 1, "r1", plain.clone(), 7).unwrap().1);
        assert!(store(&conn, 1, "r1", plain, 8).unwrap().1);
        let all = ReportFilter {
            kind: None,
            robot: None,
        };
        let listed = query_reports(&conn, &all).unwrap();
        assert_eq!(listed.len(), 4);
        assert_eq!(
            listed[0].report_id.as_deref(),
            Some("00000000000000000001-run_done")
        );
    }

    #[test]
    fn stored_reports_list_with_their_robot_and_filter_by_kind() {
        let dir = tempfile::tempdir().unwrap();
        let conn = db::open(&dir.path().join("d.sqlite")).unwrap();
        crate::auth::add_robot(&conn, "r1").unwrap();
        for kind in ["missed_window", "run_done", "run_done"] {
            conn.execute(
                "INSERT INTO reports (robot_id, store, kind, detail, at, received_ms)
                 VALUES (1, 's1', ?1, 'd', 'now', 5)",
                [kind],
            )
            .unwrap();
        }
        let all = ReportFilter {
            kind: None,
            robot: None,
        };
        let listed = query_reports(&conn, &all).unwrap();
        assert_eq!(listed.len(), 3);
        assert!(listed.iter().all(|r| r.robot == "r1"));
        let done = ReportFilter {
            kind: Some("run_done".into()),
            robot: None,
        };
        assert_eq!(query_reports(&conn, &done).unwrap().len(), 2);
        let other = ReportFilter {
            kind: None,
            robot: Some("r9".into()),
        };
        assert!(query_reports(&conn, &other).unwrap().is_empty());
    }
}
