//! `robot map from-log`: an occupancy map ray-cast from a log's scans at the poses their lines
//! carry (a corrected log's reference trajectory), so a localizer can be tested on it.

use crate::localize::carmen::{read_log_file, LogEvent};
use crate::mapping::{distinct_hit_cells, map_from_scans, RaycastParams};
use anyhow::{bail, Context, Result};
use shared::geometry::Pose2;
use std::path::PathBuf;

/// Command-line arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The CARMEN log (plain or gzip).
    pub log: PathBuf,
    /// Output folder: map.pgm and map.yaml (ROS map_server).
    #[arg(long)]
    pub out: PathBuf,
    /// Metres per cell.
    #[arg(long, default_value_t = RaycastParams::default().resolution_m)]
    pub resolution: f64,
    /// Returns at or beyond this range (m) are left out.
    #[arg(long, default_value_t = RaycastParams::default().max_range_m)]
    pub max_range: f64,
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let events = read_log_file(&args.log)
        .with_context(|| format!("{}: bad CARMEN log", args.log.display()))?;
    let scans: Vec<(Pose2, &crate::laser::LaserScan)> = events
        .iter()
        .filter_map(|e| match e {
            LogEvent::Scan(s) => Some((s.odom.compose(s.laser_in_base), &s.scan)),
            LogEvent::Odom(_) => None,
        })
        .collect();
    if scans.is_empty() {
        bail!("{}: the log has no laser scan", args.log.display());
    }
    let params = RaycastParams {
        resolution_m: args.resolution,
        max_range_m: args.max_range,
        ..RaycastParams::default()
    };
    let grid = map_from_scans(&scans, &params)?;
    let yaml = shared::map_io::save_ros_map(&grid, &args.out, "map")?;
    let (free, occupied, unknown) = grid.counts();
    println!(
        "{}: {} scans, {} x {} cells at {} m ({free} free, {occupied} occupied, {unknown} unknown); \
         returns in {} distinct cells",
        yaml.display(),
        scans.len(),
        grid.width(),
        grid.height(),
        grid.resolution(),
        distinct_hit_cells(&scans, args.resolution, args.max_range)
    );
    Ok(())
}
