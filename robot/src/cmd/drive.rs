//! `robot drive`: run one tour on real (or pseudo-terminal) devices and record it.

use crate::camera::capture::{self, CaptureConfig, CaptureStats, CaptureThread};
use crate::camera::{CameraDevice, CameraRequest};
use crate::control::live::{self, LiveSummary};
use crate::control::record::TsvRecorder;
use crate::control::step::{ControlConfig, Controller, NOMINAL_WHEELS};
use crate::control::timing::LoopTiming;
use crate::control::tour_file::read_tour;
use crate::devices::roboclaw::{MotorConfig, RoboClaw};
use crate::devices::scip2::{LidarConfig, Utm30lx};
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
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
    /// Stop after this many seconds even if the tour is not done.
    #[arg(long)]
    pub max_duration: Option<f64>,
    /// Tour speed in m/s (the platform's top speed is 1.4; 0.5 keeps camera frames sharp).
    #[arg(long, default_value_t = 0.5)]
    pub speed: f64,
    /// A camera to capture from while driving: `v4l2:/dev/video0` or `sim:SOCKET` (the
    /// simulator's camera). Frames are counted, not recorded.
    #[arg(long)]
    pub camera: Option<String>,
    /// Frames per second taken from the camera.
    #[arg(long, default_value_t = 10.0)]
    pub camera_rate: f64,
}

pub fn run(args: Args) -> Result<()> {
    anyhow::ensure!(
        args.speed > 0.0 && args.speed <= 1.4,
        "--speed {} m/s is outside (0, 1.4]",
        args.speed
    );
    // A camera named wrongly is refused before anything moves; a simulated one connects when
    // the simulator is up.
    let camera = match &args.camera {
        Some(dev) => Some(start_camera(dev, args.camera_rate)?),
        None => None,
    };
    let map = shared::map_io::load_ros_map(&args.map)?;
    let tour = read_tour(&args.tour)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("cannot install the signal handler")?;
    }

    let mut config = ControlConfig::default();
    config.hl.max_speed_mps = args.speed;
    let mut lidar = Utm30lx::new(LidarConfig::new(&args.lidar));
    lidar
        .connect()
        .with_context(|| format!("laser at {}", args.lidar.display()))?;
    let mut motor = RoboClaw::new(MotorConfig::new(&args.motor, NOMINAL_WHEELS));
    motor
        .connect()
        .with_context(|| format!("motor controller at {}", args.motor.display()))?;

    let clock = crate::control::clock::MonotonicClock;
    let mut controller = Controller::new(
        &map.grid,
        &tour,
        config,
        args.seed,
        crate::control::clock::Clock::now_ns(&clock),
    )?;
    let mut recorder = TsvRecorder::create_in(&args.out)?;
    let mut timing = LoopTiming::new(controller.config().period_ns);
    eprintln!(
        "robot drive: {} waypoints, {:.1} m planned",
        tour.waypoints.len(),
        tour.total_length_m
    );
    let summary = live::run(
        &mut controller,
        lidar,
        &mut motor,
        &stop,
        args.max_duration.map(Duration::from_secs_f64),
        &mut timing,
        &mut recorder,
    );
    let camera = camera.map(|(thread, bytes)| (thread.stop(), bytes.load(Ordering::Relaxed)));
    recorder.finish().context("cannot write the run record")?;
    write_summary(&args, &controller, &summary, &timing, camera.as_ref())?;
    if let Some((stats, bytes)) = &camera {
        eprintln!(
            "robot drive: camera {} frames ({:.1} MB), {} errors, {} disconnects{}",
            stats.frames,
            *bytes as f64 / 1e6,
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
    Ok(())
}

/// The camera thread with a sink that only counts bytes (the run log takes its place later).
fn start_camera(device: &str, rate_hz: f64) -> Result<(CaptureThread, Arc<AtomicU64>)> {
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
    let bytes = Arc::new(AtomicU64::new(0));
    let counted = Arc::clone(&bytes);
    let config = CaptureConfig {
        rate_hz,
        ..CaptureConfig::default()
    };
    let thread = capture::spawn(cam, config, move |f| {
        counted.fetch_add(f.jpeg.len() as u64, Ordering::Relaxed);
    })
    .context("cannot start the camera thread")?;
    Ok((thread, bytes))
}

fn write_summary(
    args: &Args,
    controller: &Controller,
    summary: &LiveSummary,
    timing: &LoopTiming,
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
    });
    if let Some((stats, bytes)) = camera {
        json["camera_frames"] = stats.frames.into();
        json["camera_bytes"] = (*bytes).into();
        json["camera_errors"] = stats.errors.into();
        json["camera_disconnects"] = stats.disconnects.into();
    }
    let p = args.out.join("summary.json");
    std::fs::write(&p, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("cannot write {}", p.display()))
}
