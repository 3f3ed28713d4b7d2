//! `robot localize`: run the localizer offline over a CARMEN log and write the pose at every
//! scan.

use crate::localize::carmen::{read_log_file, scans_with_odometry, OdometrySource, ScanRecord};
use crate::localize::track_error::TrackError;
use crate::localize::{Amcl, AmclParams, PoseEstimate};
use anyhow::{bail, Context, Result};
use shared::geometry::Pose2;
use shared::map::OccupancyGrid;
use std::io::{BufWriter, Write};
use std::path::PathBuf;

/// Command-line arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// The map (ROS map_server YAML).
    #[arg(long)]
    pub map: PathBuf,
    /// The log (plain or gzip): FLASER / ROBOTLASER1 scans, and ODOM lines where the
    /// odometry comes from them.
    #[arg(long)]
    pub carmen: PathBuf,
    /// Where the odometry is: `flaser` for raw logs (the scan lines' robot pose),
    /// `odom-increments` for GMapping-corrected logs (rebuilt from the ODOM lines).
    #[arg(long, value_enum, default_value_t = OdometrySource::Flaser)]
    pub odometry: OdometrySource,
    /// Compare every estimate with the pose the scan's line logged (a corrected log's
    /// reference; needs `--odometry odom-increments`) and print the errors.
    #[arg(long)]
    pub truth: bool,
    /// Start near this map pose, X,Y,YAW (m, m, rad). Without it (and without --global) the
    /// filter starts at the first scan's odometry pose, i.e. the odometry frame is taken as
    /// the map frame at the start.
    #[arg(long, value_parser = parse_pose, allow_hyphen_values = true, conflicts_with = "global")]
    pub init: Option<Pose2>,
    /// Global localization: start with particles all over the free space.
    #[arg(long)]
    pub global: bool,
    /// Output: one line per scan, `t x y yaw cov_xx cov_yy cov_yawyaw particles`.
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the filter's random numbers; the same seed and log give the same output.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

fn parse_pose(s: &str) -> Result<Pose2, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect::<Option<_>>()
        .ok_or_else(|| format!("`{s}` is not X,Y,YAW"))?;
    match v[..] {
        [x, y, yaw] => Ok(Pose2::new(x, y, yaw)),
        _ => Err(format!("`{s}` is not X,Y,YAW (three numbers)")),
    }
}

/// Where the filter starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Start {
    /// At the first scan's odometry pose.
    FirstOdometry,
    /// Near a given map pose.
    Pose(Pose2),
    /// Anywhere in free space.
    Global,
}

/// The spread of the initial belief around a given start: 0.25 m and 0.1 rad (6°) standard
/// deviation, a start someone set by eye or a dock whose pose is known roughly.
pub const INIT_STD_XY_M: f64 = 0.25;
pub const INIT_STD_YAW_RAD: f64 = 0.1;

/// The filter's output at one scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseRow {
    pub t_s: f64,
    pub estimate: PoseEstimate,
}

/// Runs the filter over `scans` (in order) and returns the estimate at each: the pose carried
/// by odometry to the scan, the covariance and particle count of the last update. The laser's
/// mounting is taken from the first scan.
pub fn localize_log(
    grid: &OccupancyGrid,
    scans: &[ScanRecord],
    start: Start,
    params: AmclParams,
    seed: u64,
) -> Result<Vec<PoseRow>> {
    let Some(first) = scans.first() else {
        bail!("the log has no laser scan");
    };
    let params = AmclParams {
        laser_pose: first.laser_in_base,
        ..params
    };
    let mut amcl = Amcl::new(grid, params, seed)?;
    let cov = [
        [INIT_STD_XY_M * INIT_STD_XY_M, 0.0, 0.0],
        [0.0, INIT_STD_XY_M * INIT_STD_XY_M, 0.0],
        [0.0, 0.0, INIT_STD_YAW_RAD * INIT_STD_YAW_RAD],
    ];
    match start {
        Start::FirstOdometry => amcl.init_pose(first.odom, cov),
        Start::Pose(p) => amcl.init_pose(p, cov),
        Start::Global => amcl.init_global(),
    }
    let mut rows = Vec::with_capacity(scans.len());
    for s in scans {
        amcl.update(s.odom, &s.scan);
        let estimate = PoseEstimate {
            pose: amcl.predict(s.odom),
            ..amcl.estimate()
        };
        rows.push(PoseRow {
            t_s: s.t_s,
            estimate,
        });
    }
    Ok(rows)
}

/// The odometry alone, started at `start`: each scan's odometry moved so the first one sits
/// at `start`.
pub fn dead_reckoning(scans: &[ScanRecord], start: Pose2) -> Vec<Pose2> {
    let Some(first) = scans.first() else {
        return Vec::new();
    };
    let to_start = start.compose(first.odom.inverse());
    scans.iter().map(|s| to_start.compose(s.odom)).collect()
}

/// Writes the rows as `t x y yaw cov_xx cov_yy cov_yawyaw particles`, tab-separated.
pub fn write_rows<W: Write>(out: &mut W, rows: &[PoseRow]) -> std::io::Result<()> {
    for r in rows {
        let (p, c) = (r.estimate.pose, r.estimate.cov);
        writeln!(
            out,
            "{:.6}\t{:.6}\t{:.6}\t{:.6}\t{:.3e}\t{:.3e}\t{:.3e}\t{}",
            r.t_s, p.x, p.y, p.theta, c[0][0], c[1][1], c[2][2], r.estimate.particles
        )?;
    }
    Ok(())
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    if args.truth && args.odometry != OdometrySource::OdomIncrements {
        bail!(
            "--truth compares with a corrected log's poses, which only a log read with \
             --odometry odom-increments has apart from its odometry"
        );
    }
    let map = shared::map_io::load_ros_map(&args.map)
        .with_context(|| format!("{}: cannot load the map", args.map.display()))?;
    let events = read_log_file(&args.carmen)
        .with_context(|| format!("{}: bad CARMEN log", args.carmen.display()))?;
    let logged = scans_with_odometry(&events, args.odometry)
        .with_context(|| format!("{}: no odometry to localize with", args.carmen.display()))?;
    let (scans, reference): (Vec<ScanRecord>, Vec<Pose2>) =
        logged.into_iter().map(|s| (s.record, s.logged)).unzip();
    let start = match (args.init, args.global) {
        (Some(p), _) => Start::Pose(p),
        (None, true) => Start::Global,
        (None, false) => Start::FirstOdometry,
    };
    let params = if args.global {
        AmclParams::global()
    } else {
        AmclParams::default()
    };
    let rows = localize_log(&map.grid, &scans, start, params, args.seed)?;
    let file = std::fs::File::create(&args.out)
        .with_context(|| format!("{}: cannot create", args.out.display()))?;
    let mut out = BufWriter::new(file);
    write_rows(&mut out, &rows)
        .and_then(|()| out.flush())
        .with_context(|| format!("{}: cannot write", args.out.display()))?;
    if let Some(last) = rows.last() {
        let p = last.estimate.pose;
        println!(
            "{}: {} scans; last pose ({:.3}, {:.3}, {:.3} rad) at t = {:.3} s",
            args.out.display(),
            rows.len(),
            p.x,
            p.y,
            p.theta,
            last.t_s
        );
    }
    if args.truth {
        let estimates: Vec<Pose2> = rows.iter().map(|r| r.estimate.pose).collect();
        let start = args.init.unwrap_or(reference[0]);
        if let Some(e) = TrackError::between(&estimates, &reference) {
            println!("filter against the reference:    {}", e.summary());
        }
        if let Some(e) = TrackError::between(&dead_reckoning(&scans, start), &reference) {
            println!("odometry alone from the start:   {}", e.summary());
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn poses_parse() {
        assert_eq!(parse_pose("1,-2.5,0.3"), Ok(Pose2::new(1.0, -2.5, 0.3)));
        assert!(parse_pose("1,2").is_err());
        assert!(parse_pose("1,2,x").is_err());
        assert!(parse_pose("1,2,inf").is_err());
    }
}
