//! Numbered schema migrations. A migration is never edited once released: add a new one.

use rusqlite::Connection;

use super::DbError;

/// Migrations in order; migration `i` brings the schema to version `i + 1`.
const MIGRATIONS: &[&str] = &[
    // 1: robots, runs, uploads, segments and the job queue.
    "CREATE TABLE robots (
        id INTEGER PRIMARY KEY,
        name TEXT NOT NULL UNIQUE,
        token_sha256 BLOB NOT NULL,
        created_ms INTEGER NOT NULL
    );
    CREATE TABLE runs (
        id INTEGER PRIMARY KEY,
        robot_id INTEGER NOT NULL REFERENCES robots(id),
        name TEXT NOT NULL,
        created_ms INTEGER NOT NULL,
        UNIQUE (robot_id, name)
    );
    CREATE TABLE uploads (
        id INTEGER PRIMARY KEY,
        robot_id INTEGER NOT NULL REFERENCES robots(id),
        run_id INTEGER NOT NULL REFERENCES runs(id),
        segment_name TEXT NOT NULL,
        client_name TEXT NOT NULL,
        size INTEGER NOT NULL,
        sha256 TEXT NOT NULL,
        offset INTEGER NOT NULL DEFAULT 0,
        created_ms INTEGER NOT NULL,
        completed_ms INTEGER,
        UNIQUE (run_id, segment_name)
    );
    CREATE TABLE segments (
        id INTEGER PRIMARY KEY,
        upload_id INTEGER NOT NULL UNIQUE REFERENCES uploads(id),
        run_id INTEGER NOT NULL REFERENCES runs(id),
        name TEXT NOT NULL,
        path TEXT NOT NULL,
        size INTEGER NOT NULL,
        sha256 TEXT NOT NULL,
        stored_ms INTEGER NOT NULL
    );
    CREATE TABLE jobs (
        id INTEGER PRIMARY KEY,
        kind TEXT NOT NULL,
        payload TEXT NOT NULL,
        unique_key TEXT UNIQUE,
        state TEXT NOT NULL CHECK (state IN ('pending', 'running', 'done', 'dead')),
        attempts INTEGER NOT NULL DEFAULT 0,
        max_attempts INTEGER NOT NULL,
        run_after_ms INTEGER NOT NULL,
        lease_holder TEXT,
        lease_expires_ms INTEGER,
        last_error TEXT,
        created_ms INTEGER NOT NULL,
        finished_ms INTEGER
    );
    CREATE INDEX jobs_claimable ON jobs (state, kind, run_after_ms);",
    // 2: ingestion results: camera frames synced to poses, and the scans kept for their depth.
    "CREATE TABLE scans (
        id INTEGER PRIMARY KEY,
        segment_id INTEGER NOT NULL REFERENCES segments(id),
        seq INTEGER NOT NULL,
        stamp_ns INTEGER NOT NULL,
        angle_min REAL NOT NULL,
        angle_increment REAL NOT NULL,
        range_max REAL NOT NULL,
        ranges_f32le BLOB NOT NULL,
        UNIQUE (segment_id, seq)
    );
    CREATE TABLE frames (
        id INTEGER PRIMARY KEY,
        segment_id INTEGER NOT NULL REFERENCES segments(id),
        seq INTEGER NOT NULL,
        stamp_ns INTEGER NOT NULL,
        path TEXT NOT NULL,
        width INTEGER NOT NULL,
        height INTEGER NOT NULL,
        x REAL, y REAL, theta REAL,
        cov_json TEXT,
        pose_gap_ns INTEGER,
        flag TEXT NOT NULL CHECK (flag IN ('ok', 'no_pose', 'pose_gap', 'covariance')),
        scan_id INTEGER REFERENCES scans(id),
        UNIQUE (segment_id, seq)
    );",
    // 3: store profiles; what ingestion learns of a run from its log (store,
    // calibration, how many segments it has); each job's run (set from its payload by a trigger,
    // so the queue code stays generic); recognition results; the semantic map's rows.
    "CREATE TABLE stores (
        id INTEGER PRIMARY KEY,
        name TEXT NOT NULL UNIQUE,
        dir TEXT NOT NULL,
        products INTEGER NOT NULL,
        sides INTEGER NOT NULL,
        created_ms INTEGER NOT NULL
    );
    ALTER TABLE runs ADD COLUMN store TEXT;
    ALTER TABLE runs ADD COLUMN calibration_json TEXT;
    ALTER TABLE runs ADD COLUMN last_segment_index INTEGER;
    ALTER TABLE segments ADD COLUMN log_index INTEGER;
    ALTER TABLE jobs ADD COLUMN run_id INTEGER;
    CREATE TRIGGER jobs_run_id AFTER INSERT ON jobs WHEN NEW.run_id IS NULL
    BEGIN
        UPDATE jobs SET run_id = CASE NEW.kind
            WHEN 'ingest' THEN (SELECT run_id FROM segments
                                WHERE id = json_extract(NEW.payload, '$.segment_id'))
            WHEN 'recognize' THEN (SELECT s.run_id FROM frames f JOIN segments s ON s.id = f.segment_id
                                   WHERE f.id = json_extract(NEW.payload, '$.frame_id'))
            WHEN 'semantic' THEN json_extract(NEW.payload, '$.run_id')
        END
        WHERE id = NEW.id;
    END;
    UPDATE jobs SET run_id = CASE kind
        WHEN 'ingest' THEN (SELECT run_id FROM segments WHERE id = json_extract(jobs.payload, '$.segment_id'))
        WHEN 'recognize' THEN (SELECT s.run_id FROM frames f JOIN segments s ON s.id = f.segment_id
                               WHERE f.id = json_extract(jobs.payload, '$.frame_id'))
    END;
    CREATE INDEX jobs_by_run ON jobs (run_id, kind, state);
    CREATE TABLE detections (
        id INTEGER PRIMARY KEY,
        frame_id INTEGER NOT NULL REFERENCES frames(id),
        k INTEGER NOT NULL,
        run_id INTEGER NOT NULL REFERENCES runs(id),
        upc TEXT NOT NULL,
        labels_json TEXT NOT NULL,
        score REAL NOT NULL,
        bbox_x REAL NOT NULL, bbox_y REAL NOT NULL, bbox_w REAL NOT NULL, bbox_h REAL NOT NULL,
        side_index INTEGER, shelf INTEGER, side INTEGER,
        along_m REAL, height_m REAL,
        map_x REAL, map_y REAL,
        unplaced TEXT,
        UNIQUE (frame_id, k)
    );
    CREATE INDEX detections_by_run ON detections (run_id);
    CREATE TABLE sections (
        run_id INTEGER NOT NULL REFERENCES runs(id),
        k INTEGER NOT NULL,
        shelf INTEGER NOT NULL, side INTEGER NOT NULL,
        department TEXT NOT NULL,
        start_m REAL NOT NULL, end_m REAL NOT NULL, length_m REAL NOT NULL,
        PRIMARY KEY (run_id, k)
    );
    CREATE TABLE objects (
        run_id INTEGER NOT NULL REFERENCES runs(id),
        k INTEGER NOT NULL,
        shelf INTEGER NOT NULL, side INTEGER NOT NULL,
        along_m REAL NOT NULL, height_m REAL NOT NULL,
        upc TEXT, initial_upc TEXT NOT NULL,
        department TEXT NOT NULL,
        confidence REAL NOT NULL,
        sightings INTEGER NOT NULL,
        evidence_json TEXT NOT NULL,
        PRIMARY KEY (run_id, k)
    );",
    // 4: robots' reports about their day: self-check failures, missed windows, runs.
    "CREATE TABLE reports (
        id INTEGER PRIMARY KEY,
        robot_id INTEGER NOT NULL REFERENCES robots(id),
        store TEXT NOT NULL,
        kind TEXT NOT NULL CHECK (kind IN ('self_check_failed', 'missed_window', 'run_done')),
        detail TEXT NOT NULL,
        at TEXT NOT NULL,
        received_ms INTEGER NOT NULL
    );
    CREATE INDEX reports_by_robot ON reports (robot_id, id);",
    // 5: each ingested segment's first and last pose estimates (JSON of `PoseEstimate`), so a
    // frame between two segments is synced across the boundary.
    "ALTER TABLE segments ADD COLUMN first_pose_json TEXT;
    ALTER TABLE segments ADD COLUMN last_pose_json TEXT;",
    // 6: the robot's own id of a report, so a report resent after a lost answer is stored once.
    "ALTER TABLE reports ADD COLUMN report_id TEXT;
    CREATE UNIQUE INDEX reports_once ON reports (robot_id, report_id) WHERE report_id IS NOT NULL;",
];

/// The version this build brings a database to.
pub const SCHEMA_VERSION: i64 = MIGRATIONS.len() as i64;

/// Applies the migrations the database lacks, each in its own transaction with its version row.
pub fn migrate(conn: &Connection) -> Result<(), DbError> {
    conn.execute_batch(
        "CREATE TABLE IF NOT EXISTS schema_version (version INTEGER NOT NULL, applied_ms INTEGER NOT NULL)",
    )?;
    let current: i64 = conn.query_row(
        "SELECT COALESCE(MAX(version), 0) FROM schema_version",
        [],
        |r| r.get(0),
    )?;
    if current > SCHEMA_VERSION {
        return Err(DbError::TooNew {
            found: current,
            supported: SCHEMA_VERSION,
        });
    }
    for (i, sql) in MIGRATIONS.iter().enumerate().skip(current as usize) {
        // IMMEDIATE: two processes opening a fresh database must not both migrate it.
        conn.execute_batch("BEGIN IMMEDIATE")?;
        let applied: i64 = conn.query_row(
            "SELECT COALESCE(MAX(version), 0) FROM schema_version",
            [],
            |r| r.get(0),
        )?;
        let version = i as i64 + 1;
        let result = if applied >= version {
            Ok(())
        } else {
            conn.execute_batch(sql).and_then(|()| {
                conn.execute(
                    "INSERT INTO schema_version (version, applied_ms) VALUES (?1, ?2)",
                    (version, super::now_ms()),
                )
                .map(drop)
            })
        };
        match result {
            Ok(()) => conn.execute_batch("COMMIT")?,
            Err(e) => {
                let _ = conn.execute_batch("ROLLBACK");
                return Err(e.into());
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn migrating_twice_keeps_one_version_row_per_migration() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dock.sqlite");
        drop(super::super::open(&path).unwrap());
        let conn = super::super::open(&path).unwrap();
        let (n, max): (i64, i64) = conn
            .query_row(
                "SELECT COUNT(*), MAX(version) FROM schema_version",
                [],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .unwrap();
        assert_eq!((n, max), (SCHEMA_VERSION, SCHEMA_VERSION));
        let mode: String = conn
            .query_row("PRAGMA journal_mode", [], |r| r.get(0))
            .unwrap();
        assert_eq!(mode, "wal");
    }

    #[test]
    fn a_newer_database_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("dock.sqlite");
        drop(super::super::open(&path).unwrap());
        {
            let c = Connection::open(&path).unwrap();
            c.execute("INSERT INTO schema_version VALUES (99, 0)", [])
                .unwrap();
        }
        assert!(matches!(
            super::super::open(&path),
            Err(DbError::TooNew { found: 99, .. })
        ));
    }
}
