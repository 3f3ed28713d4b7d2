//! HTTP handlers of the upload protocol. A PATCH body is streamed to the segment's file chunk by
//! chunk (never held whole), with a read timeout between chunks of the body rather than a limit
//! on the whole request.

use std::pin::Pin;
use std::sync::Arc;

use axum::body::{Body, HttpBody};
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Json;
use sha2::{Digest, Sha256};
use shared::upload::{
    parse_checksum_header, CreateUpload, ErrorBody, Receipt, UploadStatus, CHUNK_CONTENT_TYPE,
    UPLOAD_CHECKSUM, UPLOAD_LENGTH, UPLOAD_OFFSET,
};
use tokio::io::AsyncWriteExt;

use super::store::{self, Upload};
use crate::api::error::ApiError;
use crate::api::{authenticate, AppState};
use crate::auth::Robot;

/// Announce a segment (idempotent per segment id).
#[utoipa::path(
    post, path = "/api/v1/uploads", request_body = CreateUpload, tag = "uploads",
    security(("bearer" = [])),
    responses(
        (status = 201, description = "New upload", body = UploadStatus),
        (status = 200, description = "Existing upload: its offset, or its receipt when complete", body = UploadStatus),
        (status = 400, description = "Invalid name or digest", body = ErrorBody),
        (status = 401, description = "Missing or unknown token", body = ErrorBody),
        (status = 409, description = "Segment id known in this run with another size or digest", body = ErrorBody),
        (status = 413, description = "Segment larger than the dock accepts", body = ErrorBody),
    )
)]
pub async fn create(
    State(state): State<Arc<AppState>>,
    headers: HeaderMap,
    Json(req): Json<CreateUpload>,
) -> Result<Response, ApiError> {
    let robot = authenticate(&state, &headers).await?;
    let max = state.limits.max_segment_bytes;
    let (upload, new) = state
        .db
        .call(move |c| store::create(c, &robot, &req, max))
        .await?;
    let status = if new {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    let mut resp = (status, Json(upload.status())).into_response();
    if let Ok(v) = HeaderValue::from_str(&format!("/api/v1/uploads/{}", upload.id)) {
        resp.headers_mut().insert(axum::http::header::LOCATION, v);
    }
    Ok(resp)
}

async fn load(state: &AppState, robot: &Robot, id: i64) -> Result<Upload, ApiError> {
    let robot = robot.clone();
    state
        .db
        .call(move |c| store::get(c, &robot, id).map_err(ApiError::from))
        .await?
        .ok_or_else(|| ApiError::not_found("upload"))
}

/// Where an upload stands.
#[utoipa::path(
    get, path = "/api/v1/uploads/{id}", tag = "uploads", security(("bearer" = [])),
    params(("id" = i64, Path, description = "Upload id")),
    responses(
        (status = 200, body = UploadStatus),
        (status = 404, description = "No such upload of this robot", body = ErrorBody),
    )
)]
pub async fn status(
    State(state): State<Arc<AppState>>,
    Path(id): Path<i64>,
    headers: HeaderMap,
) -> Result<Json<UploadStatus>, ApiError> {
    let robot = authenticate(&state, &headers).await?;
    Ok(Json(load(&state, &robot, id).await?.status()))
}

/// The stored offset in `Upload-Offset` (tus's offset query).
#[utoipa::path(
    head, path = "/api/v1/uploads/{id}", tag = "uploads", security(("bearer" = [])),
    params(("id" = i64, Path, description = "Upload id")),
    responses(
        (status = 200, description = "Upload-Offset and Upload-Length headers"),
        (status = 404, description = "No such upload of this robot"),
    )
)]
pub async fn offset(
    State(state): State<Arc<AppState>>,
    Path(id): Path<i64>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let robot = authenticate(&state, &headers).await?;
    let upload = load(&state, &robot, id).await?;
    Ok((
        StatusCode::OK,
        [
            (UPLOAD_OFFSET, upload.offset.to_string()),
            (UPLOAD_LENGTH, upload.size.to_string()),
            ("cache-control", "no-store".to_string()),
        ],
    )
        .into_response())
}

fn header<'a>(headers: &'a HeaderMap, name: &str) -> Option<&'a str> {
    headers.get(name).and_then(|v| v.to_str().ok())
}

/// Append a chunk at `Upload-Offset`, checked against `Upload-Checksum: sha256 <hex>`.
#[utoipa::path(
    patch, path = "/api/v1/uploads/{id}", tag = "uploads", security(("bearer" = [])),
    params(
        ("id" = i64, Path, description = "Upload id"),
        ("Upload-Offset" = u64, Header, description = "Offset the chunk starts at"),
        ("Upload-Checksum" = String, Header, description = "`sha256 <lowercase hex>` of the chunk"),
    ),
    request_body(content = Vec<u8>, content_type = "application/offset+octet-stream"),
    responses(
        (status = 204, description = "Chunk stored; new Upload-Offset header"),
        (status = 200, description = "Last chunk: segment verified, synced and recorded", body = Receipt),
        (status = 409, description = "Upload-Offset differs from the stored offset (in the body)", body = ErrorBody),
        (status = 413, description = "Chunk past the segment's size or over the chunk limit", body = ErrorBody),
        (status = 415, description = "Wrong content type", body = ErrorBody),
        (status = 422, description = "Whole segment failed its SHA-256: upload restarts at 0", body = ErrorBody),
        (status = 460, description = "Chunk checksum mismatch: chunk discarded", body = ErrorBody),
    )
)]
pub async fn append(
    State(state): State<Arc<AppState>>,
    Path(id): Path<i64>,
    headers: HeaderMap,
    body: Body,
) -> Result<Response, ApiError> {
    let robot = authenticate(&state, &headers).await?;
    if header(&headers, "content-type") != Some(CHUNK_CONTENT_TYPE) {
        return Err(ApiError::new(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "content_type",
            format!("PATCH bodies are {CHUNK_CONTENT_TYPE}"),
        ));
    }
    let offset: u64 = header(&headers, UPLOAD_OFFSET)
        .and_then(|v| v.trim().parse().ok())
        .ok_or_else(|| ApiError::bad_request("missing or invalid Upload-Offset"))?;
    let checksum = header(&headers, UPLOAD_CHECKSUM)
        .and_then(parse_checksum_header)
        .ok_or_else(|| ApiError::bad_request("missing or invalid Upload-Checksum (sha256 <hex>)"))?
        .to_string();

    // One writer per upload: a resumed request waits for a dying one to let go.
    let lock = state.upload_lock(id);
    let _guard = lock.lock().await;
    let upload = load(&state, &robot, id).await?;
    if upload.completed_ms.is_some() {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "complete",
            "the upload is complete: create it again for its receipt",
        )
        .with_offset(upload.size));
    }
    if offset != upload.offset {
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "offset_mismatch",
            format!("Upload-Offset {offset}, stored {}", upload.offset),
        )
        .with_offset(upload.offset));
    }
    let path = state.data_dir.join(upload.relative_path(&robot.name));
    let (file, held) = {
        let path = path.clone();
        tokio::task::spawn_blocking(move || store::open_at(&path, offset))
            .await
            .map_err(|e| ApiError::internal(e.to_string()))??
    };
    if held < offset {
        drop(file);
        state
            .db
            .call(move |c| store::rewind(c, id, held).map_err(ApiError::from))
            .await?;
        return Err(ApiError::new(
            StatusCode::CONFLICT,
            "offset_mismatch",
            format!("the segment file holds only {held} bytes: continue there"),
        )
        .with_offset(held));
    }
    let room = (upload.size - offset).min(state.limits.max_chunk_bytes);
    let received = receive(&state, body, file, room, upload.size - offset).await;
    let (file, written, digest) = match received {
        Ok(r) => r,
        Err((file, e)) => {
            discard(file, offset).await;
            return Err(e);
        }
    };
    if digest != checksum {
        discard(file, offset).await;
        return Err(ApiError::checksum_mismatch(offset));
    }
    let new_offset = offset + written;
    if new_offset < upload.size {
        drop(file);
        let advanced = state
            .db
            .call(move |c| store::advance(c, id, offset, new_offset).map_err(ApiError::from))
            .await?;
        if !advanced {
            return Err(ApiError::new(
                StatusCode::CONFLICT,
                "offset_mismatch",
                "the upload moved on meanwhile",
            ));
        }
        return Ok((
            StatusCode::NO_CONTENT,
            [(UPLOAD_OFFSET, new_offset.to_string())],
        )
            .into_response());
    }
    let receipt = finish(&state, robot, upload, file, path).await?;
    state.release_upload_lock(id);
    Ok((
        StatusCode::OK,
        [(UPLOAD_OFFSET, new_offset.to_string())],
        Json(receipt),
    )
        .into_response())
}

/// Streams the body into `file`; returns the bytes written and their SHA-256, or the file back
/// with the error so the caller can discard the partial chunk.
async fn receive(
    state: &AppState,
    mut body: Body,
    file: std::fs::File,
    room: u64,
    left_in_segment: u64,
) -> Result<(tokio::fs::File, u64, String), (tokio::fs::File, ApiError)> {
    let mut file = tokio::fs::File::from_std(file);
    let mut hasher = Sha256::new();
    let mut written: u64 = 0;
    loop {
        let frame = tokio::time::timeout(
            state.limits.idle_timeout,
            std::future::poll_fn(|cx| Pin::new(&mut body).poll_frame(cx)),
        )
        .await;
        let frame = match frame {
            Err(_) => {
                let e = ApiError::new(
                    StatusCode::REQUEST_TIMEOUT,
                    "idle_timeout",
                    "no body data within the idle timeout",
                );
                return Err((file, e));
            }
            Ok(None) => break,
            Ok(Some(Err(e))) => {
                return Err((file, ApiError::bad_request(format!("body: {e}"))));
            }
            Ok(Some(Ok(frame))) => frame,
        };
        let Ok(data) = frame.into_data() else {
            continue;
        };
        let n = data.len() as u64;
        if written + n > room {
            let e = ApiError::too_large(format!(
                "chunk exceeds {room} bytes (the segment has {left_in_segment} left, chunks are limited to {})",
                state.limits.max_chunk_bytes
            ));
            return Err((file, e));
        }
        hasher.update(&data);
        if let Err(e) = file.write_all(&data).await {
            return Err((file, e.into()));
        }
        written += n;
    }
    if let Err(e) = file.flush().await {
        return Err((file, e.into()));
    }
    Ok((file, written, shared::upload::to_hex(&hasher.finalize())))
}

/// Cuts an unverified chunk off the file.
async fn discard(file: tokio::fs::File, offset: u64) {
    if let Err(e) = file.set_len(offset).await {
        tracing::warn!("discarding a partial chunk: {e}");
    }
}

/// The last chunk is in: sync the file, check the whole segment, record it and its ingestion.
async fn finish(
    state: &AppState,
    robot: Robot,
    upload: Upload,
    file: tokio::fs::File,
    path: std::path::PathBuf,
) -> Result<Receipt, ApiError> {
    let file = file.into_std().await;
    let data_dir = state.data_dir.clone();
    let expected = upload.sha256.clone();
    let verified = tokio::task::spawn_blocking(move || -> std::io::Result<bool> {
        file.sync_all()?;
        drop(file);
        let ok = store::file_sha256(&path)? == expected;
        if ok {
            store::sync_dirs(&path, &data_dir)?;
        } else {
            std::fs::OpenOptions::new()
                .write(true)
                .open(&path)?
                .set_len(0)?;
        }
        Ok(ok)
    })
    .await
    .map_err(|e| ApiError::internal(e.to_string()))??;
    let id = upload.id;
    if !verified {
        state
            .db
            .call(move |c| store::restart(c, id).map_err(ApiError::from))
            .await?;
        return Err(ApiError::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "segment_checksum_mismatch",
            "the assembled segment does not match its SHA-256; upload it again from 0",
        )
        .with_offset(0));
    }
    let max_attempts = state.max_attempts;
    let done = state
        .db
        .call(move |c| store::finish(c, &robot, &upload, max_attempts).map_err(ApiError::from))
        .await?;
    done.receipt()
        .ok_or_else(|| ApiError::internal("segment recorded without a completion time"))
}
