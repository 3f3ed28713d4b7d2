//! Export to MCAP with Foxglove's message schemas (JSON encoding), so a run opens in Foxglove
//! or Lichtblick: the laser (`/scan`, foxglove.LaserScan in the `laser` frame), the pose
//! estimate (`/pose`, foxglove.PoseInFrame in `map`), the transforms map→base_link (each
//! estimate) and base_link→laser (once) on `/tf` (foxglove.FrameTransform), camera frames
//! (`/camera`, foxglove.CompressedImage) and, given the map, `/map` (foxglove.Grid).
//!
//! Field names follow Foxglove's published schemas (github.com/foxglove/schemas,
//! schemas/jsonschema); message times are the log's CLOCK_MONOTONIC stamps.

use super::reader::RunReader;
use mcap::records::MessageHeader;
use mcap::{WriteOptions, Writer};
use serde_json::{json, Value};
use shared::geometry::Pose2;
use shared::map::{Cell, OccupancyGrid};
use shared::runlog::{Header, Record};
use std::collections::BTreeMap;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error(transparent)]
    Log(#[from] super::RunLogError),
    #[error("cannot write {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
}

/// Messages written per topic.
pub type TopicCounts = BTreeMap<String, u64>;

pub const SCAN_TOPIC: &str = "/scan";
pub const POSE_TOPIC: &str = "/pose";
pub const TF_TOPIC: &str = "/tf";
pub const CAMERA_TOPIC: &str = "/camera";
pub const MAP_TOPIC: &str = "/map";

/// Our own minimal JSON Schemas: the name (`foxglove.X`) is what viewers go by, the properties
/// say what each message holds.
fn schema(name: &str, properties: Value) -> Vec<u8> {
    json!({"title": name, "type": "object", "properties": properties})
        .to_string()
        .into_bytes()
}

fn time_schema() -> Value {
    json!({"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}})
}

fn pose_schema() -> Value {
    json!({"type": "object", "properties": {
        "position": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}},
        "orientation": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}}
    }})
}

fn time(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

/// A yaw about z as a quaternion.
fn yaw_quaternion(yaw: f64) -> Value {
    json!({"x": 0.0, "y": 0.0, "z": (yaw / 2.0).sin(), "w": (yaw / 2.0).cos()})
}

fn pose_json(p: Pose2, z: f64) -> Value {
    json!({"position": {"x": p.x, "y": p.y, "z": z}, "orientation": yaw_quaternion(p.theta)})
}

/// Standard base64 (RFC 4648, with padding): Foxglove's JSON encoding of byte fields.
pub fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for (i, shift) in [18, 12, 6, 0].into_iter().enumerate() {
            if i <= chunk.len() {
                out.push(char::from(ALPHABET[((n >> shift) & 63) as usize]));
            } else {
                out.push('=');
            }
        }
    }
    out
}

struct Channels {
    scan: u16,
    pose: u16,
    tf: u16,
    camera: u16,
    map: u16,
}

struct Out<W: Write + Seek> {
    writer: Writer<W>,
    sequence: u32,
    counts: TopicCounts,
}

impl<W: Write + Seek> Out<W> {
    fn message(
        &mut self,
        channel: u16,
        topic: &str,
        stamp_ns: u64,
        v: &Value,
    ) -> Result<(), ExportError> {
        self.sequence = self.sequence.wrapping_add(1);
        let data = serde_json::to_vec(v)?;
        self.writer.write_to_known_channel(
            &MessageHeader {
                channel_id: channel,
                sequence: self.sequence,
                log_time: stamp_ns,
                publish_time: stamp_ns,
            },
            &data,
        )?;
        *self.counts.entry(topic.to_owned()).or_default() += 1;
        Ok(())
    }
}

fn channels<W: Write + Seek>(w: &mut Writer<W>) -> Result<Channels, ExportError> {
    let none = BTreeMap::new();
    let mut add = |name: &str, props: Value, topic: &str| -> Result<u16, ExportError> {
        let id = w.add_schema(name, "jsonschema", &schema(name, props))?;
        Ok(w.add_channel(id, topic, "json", &none)?)
    };
    let vec3 = json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}});
    let quat = json!({"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}, "w": {"type": "number"}}});
    let numbers = json!({"type": "array", "items": {"type": "number"}});
    let bytes = json!({"type": "string", "contentEncoding": "base64"});
    Ok(Channels {
        scan: add(
            "foxglove.LaserScan",
            json!({"timestamp": time_schema(), "frame_id": {"type": "string"}, "pose": pose_schema(),
                   "start_angle": {"type": "number"}, "end_angle": {"type": "number"},
                   "ranges": numbers, "intensities": numbers}),
            SCAN_TOPIC,
        )?,
        pose: add(
            "foxglove.PoseInFrame",
            json!({"timestamp": time_schema(), "frame_id": {"type": "string"}, "pose": pose_schema()}),
            POSE_TOPIC,
        )?,
        tf: add(
            "foxglove.FrameTransform",
            json!({"timestamp": time_schema(), "parent_frame_id": {"type": "string"},
                   "child_frame_id": {"type": "string"}, "translation": vec3, "rotation": quat}),
            TF_TOPIC,
        )?,
        camera: add(
            "foxglove.CompressedImage",
            json!({"timestamp": time_schema(), "frame_id": {"type": "string"}, "data": bytes,
                   "format": {"type": "string"}}),
            CAMERA_TOPIC,
        )?,
        map: add(
            "foxglove.Grid",
            json!({"timestamp": time_schema(), "frame_id": {"type": "string"}, "pose": pose_schema(),
                   "column_count": {"type": "integer"},
                   "cell_size": {"type": "object", "properties": {"x": {"type": "number"}, "y": {"type": "number"}}},
                   "row_stride": {"type": "integer"}, "cell_stride": {"type": "integer"},
                   "fields": {"type": "array", "items": {"type": "object", "properties": {
                       "name": {"type": "string"}, "offset": {"type": "integer"}, "type": {"type": "integer"}}}},
                   "data": bytes}),
            MAP_TOPIC,
        )?,
    })
}

/// The map as a one-byte-per-cell grid (0 free, 100 occupied, 255 unknown: ROS's occupancy
/// values), bottom row first as Grid's row-major layout from its corner pose expects.
fn grid_json(grid: &OccupancyGrid, stamp_ns: u64) -> Value {
    let data: Vec<u8> = grid
        .cells()
        .iter()
        .map(|c| match c {
            Cell::Free => 0,
            Cell::Occupied => 100,
            Cell::Unknown => 255,
        })
        .collect();
    let r = grid.resolution();
    json!({
        "timestamp": time(stamp_ns),
        "frame_id": "map",
        "pose": pose_json(grid.origin(), 0.0),
        "column_count": grid.width(),
        "cell_size": {"x": r, "y": r},
        "row_stride": grid.width(),
        "cell_stride": 1,
        // foxglove.NumericType UINT8 = 1.
        "fields": [{"name": "occupancy", "offset": 0, "type": 1}],
        "data": base64(&data),
    })
}

/// Writes the run in `dir` to `out` as MCAP; returns the messages per topic.
pub fn export_mcap(
    dir: &Path,
    out: &Path,
    map: Option<&OccupancyGrid>,
) -> Result<TopicCounts, ExportError> {
    let io = |source| ExportError::Io {
        path: out.display().to_string(),
        source,
    };
    let file = std::fs::File::create(out).map_err(io)?;
    let writer = WriteOptions::new()
        .compression(None)
        .profile("")
        .create(BufWriter::new(file))?;
    let mut o = Out {
        writer,
        sequence: 0,
        counts: TopicCounts::new(),
    };
    let ch = channels(&mut o.writer)?;
    let mut header: Option<Header> = None;
    for record in RunReader::open(dir)? {
        match record {
            Record::Header(h) => {
                let t = h.start_monotonic_ns;
                let l = h.laser;
                o.message(ch.tf, TF_TOPIC, t, &json!({
                    "timestamp": time(t), "parent_frame_id": "base_link", "child_frame_id": "laser",
                    "translation": {"x": l.x, "y": l.y, "z": l.z}, "rotation": yaw_quaternion(l.yaw)}))?;
                if let Some(grid) = map {
                    o.message(ch.map, MAP_TOPIC, t, &grid_json(grid, t))?;
                }
                header = Some(*h);
            }
            Record::Scan(s) => {
                let mut ranges = Vec::new();
                s.ranges.to_metres(&mut ranges);
                // No return: 0, which viewers draw at the sensor (JSON has no NaN).
                let ranges: Vec<f64> = ranges
                    .iter()
                    .map(|&r| if r.is_finite() { f64::from(r) } else { 0.0 })
                    .collect();
                let end = s.angle_min + s.angle_increment * (ranges.len().max(1) - 1) as f64;
                o.message(
                    ch.scan,
                    SCAN_TOPIC,
                    s.stamp_ns,
                    &json!({
                    "timestamp": time(s.stamp_ns), "frame_id": "laser",
                    "pose": pose_json(Pose2::default(), 0.0),
                    "start_angle": s.angle_min, "end_angle": end,
                    "ranges": ranges, "intensities": []}),
                )?;
            }
            Record::PoseEstimate(p) => {
                let t = p.stamp_ns;
                o.message(
                    ch.pose,
                    POSE_TOPIC,
                    t,
                    &json!({
                    "timestamp": time(t), "frame_id": "map", "pose": pose_json(p.pose, 0.0)}),
                )?;
                o.message(
                    ch.tf,
                    TF_TOPIC,
                    t,
                    &json!({
                    "timestamp": time(t), "parent_frame_id": "map", "child_frame_id": "base_link",
                    "translation": {"x": p.pose.x, "y": p.pose.y, "z": 0.0},
                    "rotation": yaw_quaternion(p.pose.theta)}),
                )?;
            }
            Record::CameraFrame(f) => {
                o.message(
                    ch.camera,
                    CAMERA_TOPIC,
                    f.stamp_ns,
                    &json!({
                    "timestamp": time(f.stamp_ns), "frame_id": "camera",
                    "data": base64(&f.jpeg), "format": "jpeg"}),
                )?;
            }
            _ => {}
        }
    }
    if let Some(h) = &header {
        let mut meta = BTreeMap::new();
        meta.insert("robot_id".to_owned(), h.robot_id.clone());
        meta.insert("run_id".to_owned(), h.run_id.clone());
        meta.insert("store_id".to_owned(), h.store_id.clone());
        meta.insert("map_hash".to_owned(), h.map_hash.clone());
        meta.insert("start_wall_clock".to_owned(), h.start_wall_clock.clone());
        o.writer.write_metadata(&mcap::records::Metadata {
            name: "run".into(),
            metadata: meta,
        })?;
    }
    o.writer.finish()?;
    Ok(o.counts)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        // RFC 4648 section 10.
        for (raw, enc) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(raw.as_bytes()), enc);
        }
    }
}
