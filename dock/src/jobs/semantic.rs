//! The `semantic` job kind: once a run's segments are all ingested and its frames all
//! recognised, its placed detections are merged into the virtual map, segmented into
//! departments, and written out: `DIR/runs/<run>/semantic.json`, `semantic_map.png`,
//! `sections.csv`, `sections.json` (each atomically) and the `sections`/`objects` rows.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use rusqlite::{Connection, OptionalExtension, Transaction};
use semantic::result::Evidence;
use semantic::{
    build_semantic_map, ProjectedDetection, SegmentConfig, SemanticMap, SoftLabel, VirtualMap,
    VirtualMapConfig,
};
use serde::{Deserialize, Serialize};
use shared::geometry::Point2;

use super::{queue, JobContext, JobHandler, ResultWriter};
use crate::db::DbError;
use crate::store::ProfileCache;

/// Kind name of semantic-map jobs.
pub const SEMANTIC: &str = "semantic";

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SemanticPayload {
    pub run_id: i64,
}

/// Unique key of a run's semantic job: one per run however often the check passes.
pub fn unique_key(run_id: i64) -> String {
    format!("{SEMANTIC}:run:{run_id}")
}

/// The folder of a run's results.
pub fn run_dir(data_dir: &Path, run_id: i64) -> PathBuf {
    data_dir.join("runs").join(run_id.to_string())
}

/// Errors of finding a run's result.
#[derive(Debug, thiserror::Error)]
pub enum RunResultError {
    #[error("{0}: no dock database there")]
    NoDatabase(PathBuf),
    #[error("no run {0:?}")]
    NoRun(String),
    #[error("run name {0:?} is ambiguous (several robots): give its id")]
    Ambiguous(String),
    #[error("run {0} has no semantic map yet (see `GET /api/v1/runs/{0}`)")]
    NotProcessed(i64),
    #[error(transparent)]
    Db(#[from] DbError),
}

/// The `semantic.json` of a dock's run, given by id or by its name when that is unique
/// (`dock eval --data --run`).
pub fn result_of_run(data_dir: &Path, run: &str) -> Result<PathBuf, RunResultError> {
    let db = crate::server::db_path(data_dir);
    if !db.is_file() {
        return Err(RunResultError::NoDatabase(data_dir.to_path_buf()));
    }
    let conn = crate::db::open(&db)?;
    let by_name = |conn: &Connection| -> Result<Vec<i64>, rusqlite::Error> {
        let mut st = conn.prepare("SELECT id FROM runs WHERE name = ?1")?;
        let rows = st.query_map([run], |r| r.get(0))?;
        rows.collect()
    };
    let ids: Vec<i64> = match run.parse::<i64>() {
        Ok(id) => conn
            .query_row("SELECT id FROM runs WHERE id = ?1", [id], |r| r.get(0))
            .optional()
            .map_err(DbError::from)?
            .into_iter()
            .collect(),
        Err(_) => by_name(&conn).map_err(DbError::from)?,
    };
    let id = match ids[..] {
        [id] => id,
        [] => return Err(RunResultError::NoRun(run.to_string())),
        _ => return Err(RunResultError::Ambiguous(run.to_string())),
    };
    let path = run_dir(data_dir, id).join("semantic.json");
    if !path.is_file() {
        return Err(RunResultError::NotProcessed(id));
    }
    Ok(path)
}

/// Queues the run's semantic job when every segment up to the one with the log's end is
/// ingested, no ingestion or recognition of it is pending or running, and none died (a run
/// with dead jobs is failed, not mapped from part of its frames). Called in the transaction
/// that completes each ingest and recognize job, after that job is marked done.
pub fn queue_if_ready(tx: &Transaction<'_>, run_id: i64, attempts: u32) -> Result<(), DbError> {
    let (last, ingested, busy, dead): (Option<i64>, i64, i64, i64) = tx.query_row(
        "SELECT r.last_segment_index,
                (SELECT COUNT(DISTINCT log_index) FROM segments
                  WHERE run_id = r.id AND log_index IS NOT NULL),
                (SELECT COUNT(*) FROM jobs WHERE run_id = r.id
                  AND kind IN ('ingest', 'recognize') AND state IN ('pending', 'running')),
                (SELECT COUNT(*) FROM jobs WHERE run_id = r.id AND state = 'dead')
         FROM runs r WHERE r.id = ?1",
        [run_id],
        |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?, r.get(3)?)),
    )?;
    let complete = last.is_some_and(|l| ingested == l + 1);
    if complete && busy == 0 && dead == 0 {
        let payload = serde_json::to_string(&SemanticPayload { run_id })
            .map_err(|e| DbError::Task(e.to_string()))?;
        queue::enqueue(
            tx,
            SEMANTIC,
            &payload,
            Some(&unique_key(run_id)),
            attempts,
            crate::db::now_ms(),
        )?;
    }
    Ok(())
}

/// A placed detection as the semantic job reads it back.
struct Placed {
    frame_id: i64,
    side_index: usize,
    along_m: f64,
    height_m: f64,
    map: [f64; 2],
    labels: Vec<SoftLabel>,
    score: f64,
    bbox: [f64; 4],
}

struct RunRow {
    name: String,
    store: Option<String>,
}

fn load_run(conn: &Connection, run_id: i64) -> Result<(RunRow, Vec<Placed>, Vec<Point2>), String> {
    let e = |e: rusqlite::Error| e.to_string();
    let run = conn
        .query_row(
            "SELECT name, store FROM runs WHERE id = ?1",
            [run_id],
            |r| {
                Ok(RunRow {
                    name: r.get(0)?,
                    store: r.get(1)?,
                })
            },
        )
        .optional()
        .map_err(e)?
        .ok_or_else(|| format!("run {run_id} does not exist"))?;
    // Frame then rank order: the virtual map's merging depends on the order of sightings, and
    // a re-run must build the same map.
    let mut st = conn
        .prepare(
            "SELECT frame_id, side_index, along_m, height_m, map_x, map_y, labels_json, score,
                    bbox_x, bbox_y, bbox_w, bbox_h
             FROM detections WHERE run_id = ?1 AND side_index IS NOT NULL ORDER BY frame_id, k",
        )
        .map_err(e)?;
    let rows = st
        .query_map([run_id], |r| {
            let labels: String = r.get(6)?;
            Ok((
                Placed {
                    frame_id: r.get(0)?,
                    side_index: r.get::<_, i64>(1)?.max(0) as usize,
                    along_m: r.get(2)?,
                    height_m: r.get(3)?,
                    map: [r.get(4)?, r.get(5)?],
                    labels: Vec::new(),
                    score: r.get(7)?,
                    bbox: [r.get(8)?, r.get(9)?, r.get(10)?, r.get(11)?],
                },
                labels,
            ))
        })
        .map_err(e)?;
    let mut placed = Vec::new();
    for row in rows {
        let (mut p, labels) = row.map_err(e)?;
        let pairs: Vec<(String, f64)> = serde_json::from_str(&labels)
            .map_err(|err| format!("detection of frame {}: labels: {err}", p.frame_id))?;
        p.labels = pairs
            .into_iter()
            .map(|(upc, prob)| SoftLabel { upc, prob })
            .collect();
        placed.push(p);
    }
    let mut st = conn
        .prepare(
            "SELECT f.x, f.y FROM frames f JOIN segments s ON s.id = f.segment_id
             WHERE s.run_id = ?1 AND f.x IS NOT NULL ORDER BY f.stamp_ns",
        )
        .map_err(e)?;
    let path = st
        .query_map([run_id], |r| Ok(Point2::new(r.get(0)?, r.get(1)?)))
        .map_err(e)?
        .collect::<Result<Vec<_>, _>>()
        .map_err(e)?;
    Ok((run, placed, path))
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> String {
    format!("{}: {e}", path.display())
}

/// Writes `bytes` as `dir/name` through a temporary file and a rename.
fn write_atomic(dir: &Path, name: &str, bytes: &[u8]) -> Result<(), String> {
    let tmp = dir.join(format!("{name}.tmp"));
    let path = dir.join(name);
    std::fs::write(&tmp, bytes).map_err(|e| io_err(&tmp, e))?;
    std::fs::File::open(&tmp)
        .and_then(|f| f.sync_all())
        .map_err(|e| io_err(&tmp, e))?;
    std::fs::rename(&tmp, &path).map_err(|e| io_err(&path, e))
}

/// The semantic-map handler; shares the store profiles with recognition.
pub struct SemanticMapper {
    pub profiles: Arc<ProfileCache>,
    pub virtual_map: VirtualMapConfig,
    pub segment: SegmentConfig,
}

impl SemanticMapper {
    pub fn new(profiles: Arc<ProfileCache>) -> Self {
        Self {
            profiles,
            virtual_map: VirtualMapConfig::default(),
            segment: SegmentConfig::default(),
        }
    }

    /// Builds the run's map and writes its files; returns it.
    pub fn build(&self, data_dir: &Path, run_id: i64) -> Result<SemanticMap, String> {
        let conn = crate::db::open(&crate::server::db_path(data_dir)).map_err(|e| e.to_string())?;
        let (run, placed, path) = load_run(&conn, run_id)?;
        drop(conn);
        let store = run
            .store
            .ok_or_else(|| format!("run {run_id}: no store id (the log header never arrived)"))?;
        let profile = self
            .profiles
            .get(data_dir, &store)
            .map_err(|e| format!("store {store}: {e}"))?;
        let mut vm = VirtualMap::new(profile.sides.clone(), self.virtual_map);
        for p in &placed {
            let det = ProjectedDetection {
                point: [p.map[0], p.map[1], p.height_m],
                side: p.side_index,
                along_m: p.along_m,
                height_m: p.height_m,
                labels: p.labels.clone(),
                score: p.score,
                evidence: Some(Evidence {
                    frame_id: p.frame_id,
                    bbox_px: [
                        (p.bbox[0] - p.bbox[2] / 2.0) as f32,
                        (p.bbox[1] - p.bbox[3] / 2.0) as f32,
                        p.bbox[2] as f32,
                        p.bbox[3] as f32,
                    ],
                    upc: p.labels.first().map(|l| l.upc.clone()).unwrap_or_default(),
                    score: p.score,
                }),
            };
            vm.add(&det, &profile.catalog)
                .map_err(|e| format!("run {run_id}, frame {}: {e}", p.frame_id))?;
        }
        let map = build_semantic_map(&store, &run.name, &vm, &profile.catalog, &self.segment)
            .map_err(|e| format!("run {run_id}: segmentation: {e}"))?;
        let grid = shared::map_io::load_ros_map(&profile.map_yaml())
            .map_err(|e| format!("store {store}: {e}"))?
            .grid;
        let dir = run_dir(data_dir, run_id);
        std::fs::create_dir_all(&dir).map_err(|e| io_err(&dir, e))?;
        let json = serde_json::to_string_pretty(&map).map_err(|e| e.to_string())?;
        write_atomic(&dir, "semantic.json", json.as_bytes())?;
        let img = semantic::render::render_semantic_map(&grid, &map, Some(path.as_slice()))
            .map_err(|e| format!("run {run_id}: rendering: {e}"))?;
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| format!("run {run_id}: rendering: {e}"))?;
        write_atomic(&dir, "semantic_map.png", &png)?;
        write_atomic(
            &dir,
            "sections.csv",
            semantic::export::sections_csv(&map).as_bytes(),
        )?;
        let sections = semantic::export::sections_json(&map).map_err(|e| e.to_string())?;
        write_atomic(&dir, "sections.json", sections.as_bytes())?;
        Ok(map)
    }
}

/// Replaces the run's section and object rows with the map's.
pub fn write_map_rows(tx: &Transaction<'_>, run_id: i64, map: &SemanticMap) -> Result<(), DbError> {
    tx.execute("DELETE FROM sections WHERE run_id = ?1", [run_id])?;
    tx.execute("DELETE FROM objects WHERE run_id = ?1", [run_id])?;
    for (k, s) in map.sections.iter().enumerate() {
        tx.execute(
            "INSERT INTO sections (run_id, k, shelf, side, department, start_m, end_m, length_m)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8)",
            rusqlite::params![
                run_id,
                k as i64,
                s.shelf as i64,
                s.side as i64,
                s.department,
                s.start_m,
                s.end_m,
                s.length_m()
            ],
        )?;
    }
    for (k, o) in map.objects.iter().enumerate() {
        let evidence =
            serde_json::to_string(&o.evidence).map_err(|e| DbError::Task(e.to_string()))?;
        tx.execute(
            "INSERT INTO objects (run_id, k, shelf, side, along_m, height_m, upc, initial_upc,
                 department, confidence, sightings, evidence_json)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12)",
            rusqlite::params![
                run_id,
                k as i64,
                o.shelf as i64,
                o.side as i64,
                o.along_m,
                o.height_m,
                o.upc,
                o.initial_upc,
                o.department,
                o.confidence,
                o.sightings as i64,
                evidence
            ],
        )?;
    }
    Ok(())
}

impl JobHandler for SemanticMapper {
    fn run(&self, ctx: &JobContext<'_>) -> Result<ResultWriter, String> {
        let p: SemanticPayload =
            serde_json::from_str(ctx.payload).map_err(|e| format!("bad semantic payload: {e}"))?;
        let map = self.build(ctx.data_dir, p.run_id)?;
        Ok(Box::new(move |tx: &Transaction<'_>| {
            write_map_rows(tx, p.run_id, &map)
        }))
    }
}
