//! `robot log info|check|export`: look into a run log directory.

use crate::runlog::export::export_mcap;
use crate::runlog::summary::summarize;
use crate::runlog::{salvage_dir, RunReader};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum Command {
    /// The header, records per type, duration, dropped frames and how the run ended.
    Info {
        /// The run's log directory (`OUT/log`).
        log: PathBuf,
    },
    /// Verify every segment; exits non-zero if anything is damaged or unfinished.
    Check {
        log: PathBuf,
        /// First close unfinished segments, cut after their last complete record.
        #[arg(long)]
        salvage: bool,
    },
    /// Write the run as MCAP with Foxglove schemas (open it in Foxglove or Lichtblick).
    Export {
        log: PathBuf,
        /// The MCAP file to write.
        #[arg(long, short)]
        out: PathBuf,
        /// The store map (ROS YAML), exported as a grid in the map frame.
        #[arg(long)]
        map: Option<PathBuf>,
    },
}

pub fn run(command: Command) -> Result<()> {
    match command {
        Command::Info { log } => info(log),
        Command::Check { log, salvage } => check(log, salvage),
        Command::Export { log, out, map } => {
            let grid = match &map {
                Some(p) => Some(shared::map_io::load_ros_map(p)?.grid),
                None => None,
            };
            let counts = export_mcap(&log, &out, grid.as_ref())
                .with_context(|| format!("exporting {}", log.display()))?;
            for (topic, n) in &counts {
                println!("{topic}\t{n}");
            }
            println!("wrote {}", out.display());
            Ok(())
        }
    }
}

fn info(log: PathBuf) -> Result<()> {
    let s = summarize(RunReader::open(&log)?);
    match &s.header {
        Some(h) => {
            println!(
                "run        {} (robot {}, store {})",
                h.run_id, h.robot_id, h.store_id
            );
            println!(
                "started    {} (monotonic {} ns)",
                h.start_wall_clock, h.start_monotonic_ns
            );
            println!("software   {}", h.software_version);
            println!("map        {} (sha256 {})", h.replay.map_path, h.map_hash);
            println!(
                "tour       {} waypoints, {:.1} m; seed {}",
                h.replay.tour.waypoints.len(),
                h.replay.tour.total_length_m,
                h.replay.seed
            );
            let c = &h.camera;
            println!(
                "camera     {}x{} fx {:.1} at ({:.2}, {:.2}, {:.2}) yaw {:.1}°",
                c.intrinsics.width,
                c.intrinsics.height,
                c.intrinsics.fx,
                c.mount.x,
                c.mount.y,
                c.mount.z,
                c.mount.yaw.to_degrees()
            );
            println!(
                "laser      ({:.2}, {:.2}, {:.2}) yaw {:.1}°; wheels r {:.4} m, track {:.3} m, {} ticks/rev",
                h.laser.x,
                h.laser.y,
                h.laser.z,
                h.laser.yaw.to_degrees(),
                h.wheels.radius_m,
                h.wheels.track_m,
                h.wheels.ticks_per_rev
            );
        }
        None => println!("no header record"),
    }
    println!("duration   {:.1} s", s.duration_s());
    println!(
        "segments   {} ({} bytes)",
        s.segments.len(),
        s.segments.iter().map(|g| g.bytes).sum::<u64>()
    );
    for (kind, n) in &s.counts {
        println!("  {kind:<14} {n}");
    }
    println!("camera     {} bytes of JPEG", s.camera_bytes);
    println!("deadline   {} missed cycles", s.deadline_misses);
    match &s.end {
        Some(e) => println!(
            "end        {} ({} frames dropped, {} records dropped)",
            e.reason.describe(),
            e.frames_dropped,
            e.records_dropped
        ),
        None => println!("end        none: the run was cut short"),
    }
    for p in &s.problems {
        println!("problem    {p}");
    }
    Ok(())
}

fn check(log: PathBuf, salvage: bool) -> Result<()> {
    if salvage {
        for s in salvage_dir(&log)? {
            match &s.path {
                Some(p) => println!(
                    "salvaged {}: {} records kept, {} bytes cut",
                    p.display(),
                    s.records,
                    s.cut_bytes
                ),
                None => println!("removed an empty unfinished segment"),
            }
        }
    }
    let (segments, problems) = RunReader::open(&log)?.check();
    for s in &segments {
        println!(
            "{}\t{} records\t{} bytes\t{}",
            s.path.display(),
            s.records,
            s.bytes,
            match (&s.damage, s.unfinished) {
                (Some(d), _) => d.to_string(),
                (None, true) => "unfinished".into(),
                (None, false) => "ok".into(),
            }
        );
    }
    if problems.is_empty() {
        println!("ok: {} segments intact", segments.len());
        return Ok(());
    }
    for p in &problems {
        eprintln!("{p}");
    }
    bail!("{} problem(s) in {}", problems.len(), log.display())
}
