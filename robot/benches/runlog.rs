//! Run-log writer throughput under the robot's load: 40 Hz scans of 1081 beams with the rest of
//! a cycle's records, plus 10 Hz camera frames of 1280×1024 JPEG size (300–500 kB), on real
//! files. A thread plays the 40 Hz control loop and times its own `record()`/`frame()` calls:
//! the log must never make it miss a deadline.
//!
//! `cargo bench -p robot --bench runlog` (RUNLOG_BENCH_SECS sets the duration, default 20 s).

use robot::runlog::header::default_camera;
use robot::runlog::{RunLogWriter, WriterConfig};
use shared::geometry::Pose2;
use shared::runlog::{
    CameraFrame, Cycle, EncoderReading, EndReason, Header, LaserMount, LoopTiming, Mode, Odometry,
    PoseEstimate, Ranges, Record, ReplaySetup, Scan, WheelCommand, WheelGeometry, FORMAT_VERSION,
};
use std::error::Error;
use std::time::{Duration, Instant};

const PERIOD: Duration = Duration::from_millis(25);
const BEAMS: usize = 1081;

fn header() -> Result<Header, Box<dyn Error>> {
    let tour = serde_json::from_str(
        r#"{"version":1,"map":"m.yaml","mode":"line","dock":{"x":0,"y":0,"theta":0},
        "offset_m":0.61,"spacing_m":0.25,"robot_radius_m":0.25,"segments":[],"connections":[],
        "waypoints":[],"shelf_length_m":0,"connection_length_m":0,"total_length_m":0}"#,
    )?;
    Ok(Header {
        format_version: FORMAT_VERSION,
        robot_id: "bench".into(),
        run_id: "bench".into(),
        store_id: "bench".into(),
        map_hash: String::new(),
        software_version: "bench".into(),
        camera: default_camera(),
        laser: LaserMount {
            x: 0.2,
            y: 0.0,
            z: 0.3,
            yaw: 0.0,
        },
        wheels: WheelGeometry {
            radius_m: 0.0762,
            track_m: 0.42,
            ticks_per_rev: 4096.0,
        },
        start_wall_clock: String::new(),
        start_monotonic_ns: 0,
        replay: ReplaySetup {
            map_path: String::new(),
            tour,
            seed: 0,
            controller_start_ns: 0,
            control_config: Vec::new(),
        },
    })
}

/// Bytes that do not compress, like JPEG data; sizes vary over 300–500 kB.
fn jpeg_like(seq: u64) -> Vec<u8> {
    let len = 300_000 + (seq.wrapping_mul(7919) % 200_001) as usize;
    let mut x = seq.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..len)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        })
        .collect()
}

fn cycle_records(k: u64, now_ns: u64) -> Vec<Record> {
    let ranges: Vec<u16> = (0..BEAMS as u64)
        .map(|i| (500 + (i * 37 + k * 11) % 29_000) as u16)
        .collect();
    let pose = Pose2::new(k as f64 * 0.0125, 1.0, 0.1);
    vec![
        Record::Scan(Scan {
            stamp_ns: now_ns,
            seq: k,
            angle_min: -2.356,
            angle_increment: 0.004363,
            range_max: 30.0,
            ranges: Ranges::Millimetres(ranges),
        }),
        Record::Cycle(Cycle {
            now_ns,
            scan_seq: Some(k),
            encoders: Some(EncoderReading {
                stamp_ns: now_ns,
                left: k as u32 * 11,
                right: k as u32 * 12,
            }),
            device_fault: false,
        }),
        Record::Odometry(Odometry {
            stamp_ns: now_ns,
            left: k as u32 * 11,
            right: k as u32 * 12,
            pose,
        }),
        Record::PoseEstimate(PoseEstimate {
            stamp_ns: now_ns,
            pose,
            cov: [[1e-4, 0.0, 0.0], [0.0, 1e-4, 0.0], [0.0, 0.0, 1e-5]],
            filter_updated: true,
        }),
        Record::WheelCommand(WheelCommand {
            stamp_ns: now_ns,
            left_mps: 0.5,
            right_mps: 0.5,
            v_mps: 0.5,
            w_radps: 0.0,
            mode: Mode::Driving,
        }),
        Record::LoopTiming(LoopTiming {
            cycle_start_ns: now_ns,
            duration_ns: 400_000,
            missed_deadline: false,
        }),
    ]
}

fn main() -> Result<(), Box<dyn Error>> {
    let secs: u64 = std::env::var("RUNLOG_BENCH_SECS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let dir = tempfile::tempdir()?;
    let mut writer = RunLogWriter::create(dir.path(), header()?, WriterConfig::default())?;
    let cycles = secs * 40;
    let start = Instant::now();
    let mut next = start;
    let (mut worst_record, mut worst_frame) = (Duration::ZERO, Duration::ZERO);
    let mut call_ns: Vec<u64> = Vec::with_capacity(cycles as usize * 7);
    let (mut misses, mut records, mut frames, mut offered_bytes) = (0u64, 0u64, 0u64, 0u64);
    let mut pending_frame = Some(jpeg_like(0));
    for k in 1..=cycles {
        next += PERIOD;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
        let cycle_start = Instant::now();
        let now_ns = (cycle_start - start).as_nanos() as u64;
        // Built before the timed calls: making the data is the sensors' job, not the log's.
        let batch = cycle_records(k, now_ns);
        let frame = if k % 4 == 0 {
            pending_frame.take().map(|jpeg| CameraFrame {
                stamp_ns: now_ns,
                seq: k / 4,
                width: 1280,
                height: 1024,
                jpeg,
            })
        } else {
            None
        };
        for r in batch {
            let t = Instant::now();
            writer.record(r);
            let d = t.elapsed();
            worst_record = worst_record.max(d);
            call_ns.push(d.as_nanos() as u64);
            records += 1;
        }
        if let Some(f) = frame {
            offered_bytes += f.jpeg.len() as u64;
            let t = Instant::now();
            writer.frame(f);
            let d = t.elapsed();
            worst_frame = worst_frame.max(d);
            call_ns.push(d.as_nanos() as u64);
            frames += 1;
        }
        // A deadline miss: this cycle's logging is still going when the next cycle is due.
        if Instant::now() > next + PERIOD {
            misses += 1;
        }
        if pending_frame.is_none() {
            // The camera prepares the next frame between cycles.
            pending_frame = Some(jpeg_like(k / 4 + 1));
        }
    }
    let loop_s = start.elapsed().as_secs_f64();
    let dropped = writer.frames_dropped();
    let report = writer.finish(EndReason::Finished)?;
    let total_s = start.elapsed().as_secs_f64();
    call_ns.sort_unstable();
    let q = |p: f64| call_ns[((call_ns.len() - 1) as f64 * p) as usize] as f64 * 1e-3;
    println!("run-log writer, {secs} s at 40 Hz scans ({BEAMS} beams) + 10 Hz 300-500 kB frames");
    println!(
        "  written      {:.1} MB in {} segment(s), {:.2} MB/s over {:.1} s (offered {:.2} MB/s)",
        report.bytes as f64 * 1e-6,
        report.segments,
        report.bytes as f64 * 1e-6 / total_s,
        total_s,
        offered_bytes as f64 * 1e-6 / loop_s
    );
    println!(
        "  records      {} ({:.0} records/s), {} frames offered, {} dropped, {} syncs",
        report.records,
        report.records as f64 / total_s,
        frames,
        dropped,
        report.syncs
    );
    println!(
        "  enqueue      p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs; worst record() {:.1} µs, worst frame() {:.1} µs",
        q(0.5),
        q(0.99),
        q(0.999),
        worst_record.as_secs_f64() * 1e6,
        worst_frame.as_secs_f64() * 1e6
    );
    println!(
        "  control loop {} cycles, {} records, {} deadline misses",
        cycles, records, misses
    );
    if misses > 0 {
        return Err(format!("{misses} control-loop deadline misses").into());
    }
    Ok(())
}
