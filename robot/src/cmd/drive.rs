//! `robot drive`: run one tour on real (or pseudo-terminal) devices and record it.

use crate::camera::capture::{self, CaptureConfig, CaptureStats, CaptureThread};
use crate::camera::{CameraDevice, CameraRequest};
use crate::control::live::{self, LiveSummary};
use crate::control::record::TsvRecorder;
use crate::control::step::{ControlConfig, Controller, NOMINAL_WHEELS};
use crate::control::timing::LoopTiming;
use crate::control::tour_file::read_tour;
use crate::devices::odometry::WheelGeometry;
use crate::devices::roboclaw::{MotorConfig, RoboClaw};
use crate::devices::scip2::{LidarConfig, Utm30lx};
use crate::runlog::header::{self, RunIdentity};
use crate::runlog::{RunLogSink, RunLogWriter, WriterConfig, WriterReport};
use crate::upload::{find_segments, UploaderConfig};
use anyhow::{Context, Result};
use shared::camera::CameraCalibration;
use shared::map_io::RosMap;
use shared::runlog::{CameraFrame, EndReason, Header};
use shared::tour::Tour;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::time::Duration;

#[derive(clap::Args)]
pub struct Args {
    /// The store map (ROS map_server YAML) the tour was planned on.
    pub map: PathBuf,
    /// The tour to drive (`tour.json` from `robot plan`).
    #[arg(long)]
    pub tour: PathBuf,
    /// The laser's serial device.
    #[arg(long)]
    pub lidar: PathBuf,
    /// The motor controller's serial device.
    #[arg(long)]
    pub motor: PathBuf,
    /// Where `poses.tsv`, `events.tsv` and `summary.json` go.
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the localization filter.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The control loop's SCHED_FIFO priority while driving (1-99; 0 leaves it at normal
    /// priority). Without the right to it (CAP_SYS_NICE or an rtprio limit) the tour runs
    /// anyway, with a warning.
    #[arg(long, default_value_t = crate::control::realtime::DEFAULT_PRIORITY,
          value_parser = clap::value_parser!(u8).range(0..=99))]
    pub realtime_priority: u8,
    /// Stop after this many seconds even if the tour is not done.
    #[arg(long)]
    pub max_duration: Option<f64>,
    /// Tour speed in m/s (the platform's top speed is 1.4; 0.5 keeps camera frames sharp).
    #[arg(long, default_value_t = 0.5)]
    pub speed: f64,
    /// Where the run log goes (default: `OUT/log`); one directory per run.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// The robot's name in the run log.
    #[arg(long, default_value = "robot")]
    pub robot_id: String,
    /// The store's name in the run log (default: the map file's stem).
    #[arg(long)]
    pub store_id: Option<String>,
    /// A camera to capture from while driving: `v4l2:/dev/video0` or `sim:SOCKET` (the
    /// simulator's camera). Its frames go into the run log.
    #[arg(long)]
    pub camera: Option<String>,
    /// Frames per second taken from the camera.
    #[arg(long, default_value_t = 10.0)]
    pub camera_rate: f64,
    /// The camera's calibration (JSON intrinsics and mount, the format of `robot run`'s
    /// `calibration.camera_file`); without it the header records the paper's mount on a
    /// 1280×1024, 60° camera, and the dock projects detections with that.
    #[arg(long, requires = "camera")]
    pub camera_calibration: Option<PathBuf>,
    /// A dock to upload the run's segments to once the run log is finished (as `robot upload`
    /// would); if it cannot be reached the segments stay for the next `robot upload`.
    #[arg(long, requires = "token")]
    pub dock: Option<String>,
    /// This robot's token at `--dock`.
    #[arg(long, requires = "dock")]
    pub token: Option<String>,
}

/// One tour's settings: `robot drive` takes them from its flags, `robot run` from its
/// configuration, and both drive it through [`drive_tour`].
#[derive(Debug, Clone)]
pub struct TourSpec {
    pub map: PathBuf,
    pub tour: PathBuf,
    pub lidar: PathBuf,
    pub motor: PathBuf,
    pub out: PathBuf,
    pub log: PathBuf,
    pub seed: u64,
    /// SCHED_FIFO priority of the loop; 0: normal scheduling.
    pub realtime_priority: u8,
    pub max_duration: Option<f64>,
    pub speed: f64,
    pub robot_id: String,
    pub store_id: String,
    pub camera: Option<String>,
    pub camera_rate: f64,
    pub wheels: WheelGeometry,
    pub calibration: CameraCalibration,
    /// The dock's URL and this robot's token there.
    pub dock: Option<(String, String)>,
}

impl TourSpec {
    fn from_args(args: Args) -> Result<Self> {
        let store_id = args.store_id.clone().unwrap_or_else(|| {
            args.map
                .file_stem()
                .map_or_else(|| "store".into(), |s| s.to_string_lossy().into_owned())
        });
        let calibration = match &args.camera_calibration {
            Some(f) => header::read_camera(f).map_err(anyhow::Error::msg)?,
            None => header::default_camera(),
        };
        Ok(Self {
            log: args.log.clone().unwrap_or_else(|| args.out.join("log")),
            dock: args.dock.zip(args.token),
            map: args.map,
            tour: args.tour,
            lidar: args.lidar,
            motor: args.motor,
            out: args.out,
            seed: args.seed,
            realtime_priority: args.realtime_priority,
            max_duration: args.max_duration,
            speed: args.speed,
            robot_id: args.robot_id,
            store_id,
            camera: args.camera,
            camera_rate: args.camera_rate,
            wheels: NOMINAL_WHEELS,
            calibration,
        })
    }
}

/// How a tour went.
#[derive(Debug, Clone, PartialEq)]
pub struct TourOutcome {
    pub run_id: String,
    pub finished: bool,
    /// Stopped by a signal.
    pub interrupted: bool,
    pub duration_s: f64,
    /// What became of the upload, when a dock was given.
    pub upload: Option<String>,
}

/// A flag set by SIGINT or SIGTERM: the loops that move the robot poll it and stop the motors.
pub fn stop_on_signals() -> Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("cannot install the signal handler")?;
    }
    Ok(stop)
}

pub fn run(args: Args) -> Result<()> {
    let stop = stop_on_signals()?;
    drive_tour(&TourSpec::from_args(args)?, &stop).map(drop)
}

/// Drives one tour on the devices, records it, and uploads it when a dock is given; `stop`
/// ends it early with the motors stopped and the log closed.
pub fn drive_tour(args: &TourSpec, stop: &AtomicBool) -> Result<TourOutcome> {
    anyhow::ensure!(
        args.speed > 0.0 && args.speed <= 1.4,
        "--speed {} m/s is outside (0, 1.4]",
        args.speed
    );
    // A camera named wrongly is refused before anything moves; a simulated one connects when
    // the simulator is up.
    let (camera, frames) = match &args.camera {
        Some(dev) => {
            let (thread, dropped, frames) = start_camera(dev, args.camera_rate)?;
            (Some((thread, dropped)), Some(frames))
        }
        None => (None, None),
    };
    let map = shared::map_io::load_ros_map(&args.map)?;
    let tour = read_tour(&args.tour)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;

    let mut config = ControlConfig::default();
    config.hl.max_speed_mps = args.speed;
    config.wheels = args.wheels;
    let mut lidar = Utm30lx::new(LidarConfig::new(&args.lidar));
    lidar
        .connect()
        .with_context(|| format!("laser at {}", args.lidar.display()))?;
    let mut motor = RoboClaw::new(MotorConfig::new(&args.motor, args.wheels));
    motor
        .connect()
        .with_context(|| format!("motor controller at {}", args.motor.display()))?;

    let clock = crate::control::clock::MonotonicClock;
    let start_ns = crate::control::clock::Clock::now_ns(&clock);
    let mut controller = Controller::new(&map.grid, &tour, config, args.seed, start_ns)?;
    let mut recorder = TsvRecorder::create_in(&args.out)?;
    let log_dir = &args.log;
    let header = run_header(args, &map, &tour, controller.config(), start_ns)?;
    let run_id = header.run_id.clone();
    let writer = RunLogWriter::create(log_dir, header, WriterConfig::default())
        .with_context(|| format!("cannot start the run log in {}", log_dir.display()))?;
    let mut runlog = RunLogSink::new(writer);
    if let Some(frames) = frames {
        runlog = runlog.with_frames(frames);
    }
    let mut timing = LoopTiming::new(controller.config().period_ns);
    eprintln!(
        "robot drive: {} waypoints, {:.1} m planned",
        tour.waypoints.len(),
        tour.total_length_m
    );
    let realtime = args.realtime_priority > 0;
    if realtime {
        match crate::control::realtime::enter(i32::from(args.realtime_priority)) {
            Ok(()) => eprintln!(
                "robot drive: control loop at SCHED_FIFO {}, memory locked",
                args.realtime_priority
            ),
            Err(e) => eprintln!("robot drive: warning: normal priority: {e}"),
        }
    }
    let summary = live::run(
        &mut controller,
        lidar,
        &mut motor,
        stop,
        args.max_duration.map(Duration::from_secs_f64),
        &mut timing,
        &mut [&mut recorder, &mut runlog],
    );
    if realtime {
        crate::control::realtime::leave();
    }
    let camera = camera.map(|(thread, dropped)| (thread.stop(), dropped.load(Ordering::Relaxed)));
    recorder.finish().context("cannot write the run record")?;
    let end = if summary.finished {
        EndReason::Finished
    } else {
        EndReason::Stopped
    };
    let log = runlog
        .finish(end)
        .with_context(|| format!("cannot finish the run log in {}", log_dir.display()))?;
    write_summary(args, &controller, &summary, &timing, &log, camera.as_ref())?;
    if summary.halted {
        eprintln!(
            "robot drive: stopped: the run log ended ({})",
            log.end.as_ref().map_or_else(String::new, |r| r.describe())
        );
    }
    if let Some((stats, dropped)) = &camera {
        eprintln!(
            "robot drive: camera {} frames, {} dropped before the log, {} errors, {} disconnects{}",
            stats.frames,
            dropped,
            stats.errors,
            stats.disconnects,
            stats
                .last_error
                .as_ref()
                .map(|e| format!(" (last: {e})"))
                .unwrap_or_default()
        );
    }
    eprintln!(
        "robot drive: {} after {:.1} s, {} cycles, p99 {:.2} ms, {} deadline misses",
        if summary.finished {
            "finished"
        } else {
            "stopped"
        },
        summary.duration_s,
        timing.cycles(),
        timing.quantile_ms(0.99),
        timing.misses()
    );
    let upload = args
        .dock
        .as_ref()
        .map(|(dock, token)| upload_run(dock, token, log_dir));
    Ok(TourOutcome {
        run_id,
        finished: summary.finished,
        interrupted: summary.interrupted,
        duration_s: summary.duration_s,
        upload,
    })
}

/// Sends the finished run's segments to the dock and says how that went. A failure is reported,
/// not returned: the tour itself went fine, and whatever was not uploaded stays for the next
/// `robot upload`.
pub(crate) fn upload_run(dock: &str, token: &str, log_dir: &Path) -> String {
    let result = find_segments(&[log_dir.to_path_buf()])
        .map_err(anyhow::Error::from)
        .and_then(|paths| {
            let n = paths.len();
            super::upload::send(UploaderConfig::new(dock, token), &paths, false).map(|f| (f, n))
        });
    let outcome = match result {
        Ok((0, n)) => format!("{n} segments uploaded to {dock}"),
        Ok((failed, n)) => format!(
            "{failed} of {n} segments not uploaded to {dock}; they stay in {} for `robot upload`",
            log_dir.display()
        ),
        Err(e) => format!(
            "upload to {dock} failed: {e:#}; the segments stay in {} for `robot upload`",
            log_dir.display()
        ),
    };
    eprintln!("robot drive: {outcome}");
    outcome
}

/// Frames waiting for the control loop to hand them to the run log; more than this and the
/// camera's own frames are dropped (and counted) before they reach it.
const FRAME_QUEUE: usize = 8;

/// The camera thread, feeding a bounded queue the run-log sink drains every cycle.
fn start_camera(
    device: &str,
    rate_hz: f64,
) -> Result<(CaptureThread, Arc<AtomicU64>, Receiver<CameraFrame>)> {
    anyhow::ensure!(
        rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 120.0,
        "--camera-rate {rate_hz} is outside (0, 120]"
    );
    let dev: CameraDevice = device.parse()?;
    let cam = dev
        .open(CameraRequest {
            rate_hz,
            ..CameraRequest::default()
        })
        .with_context(|| format!("camera {device}"))?;
    let dropped = Arc::new(AtomicU64::new(0));
    let counted = Arc::clone(&dropped);
    let (tx, rx) = sync_channel(FRAME_QUEUE);
    let config = CaptureConfig {
        rate_hz,
        ..CaptureConfig::default()
    };
    let thread = capture::spawn(cam, config, move |f| {
        let frame = CameraFrame {
            stamp_ns: f.stamp_ns,
            seq: f.seq,
            width: f.width,
            height: f.height,
            jpeg: f.jpeg,
        };
        if tx.try_send(frame).is_err() {
            counted.fetch_add(1, Ordering::Relaxed);
        }
    })
    .context("cannot start the camera thread")?;
    Ok((thread, dropped, rx))
}

fn write_summary(
    args: &TourSpec,
    controller: &Controller,
    summary: &LiveSummary,
    timing: &LoopTiming,
    log: &WriterReport,
    camera: Option<&(CaptureStats, u64)>,
) -> Result<()> {
    let (skipped_m, skipped) = controller.follower().skipped();
    let mut json = serde_json::json!({
        "finished": summary.finished,
        "interrupted": summary.interrupted,
        "duration_s": summary.duration_s,
        "cycles": timing.cycles(),
        "deadline_misses": timing.misses(),
        "loop_p50_ms": timing.quantile_ms(0.5),
        "loop_p99_ms": timing.quantile_ms(0.99),
        "loop_max_ms": timing.max_ms(),
        "scans": summary.scans,
        "lidar_errors": summary.lidar_errors,
        "motor_errors": summary.motor_errors,
        "waypoints": controller.follower().waypoints().len(),
        "waypoints_done": controller.follower().next_index(),
        "skipped_waypoints": skipped,
        "skipped_m": skipped_m,
        "log_records": log.records,
        "log_bytes": log.bytes,
        "log_segments": log.segments,
        "log_frames_dropped": log.frames_dropped,
        "log_records_dropped": log.records_dropped,
        "log_end": log.end.as_ref().map(|r| r.describe()),
    });
    if let Some((stats, dropped)) = camera {
        json["camera_frames"] = stats.frames.into();
        json["camera_frames_dropped"] = (*dropped).into();
        json["camera_errors"] = stats.errors.into();
        json["camera_disconnects"] = stats.disconnects.into();
    }
    let p = args.out.join("summary.json");
    std::fs::write(&p, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("cannot write {}", p.display()))
}

fn run_header(
    args: &TourSpec,
    map: &RosMap,
    tour: &Tour,
    config: &ControlConfig,
    start_ns: u64,
) -> Result<Header> {
    let wall = header::wall_clock_now();
    let id = RunIdentity {
        run_id: format!("{}-{}", args.robot_id, header::compact_stamp(&wall)),
        robot_id: args.robot_id.clone(),
        store_id: args.store_id.clone(),
        map_path: args.map.display().to_string(),
        map_hash: header::map_hash(&args.map, &map.image_path)?,
        start_wall_clock: wall,
        start_monotonic_ns: start_ns,
    };
    Ok(header::build(
        id,
        config,
        tour,
        args.seed,
        start_ns,
        args.calibration,
    )?)
}
