//! Upload rows and the segment files they fill. The file of an upload is written in place at its
//! final path; the database's `offset` counts only checksummed chunks, and bytes past it (a chunk
//! cut short by a crash or a disconnect) are cut off before the next chunk is appended.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use rusqlite::{Connection, OptionalExtension, TransactionBehavior};
use sha2::{Digest, Sha256};
use shared::upload::{valid_name, valid_sha256_hex, CreateUpload, Receipt, UploadStatus};

use crate::api::error::ApiError;
use crate::auth::Robot;
use crate::db::{self, DbError};
use crate::jobs::{ingest, queue};

/// One upload as stored.
#[derive(Debug, Clone)]
pub struct Upload {
    pub id: i64,
    pub run: String,
    pub segment: String,
    pub size: u64,
    pub sha256: String,
    pub offset: u64,
    pub completed_ms: Option<i64>,
}

impl Upload {
    /// Path relative to the data directory; every component is a validated name.
    pub fn relative_path(&self, robot: &str) -> PathBuf {
        Path::new("segments")
            .join(robot)
            .join(&self.run)
            .join(format!("{}.rlog", self.segment))
    }

    pub fn receipt(&self) -> Option<Receipt> {
        self.completed_ms.map(|t| Receipt {
            run_id: self.run.clone(),
            segment_id: self.segment.clone(),
            size: self.size,
            sha256: self.sha256.clone(),
            stored_durably: true,
            stored_at_ms: u64::try_from(t).unwrap_or(0),
        })
    }

    pub fn status(&self) -> UploadStatus {
        UploadStatus {
            upload_id: u64::try_from(self.id).unwrap_or(0),
            offset: self.offset,
            size: self.size,
            receipt: self.receipt(),
        }
    }
}

fn to_u64(v: i64) -> u64 {
    u64::try_from(v).unwrap_or(0)
}

fn to_i64(v: u64) -> i64 {
    i64::try_from(v).unwrap_or(i64::MAX)
}

/// Creates the upload of a segment, or finds the one with the same segment id (idempotent).
/// Returns the upload and whether it was new.
pub fn create(
    conn: &mut Connection,
    robot: &Robot,
    req: &CreateUpload,
    max_size: u64,
) -> Result<(Upload, bool), ApiError> {
    for (what, v) in [("run_id", &req.run_id), ("segment_id", &req.segment_id)] {
        if !valid_name(v) {
            return Err(ApiError::bad_request(format!(
                "{what} {v:?}: use 1-64 of A-Z a-z 0-9 _ . - (not starting with '.')"
            )));
        }
    }
    if !valid_sha256_hex(&req.sha256) {
        return Err(ApiError::bad_request(
            "sha256 must be 64 lowercase hex digits",
        ));
    }
    if req.size > max_size {
        return Err(ApiError::too_large(format!(
            "segment of {} bytes exceeds the limit of {max_size}",
            req.size
        )));
    }
    let tx = conn
        .transaction_with_behavior(TransactionBehavior::Immediate)
        .map_err(DbError::from)?;
    if let Some(existing) = find(&tx, robot, &req.run_id, &req.segment_id)? {
        if existing.sha256 != req.sha256 || existing.size != req.size {
            return Err(ApiError::new(
                axum::http::StatusCode::CONFLICT,
                "segment_conflict",
                format!(
                    "segment {} of run {} was announced with another size or SHA-256",
                    req.segment_id, req.run_id
                ),
            ));
        }
        return Ok((existing, false));
    }
    let now = db::now_ms();
    tx.execute(
        "INSERT INTO runs (robot_id, name, created_ms) VALUES (?1, ?2, ?3)
         ON CONFLICT (robot_id, name) DO NOTHING",
        (robot.id, &req.run_id, now),
    )?;
    let run_id: i64 = tx.query_row(
        "SELECT id FROM runs WHERE robot_id = ?1 AND name = ?2",
        (robot.id, &req.run_id),
        |r| r.get(0),
    )?;
    tx.execute(
        "INSERT INTO uploads (robot_id, run_id, segment_name, client_name, size, sha256, created_ms)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
        (
            robot.id,
            run_id,
            &req.segment_id,
            &req.name,
            to_i64(req.size),
            &req.sha256,
            now,
        ),
    )?;
    let id = tx.last_insert_rowid();
    tx.commit().map_err(DbError::from)?;
    Ok((
        Upload {
            id,
            run: req.run_id.clone(),
            segment: req.segment_id.clone(),
            size: req.size,
            sha256: req.sha256.clone(),
            offset: 0,
            completed_ms: None,
        },
        true,
    ))
}

const SELECT: &str =
    "SELECT u.id, r.name, u.segment_name, u.size, u.sha256, u.offset, u.completed_ms
     FROM uploads u JOIN runs r ON r.id = u.run_id";

fn row(r: &rusqlite::Row<'_>) -> rusqlite::Result<Upload> {
    Ok(Upload {
        id: r.get(0)?,
        run: r.get(1)?,
        segment: r.get(2)?,
        size: to_u64(r.get(3)?),
        sha256: r.get(4)?,
        offset: to_u64(r.get(5)?),
        completed_ms: r.get(6)?,
    })
}

fn find(
    conn: &Connection,
    robot: &Robot,
    run: &str,
    segment: &str,
) -> Result<Option<Upload>, DbError> {
    Ok(conn
        .query_row(
            &format!("{SELECT} WHERE u.robot_id = ?1 AND r.name = ?2 AND u.segment_name = ?3"),
            (robot.id, run, segment),
            row,
        )
        .optional()?)
}

/// The robot's upload `id`; another robot's uploads do not exist for it.
pub fn get(conn: &Connection, robot: &Robot, id: i64) -> Result<Option<Upload>, DbError> {
    Ok(conn
        .query_row(
            &format!("{SELECT} WHERE u.id = ?1 AND u.robot_id = ?2"),
            (id, robot.id),
            row,
        )
        .optional()?)
}

/// Records checksummed progress, only from the offset the chunk was appended at.
pub fn advance(conn: &Connection, id: i64, from: u64, to: u64) -> Result<bool, DbError> {
    let n = conn.execute(
        "UPDATE uploads SET offset = ?3 WHERE id = ?1 AND offset = ?2 AND completed_ms IS NULL",
        (id, to_i64(from), to_i64(to)),
    )?;
    Ok(n == 1)
}

/// Opens the upload's file for appending at `offset`, cutting off unverified bytes past it.
/// Returns the file and the offset it can continue at: less than `offset` only when the file
/// lost bytes it had (a power loss before they reached the disk).
pub fn open_at(path: &Path, offset: u64) -> std::io::Result<(File, u64)> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let mut file = OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(path)?;
    let len = file.metadata()?.len();
    if len > offset {
        file.set_len(offset)?;
    }
    let at = len.min(offset);
    file.seek(SeekFrom::Start(at))?;
    Ok((file, at))
}

/// Moves an upload's offset back to what its file still holds.
pub fn rewind(conn: &Connection, id: i64, to: u64) -> Result<(), DbError> {
    conn.execute(
        "UPDATE uploads SET offset = ?2 WHERE id = ?1 AND offset > ?2 AND completed_ms IS NULL",
        (id, to_i64(to)),
    )?;
    Ok(())
}

/// SHA-256 of a file, lowercase hex.
pub fn file_sha256(path: &Path) -> std::io::Result<String> {
    let mut f = File::open(path)?;
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        h.update(&buf[..n]);
    }
    Ok(shared::upload::to_hex(&h.finalize()))
}

/// Fsyncs the directories from the file's up to `root`, so the file's name survives power loss.
pub fn sync_dirs(file: &Path, root: &Path) -> std::io::Result<()> {
    let mut dir = file.parent();
    while let Some(d) = dir {
        File::open(d)?.sync_all()?;
        if d == root {
            break;
        }
        dir = d.parent();
    }
    Ok(())
}

/// Records the completed segment and queues its ingestion in one durable transaction. The file
/// must be synced first. Idempotent: a second call finds the upload complete and changes nothing.
pub fn finish(
    conn: &mut Connection,
    robot: &Robot,
    upload: &Upload,
    max_attempts: u32,
) -> Result<Upload, DbError> {
    let rel = upload.relative_path(&robot.name);
    let rel = rel.to_string_lossy().into_owned();
    db::durably(conn, |conn| {
        let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        let now = db::now_ms();
        let n = tx.execute(
            "UPDATE uploads SET offset = size, completed_ms = ?2
             WHERE id = ?1 AND completed_ms IS NULL",
            (upload.id, now),
        )?;
        if n == 1 {
            tx.execute(
                "INSERT INTO segments (upload_id, run_id, name, path, size, sha256, stored_ms)
                 SELECT id, run_id, segment_name, ?2, size, sha256, ?3 FROM uploads WHERE id = ?1",
                (upload.id, &rel, now),
            )?;
            let segment_id = tx.last_insert_rowid();
            let payload = serde_json::to_string(&ingest::IngestPayload {
                segment_id,
                robot: robot.name.clone(),
                run: upload.run.clone(),
                path: rel.clone(),
            })
            .map_err(|e| DbError::Task(e.to_string()))?;
            queue::enqueue(
                &tx,
                ingest::INGEST,
                &payload,
                Some(&ingest::unique_key(segment_id)),
                max_attempts,
                now,
            )?;
        }
        tx.commit()?;
        Ok(())
    })?;
    conn.query_row(&format!("{SELECT} WHERE u.id = ?1"), [upload.id], row)
        .map_err(DbError::from)
}

/// Starts an upload over after its assembled file failed the whole-segment check.
pub fn restart(conn: &Connection, id: i64) -> Result<(), DbError> {
    conn.execute(
        "UPDATE uploads SET offset = 0 WHERE id = ?1 AND completed_ms IS NULL",
        [id],
    )?;
    Ok(())
}
