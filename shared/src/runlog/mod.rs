//! The robot's run log: every sensor reading, estimate, command, event and camera frame of a
//! run, on the robot's CLOCK_MONOTONIC, in crash-safe segment files (`docs/runlog-format.md`).
//!
//! The record types and the framing codec live here so the robot (writer), the dock (ingestion)
//! and the tools (check, export, replay) decode the same bytes with the same code.

mod frame;
mod record;

pub use frame::{
    decode_segment, decode_segment_header, encode_frame, encode_segment_header, Damage, FrameError,
    SegmentContents, SegmentHeader, FORMAT_VERSION, FRAME_OVERHEAD, MAGIC, MAX_RECORD_BYTES,
    MAX_RUN_ID_BYTES,
};
pub use record::{
    CameraFrame, Cycle, EncoderReading, End, EndReason, Event, EventKind, Header, LaserMount,
    LoopTiming, Mode, Odometry, PoseEstimate, Ranges, Record, ReplaySetup, Scan, StopCause,
    WheelCommand, WheelGeometry,
};
