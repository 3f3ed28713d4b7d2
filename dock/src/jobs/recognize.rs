//! The `recognize` job kind: one usable frame → product candidates (dense SIFT, NBNN, Hough
//! voting) with soft labels, each placed on the store's shelf sides from the run's calibration,
//! the frame's pose and the laser scan synced to it. Results are `detections` rows keyed by
//! (frame, candidate rank), so a re-run overwrites instead of adding.

use std::path::Path;
use std::sync::Arc;

use rusqlite::{Connection, OptionalExtension, Transaction};
use semantic::{
    project_detection, ImageDetection, ProjectionConfig, ScanView, SizeEvidence, SoftLabel,
};
use serde::{Deserialize, Serialize};
use shared::geometry::Pose2;
use vision::recognize::{recognize_colour_frame, Params};

use super::{JobContext, JobHandler, ResultWriter};
use crate::db::DbError;
use crate::ingest::Calibration;
use crate::store::ProfileCache;

pub use crate::ingest::RECOGNIZE;

/// Payload ingestion writes for each usable frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RecognizePayload {
    pub frame_id: i64,
}

/// Soft labels kept per candidate (the rest of the mass is noise for the virtual map).
const LABELS_KEPT: usize = 5;

/// One candidate as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct Detection {
    pub k: usize,
    pub labels: Vec<SoftLabel>,
    pub score: f64,
    /// Centre x, y and size w, h in frame pixels.
    pub bbox: [f64; 4],
    /// Where it was placed: (side index into the store's sides, along, height, map x, map y),
    /// or why it could not be.
    pub placed: Result<(usize, f64, f64, f64, f64), String>,
}

type Recognized = (i64, Vec<semantic::ShelfSide>, Vec<Detection>);

/// What the handler reads of its frame.
struct FrameRow {
    path: String,
    pose: Option<Pose2>,
    scan: Option<(f64, f64, f64, Vec<u8>)>,
    store: Option<String>,
    calibration: Option<String>,
    run_id: i64,
}

fn load_frame(conn: &Connection, frame_id: i64) -> Result<Option<FrameRow>, DbError> {
    Ok(conn
        .query_row(
            "SELECT f.path, f.x, f.y, f.theta, sc.angle_min, sc.angle_increment, sc.range_max,
                    sc.ranges_f32le, r.store, r.calibration_json, r.id
             FROM frames f JOIN segments s ON s.id = f.segment_id JOIN runs r ON r.id = s.run_id
             LEFT JOIN scans sc ON sc.id = f.scan_id
             WHERE f.id = ?1",
            [frame_id],
            |r| {
                let pose = match (r.get(1)?, r.get(2)?, r.get(3)?) {
                    (Some(x), Some(y), Some(t)) => Some(Pose2::new(x, y, t)),
                    _ => None,
                };
                let scan = match (r.get(4)?, r.get(5)?, r.get(6)?, r.get(7)?) {
                    (Some(a), Some(i), Some(m), Some(b)) => Some((a, i, m, b)),
                    _ => None,
                };
                Ok(FrameRow {
                    path: r.get(0)?,
                    pose,
                    scan,
                    store: r.get(8)?,
                    calibration: r.get(9)?,
                    run_id: r.get(10)?,
                })
            },
        )
        .optional()?)
}

/// The recognition handler: profiles (with their libraries) are loaded once per store and
/// shared by every worker. Recognition itself runs on rayon's global pool, which all workers
/// share, so two workers never oversubscribe the cores with nested pools.
pub struct Recognizer {
    pub profiles: Arc<ProfileCache>,
    pub params: Params,
    pub projection: ProjectionConfig,
    /// Attempts of the semantic job queued when the run's last frame is done.
    pub semantic_attempts: u32,
}

impl Recognizer {
    pub fn new(profiles: Arc<ProfileCache>, semantic_attempts: u32) -> Self {
        Self {
            profiles,
            params: Params::default(),
            projection: ProjectionConfig::default(),
            semantic_attempts,
        }
    }

    /// The frame's run, the store's sides and the frame's detections.
    fn recognize(&self, data_dir: &Path, frame_id: i64) -> Result<Recognized, String> {
        let conn = crate::db::open(&crate::server::db_path(data_dir)).map_err(|e| e.to_string())?;
        let f = load_frame(&conn, frame_id)
            .map_err(|e| e.to_string())?
            .ok_or_else(|| format!("frame {frame_id} does not exist"))?;
        drop(conn);
        let store = f
            .store
            .ok_or_else(|| format!("frame {frame_id}: its run's log header has not arrived"))?;
        let cal: Calibration = serde_json::from_str(f.calibration.as_deref().unwrap_or(""))
            .map_err(|e| format!("frame {frame_id}: run calibration: {e}"))?;
        let profile = self
            .profiles
            .get(data_dir, &store)
            .map_err(|e| format!("store {store}: {e}"))?;
        let path = data_dir.join(&f.path);
        let bytes = std::fs::read(&path).map_err(|e| format!("{}: {e}", path.display()))?;
        let img = image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg)
            .map_err(|e| format!("frame {frame_id}: corrupt JPEG {}: {e}", f.path))?
            .to_rgb8();
        let k = &cal.camera.intrinsics;
        if img.dimensions() != (k.width, k.height) {
            return Err(format!(
                "frame {frame_id} is {}×{} but the run's camera calibration is for {}×{}: \
                 its detections cannot be placed",
                img.width(),
                img.height(),
                k.width,
                k.height
            ));
        }
        let candidates = recognize_colour_frame(&profile.library, &img, &self.params)
            .map_err(|e| format!("frame {frame_id}: recognition: {e}"))?;
        let ranges: Vec<f32> = f
            .scan
            .as_ref()
            .map(|s| {
                s.3.chunks_exact(4)
                    .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect()
            })
            .unwrap_or_default();
        let laser = Pose2::new(cal.laser.x, cal.laser.y, cal.laser.yaw);
        let mut out = Vec::with_capacity(candidates.len());
        for (k, c) in candidates.iter().enumerate() {
            let labels: Vec<SoftLabel> = c
                .labels
                .iter()
                .take(LABELS_KEPT)
                .filter_map(|&(class, prob)| {
                    profile
                        .library
                        .products
                        .get(class as usize)
                        .map(|p| SoftLabel {
                            upc: p.upc.clone(),
                            prob: f64::from(prob),
                        })
                })
                .collect();
            // The box is the most likely product's template at the votes' scale.
            let size = c
                .labels
                .first()
                .and_then(|&(class, _)| profile.library.products.get(class as usize))
                .and_then(|p| p.size_m)
                .map(|[w, h, _]| SizeEvidence {
                    box_px: [f64::from(c.width), f64::from(c.height)],
                    product_m: [f64::from(w), f64::from(h)],
                });
            let det = ImageDetection {
                u: f64::from(c.x),
                v: f64::from(c.y),
                labels: labels.clone(),
                score: f64::from(c.score),
                size,
            };
            let placed = match (&f.scan, f.pose) {
                (Some(s), Some(robot)) => {
                    let view = ScanView {
                        angle_min_rad: s.0,
                        angle_increment_rad: s.1,
                        range_max_m: s.2,
                        ranges: &ranges,
                    };
                    project_detection(
                        &det,
                        &cal.camera,
                        laser,
                        &view,
                        robot,
                        &profile.sides,
                        &self.projection,
                    )
                    .map(|p| (p.side, p.along_m, p.height_m, p.point[0], p.point[1]))
                    .map_err(|e| e.to_string())
                }
                _ => Err("the frame has no pose or no synced scan".to_string()),
            };
            out.push(Detection {
                k,
                labels,
                score: f64::from(c.score),
                bbox: [
                    f64::from(c.x),
                    f64::from(c.y),
                    f64::from(c.width),
                    f64::from(c.height),
                ],
                placed,
            });
        }
        Ok((f.run_id, profile.sides.clone(), out))
    }
}

/// Upserts a frame's detections (and drops ranks a previous attempt had beyond this one's).
pub fn write_detections(
    tx: &Transaction<'_>,
    frame_id: i64,
    run_id: i64,
    profile_sides: &[semantic::ShelfSide],
    dets: &[Detection],
) -> Result<(), DbError> {
    tx.execute(
        "DELETE FROM detections WHERE frame_id = ?1 AND k >= ?2",
        (frame_id, dets.len() as i64),
    )?;
    for d in dets {
        let labels = serde_json::to_string(
            &d.labels
                .iter()
                .map(|l| (l.upc.as_str(), l.prob))
                .collect::<Vec<_>>(),
        )
        .map_err(|e| DbError::Task(e.to_string()))?;
        let upc = d.labels.first().map(|l| l.upc.clone()).unwrap_or_default();
        let (side_index, shelf, side, along, height, mx, my, unplaced) = match &d.placed {
            Ok((i, a, h, x, y)) => {
                let s = profile_sides.get(*i);
                (
                    Some(*i as i64),
                    s.map(|s| s.shelf as i64),
                    s.map(|s| s.side as i64),
                    Some(*a),
                    Some(*h),
                    Some(*x),
                    Some(*y),
                    None,
                )
            }
            Err(why) => (None, None, None, None, None, None, None, Some(why.as_str())),
        };
        tx.execute(
            "INSERT INTO detections (frame_id, k, run_id, upc, labels_json, score,
                 bbox_x, bbox_y, bbox_w, bbox_h, side_index, shelf, side, along_m, height_m,
                 map_x, map_y, unplaced)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16, ?17, ?18)
             ON CONFLICT (frame_id, k) DO UPDATE SET
                 run_id = excluded.run_id, upc = excluded.upc, labels_json = excluded.labels_json,
                 score = excluded.score, bbox_x = excluded.bbox_x, bbox_y = excluded.bbox_y,
                 bbox_w = excluded.bbox_w, bbox_h = excluded.bbox_h,
                 side_index = excluded.side_index, shelf = excluded.shelf, side = excluded.side,
                 along_m = excluded.along_m, height_m = excluded.height_m,
                 map_x = excluded.map_x, map_y = excluded.map_y, unplaced = excluded.unplaced",
            rusqlite::params![
                frame_id,
                d.k as i64,
                run_id,
                upc,
                labels,
                d.score,
                d.bbox[0],
                d.bbox[1],
                d.bbox[2],
                d.bbox[3],
                side_index,
                shelf,
                side,
                along,
                height,
                mx,
                my,
                unplaced,
            ],
        )?;
    }
    Ok(())
}

impl JobHandler for Recognizer {
    fn run(&self, ctx: &JobContext<'_>) -> Result<ResultWriter, String> {
        let p: RecognizePayload =
            serde_json::from_str(ctx.payload).map_err(|e| format!("bad recognize payload: {e}"))?;
        let started = std::time::Instant::now();
        let (run_id, sides, dets) = self.recognize(ctx.data_dir, p.frame_id)?;
        tracing::info!(
            frame = p.frame_id,
            candidates = dets.len(),
            ms = started.elapsed().as_millis() as u64,
            "recognised"
        );
        let attempts = self.semantic_attempts;
        Ok(Box::new(move |tx: &Transaction<'_>| {
            write_detections(tx, p.frame_id, run_id, &sides, &dets)?;
            super::semantic::queue_if_ready(tx, run_id, attempts)
        }))
    }
}
