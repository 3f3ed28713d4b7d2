//! Views of the ingested camera frames: their synced poses and flags as JSON, and each frame's
//! JPEG on its own so that listing a run stays small.

use std::sync::Arc;

use axum::extract::{Path, State};
use axum::http::header::CONTENT_TYPE;
use axum::response::{IntoResponse, Response};
use axum::Json;
use rusqlite::{Connection, OptionalExtension};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::error::ApiError;
use super::AppState;

/// The robot's pose at a frame's timestamp (map frame, metres and radians).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FramePose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// An ingested camera frame, without its JPEG (fetch `image`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct FrameInfo {
    pub id: i64,
    pub segment_id: i64,
    pub seq: i64,
    pub stamp_ns: i64,
    pub width: i64,
    pub height: i64,
    /// None when no pose estimates bracket the frame (flag `no_pose`).
    pub pose: Option<FramePose>,
    /// Covariance of (x, y, theta), row-major.
    pub covariance: Option<[[f64; 3]; 3]>,
    /// Interval between the two estimates the pose was interpolated from.
    pub pose_gap_ns: Option<i64>,
    /// ok, no_pose, pose_gap or covariance; only `ok` frames go to recognition.
    pub flag: String,
    /// The laser scan nearest the frame, kept for its depth.
    pub scan_id: Option<i64>,
    pub scan_stamp_ns: Option<i64>,
    /// Path of the frame's JPEG on this dock.
    pub image: String,
}

/// A path id: a positive integer, else a JSON 400 (axum's own rejection is plain text).
pub(crate) fn parse_id(raw: &str, what: &str) -> Result<i64, ApiError> {
    match raw.parse::<i64>() {
        Ok(id) if id > 0 => Ok(id),
        _ => Err(ApiError::bad_request(format!(
            "{what} id {raw:?} is not a positive integer"
        ))),
    }
}

fn image_path(id: i64) -> String {
    format!("/api/v1/frames/{id}/image")
}

fn query_frames(c: &Connection, run: i64) -> Result<Vec<FrameInfo>, ApiError> {
    let mut st = c.prepare(
        "SELECT f.id, f.segment_id, f.seq, f.stamp_ns, f.width, f.height, f.x, f.y, f.theta,
                f.cov_json, f.pose_gap_ns, f.flag, f.scan_id, sc.stamp_ns
         FROM frames f JOIN segments s ON s.id = f.segment_id
         LEFT JOIN scans sc ON sc.id = f.scan_id
         WHERE s.run_id = ?1 ORDER BY f.segment_id, f.seq",
    )?;
    let rows = st.query_map([run], |r| {
        let pose = match (r.get(6)?, r.get(7)?, r.get(8)?) {
            (Some(x), Some(y), Some(theta)) => Some(FramePose { x, y, theta }),
            _ => None,
        };
        let id: i64 = r.get(0)?;
        Ok((
            FrameInfo {
                id,
                segment_id: r.get(1)?,
                seq: r.get(2)?,
                stamp_ns: r.get(3)?,
                width: r.get(4)?,
                height: r.get(5)?,
                pose,
                covariance: None,
                pose_gap_ns: r.get(10)?,
                flag: r.get(11)?,
                scan_id: r.get(12)?,
                scan_stamp_ns: r.get(13)?,
                image: image_path(id),
            },
            r.get::<_, Option<String>>(9)?,
        ))
    })?;
    let mut out = Vec::new();
    for row in rows {
        let (mut frame, cov) = row?;
        frame.covariance = cov
            .map(|j| serde_json::from_str(&j))
            .transpose()
            .map_err(|e| ApiError::internal(format!("frame {}: covariance: {e}", frame.id)))?;
        out.push(frame);
    }
    Ok(out)
}

#[utoipa::path(get, path = "/api/v1/runs/{id}/frames", tag = "views",
    params(("id" = i64, Path, description = "Run id")),
    responses((status = 200, body = Vec<FrameInfo>),
              (status = 400, body = shared::upload::ErrorBody),
              (status = 404, body = shared::upload::ErrorBody)))]
pub async fn run_frames(
    State(s): State<Arc<AppState>>,
    Path(raw): Path<String>,
) -> Result<Json<Vec<FrameInfo>>, ApiError> {
    let id = parse_id(&raw, "run")?;
    Ok(Json(
        s.db.call(move |c| {
            let exists: Option<i64> = c
                .query_row("SELECT id FROM runs WHERE id = ?1", [id], |r| r.get(0))
                .optional()?;
            exists.ok_or_else(|| ApiError::not_found("run"))?;
            query_frames(c, id)
        })
        .await?,
    ))
}

#[utoipa::path(get, path = "/api/v1/frames/{id}/image", tag = "views",
    params(("id" = i64, Path, description = "Frame id")),
    responses((status = 200, content_type = "image/jpeg", body = Vec<u8>,
               description = "The frame's JPEG as the robot recorded it"),
              (status = 400, body = shared::upload::ErrorBody),
              (status = 404, body = shared::upload::ErrorBody)))]
pub async fn frame_image(
    State(s): State<Arc<AppState>>,
    Path(raw): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_id(&raw, "frame")?;
    let bytes = frame_jpeg(&s, id).await?;
    Ok(([(CONTENT_TYPE, "image/jpeg")], bytes).into_response())
}

/// A frame's stored JPEG: 404 for an unknown frame, and for a row whose file is gone (logged,
/// since ingestion wrote it).
pub(crate) async fn frame_jpeg(s: &AppState, id: i64) -> Result<Vec<u8>, ApiError> {
    let rel: String =
        s.db.call(move |c| {
            c.query_row("SELECT path FROM frames WHERE id = ?1", [id], |r| r.get(0))
                .optional()?
                .ok_or_else(|| ApiError::not_found("frame"))
        })
        .await?;
    match tokio::fs::read(s.data_dir.join(&rel)).await {
        Ok(b) => Ok(b),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            tracing::error!("frame {id}: image {rel} is missing");
            Err(ApiError::not_found("frame image"))
        }
        Err(e) => Err(e.into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_must_be_positive_integers() {
        assert_eq!(parse_id("42", "run").unwrap(), 42);
        for bad in ["0", "-3", "x", "", "1.5", "99999999999999999999"] {
            let e = parse_id(bad, "run").unwrap_err();
            assert_eq!(e.status, axum::http::StatusCode::BAD_REQUEST, "{bad}");
        }
    }
}
