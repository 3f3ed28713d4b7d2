//! The in-process transport: world, people, fake devices and the robot's control step on one
//! simulated clock, 1 ms physics ticks, a control cycle every 25 ms. Nothing here reads the wall
//! clock except to time the control step, so the same seed gives the same run.

use super::host::{LidarHost, MotorHost};
use super::score::Sample;
use super::{build_world, score, sim_camera, step_people, time_limit_s, Report, RunConfig, Tracks};
use crate::camera::{CameraView, SimCamera};
use crate::fakes::faults::Faults;
use crate::fakes::roboclaw::{RoboClaw, RoboClawModel};
use crate::fakes::runner::{FakeDevice, Injector};
use crate::fakes::utm30lx::Utm30lx;
use crate::world::boxes::BoxObstacle;
use anyhow::{Context, Result};
use robot::control::live::{CycleRecord, CycleSink};
use robot::control::record::TsvRecorder;
use robot::control::step::{ControlConfig, Controller, CycleInput, Event, Mode, StopReason};
use robot::control::timing::LoopTiming;
use robot::laser::LaserScan;
use robot::localize::carmen::CarmenWriter;
use robot::runlog::header::{self, RunIdentity};
use robot::runlog::{RunLogSink, RunLogWriter, WriterConfig};
use shared::camera::CameraCalibration;
use shared::geometry::Pose2;
use shared::map::OccupancyGrid;
use shared::runlog::{CameraFrame, EndReason};
use shared::tour::Tour;
use std::io::BufWriter;
use std::time::{Duration, Instant};

const TICK_NS: u64 = 1_000_000;
const CROWD_EVERY: u64 = 5;
const TRACK_EVERY_NS: u64 = 500_000_000;

/// The control configuration both transports use.
pub fn control_config(cfg: &RunConfig) -> ControlConfig {
    let mut c = cfg.control.clone().unwrap_or_default();
    c.hl.max_speed_mps = cfg.speed_mps;
    c
}

/// Where the robot really starts: at the dock, off by a few centimetres and a degree, as a real
/// docking station leaves it.
pub fn start_pose(dock: Pose2, seed: u64) -> Pose2 {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0xd0c4);
    Pose2::new(
        dock.x + rng.random_range(-0.03..0.03),
        dock.y + rng.random_range(-0.03..0.03),
        dock.theta + rng.random_range(-1.0f64..1.0).to_radians(),
    )
}

pub fn run(
    cfg: &RunConfig,
    grid: &OccupancyGrid,
    tour: &Tour,
) -> Result<(Report, Tracks, Vec<BoxObstacle>)> {
    let base = Instant::now();
    let at = |ns: u64| base + Duration::from_nanos(ns);
    let (mut world, mut crowd, _) = build_world(cfg, grid, tour)?;
    let mut camera = match &cfg.camera {
        Some(c) => Some(FrameClock {
            camera: sim_camera(c, &cfg.map, &world, cfg.seed)?,
            period_ns: c.period_ns(),
            next_ns: 0,
            seq: 0,
        }),
        None => None,
    };

    let mut lidar = Utm30lx::new(Box::new(world.scene()), at(0)).with_timer(0, at(0));
    let mut motor = RoboClaw::new(RoboClawModel::default(), at(0));
    let mut lidar_inj = Injector::new(Faults::default(), cfg.seed);
    let mut motor_inj = Injector::new(Faults::default(), cfg.seed ^ 1);
    let mut lidar_host = LidarHost::start(&mut lidar, at(0), &mut lidar_inj)?;
    let config = control_config(cfg);
    let mut motor_host = MotorHost::new(0x80, config.wheels, 1.0);
    let period = config.period_ns;
    let laser_pose = config.laser_pose;
    let mut controller = Controller::new(grid, tour, config, cfg.seed, 0)?;
    let mut carmen = match &cfg.carmen {
        Some(p) => Some(CarmenWriter::new(BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("cannot create {}", p.display()))?,
        ))),
        None => None,
    };

    // The same record `robot drive` keeps, so both transports leave the same files.
    let mut recorder = TsvRecorder::create_in(&cfg.out.join("robot"))?;
    // The robot's run log, as `robot drive` writes it, on the simulated clock.
    let log_dir = cfg.out.join("log");
    let writer = RunLogWriter::create(
        &log_dir,
        run_header(
            cfg,
            tour,
            controller.config(),
            camera.as_ref().map(|c| *c.camera.calibration()),
        )?,
        WriterConfig::default(),
    )
    .with_context(|| format!("cannot start the run log in {}", log_dir.display()))?;
    let mut runlog = RunLogSink::new(writer);
    let limit_ns = (time_limit_s(cfg, tour) * 1e9) as u64;
    let mut scan = LaserScan {
        ranges: Vec::with_capacity(1081),
        ..LaserScan::default()
    };
    let mut fresh = false;
    let mut timing = LoopTiming::new(period);
    let mut tracks = Tracks {
        people: vec![Vec::new(); cfg.people],
        ..Tracks::default()
    };
    let mut samples = Vec::new();
    let mut people = Vec::with_capacity(cfg.people);
    let mut idle = Vec::new();
    let (mut finished, mut obstacle_stops, mut collisions_seen) = (false, 0u64, 0usize);
    let mut t: u64 = 0;
    while t <= limit_ns {
        t += TICK_NS;
        let now = at(t);
        idle.clear();
        motor.tick(now, &mut motor_inj, &mut idle);
        world.step(TICK_NS as f64 * 1e-9, motor.speeds())?;
        if (t / TICK_NS).is_multiple_of(CROWD_EVERY) {
            let dt = (CROWD_EVERY * TICK_NS) as f64 * 1e-9;
            step_people(&mut world, &mut crowd, dt, &mut people);
        }
        if world.collisions() > collisions_seen {
            collisions_seen = world.collisions();
            tracks.collisions.push(world.robot_pose().position());
        }
        if let Some(cam) = camera.as_mut() {
            if let Some(frame) = cam.due(t, &world, crowd.people())? {
                runlog.frame(frame);
            }
        }
        lidar.set_scene(Box::new(world.scene()));
        if lidar_host.poll(&mut lidar, now, &mut lidar_inj, &mut scan) {
            fresh = true;
        }
        if !t.is_multiple_of(period) {
            continue;
        }
        let encoders = motor_host
            .read_encoders(&mut motor, now, &mut motor_inj)
            .ok()
            .map(|c| (t, c));
        let input = CycleInput {
            now_ns: t,
            scan: fresh.then_some(&scan),
            encoders,
            device_fault: false,
        };
        let clock = Instant::now();
        let out = controller.step(&input);
        let cycle_ns = u64::try_from(clock.elapsed().as_nanos()).unwrap_or(u64::MAX);
        let missed = timing.record(cycle_ns);
        let record = CycleRecord {
            input: &input,
            out: &out,
            odometry: controller.odometry_pose(),
            cycle_start_ns: t,
            cycle_ns,
            missed,
        };
        recorder.cycle(&record);
        runlog.cycle(&record);
        motor_host.set_speeds(&mut motor, out.wheels, now, &mut motor_inj)?;
        if let Some(w) = carmen.as_mut() {
            let t_s = t as f64 * 1e-9;
            let odom = controller.odometry_pose();
            if fresh {
                w.write_scan(&scan, odom, laser_pose, scan.stamp_ns as f64 * 1e-9)?;
            }
            w.write_odom(odom, out.twist.v_mps, out.twist.w_radps, t_s)?;
        }
        fresh = false;
        obstacle_stops += out
            .events
            .iter()
            .filter(|e| matches!(e, Event::Stopped(StopReason::Obstacle)))
            .count() as u64;
        let t_s = t as f64 * 1e-9;
        let truth = world.robot_pose();
        tracks.truth.push((t_s, truth));
        tracks.estimate.push((t_s, out.pose));
        samples.push(Sample {
            t_s,
            truth,
            estimate: out.pose,
        });
        if t.is_multiple_of(TRACK_EVERY_NS) {
            for (track, p) in tracks.people.iter_mut().zip(crowd.people()) {
                track.push(p.position);
            }
        }
        if out.mode == Mode::Finished {
            finished = true;
            break;
        }
        if runlog.halted() {
            // As on the robot: no driving without a record.
            break;
        }
    }
    recorder.finish().context("cannot write the run record")?;
    runlog
        .finish(if finished {
            EndReason::Finished
        } else {
            EndReason::Stopped
        })
        .with_context(|| format!("cannot finish the run log in {}", log_dir.display()))?;
    if let Some(mut w) = carmen {
        w.flush()?;
    }
    let (skipped_m, skipped_waypoints) = controller.follower().skipped();
    let report = Report {
        finished,
        collisions: world.collisions() as u64,
        min_clearance_m: world.min_clearance_m(),
        skipped_m,
        skipped_waypoints,
        loop_p50_ms: timing.quantile_ms(0.5),
        loop_p99_ms: timing.quantile_ms(0.99),
        loop_max_ms: timing.max_ms(),
        deadline_misses: timing.misses(),
        cycles: timing.cycles(),
        obstacle_stops,
        ..score(cfg, tour, &tracks, &samples)
    };
    Ok((report, tracks, world.boxes().to_vec()))
}

/// The simulated camera on the simulated clock: a frame from the true pose each period.
struct FrameClock {
    camera: SimCamera,
    period_ns: u64,
    next_ns: u64,
    seq: u64,
}

impl FrameClock {
    /// The frame due at simulated time `t_ns`, if one is.
    fn due(
        &mut self,
        t_ns: u64,
        world: &crate::world::store::World,
        people: &[crate::world::people::Person],
    ) -> Result<Option<CameraFrame>> {
        if t_ns < self.next_ns {
            return Ok(None);
        }
        self.next_ns += self.period_ns;
        let f = self
            .camera
            .frame(&CameraView::of_world(world, people), t_ns, self.seq)
            .context("cannot encode a camera frame")?;
        self.seq += 1;
        Ok(Some(CameraFrame {
            stamp_ns: f.stamp_ns,
            seq: f.seq,
            width: f.width,
            height: f.height,
            jpeg: f.jpeg,
        }))
    }
}

/// The run log's header for a simulated run: the robot's identity as `sim`, the run named by
/// its seed, the clock starting at 0, the simulated camera's calibration when there is one.
fn run_header(
    cfg: &RunConfig,
    tour: &Tour,
    config: &ControlConfig,
    camera: Option<CameraCalibration>,
) -> Result<shared::runlog::Header> {
    let map = shared::map_io::load_ros_map(&cfg.map)?;
    let id = RunIdentity {
        robot_id: "sim".into(),
        run_id: format!("sim-seed{}", cfg.seed),
        store_id: cfg
            .map
            .file_stem()
            .map_or_else(|| "store".into(), |s| s.to_string_lossy().into_owned()),
        map_path: cfg.map.display().to_string(),
        map_hash: header::map_hash(&cfg.map, &map.image_path)?,
        start_wall_clock: header::wall_clock_now(),
        start_monotonic_ns: 0,
    };
    Ok(header::build(
        id,
        config,
        tour,
        cfg.seed,
        0,
        camera.unwrap_or_else(header::default_camera),
    )?)
}
