//! The live loop: real devices, real time. The laser streams on its own thread (its driver
//! blocks for a scan and reconnects by itself); the loop, at a fixed rate, reads the encoders,
//! takes the newest scan, runs [`Controller::step`] and sends the wheel speeds.
//!
//! A cycle that overruns its period is counted and the schedule restarts from now rather than
//! bursting to catch up; a stale scan or odometry stops the robot inside the step itself.

use super::clock::{Clock, MonotonicClock};
use super::step::{Controller, CycleInput, CycleOutput, Mode};
use super::timing::LoopTiming;
use crate::devices::{EncoderCounts, Lidar, Scan, WheelDrive};
use crate::laser::LaserScan;
use shared::geometry::Pose2;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// Consecutive failed encoder reads after which the drive counts as failed (each read already
/// retried inside the driver).
const MOTOR_FAULT_AFTER: u32 = 3;

/// One cycle as the run's records see it.
#[derive(Debug, Clone, Copy)]
pub struct CycleRecord<'a> {
    pub input: &'a CycleInput<'a>,
    pub out: &'a CycleOutput,
    /// The controller's odometry pose after the step.
    pub odometry: Pose2,
    pub cycle_start_ns: u64,
    pub cycle_ns: u64,
    pub missed: bool,
}

/// Receives every cycle (the run's record); called after the wheel command went out.
pub trait CycleSink {
    fn cycle(&mut self, c: &CycleRecord);
    /// True once the sink can no longer record (the run log's storage is full or too slow):
    /// the robot must stop rather than drive unrecorded.
    fn halted(&self) -> bool {
        false
    }
}

#[derive(Debug, Clone, Default)]
pub struct LiveSummary {
    pub finished: bool,
    pub interrupted: bool,
    /// A sink could no longer record.
    pub halted: bool,
    pub scans: u64,
    pub lidar_errors: u64,
    pub motor_errors: u64,
    pub duration_s: f64,
}

/// The newest scan from the laser thread, with a sequence number so the loop sees each once.
#[derive(Default)]
struct ScanSlot {
    seq: u64,
    scan: LaserScan,
}

/// Converts a driver scan to the control core's form, stamped on the loop's clock.
pub fn to_laser_scan(scan: &Scan, stamp_ns: u64, range_max_m: f64, out: &mut LaserScan) {
    out.stamp_ns = stamp_ns;
    out.range_max_m = range_max_m;
    let n = scan.beams.len();
    out.angle_min_rad = scan.beams.first().map_or(0.0, |b| b.angle_rad);
    out.angle_increment_rad = match (scan.beams.first(), scan.beams.last()) {
        (Some(a), Some(b)) if n > 1 => (b.angle_rad - a.angle_rad) / (n - 1) as f64,
        _ => 0.0,
    };
    out.ranges.clear();
    out.ranges.extend(
        scan.beams
            .iter()
            .map(|b| if b.valid { b.range_m as f32 } else { f32::NAN }),
    );
}

/// Runs the tour until it finishes or `stop` is set; the motors are stopped on the way out.
pub fn run<L, D>(
    controller: &mut Controller,
    mut lidar: L,
    drive: &mut D,
    stop: &AtomicBool,
    max_duration: Option<Duration>,
    timing: &mut LoopTiming,
    sinks: &mut [&mut dyn CycleSink],
) -> LiveSummary
where
    L: Lidar + Send + 'static,
    D: WheelDrive,
{
    let clock = MonotonicClock;
    let slot = Arc::new(Mutex::new(ScanSlot::default()));
    let lidar_errors = Arc::new(AtomicU64::new(0));
    let quit = Arc::new(AtomicBool::new(false));
    // UTM-30LX maximum range.
    let range_max = 30.0;
    let reader = {
        let (slot, errors, quit) = (
            Arc::clone(&slot),
            Arc::clone(&lidar_errors),
            Arc::clone(&quit),
        );
        std::thread::spawn(move || {
            while !quit.load(Ordering::Relaxed) {
                match lidar.next_scan() {
                    Ok(scan) => {
                        let stamp = clock.at(scan.host_time);
                        if let Ok(mut s) = slot.lock() {
                            s.seq += 1;
                            to_laser_scan(&scan, stamp, range_max, &mut s.scan);
                        }
                    }
                    Err(_) => {
                        errors.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
        })
    };

    let period = controller.config().period_ns;
    let start = clock.now_ns();
    let mut next = start;
    let mut seen = 0u64;
    let mut scan = LaserScan {
        ranges: Vec::with_capacity(1441),
        ..LaserScan::default()
    };
    let mut summary = LiveSummary::default();
    let mut motor_failures = 0u32;
    loop {
        if stop.load(Ordering::Relaxed) {
            summary.interrupted = true;
            break;
        }
        let now = clock.now_ns();
        if max_duration.is_some_and(|d| now - start >= d.as_nanos() as u64) {
            summary.interrupted = true;
            break;
        }
        if now < next {
            std::thread::sleep(Duration::from_nanos(next - now));
        }
        let cycle_start = clock.now_ns();
        let encoders = match drive.read_encoders() {
            Ok(c) => {
                motor_failures = 0;
                Some((clock.now_ns(), c))
            }
            Err(_) => {
                motor_failures += 1;
                summary.motor_errors += 1;
                None::<(u64, EncoderCounts)>
            }
        };
        let fresh = match slot.lock() {
            Ok(s) if s.seq != seen => {
                seen = s.seq;
                scan.clone_from(&s.scan);
                true
            }
            _ => false,
        };
        summary.scans += u64::from(fresh);
        let input = CycleInput {
            now_ns: clock.now_ns(),
            scan: fresh.then_some(&scan),
            encoders,
            device_fault: motor_failures >= MOTOR_FAULT_AFTER,
        };
        let out = controller.step(&input);
        if drive.set_wheel_speeds(out.wheels).is_err() {
            summary.motor_errors += 1;
        }
        let end = clock.now_ns();
        let cycle_ns = end - cycle_start;
        let missed = timing.record(cycle_ns);
        if missed {
            eprintln!(
                "robot drive: cycle took {:.1} ms, over the {:.1} ms period ({} misses so far)",
                cycle_ns as f64 * 1e-6,
                period as f64 * 1e-6,
                timing.misses()
            );
        }
        let record = CycleRecord {
            input: &input,
            out: &out,
            odometry: controller.odometry_pose(),
            cycle_start_ns: cycle_start,
            cycle_ns,
            missed,
        };
        for sink in sinks.iter_mut() {
            sink.cycle(&record);
        }
        if out.mode == Mode::Finished {
            summary.finished = true;
            break;
        }
        if sinks.iter().any(|s| s.halted()) {
            summary.halted = true;
            break;
        }
        next += period;
        if next < end {
            // Overran: restart the schedule instead of bursting.
            next = end + period;
        }
    }
    // Motors first; the controller's serial timeout stops them anyway if this fails.
    let _ = drive.stop();
    quit.store(true, Ordering::Relaxed);
    let _ = reader.join();
    summary.lidar_errors = lidar_errors.load(Ordering::Relaxed);
    summary.duration_s = (clock.now_ns() - start) as f64 * 1e-9;
    summary
}
