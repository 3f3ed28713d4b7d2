//! `robot run --config robot.toml`: the robot's service. It boots with the store's computer,
//! waits for the tour window before opening, checks itself, tours, uploads and reports.

use crate::boot::clock::{SystemClock, WallClock};
use crate::boot::config::{RobotConfig, TourSource};
use crate::boot::day::DayLoop;
use crate::control::tour_file::read_tour;
use anyhow::{Context, Result};
use jiff::Timestamp;
use std::fmt::Write;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The robot's configuration (see robot/systemd/robot.example.toml).
    #[arg(long)]
    pub config: PathBuf,
    /// Print what it would do today and exit: non-zero when the configuration is bad.
    #[arg(long)]
    pub dry_run: bool,
    /// Pretend the time is this (RFC 3339, e.g. 2026-12-14T06:00:00+01:00): for rehearsing
    /// a day; the clock runs on from there.
    #[arg(long)]
    pub now: Option<Timestamp>,
    /// Stop after this many opening days (default: run until stopped).
    #[arg(long)]
    pub days: Option<u32>,
}

pub fn run(args: Args) -> Result<()> {
    let cfg = RobotConfig::load(&args.config)?;
    let clock = match args.now {
        Some(t) => SystemClock::starting_at(t),
        None => SystemClock::default(),
    };
    if args.dry_run {
        print!("{}", dry_run(&cfg, clock.now())?);
        return Ok(());
    }
    // Installed first: a SIGTERM while planning or waiting ends the service cleanly.
    let stop = crate::cmd::drive::stop_on_signals()?;
    cfg.read_token()?;
    let tour = crate::boot::tour_file(&cfg)?;
    read_tour(&tour).with_context(|| format!("the tour {}", tour.display()))?;
    DayLoop {
        cfg: &cfg,
        clock: &clock,
        stop: &stop,
        tour,
    }
    .run(args.days)?;
    eprintln!("robot run: stopped");
    Ok(())
}

/// What `robot run` would do at `now`; an error when anything it needs is missing or bad.
pub fn dry_run(cfg: &RobotConfig, now: Timestamp) -> Result<String> {
    let s = &cfg.schedule;
    let zone = s.zone().clone();
    let mut out = String::new();
    let local = now.to_zoned(zone.clone());
    writeln!(out, "config: {}", cfg.path.display())?;
    writeln!(out, "store {}, robot {}", cfg.store, cfg.robot)?;
    writeln!(
        out,
        "now: {} {} ({} UTC)",
        local.strftime("%a %Y-%m-%d %H:%M"),
        s.zone_name(),
        now.strftime("%Y-%m-%d %H:%M")
    )?;
    let today = s.today(now);
    let utc = |z: &jiff::Zoned| z.timestamp().strftime("%H:%M").to_string();
    match s.window_on(today)? {
        Some(w) => writeln!(
            out,
            "today: open {}-{}; tour window {}-{} local ({}-{} UTC)",
            w.hours.open.strftime("%H:%M"),
            w.hours.close.strftime("%H:%M"),
            w.start.strftime("%H:%M"),
            w.latest.strftime("%H:%M"),
            utc(&w.start),
            utc(&w.latest)
        )?,
        None => writeln!(out, "today: closed")?,
    }
    let next = s.next(now, None)?;
    if let Some(w) = &next.missed {
        writeln!(
            out,
            "would report: missed window (latest start {} has passed)",
            w.latest.strftime("%H:%M")
        )?;
    }
    let w = &next.upcoming;
    if w.start.timestamp() <= now {
        writeln!(
            out,
            "would start the tour now (until {})",
            w.latest.strftime("%H:%M")
        )?;
    } else {
        writeln!(
            out,
            "would wait until {} ({} UTC) for the tour of {}",
            w.start.strftime("%a %Y-%m-%d %H:%M"),
            w.start.timestamp().strftime("%Y-%m-%d %H:%M"),
            w.date
        )?;
    }
    writeln!(out, "self-check:")?;
    let d = &cfg.devices;
    let c = &cfg.checks;
    writeln!(
        out,
        "  lidar {} ({} scans)",
        d.lidar.display(),
        c.lidar_scans
    )?;
    writeln!(
        out,
        "  motor {} (answers, serial timeout set; battery >= {:.1} V)",
        d.motor.display(),
        c.battery_min_v
    )?;
    match &d.camera {
        Some(cam) => writeln!(
            out,
            "  camera {cam} (a frame within {:.1} s)",
            c.camera_timeout.as_secs_f64()
        )?,
        None => writeln!(out, "  camera: none configured")?,
    }
    writeln!(
        out,
        "  disk {} (>= {} MB free)",
        cfg.log_dir.display(),
        c.disk_min_bytes >> 20
    )?;
    let map = shared::map_io::load_ros_map(&cfg.map)
        .with_context(|| format!("map: {}", cfg.map.display()))?;
    writeln!(
        out,
        "map: {} ({}x{} cells)",
        cfg.map.display(),
        map.grid.width(),
        map.grid.height()
    )?;
    match &cfg.tour {
        TourSource::File(p) => {
            let t = read_tour(p).with_context(|| format!("tour: {}", p.display()))?;
            writeln!(
                out,
                "tour: {}, {:.1} m, {} waypoints, {} shelf segments",
                p.display(),
                t.total_length_m,
                t.waypoints.len(),
                t.segments.len()
            )?;
        }
        TourSource::PlanOnStart => writeln!(
            out,
            "tour: planned from the map at start into {}",
            cfg.log_dir.join("plan").display()
        )?,
    }
    cfg.read_token()?;
    writeln!(
        out,
        "dock: {} (token from {})",
        cfg.dock.url,
        cfg.dock.token_file.display()
    )?;
    let waiting = crate::boot::report::Outbox::new(&cfg.log_dir).pending()?;
    if !waiting.is_empty() {
        writeln!(
            out,
            "would first resend {} report(s) the dock has not taken",
            waiting.len()
        )?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::geometry::Pose2;
    use shared::map::{Cell, OccupancyGrid};
    use shared::tour::{SegmentMode, Tour, Waypoint, WaypointKind, TOUR_FORMAT_VERSION};
    use std::os::unix::fs::PermissionsExt;
    use std::path::Path;

    const EXAMPLE: &str = include_str!("../../systemd/robot.example.toml");

    /// The example config in `dir` with the map, tour and token it names.
    fn example(dir: &Path) -> RobotConfig {
        let grid = OccupancyGrid::new(40, 30, 0.05, Pose2::default(), Cell::Free);
        shared::map_io::save_ros_map(&grid, dir, "store").unwrap();
        let wp = |x: f64| Waypoint {
            x,
            y: 0.5,
            theta: 0.0,
            kind: WaypointKind::Transit,
            segment: None,
        };
        let tour = Tour {
            version: TOUR_FORMAT_VERSION,
            map: "store.yaml".into(),
            mode: SegmentMode::Line,
            dock: Pose2::default(),
            offset_m: 0.61,
            spacing_m: 0.3,
            robot_radius_m: 0.25,
            segments: vec![],
            connections: vec![],
            waypoints: vec![wp(0.2), wp(0.5), wp(0.8)],
            shelf_length_m: 0.0,
            connection_length_m: 0.6,
            total_length_m: 0.6,
        };
        std::fs::write(dir.join("tour.json"), serde_json::to_string(&tour).unwrap()).unwrap();
        let token = dir.join("token");
        std::fs::write(&token, "dk1_0123\n").unwrap();
        std::fs::set_permissions(&token, std::fs::Permissions::from_mode(0o600)).unwrap();
        let path = dir.join("robot.toml");
        std::fs::write(&path, EXAMPLE).unwrap();
        RobotConfig::load(&path).unwrap()
    }

    #[test]
    fn dry_run_of_the_example_config_shows_the_window_devices_tour_and_dock() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = example(dir.path());
        // Monday 2026-12-14 05:00 in New York (EST, UTC-5): opening 08:00, lead 90 min.
        let out = dry_run(&cfg, "2026-12-14T10:00:00Z".parse().unwrap()).unwrap();
        for want in [
            "store corner-shop, robot robot-1",
            "today: open 08:00-21:00; tour window 06:30-07:00 local (11:30-12:00 UTC)",
            "would wait until Mon 2026-12-14 06:30 (2026-12-14 11:30 UTC)",
            "lidar /dev/ttyACM0 (3 scans)",
            "motor /dev/ttyACM1",
            "battery >= 23.0 V",
            "camera v4l2:/dev/video0",
            "0.6 m, 3 waypoints",
            "dock: http://dock.local:8470",
        ] {
            assert!(out.contains(want), "missing {want:?} in:\n{out}");
        }
        // Sunday is closed: Monday's window is next.
        let out = dry_run(&cfg, "2026-12-20T15:00:00Z".parse().unwrap()).unwrap();
        assert!(out.contains("today: closed"), "{out}");
        assert!(
            out.contains("would wait until Mon 2026-12-21 06:30"),
            "{out}"
        );
        // Inside the window: now. After it: the missed window.
        let out = dry_run(&cfg, "2026-12-14T11:45:00Z".parse().unwrap()).unwrap();
        assert!(out.contains("would start the tour now"), "{out}");
        let out = dry_run(&cfg, "2026-12-14T13:00:00Z".parse().unwrap()).unwrap();
        assert!(out.contains("would report: missed window"), "{out}");
        assert!(!out.contains("resend"), "{out}");
        // A report the dock has not taken yet is announced.
        let mut cfg = cfg;
        cfg.log_dir = dir.path().join("log");
        let r = crate::boot::report::Report::new(
            "robot-1",
            "corner-shop",
            crate::boot::report::ReportKind::MissedWindow,
            String::new(),
            "2026-12-11T13:00:00Z".parse().unwrap(),
        );
        crate::boot::report::Outbox::new(&cfg.log_dir)
            .put(&r)
            .unwrap();
        let out = dry_run(&cfg, "2026-12-14T13:00:00Z".parse().unwrap()).unwrap();
        assert!(
            out.contains("would first resend 1 report(s) the dock has not taken"),
            "{out}"
        );
    }

    #[test]
    fn dry_run_fails_with_the_reason_when_a_named_file_is_bad() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = example(dir.path());
        let now = "2026-12-14T10:00:00Z".parse().unwrap();
        std::fs::set_permissions(
            dir.path().join("token"),
            std::fs::Permissions::from_mode(0o644),
        )
        .unwrap();
        let e = format!("{:#}", dry_run(&cfg, now).unwrap_err());
        assert!(e.contains("dock.token_file"), "{e}");
        std::fs::write(dir.path().join("tour.json"), "[]").unwrap();
        let e = format!("{:#}", dry_run(&cfg, now).unwrap_err());
        assert!(e.contains("tour.json"), "{e}");
    }
}
