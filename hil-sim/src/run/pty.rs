//! The pseudo-terminal transport: the fakes on ptys in real time, the world stepping them on a
//! thread of its own, and the real `robot drive` binary driving the tour through them. The
//! robot's `poses.tsv` and this side's ground truth share CLOCK_MONOTONIC, so they pair up.

use super::score::{truth_at, Sample};
use super::{
    build_world, score, sim_camera, step_people, time_limit_s, Report, RobotUpload, RunConfig,
    Tracks,
};
use crate::camera::{CameraServer, CameraView, ServerConfig};
use crate::fakes::faults::Faults;
use crate::fakes::roboclaw::{RoboClaw, RoboClawModel};
use crate::fakes::runner::spawn;
use crate::fakes::utm30lx::Utm30lx;
use crate::world::boxes::BoxObstacle;
use anyhow::{bail, Context, Result};
use robot::control::clock::{Clock, MonotonicClock};
use robot::control::record::read_poses;
use shared::map::OccupancyGrid;
use shared::tour::Tour;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How often the world steps (and refreshes what the laser sees).
const WORLD_TICK: Duration = Duration::from_millis(2);
const TRACK_EVERY_S: f64 = 0.5;

/// The `robot` binary: as configured, else next to this executable (cargo puts both in the
/// same target directory).
fn robot_binary(cfg: &RunConfig) -> Result<PathBuf> {
    if let Some(p) = &cfg.robot_bin {
        return Ok(p.clone());
    }
    let exe = std::env::current_exe().context("cannot locate this executable")?;
    let dir = exe.parent().context("this executable has no directory")?;
    // Test binaries live one level down, in deps/.
    for candidate in [dir.join("robot"), dir.join("../robot")] {
        if candidate.is_file() {
            return Ok(candidate);
        }
    }
    bail!(
        "cannot find the robot binary next to {} (build it, or pass --robot-bin)",
        exe.display()
    )
}

fn lock<T>(m: &Mutex<T>) -> Result<std::sync::MutexGuard<'_, T>> {
    m.lock()
        .map_err(|_| anyhow::anyhow!("a fake device thread panicked"))
}

pub fn run(
    cfg: &RunConfig,
    grid: &OccupancyGrid,
    tour: &Tour,
    upload: Option<&RobotUpload>,
) -> Result<(Report, Tracks, Vec<BoxObstacle>)> {
    let robot_bin = robot_binary(cfg)?;
    let tour_path = match &cfg.tour {
        Some(p) => p.clone(),
        None => cfg.out.join("plan").join("tour.json"),
    };
    let dev = cfg.out.join("dev");
    std::fs::create_dir_all(&dev).with_context(|| format!("cannot create {}", dev.display()))?;
    let robot_out = cfg.out.join("robot");
    let (mut world, mut crowd, _) = build_world(cfg, grid, tour)?;
    let lidar = Arc::new(Mutex::new(Utm30lx::new(
        Box::new(world.scene()),
        Instant::now(),
    )));
    let motor = Arc::new(Mutex::new(RoboClaw::new(
        RoboClawModel::default(),
        Instant::now(),
    )));
    let (lidar_link, motor_link) = (dev.join("lidar"), dev.join("motor"));
    let lidar_fake = spawn(Arc::clone(&lidar), &lidar_link, Faults::default(), cfg.seed)?;
    let motor_fake = spawn(Arc::clone(&motor), &motor_link, Faults::default(), cfg.seed)?;
    // The camera renders from the latest true state the world loop below publishes.
    let view = Arc::new(Mutex::new(CameraView::of_world(&world, crowd.people())));
    let camera = match &cfg.camera {
        Some(c) => {
            let path = dev.join("camera.sock");
            let published = Arc::clone(&view);
            let sim = sim_camera(c, &cfg.map, &world, cfg.seed)?;
            // The robot records the camera's calibration in its run log, and the dock projects
            // detections with it: it must be the simulated camera's own.
            let calibration = dev.join("camera.json");
            std::fs::write(&calibration, serde_json::to_vec_pretty(sim.calibration())?)
                .with_context(|| format!("cannot write {}", calibration.display()))?;
            let server = CameraServer::spawn(
                &ServerConfig {
                    path: path.clone(),
                    rate_hz: c.rate_hz,
                },
                sim,
                // A poisoned lock only means the world loop died; its last view is still whole.
                move || match published.lock() {
                    Ok(v) => v.clone(),
                    Err(e) => e.into_inner().clone(),
                },
            )?;
            Some((server, path, calibration, c.rate_hz))
        }
        None => None,
    };

    let limit = time_limit_s(cfg, tour);
    let mut command = Command::new(&robot_bin);
    command
        .arg("drive")
        .arg(&cfg.map)
        .arg("--tour")
        .arg(&tour_path)
        .arg("--lidar")
        .arg(&lidar_link)
        .arg("--motor")
        .arg(&motor_link)
        .arg("--out")
        .arg(&robot_out)
        .arg("--log")
        .arg(cfg.out.join("log"))
        .arg("--seed")
        .arg(cfg.seed.to_string())
        .arg("--max-duration")
        .arg(format!("{limit:.1}"))
        .arg("--speed")
        .arg(cfg.speed_mps.to_string());
    if let Some((_, path, calibration, rate_hz)) = &camera {
        command
            .arg("--camera")
            .arg(format!("sim:{}", path.display()))
            .arg("--camera-rate")
            .arg(rate_hz.to_string())
            .arg("--camera-calibration")
            .arg(calibration);
    }
    if let Some(u) = upload {
        command
            .arg("--dock")
            .arg(&u.dock_url)
            .arg("--token")
            .arg(&u.token)
            .arg("--robot-id")
            .arg(&u.robot_id)
            .arg("--store-id")
            .arg(&u.store_id);
    }
    let mut child = command
        .stdin(Stdio::null())
        .spawn()
        .with_context(|| format!("cannot start {}", robot_bin.display()))?;

    let clock = MonotonicClock;
    let t0 = clock.now_ns();
    let seconds = |ns: u64| ns.saturating_sub(t0) as f64 * 1e-9;
    let mut tracks = Tracks {
        people: vec![Vec::new(); cfg.people],
        ..Tracks::default()
    };
    let mut last = Instant::now();
    let mut next_track = 0.0;
    let mut collisions_seen = 0;
    let mut people = Vec::new();
    let deadline = Instant::now() + Duration::from_secs_f64(limit + 60.0);
    let status = loop {
        if let Some(status) = child.try_wait().context("cannot wait for the robot")? {
            break Some(status);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(WORLD_TICK);
        let now = Instant::now();
        let dt = now.duration_since(last).as_secs_f64();
        last = now;
        let pps = lock(&motor)?.speeds();
        world.step(dt, pps)?;
        step_people(&mut world, &mut crowd, dt, &mut people);
        lock(&lidar)?.set_scene(Box::new(world.scene()));
        if camera.is_some() {
            *lock(&view)? = CameraView::of_world(&world, crowd.people());
        }
        if world.collisions() > collisions_seen {
            collisions_seen = world.collisions();
            tracks.collisions.push(world.robot_pose().position());
        }
        let t = seconds(clock.now_ns());
        tracks.truth.push((t, world.robot_pose()));
        if t >= next_track {
            next_track += TRACK_EVERY_S;
            for (track, p) in tracks.people.iter_mut().zip(crowd.people()) {
                track.push(p.position);
            }
        }
    };
    if let Some((server, ..)) = camera {
        server.stop();
    }
    lidar_fake.stop()?;
    motor_fake.stop()?;
    match status {
        Some(s) if s.success() => {}
        Some(s) => bail!("robot drive failed ({s}); see its output above"),
        None => bail!("robot drive did not finish within {:.0} s", limit + 60.0),
    }

    let poses = read_poses(&robot_out.join("poses.tsv"))?;
    let mut samples = Vec::with_capacity(poses.len());
    for p in &poses {
        let t = seconds(p.t_ns);
        tracks.estimate.push((t, p.pose));
        if let Some(truth) = truth_at(&tracks.truth, t) {
            samples.push(Sample {
                t_s: t,
                truth,
                estimate: p.pose,
            });
        }
    }
    let summary_path = robot_out.join("summary.json");
    let summary: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&summary_path)
            .with_context(|| format!("cannot read {}", summary_path.display()))?,
    )
    .with_context(|| format!("{} is not JSON", summary_path.display()))?;
    let num = |k: &str| {
        summary
            .get(k)
            .and_then(serde_json::Value::as_f64)
            .unwrap_or(0.0)
    };
    let events = std::fs::read_to_string(robot_out.join("events.tsv")).unwrap_or_default();
    let report = Report {
        finished: summary
            .get("finished")
            .and_then(serde_json::Value::as_bool)
            .unwrap_or(false),
        collisions: world.collisions() as u64,
        min_clearance_m: world.min_clearance_m(),
        skipped_m: num("skipped_m"),
        skipped_waypoints: num("skipped_waypoints") as usize,
        loop_p50_ms: num("loop_p50_ms"),
        loop_p99_ms: num("loop_p99_ms"),
        loop_max_ms: num("loop_max_ms"),
        deadline_misses: num("deadline_misses") as u64,
        cycles: num("cycles") as u64,
        obstacle_stops: events
            .lines()
            .filter(|l| l.ends_with("stopped:obstacle"))
            .count() as u64,
        duration_s: num("duration_s"),
        ..score(cfg, tour, &tracks, &samples)
    };
    Ok((report, tracks, world.boxes().to_vec()))
}
