//! Ingestion of a stored segment: every camera frame gets the robot's pose at its timestamp
//! (interpolated between the two pose estimates around it) and the laser scan nearest it; frames
//! whose pose is doubtful (estimates too far apart, covariance too large, or none around them)
//! are flagged and kept out of recognition; the usable ones are queued for `recognize`.
//!
//! A frame near a segment boundary may lie past its own segment's last estimate (or before its
//! first): each ingested segment's first and last estimates are kept in `segments`, and every
//! ingestion re-syncs the run's `no_pose` frames against its neighbours' — so a boundary frame
//! gets its pose whichever of the two segments is ingested last.

use std::path::{Path, PathBuf};

use rusqlite::Transaction;
use shared::geometry::wrap_angle;
use shared::runlog::{decode_segment, CameraFrame, PoseEstimate, Record, Scan};

use crate::db::DbError;
use crate::jobs::ingest::IngestInput;
use crate::jobs::{queue, ResultWriter};

/// Kind of the recognition jobs ingestion queues (handled by the recognition code).
pub const RECOGNIZE: &str = "recognize";

/// Bounds beyond which a frame's pose is not trusted.
#[derive(Debug, Clone, Copy)]
pub struct IngestConfig {
    /// Longest interval between the two estimates a pose is interpolated from.
    pub max_pose_gap_ns: u64,
    /// Largest position standard deviation (m), from the larger of var(x), var(y).
    pub max_position_sigma_m: f64,
    /// Largest heading standard deviation (rad).
    pub max_heading_sigma_rad: f64,
    /// Attempts of the recognition jobs queued.
    pub recognize_attempts: u32,
}

impl Default for IngestConfig {
    fn default() -> Self {
        Self {
            max_pose_gap_ns: 250_000_000,
            max_position_sigma_m: 0.15,
            max_heading_sigma_rad: 0.10,
            recognize_attempts: 5,
        }
    }
}

/// Why a frame is, or is not, usable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flag {
    Ok,
    NoPose,
    PoseGap,
    Covariance,
}

impl Flag {
    pub fn as_str(self) -> &'static str {
        match self {
            Flag::Ok => "ok",
            Flag::NoPose => "no_pose",
            Flag::PoseGap => "pose_gap",
            Flag::Covariance => "covariance",
        }
    }
}

/// A frame's pose at its timestamp.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyncedPose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub cov: [[f64; 3]; 3],
    /// Interval between the two estimates it was interpolated from.
    pub gap_ns: u64,
}

/// The pose at `t` between the estimates around it (`poses` sorted by stamp), or None outside
/// them. An estimate exactly at `t` is used as is.
pub fn pose_at(poses: &[PoseEstimate], t: u64) -> Option<SyncedPose> {
    let i = poses.partition_point(|p| p.stamp_ns <= t);
    let a = poses.get(i.checked_sub(1)?)?;
    if a.stamp_ns == t {
        return Some(SyncedPose {
            x: a.pose.x,
            y: a.pose.y,
            theta: a.pose.theta,
            cov: a.cov,
            gap_ns: 0,
        });
    }
    let b = poses.get(i)?;
    let gap = b.stamp_ns - a.stamp_ns;
    let s = (t - a.stamp_ns) as f64 / gap as f64;
    let lerp = |u: f64, v: f64| u + (v - u) * s;
    let mut cov = [[0.0; 3]; 3];
    for (r, row) in cov.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = lerp(a.cov[r][c], b.cov[r][c]);
        }
    }
    Some(SyncedPose {
        x: lerp(a.pose.x, b.pose.x),
        y: lerp(a.pose.y, b.pose.y),
        theta: wrap_angle(a.pose.theta + wrap_angle(b.pose.theta - a.pose.theta) * s),
        cov,
        gap_ns: gap,
    })
}

/// Whether a frame with this pose may go to recognition.
pub fn classify(pose: Option<&SyncedPose>, config: &IngestConfig) -> Flag {
    let Some(p) = pose else {
        return Flag::NoPose;
    };
    if p.gap_ns > config.max_pose_gap_ns {
        return Flag::PoseGap;
    }
    let pos_var = p.cov[0][0].max(p.cov[1][1]);
    if !(pos_var.sqrt() <= config.max_position_sigma_m
        && p.cov[2][2].sqrt() <= config.max_heading_sigma_rad)
    {
        return Flag::Covariance;
    }
    Flag::Ok
}

/// Index of the scan nearest `t` (`scans` sorted by stamp).
pub fn nearest_scan(scans: &[Scan], t: u64) -> Option<usize> {
    let i = scans.partition_point(|s| s.stamp_ns < t);
    [i.checked_sub(1), (i < scans.len()).then_some(i)]
        .into_iter()
        .flatten()
        .min_by_key(|&k| scans[k].stamp_ns.abs_diff(t))
}

struct FrameOut {
    seq: u64,
    stamp_ns: u64,
    rel_path: String,
    width: u32,
    height: u32,
    pose: Option<SyncedPose>,
    flag: Flag,
    scan: Option<usize>,
}

fn io_err(path: &Path, e: std::io::Error) -> String {
    format!("{}: {e}", path.display())
}

/// Writes `bytes` to `path` atomically (a re-run rewrites the same file).
fn write_file(path: &Path, bytes: &[u8]) -> Result<(), String> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    }
    let tmp = path.with_extension("jpg.tmp");
    std::fs::write(&tmp, bytes).map_err(|e| io_err(&tmp, e))?;
    std::fs::File::open(&tmp)
        .and_then(|f| f.sync_all())
        .map_err(|e| io_err(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io_err(path, e))
}

/// The `ingest` function: parses the segment, writes the frames' JPEG files under `data_dir`
/// and returns the writer of the frame, scan and recognition-job rows.
pub fn ingest_segment(
    input: &IngestInput,
    data_dir: &Path,
    config: &IngestConfig,
) -> Result<ResultWriter, String> {
    let bytes = std::fs::read(&input.path).map_err(|e| io_err(&input.path, e))?;
    let contents = decode_segment(&bytes).map_err(|e| format!("{}: {e}", input.path.display()))?;
    if let Some(d) = &contents.damage {
        tracing::warn!("{}: read up to damage: {d:?}", input.path.display());
    }
    let mut poses: Vec<PoseEstimate> = Vec::new();
    let mut scans: Vec<Scan> = Vec::new();
    let mut frames: Vec<CameraFrame> = Vec::new();
    let mut run = RunFacts {
        segment_index: contents.header.segment_index,
        header: None,
        last: false,
    };
    for (_, r) in contents.records {
        match r {
            Record::PoseEstimate(p) => poses.push(p),
            Record::Scan(s) => scans.push(s),
            Record::CameraFrame(f) => frames.push(f),
            Record::Header(h) => {
                let calibration = Calibration {
                    camera: h.camera,
                    laser: h.laser,
                };
                let json = serde_json::to_string(&calibration)
                    .map_err(|e| format!("{}: calibration: {e}", input.path.display()))?;
                run.header = Some((h.store_id.clone(), json));
            }
            Record::End(_) => run.last = true,
            _ => {}
        }
    }
    poses.sort_by_key(|p| p.stamp_ns);
    scans.sort_by_key(|s| s.stamp_ns);
    let edge_json = |p: Option<&PoseEstimate>| {
        p.map(serde_json::to_string)
            .transpose()
            .map_err(|e| format!("{}: pose: {e}", input.path.display()))
    };
    let first_pose = edge_json(poses.first())?;
    let last_pose = edge_json(poses.last())?;
    let frame_dir: PathBuf = Path::new("frames")
        .join(&input.robot)
        .join(&input.run)
        .join(input.segment_id.to_string());
    let mut out = Vec::with_capacity(frames.len());
    for f in &frames {
        let rel = frame_dir.join(format!("{:08}.jpg", f.seq));
        write_file(&data_dir.join(&rel), &f.jpeg)?;
        let pose = pose_at(&poses, f.stamp_ns);
        out.push(FrameOut {
            seq: f.seq,
            stamp_ns: f.stamp_ns,
            rel_path: rel.to_string_lossy().into_owned(),
            width: f.width,
            height: f.height,
            flag: classify(pose.as_ref(), config),
            pose,
            scan: nearest_scan(&scans, f.stamp_ns),
        });
    }
    let segment_id = input.segment_id;
    let config = *config;
    let attempts = config.recognize_attempts;
    Ok(Box::new(move |tx: &Transaction<'_>| {
        write_rows(tx, segment_id, &out, &scans, attempts)?;
        let run_id = record_run_facts(tx, segment_id, &run)?;
        tx.execute(
            "UPDATE segments SET first_pose_json = ?2, last_pose_json = ?3 WHERE id = ?1",
            (segment_id, &first_pose, &last_pose),
        )?;
        sync_across_segments(tx, run_id, &config)?;
        crate::jobs::semantic::queue_if_ready(tx, run_id, attempts)
    }))
}

/// The camera calibration and laser mounting of a run, from its log header: what projecting
/// its detections needs (`runs.calibration_json`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Calibration {
    pub camera: shared::camera::CameraCalibration,
    pub laser: shared::runlog::LaserMount,
}

/// What a segment tells about its run: its place in the log, the header (store id and
/// calibration, in the first segment) and whether it is the last (it holds the `End` record).
struct RunFacts {
    segment_index: u32,
    header: Option<(String, String)>,
    last: bool,
}

/// Records the run facts; returns the run's row id.
fn record_run_facts(tx: &Transaction<'_>, segment_id: i64, f: &RunFacts) -> Result<i64, DbError> {
    let run_id: i64 = tx.query_row(
        "UPDATE segments SET log_index = ?2 WHERE id = ?1 RETURNING run_id",
        (segment_id, f.segment_index),
        |r| r.get(0),
    )?;
    if let Some((store, calibration)) = &f.header {
        tx.execute(
            "UPDATE runs SET store = ?2, calibration_json = ?3 WHERE id = ?1",
            (run_id, store, calibration),
        )?;
    }
    if f.last {
        tx.execute(
            "UPDATE runs SET last_segment_index = ?2 WHERE id = ?1",
            (run_id, f.segment_index),
        )?;
    }
    Ok(run_id)
}

fn to_i64(v: u64) -> i64 {
    i64::try_from(v).unwrap_or(i64::MAX)
}

/// Upserts keyed by (segment, seq) and unique job keys: a re-run writes the same rows again.
fn write_rows(
    tx: &Transaction<'_>,
    segment_id: i64,
    frames: &[FrameOut],
    scans: &[Scan],
    attempts: u32,
) -> Result<(), DbError> {
    let now = crate::db::now_ms();
    for f in frames {
        let scan_id: Option<i64> = match f.scan.and_then(|k| scans.get(k)) {
            None => None,
            Some(s) => {
                let mut ranges = Vec::new();
                s.ranges.to_metres(&mut ranges);
                let blob: Vec<u8> = ranges.iter().flat_map(|r| r.to_le_bytes()).collect();
                Some(tx.query_row(
                    "INSERT INTO scans (segment_id, seq, stamp_ns, angle_min, angle_increment, range_max, ranges_f32le)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)
                     ON CONFLICT (segment_id, seq) DO UPDATE SET stamp_ns = excluded.stamp_ns
                     RETURNING id",
                    (segment_id, to_i64(s.seq), to_i64(s.stamp_ns), s.angle_min, s.angle_increment, s.range_max, blob),
                    |r| r.get(0),
                )?)
            }
        };
        let cov = f
            .pose
            .map(|p| serde_json::to_string(&p.cov))
            .transpose()
            .map_err(|e| DbError::Task(e.to_string()))?;
        let frame_id: i64 = tx.query_row(
            "INSERT INTO frames (segment_id, seq, stamp_ns, path, width, height, x, y, theta, cov_json, pose_gap_ns, flag, scan_id)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13)
             ON CONFLICT (segment_id, seq) DO UPDATE SET
                 stamp_ns = excluded.stamp_ns, path = excluded.path, x = excluded.x, y = excluded.y,
                 theta = excluded.theta, cov_json = excluded.cov_json,
                 pose_gap_ns = excluded.pose_gap_ns, flag = excluded.flag, scan_id = excluded.scan_id
             RETURNING id",
            rusqlite::params![
                segment_id,
                to_i64(f.seq),
                to_i64(f.stamp_ns),
                f.rel_path,
                f.width,
                f.height,
                f.pose.map(|p| p.x),
                f.pose.map(|p| p.y),
                f.pose.map(|p| p.theta),
                cov,
                f.pose.map(|p| to_i64(p.gap_ns)),
                f.flag.as_str(),
                scan_id,
            ],
            |r| r.get(0),
        )?;
        if f.flag == Flag::Ok {
            queue_recognition(tx, frame_id, attempts, now)?;
        }
    }
    Ok(())
}

fn queue_recognition(
    tx: &Transaction<'_>,
    frame_id: i64,
    attempts: u32,
    now: i64,
) -> Result<(), DbError> {
    let payload = format!("{{\"frame_id\":{frame_id}}}");
    let key = format!("{RECOGNIZE}:frame:{frame_id}");
    queue::enqueue(tx, RECOGNIZE, &payload, Some(&key), attempts, now).map(|_| ())
}

/// Syncs the run's `no_pose` frames with the edge estimates of their own segment and of the
/// segments just before and after it in the log, where those are ingested; the frames that get
/// a trusted pose are queued for recognition.
fn sync_across_segments(
    tx: &Transaction<'_>,
    run_id: i64,
    config: &IngestConfig,
) -> Result<(), DbError> {
    let mut stmt = tx.prepare(
        "SELECT f.id, f.stamp_ns, s.first_pose_json, s.last_pose_json,
                (SELECT p.last_pose_json FROM segments p
                  WHERE p.run_id = s.run_id AND p.log_index = s.log_index - 1 LIMIT 1),
                (SELECT n.first_pose_json FROM segments n
                  WHERE n.run_id = s.run_id AND n.log_index = s.log_index + 1 LIMIT 1)
         FROM frames f JOIN segments s ON s.id = f.segment_id
         WHERE s.run_id = ?1 AND f.flag = 'no_pose'",
    )?;
    type Row = (i64, i64, [Option<String>; 4]);
    let rows: Vec<Row> = stmt
        .query_map([run_id], |r| {
            Ok((
                r.get(0)?,
                r.get(1)?,
                [r.get(2)?, r.get(3)?, r.get(4)?, r.get(5)?],
            ))
        })?
        .collect::<Result<_, _>>()?;
    let now = crate::db::now_ms();
    for (frame_id, stamp, edges) in rows {
        let mut poses = Vec::with_capacity(4);
        for json in edges.iter().flatten() {
            let p: PoseEstimate =
                serde_json::from_str(json).map_err(|e| DbError::Task(format!("edge pose: {e}")))?;
            poses.push(p);
        }
        poses.sort_by_key(|p| p.stamp_ns);
        poses.dedup_by_key(|p| p.stamp_ns);
        let Some(pose) = u64::try_from(stamp).ok().and_then(|t| pose_at(&poses, t)) else {
            continue;
        };
        let flag = classify(Some(&pose), config);
        let cov = serde_json::to_string(&pose.cov).map_err(|e| DbError::Task(e.to_string()))?;
        tx.execute(
            "UPDATE frames SET x = ?2, y = ?3, theta = ?4, cov_json = ?5, pose_gap_ns = ?6, flag = ?7
             WHERE id = ?1",
            rusqlite::params![
                frame_id,
                pose.x,
                pose.y,
                pose.theta,
                cov,
                to_i64(pose.gap_ns),
                flag.as_str()
            ],
        )?;
        if flag == Flag::Ok {
            queue_recognition(tx, frame_id, config.recognize_attempts, now)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::geometry::Pose2;

    fn est(t: u64, x: f64, theta: f64, var: f64) -> PoseEstimate {
        PoseEstimate {
            stamp_ns: t,
            pose: Pose2 {
                x,
                y: 2.0 * x,
                theta,
            },
            cov: [[var, 0.0, 0.0], [0.0, var, 0.0], [0.0, 0.0, var / 10.0]],
            filter_updated: true,
        }
    }

    #[test]
    fn poses_interpolate_between_estimates_and_across_the_angle_wrap() {
        let poses = [est(100, 0.0, 3.0, 0.01), est(200, 1.0, -3.0, 0.03)];
        let p = pose_at(&poses, 150).unwrap();
        assert!((p.x - 0.5).abs() < 1e-12 && (p.y - 1.0).abs() < 1e-12);
        // 3.0 → −3.0 is a turn of 2π − 6 through π, not −6 through 0.
        assert!(
            (wrap_angle(p.theta - std::f64::consts::PI)).abs() < 1e-9,
            "{}",
            p.theta
        );
        assert!((p.cov[0][0] - 0.02).abs() < 1e-12);
        assert_eq!(p.gap_ns, 100);
        assert_eq!(pose_at(&poses, 100).unwrap().x, 0.0);
        assert!(pose_at(&poses, 99).is_none() && pose_at(&poses, 201).is_none());
    }

    #[test]
    fn frames_with_a_pose_gap_or_a_wide_covariance_are_flagged() {
        let c = IngestConfig::default();
        let poses = [
            est(0, 0.0, 0.0, 0.001),
            est(100_000_000, 1.0, 0.0, 0.001),
            est(900_000_000, 2.0, 0.0, 0.001),
        ];
        assert_eq!(classify(pose_at(&poses, 50_000_000).as_ref(), &c), Flag::Ok);
        assert_eq!(
            classify(pose_at(&poses, 500_000_000).as_ref(), &c),
            Flag::PoseGap
        );
        assert_eq!(classify(None, &c), Flag::NoPose);
        let wide = [est(0, 0.0, 0.0, 0.1), est(100, 0.0, 0.0, 0.1)];
        assert_eq!(classify(pose_at(&wide, 50).as_ref(), &c), Flag::Covariance);
    }

    #[test]
    fn the_nearest_scan_is_found_on_either_side() {
        let scan = |t| Scan {
            stamp_ns: t,
            seq: t,
            angle_min: 0.0,
            angle_increment: 0.1,
            range_max: 5.0,
            ranges: shared::runlog::Ranges::from_metres(&[1.0]),
        };
        let scans = [scan(10), scan(20), scan(40)];
        assert_eq!(nearest_scan(&scans, 0), Some(0));
        assert_eq!(nearest_scan(&scans, 16), Some(1));
        assert_eq!(nearest_scan(&scans, 31), Some(2));
        assert_eq!(nearest_scan(&scans, 99), Some(2));
        assert_eq!(nearest_scan(&[], 5), None);
    }
}
