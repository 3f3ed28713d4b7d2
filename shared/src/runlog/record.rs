//! What a run log holds. Field order is the wire order (postcard), so it is part of the format:
//! append new enum variants at the end and bump [`super::FORMAT_VERSION`] for anything else.

use crate::camera::CameraCalibration;
use crate::geometry::Pose2;
use crate::tour::Tour;
use alloc::string::String;
use alloc::vec::Vec;
use serde::{Deserialize, Serialize};

/// The first record of a run (first record of segment 0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub format_version: u16,
    pub robot_id: String,
    pub run_id: String,
    pub store_id: String,
    /// SHA-256 (lower-case hex) of the map YAML's bytes followed by its image's bytes.
    pub map_hash: String,
    pub software_version: String,
    pub camera: CameraCalibration,
    pub laser: LaserMount,
    pub wheels: WheelGeometry,
    /// Wall-clock start (RFC 3339, UTC), to place the run in the calendar; every stamp in the
    /// log is on the monotonic clock, whose reading at the same instant is `start_monotonic_ns`.
    pub start_wall_clock: String,
    pub start_monotonic_ns: u64,
    pub replay: ReplaySetup,
}

/// The laser's mounting on the base (metres, radians).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LaserMount {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub yaw: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WheelGeometry {
    pub radius_m: f64,
    pub track_m: f64,
    pub ticks_per_rev: f64,
}

/// What rebuilds the controller exactly as it started, so `robot replay` can rerun it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplaySetup {
    /// The map file as the robot was given it (a hint; `map_hash` is what must match).
    pub map_path: String,
    pub tour: Tour,
    pub seed: u64,
    /// The clock reading the controller was created at.
    pub controller_start_ns: u64,
    /// The robot's control configuration, postcard-encoded by the robot (its layout is the
    /// robot software's, named by `software_version`).
    pub control_config: Vec<u8>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Record {
    Header(alloc::boxed::Box<Header>),
    Scan(Scan),
    Odometry(Odometry),
    PoseEstimate(PoseEstimate),
    WheelCommand(WheelCommand),
    LoopTiming(LoopTiming),
    Event(Event),
    CameraFrame(CameraFrame),
    Cycle(Cycle),
    End(End),
}

impl Record {
    /// The variant's name, for summaries.
    pub fn kind(&self) -> &'static str {
        match self {
            Record::Header(_) => "header",
            Record::Scan(_) => "scan",
            Record::Odometry(_) => "odometry",
            Record::PoseEstimate(_) => "pose_estimate",
            Record::WheelCommand(_) => "wheel_command",
            Record::LoopTiming(_) => "loop_timing",
            Record::Event(_) => "event",
            Record::CameraFrame(_) => "camera_frame",
            Record::Cycle(_) => "cycle",
            Record::End(_) => "end",
        }
    }

    /// The record's time on the run's clock (the header's is the start).
    pub fn stamp_ns(&self) -> u64 {
        match self {
            Record::Header(h) => h.start_monotonic_ns,
            Record::Scan(r) => r.stamp_ns,
            Record::Odometry(r) => r.stamp_ns,
            Record::PoseEstimate(r) => r.stamp_ns,
            Record::WheelCommand(r) => r.stamp_ns,
            Record::LoopTiming(r) => r.cycle_start_ns,
            Record::Event(r) => r.stamp_ns,
            Record::CameraFrame(r) => r.stamp_ns,
            Record::Cycle(r) => r.now_ns,
            Record::End(r) => r.stamp_ns,
        }
    }
}

/// One laser scan, stamped when the sensor took it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scan {
    pub stamp_ns: u64,
    /// Numbers the run's scans, so a [`Cycle`] can say which one it used.
    pub seq: u64,
    pub angle_min: f64,
    pub angle_increment: f64,
    pub range_max: f64,
    pub ranges: Ranges,
}

/// Ranges as whole millimetres when that loses nothing (a UTM-30LX reports millimetres), as
/// raw `f32` metres otherwise: replay needs the exact values the controller saw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Ranges {
    /// Millimetres; 0 = no valid return (NaN in metres).
    Millimetres(Vec<u16>),
    Metres(Vec<f32>),
}

impl Ranges {
    /// Millimetres if every range is NaN or exactly `mm as f32 / 1000.0`, else the raw values.
    pub fn from_metres(ranges: &[f32]) -> Self {
        let mut r = Ranges::Millimetres(Vec::with_capacity(ranges.len()));
        r.set_from_metres(ranges);
        r
    }

    /// [`Ranges::from_metres`] into this value's buffer: a caller that recycles its `Ranges`
    /// allocates nothing per scan as long as the kind of ranges does not change.
    pub fn set_from_metres(&mut self, ranges: &[f32]) {
        // Which kind first, so a buffer of the other kind is replaced with one allocation.
        let whole = ranges.iter().all(|&r| whole_millimetres(r).is_some());
        let mm = ranges.iter().map(|&r| whole_millimetres(r).unwrap_or(0));
        match (whole, &mut *self) {
            (true, Ranges::Millimetres(v)) => {
                v.clear();
                v.extend(mm);
            }
            (true, Ranges::Metres(_)) => *self = Ranges::Millimetres(mm.collect()),
            (false, Ranges::Metres(v)) => {
                v.clear();
                v.extend_from_slice(ranges);
            }
            (false, Ranges::Millimetres(_)) => *self = Ranges::Metres(ranges.to_vec()),
        }
    }

    /// The ranges in metres, NaN for no return.
    pub fn to_metres(&self, out: &mut Vec<f32>) {
        out.clear();
        match self {
            Ranges::Millimetres(mm) => out.extend(mm.iter().map(|&v| {
                if v == 0 {
                    f32::NAN
                } else {
                    millimetres_to_metres(v)
                }
            })),
            Ranges::Metres(m) => out.extend_from_slice(m),
        }
    }

    pub fn len(&self) -> usize {
        match self {
            Ranges::Millimetres(v) => v.len(),
            Ranges::Metres(v) => v.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A range as whole millimetres (0 for NaN), if that is exactly what it is.
fn whole_millimetres(r: f32) -> Option<u16> {
    if r.is_nan() {
        return Some(0);
    }
    let m = libm::roundf(r * 1000.0);
    ((1.0..=65535.0).contains(&m) && millimetres_to_metres(m as u16) == r).then_some(m as u16)
}

fn millimetres_to_metres(mm: u16) -> f32 {
    (f64::from(mm) / 1000.0) as f32
}

/// An encoder reading and the odometry pose it gave (odometry frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    pub stamp_ns: u64,
    pub left: u32,
    pub right: u32,
    pub pose: Pose2,
}

/// The localization's estimate in the map frame, with its covariance (x, y, yaw).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseEstimate {
    pub stamp_ns: u64,
    pub pose: Pose2,
    pub cov: [[f64; 3]; 3],
    /// The filter took a scan in this cycle (otherwise the pose is odometry-propagated).
    pub filter_updated: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WheelCommand {
    pub stamp_ns: u64,
    pub left_mps: f64,
    pub right_mps: f64,
    pub v_mps: f64,
    pub w_radps: f64,
    pub mode: Mode,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Mode {
    Driving,
    Stopped(StopCause),
    Finished,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum StopCause {
    StaleScan,
    StaleOdometry,
    DeviceFault,
    LocalizationLost,
    Obstacle,
}

impl StopCause {
    pub fn name(self) -> &'static str {
        match self {
            StopCause::StaleScan => "stale_scan",
            StopCause::StaleOdometry => "stale_odometry",
            StopCause::DeviceFault => "device_fault",
            StopCause::LocalizationLost => "localization_lost",
            StopCause::Obstacle => "obstacle",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LoopTiming {
    pub cycle_start_ns: u64,
    pub duration_ns: u64,
    pub missed_deadline: bool,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Event {
    pub stamp_ns: u64,
    pub kind: EventKind,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum EventKind {
    WaypointReached {
        index: u32,
    },
    /// Given up, with the length of shelf its skip left unphotographed.
    WaypointSkipped {
        index: u32,
        shelf_m: f64,
    },
    TourFinished,
    /// The robot stopped (an obstacle, a fault, lost localization, stale sensors).
    Stopped(StopCause),
    Resumed,
    /// Blocked, the robot set off on a planned detour to waypoint `goal`, `length_m` long.
    Detour {
        goal: u32,
        length_m: f64,
    },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraFrame {
    pub stamp_ns: u64,
    pub seq: u64,
    pub width: u32,
    pub height: u32,
    pub jpeg: Vec<u8>,
}

/// One control cycle's raw inputs, so replay can feed them to the same step. The outputs follow
/// it as Odometry (when `encoders` is set), PoseEstimate, WheelCommand and Event records.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cycle {
    pub now_ns: u64,
    /// The [`Scan`] that arrived since the last cycle, by its `seq`.
    pub scan_seq: Option<u64>,
    pub encoders: Option<EncoderReading>,
    pub device_fault: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct EncoderReading {
    pub stamp_ns: u64,
    pub left: u32,
    pub right: u32,
}

/// The last record of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct End {
    pub stamp_ns: u64,
    pub reason: EndReason,
    /// Camera frames not logged because storage could not keep up.
    pub frames_dropped: u64,
    /// Other records not logged (only while the run was ending for lack of storage).
    pub records_dropped: u64,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum EndReason {
    /// The tour is done.
    Finished,
    /// Interrupted: a signal, an operator, a time limit.
    Stopped,
    /// The storage is full.
    StorageFull,
    /// Storage too slow: the queue stayed full of records other than camera frames.
    QueueOverflow,
    /// Writing failed otherwise; the message says how.
    StorageError(String),
}

impl EndReason {
    pub fn describe(&self) -> String {
        match self {
            EndReason::Finished => "finished".into(),
            EndReason::Stopped => "stopped".into(),
            EndReason::StorageFull => "storage full".into(),
            EndReason::QueueOverflow => "log queue overflow (storage too slow)".into(),
            EndReason::StorageError(e) => alloc::format!("storage error: {e}"),
        }
    }
}
