//! Each control cycle as run-log records: its raw inputs (a Scan when one arrived, the Cycle),
//! its outputs (Odometry, PoseEstimate, WheelCommand, Events) and its LoopTiming. Replay builds
//! the outputs with the same [`output_records`], so "reproduces the log" means equal bytes.

use super::writer::{RunLogWriter, WriterReport};
use super::RunLogError;
use crate::control::follow::FollowEvent;
use crate::control::live::{CycleRecord, CycleSink};
use crate::control::step::{
    CycleInput, CycleOutput, Event as StepEvent, Mode as StepMode, StopReason,
};
use crate::laser::LaserScan;
use shared::geometry::Pose2;
use shared::runlog::{
    CameraFrame, Cycle, EncoderReading, EndReason, Event, EventKind, Mode, Odometry, PoseEstimate,
    Ranges, Record, Scan, StopCause, WheelCommand,
};
use std::sync::mpsc::Receiver;

pub fn stop_cause(r: StopReason) -> StopCause {
    match r {
        StopReason::StaleScan => StopCause::StaleScan,
        StopReason::StaleOdometry => StopCause::StaleOdometry,
        StopReason::DeviceFault => StopCause::DeviceFault,
        StopReason::LocalizationLost => StopCause::LocalizationLost,
        StopReason::Obstacle => StopCause::Obstacle,
    }
}

pub fn mode(m: StepMode) -> Mode {
    match m {
        StepMode::Driving => Mode::Driving,
        StepMode::Stopped(r) => Mode::Stopped(stop_cause(r)),
        StepMode::Finished => Mode::Finished,
    }
}

pub fn event_kind(e: &StepEvent) -> EventKind {
    match *e {
        StepEvent::Waypoint(FollowEvent::Reached(i)) => EventKind::WaypointReached {
            index: u32::try_from(i).unwrap_or(u32::MAX),
        },
        StepEvent::Waypoint(FollowEvent::Skipped { index, shelf_m }) => {
            EventKind::WaypointSkipped {
                index: u32::try_from(index).unwrap_or(u32::MAX),
                shelf_m,
            }
        }
        StepEvent::Waypoint(FollowEvent::Finished) => EventKind::TourFinished,
        StepEvent::Stopped(r) => EventKind::Stopped(stop_cause(r)),
        StepEvent::Resumed => EventKind::Resumed,
        StepEvent::Detour { goal, length_m } => EventKind::Detour {
            goal: u32::try_from(goal).unwrap_or(u32::MAX),
            length_m,
        },
    }
}

/// The scan as logged, its ranges in `ranges` (a recycled buffer, or a new one).
pub fn scan_record(scan: &LaserScan, seq: u64, mut ranges: Ranges) -> Scan {
    ranges.set_from_metres(&scan.ranges);
    Scan {
        stamp_ns: scan.stamp_ns,
        seq,
        angle_min: scan.angle_min_rad,
        angle_increment: scan.angle_increment_rad,
        range_max: scan.range_max_m,
        ranges,
    }
}

/// The scan as the controller saw it.
pub fn laser_scan(scan: &Scan, out: &mut LaserScan) {
    out.stamp_ns = scan.stamp_ns;
    out.angle_min_rad = scan.angle_min;
    out.angle_increment_rad = scan.angle_increment;
    out.range_max_m = scan.range_max;
    scan.ranges.to_metres(&mut out.ranges);
}

pub fn cycle_record(input: &CycleInput, scan_seq: Option<u64>) -> Cycle {
    Cycle {
        now_ns: input.now_ns,
        scan_seq,
        encoders: input.encoders.map(|(stamp_ns, c)| EncoderReading {
            stamp_ns,
            left: c.left,
            right: c.right,
        }),
        device_fault: input.device_fault,
    }
}

/// What a cycle produced, in log order, each handed to `emit` (so logging a cycle allocates
/// nothing). `odometry` is the controller's odometry pose after it.
pub fn output_records(
    cycle: &Cycle,
    out: &CycleOutput,
    odometry: Pose2,
    mut emit: impl FnMut(Record),
) {
    let now = cycle.now_ns;
    if let Some(e) = cycle.encoders {
        emit(Record::Odometry(Odometry {
            stamp_ns: e.stamp_ns,
            left: e.left,
            right: e.right,
            pose: odometry,
        }));
    }
    emit(Record::PoseEstimate(PoseEstimate {
        stamp_ns: now,
        pose: out.pose,
        cov: out.cov,
        filter_updated: out.localization_updated,
    }));
    emit(Record::WheelCommand(WheelCommand {
        stamp_ns: now,
        left_mps: out.wheels.left_mps,
        right_mps: out.wheels.right_mps,
        v_mps: out.twist.v_mps,
        w_radps: out.twist.w_radps,
        mode: mode(out.mode),
    }));
    for e in &out.events {
        emit(Record::Event(Event {
            stamp_ns: now,
            kind: event_kind(e),
        }));
    }
}

/// The loop's sink into the run log; also the camera's way in ([`RunLogSink::frame`]).
pub struct RunLogSink {
    writer: RunLogWriter,
    scans: u64,
    /// Frames from the camera thread, handed to the writer every cycle.
    frames: Option<Receiver<CameraFrame>>,
}

impl RunLogSink {
    pub fn new(writer: RunLogWriter) -> Self {
        Self {
            writer,
            scans: 0,
            frames: None,
        }
    }

    /// Takes the camera's frames from `frames` each cycle (the writer has one owner, the loop).
    pub fn with_frames(mut self, frames: Receiver<CameraFrame>) -> Self {
        self.frames = Some(frames);
        self
    }

    /// A camera frame, dropped (and counted) when storage is behind.
    pub fn frame(&mut self, frame: CameraFrame) -> bool {
        self.writer.frame(frame)
    }

    pub fn writer(&self) -> &RunLogWriter {
        &self.writer
    }

    pub fn finish(self, reason: EndReason) -> Result<WriterReport, RunLogError> {
        self.writer.finish(reason)
    }
}

impl CycleSink for RunLogSink {
    fn cycle(&mut self, c: &CycleRecord) {
        if let Some(frames) = &self.frames {
            while let Ok(f) = frames.try_recv() {
                self.writer.frame(f);
            }
        }
        let seq = c.input.scan.map(|s| {
            self.scans += 1;
            let ranges = self.writer.scan_ranges();
            self.writer
                .record(Record::Scan(scan_record(s, self.scans, ranges)));
            self.scans
        });
        let cycle = cycle_record(c.input, seq);
        self.writer.record(Record::Cycle(cycle));
        output_records(&cycle, c.out, c.odometry, |r| {
            self.writer.record(r);
        });
        self.writer
            .record(Record::LoopTiming(shared::runlog::LoopTiming {
                cycle_start_ns: c.cycle_start_ns,
                duration_ns: c.cycle_ns,
                missed_deadline: c.missed,
            }));
    }

    fn halted(&self) -> bool {
        self.writer.halted().is_some()
    }
}
