//! `hil-sim run`: one tour in the simulated store, scored against the ground truth.
//!
//! Two transports with the same protocol code: [`inproc`] steps the fake devices and the
//! robot's control step on simulated time in one process (deterministic, as fast as the CPU
//! allows); [`pty`] runs the fakes on pseudo-terminals in real time and the real `robot drive`
//! binary against them.

pub mod host;
pub mod inproc;
pub mod pty;
pub mod score;

use crate::world::boxes::BoxParams;
use crate::world::people::{Crowd, CrowdParams};
use crate::world::store::{World, WorldParams};
use anyhow::{Context, Result};
use robot::plan::planner::{Maps, PlanParams, Planner};
use robot::plan::shelves::extract_shelves;
use serde::Serialize;
use shared::geometry::{Point2, Pose2};
use shared::map::OccupancyGrid;
use shared::tour::{SegmentMode, Tour};
use std::path::{Path, PathBuf};

/// The simulated robot is the real one's footprint; tours are planned with 2 cm more clearance
/// than the avoidance keeps, so the planned path is always one it accepts.
pub const ROBOT_RADIUS_M: f64 = robot::control::step::ROBOT_RADIUS_M;
pub const PLAN_RADIUS_M: f64 = ROBOT_RADIUS_M + robot::control::step::AVOID_MARGIN_M + 0.02;

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Transport {
    /// Fakes on pseudo-terminals, real time, the real `robot drive` binary.
    Pty,
    /// Everything in this process on simulated time.
    Inproc,
}

#[derive(Debug, Clone)]
pub struct RunConfig {
    pub map: PathBuf,
    pub tour: Option<PathBuf>,
    pub seed: u64,
    pub people: usize,
    pub boxes: usize,
    pub transport: Transport,
    pub out: PathBuf,
    pub carmen: Option<PathBuf>,
    /// Give up after this much (simulated or real) time; default from the tour's length.
    pub max_duration_s: Option<f64>,
    pub speed_mps: f64,
    /// The `robot` binary for the pty transport.
    pub robot_bin: Option<PathBuf>,
    /// Control settings for the in-process transport (default: the robot's); benchmarks use it
    /// to pin the particle count.
    pub control: Option<robot::control::step::ControlConfig>,
    /// The simulated camera; without it the run has no frames.
    pub camera: Option<CameraConfig>,
    /// The wheels' slip.
    pub slip: crate::world::body::SlipModel,
}

/// The simulated camera of a run: what the shelves hold, the product pictures, and the image
/// size and frame rate (`--stock`, `--catalog`, `--camera-size`, `--camera-rate`).
#[derive(Debug, Clone, PartialEq)]
pub struct CameraConfig {
    pub stock: PathBuf,
    /// The catalog's folder or its `catalog.json`.
    pub catalog: PathBuf,
    pub width: u32,
    pub height: u32,
    pub rate_hz: f64,
    /// Tilt of the optical axis from level, radians, negative looking down (the robot records
    /// the same calibration, so the dock projects with it).
    pub pitch_rad: f64,
}

impl CameraConfig {
    /// Small enough to render in real time on the pty transport.
    pub const DEFAULT_SIZE: (u32, u32) = (640, 480);
    pub const DEFAULT_RATE_HZ: f64 = 5.0;
    pub const MAX_PITCH_RAD: f64 = 0.7;

    /// Refuses a size or rate the renderer or the camera link would refuse later, mid-run.
    pub fn check(&self) -> Result<()> {
        anyhow::ensure!(
            (1..=8192).contains(&self.width) && (1..=8192).contains(&self.height),
            "camera size {}x{} is outside 1x1..8192x8192",
            self.width,
            self.height
        );
        anyhow::ensure!(
            self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 120.0,
            "camera rate {} Hz is outside (0, 120]",
            self.rate_hz
        );
        anyhow::ensure!(
            self.pitch_rad.is_finite() && self.pitch_rad.abs() <= Self::MAX_PITCH_RAD,
            "camera pitch {} rad is outside ±{} (beyond it the frame sees the floor or the \
             ceiling, not the shelves)",
            self.pitch_rad,
            Self::MAX_PITCH_RAD
        );
        Ok(())
    }

    /// Time between frames on the run's clock.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.rate_hz).round() as u64
    }
}

/// The run's camera in `world`'s store: its walls, the stocking (which must be of this map)
/// and the catalog's templates; noise and drift seeded from the run's seed.
pub fn sim_camera(
    cam: &CameraConfig,
    map: &Path,
    world: &World,
    seed: u64,
) -> Result<crate::camera::SimCamera> {
    let stocking = crate::stock::load_stocking(&cam.stock)?;
    let map_name = map
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    anyhow::ensure!(
        stocking.map == map_name,
        "{} was stocked for map {:?}, not {:?}",
        cam.stock.display(),
        stocking.map,
        map_name
    );
    let (catalog, dir) = shared::catalog::load_catalog(&cam.catalog)
        .with_context(|| format!("cannot load the catalog {}", cam.catalog.display()))?;
    let assets = crate::camera::SceneAssets::load(
        std::sync::Arc::clone(world.walls()),
        &stocking,
        &catalog,
        &dir,
    )
    .with_context(|| format!("cannot prepare the shelves of {}", cam.stock.display()))?;
    let params = crate::camera::CameraParams {
        seed,
        ..crate::camera::CameraParams::default()
    };
    let mut calibration = crate::camera::calibration(cam.width, cam.height);
    calibration.mount.pitch = cam.pitch_rad;
    Ok(crate::camera::SimCamera::new(
        calibration,
        std::sync::Arc::new(assets),
        params,
    )?)
}

/// Camera frames in a finished run log.
pub fn count_frames(log: &Path) -> Result<u64> {
    let reader = robot::runlog::RunReader::open(log)
        .with_context(|| format!("cannot read the run log {}", log.display()))?;
    Ok(reader
        .filter(|r| matches!(r, shared::runlog::Record::CameraFrame(_)))
        .count() as u64)
}

/// Camera frames that reached the run log, from `robot drive`'s `summary.json`: those captured
/// less those dropped before the log and by it.
pub fn logged_frames(summary: &Path) -> Result<u64> {
    let text = std::fs::read_to_string(summary)
        .with_context(|| format!("cannot read {}", summary.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not JSON", summary.display()))?;
    let n = |k: &str| v.get(k).and_then(serde_json::Value::as_u64).unwrap_or(0);
    Ok(n("camera_frames")
        .saturating_sub(n("camera_frames_dropped"))
        .saturating_sub(n("log_frames_dropped")))
}

/// `report.json`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Report {
    pub map: String,
    pub transport: &'static str,
    pub seed: u64,
    pub people: usize,
    pub boxes: usize,
    pub finished: bool,
    pub collisions: u64,
    pub min_clearance_m: f64,
    pub loc_rmse_m: f64,
    pub loc_max_error_m: f64,
    pub heading_rmse_deg: f64,
    pub coverage: f64,
    pub uncovered_m: f64,
    pub skipped_m: f64,
    pub skipped_waypoints: usize,
    pub planned_length_m: f64,
    pub driven_length_m: f64,
    pub driven_vs_planned_pct: f64,
    pub duration_s: f64,
    /// Wall-clock figures: they vary run to run, unlike everything above.
    pub loop_p50_ms: f64,
    pub loop_p99_ms: f64,
    pub loop_max_ms: f64,
    pub deadline_misses: u64,
    pub cycles: u64,
    pub obstacle_stops: u64,
    /// Camera frames the run log holds (0 without a camera).
    pub camera_frames: u64,
}

/// The ground truth and the robot's view of one run, for the report and the picture.
#[derive(Debug, Clone, Default)]
pub struct Tracks {
    pub truth: Vec<(f64, Pose2)>,
    pub estimate: Vec<(f64, Pose2)>,
    pub people: Vec<Vec<Point2>>,
    pub collisions: Vec<Point2>,
}

/// Loads the map and the tour, planning one (contour mode) when none is given; the plan is kept
/// under `out/plan/`.
pub fn map_and_tour(cfg: &RunConfig) -> Result<(OccupancyGrid, Tour)> {
    let map = shared::map_io::load_ros_map(&cfg.map)?;
    let tour = match &cfg.tour {
        Some(p) => robot::control::tour_file::read_tour(p)?,
        None => {
            let tour = plan(&map.grid, &cfg.map)?;
            let dir = cfg.out.join("plan");
            std::fs::create_dir_all(&dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
            let path = dir.join("tour.json");
            std::fs::write(&path, serde_json::to_string_pretty(&tour)? + "\n")
                .with_context(|| format!("cannot write {}", path.display()))?;
            // The photographed faces, as `robot plan` writes them, for `dock store add`.
            let shelves = extract_shelves(&map.grid, &PlanParams::default().shelves);
            let boxes: Vec<[Point2; 4]> = shelves.iter().map(|s| s.corners).collect();
            let sides = shared::stock::tour_sides(&tour, &boxes)?;
            let path = dir.join("sides.json");
            std::fs::write(&path, serde_json::to_string_pretty(&sides)? + "\n")
                .with_context(|| format!("cannot write {}", path.display()))?;
            tour
        }
    };
    Ok((map.grid, tour))
}

/// The tour `hil-sim run` drives when given none (contour mode, the simulator's clearance);
/// `hil-sim stock` stocks the sides it photographs.
pub fn plan(grid: &OccupancyGrid, map_path: &Path) -> Result<Tour> {
    let mut params = PlanParams::default();
    params.costs.robot_radius_m = PLAN_RADIUS_M;
    params.segments.robot_radius_m = PLAN_RADIUS_M;
    let name = map_path
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    let maps = Maps::new(grid.clone(), &params);
    let planner = Planner::new(&maps, &name, params)
        .with_context(|| format!("planning {}", map_path.display()))?;
    let dock = planner.dock(&planner.segments(SegmentMode::Contour).segments)?;
    Ok(planner.plan_mode(SegmentMode::Contour, dock.pose)?.tour)
}

/// Where the robot binary uploads its finished run (`robot drive --dock --token`), and the
/// names it puts in the run log's header so the dock files the run under that store.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotUpload {
    pub dock_url: String,
    pub token: String,
    pub robot_id: String,
    pub store_id: String,
}

/// Runs one tour with the configured transport and writes `report.json`, `trajectory.png` and
/// the true and estimated tracks (`truth.tsv`, `estimate.tsv`).
pub fn run(cfg: &RunConfig) -> Result<Report> {
    run_uploading(cfg, None)
}

/// [`run`], the robot uploading its run log to a dock at the end (pty transport only: only the
/// real binary has the uploader).
pub fn run_uploading(cfg: &RunConfig, upload: Option<&RobotUpload>) -> Result<Report> {
    anyhow::ensure!(
        upload.is_none() || cfg.transport == Transport::Pty,
        "uploading to a dock needs the pty transport"
    );
    std::fs::create_dir_all(&cfg.out)
        .with_context(|| format!("cannot create {}", cfg.out.display()))?;
    // A run replaces the previous one in its output folder, run log included (the run log
    // itself refuses to mix two runs in one directory).
    let log = cfg.out.join("log");
    if log.exists() {
        std::fs::remove_dir_all(&log)
            .with_context(|| format!("cannot replace the previous run log {}", log.display()))?;
    }
    if let Some(cam) = &cfg.camera {
        cam.check()?;
    }
    let (grid, tour) = map_and_tour(cfg)?;
    let (mut report, tracks, boxes) = match cfg.transport {
        Transport::Inproc => inproc::run(cfg, &grid, &tour)?,
        Transport::Pty => pty::run(cfg, &grid, &tour, upload)?,
    };
    if cfg.camera.is_some() {
        report.camera_frames = match upload {
            // The robot hands its uploaded segments to the dock and deletes them.
            Some(_) => logged_frames(&cfg.out.join("robot").join("summary.json"))?,
            None => count_frames(&log)?,
        };
    }
    let path = cfg.out.join("report.json");
    std::fs::write(&path, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("cannot write {}", path.display()))?;
    write_track(&cfg.out.join("truth.tsv"), &tracks.truth)?;
    write_track(&cfg.out.join("estimate.tsv"), &tracks.estimate)?;
    write_people(&cfg.out.join("people.tsv"), &tracks.people)?;
    let truth: Vec<Pose2> = tracks.truth.iter().map(|(_, p)| *p).collect();
    let estimate: Vec<Pose2> = tracks.estimate.iter().map(|(_, p)| *p).collect();
    let img = crate::render::render_trajectory(&crate::render::TrajectoryDrawing {
        grid: &grid,
        tour: &tour,
        truth: &truth,
        estimate: &estimate,
        people_tracks: &tracks.people,
        boxes: &boxes,
        collisions: &tracks.collisions,
    });
    let png = cfg.out.join("trajectory.png");
    img.save(&png)
        .with_context(|| format!("cannot write {}", png.display()))?;
    Ok(report)
}

/// The store for one run: the world with its boxes, the crowd, and the robot's true start.
pub fn build_world(
    cfg: &RunConfig,
    grid: &OccupancyGrid,
    tour: &Tour,
) -> Result<(World, Crowd, Pose2)> {
    let start = inproc::start_pose(tour.dock, cfg.seed);
    let world = World::new(
        std::sync::Arc::new(grid.clone()),
        tour,
        start,
        WorldParams {
            seed: cfg.seed,
            boxes: BoxParams {
                count: cfg.boxes,
                ..BoxParams::default()
            },
            footprint_radius_m: ROBOT_RADIUS_M,
            slip: cfg.slip.params(),
            ..WorldParams::default()
        },
    )
    .context("cannot build the simulated store")?;
    let crowd = Crowd::new(
        grid,
        CrowdParams {
            people: cfg.people,
            seed: cfg.seed ^ 0x9e37_79b9,
            ..CrowdParams::default()
        },
        start.position(),
    )
    .context("cannot place the people")?;
    Ok((world, crowd, start))
}

/// Moves the people one step around the robot and shows them to the world.
pub fn step_people(
    world: &mut World,
    crowd: &mut Crowd,
    dt: f64,
    scratch: &mut Vec<(Point2, f64)>,
) {
    let robot = world.robot_pose();
    let v = world.body().twist().v_mps;
    let vel = Point2::new(v * robot.theta.cos(), v * robot.theta.sin());
    crowd.step(dt, robot.position(), ROBOT_RADIUS_M, vel);
    scratch.clear();
    scratch.extend(crowd.people().iter().map(|p| (p.position, p.radius_m)));
    world.set_people(scratch);
}

/// `t x y yaw` per line, seconds since the run started.
fn write_track(path: &Path, track: &[(f64, Pose2)]) -> Result<()> {
    use std::fmt::Write as _;
    let mut text = String::from("t\tx\ty\tyaw\n");
    for (t, p) in track {
        let _ = writeln!(text, "{t:.4}\t{:.5}\t{:.5}\t{:.6}", p.x, p.y, p.theta);
    }
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// `person x y` per line, every half second of the run.
fn write_people(path: &Path, tracks: &[Vec<Point2>]) -> Result<()> {
    use std::fmt::Write as _;
    let mut text = String::from("person\tx\ty\n");
    for (i, track) in tracks.iter().enumerate() {
        for p in track {
            let _ = writeln!(text, "{i}\t{:.3}\t{:.3}", p.x, p.y);
        }
    }
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}

/// The default time limit: three times the tour at speed, plus two minutes.
pub fn time_limit_s(cfg: &RunConfig, tour: &Tour) -> f64 {
    cfg.max_duration_s
        .unwrap_or(3.0 * tour.total_length_m / cfg.speed_mps + 120.0)
}

/// Builds the scored part of the report from the tracks.
pub fn score(cfg: &RunConfig, tour: &Tour, tracks: &Tracks, samples: &[score::Sample]) -> Report {
    let truth: Vec<Pose2> = tracks.truth.iter().map(|(_, p)| *p).collect();
    let loc = score::localization_error(samples);
    let (coverage, uncovered_m) = score::coverage(tour, &truth);
    let driven = score::driven_length(&truth);
    Report {
        map: cfg.map.display().to_string(),
        transport: match cfg.transport {
            Transport::Pty => "pty",
            Transport::Inproc => "inproc",
        },
        seed: cfg.seed,
        people: cfg.people,
        boxes: cfg.boxes,
        finished: false,
        collisions: 0,
        min_clearance_m: 0.0,
        loc_rmse_m: loc.rmse_m,
        loc_max_error_m: loc.max_m,
        heading_rmse_deg: loc.heading_rmse_deg,
        coverage,
        uncovered_m,
        skipped_m: 0.0,
        skipped_waypoints: 0,
        planned_length_m: tour.total_length_m,
        driven_length_m: driven,
        driven_vs_planned_pct: if tour.total_length_m > 0.0 {
            100.0 * (driven - tour.total_length_m) / tour.total_length_m
        } else {
            0.0
        },
        duration_s: tracks.truth.last().map_or(0.0, |(t, _)| *t),
        loop_p50_ms: 0.0,
        loop_p99_ms: 0.0,
        loop_max_ms: 0.0,
        deadline_misses: 0,
        cycles: 0,
        obstacle_stops: 0,
        camera_frames: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn logged_frames_leave_out_those_dropped_on_the_way() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("summary.json");
        std::fs::write(
            &p,
            r#"{"camera_frames":120,"camera_frames_dropped":3,"log_frames_dropped":2}"#,
        )
        .unwrap();
        assert_eq!(logged_frames(&p).unwrap(), 115);
        std::fs::write(&p, "not json").unwrap();
        assert!(logged_frames(&p).is_err());
    }
}
