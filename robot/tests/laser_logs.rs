//! The five shared real-robot CARMEN logs (`../shared/data/laserlogs`, GMapping-corrected):
//! read as they are, mapped by `robot::mapping` from their corrected poses, and localized from
//! their raw odometry.

use robot::cmd::localize::{dead_reckoning, localize_log, Start};
use robot::localize::carmen::{
    flaser_increment, read_log_file, scans_with_odometry, LoggedScan, OdometrySource, ScanRecord,
};
use robot::localize::track_error::TrackError;
use robot::localize::AmclParams;
use robot::mapping::{distinct_hit_cells, map_from_scans, RaycastParams};
use shared::geometry::Pose2;
use shared::map::OccupancyGrid;
use std::path::PathBuf;
use std::sync::OnceLock;

const LOGS: [&str; 5] = ["aces", "belgioioso", "csail", "fhw", "freiburg-101"];

fn log_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/laserlogs")
        .join(format!("{name}-corrected.log.gz"))
}

/// Each log's scans, read once per test binary.
fn logs() -> &'static Vec<(&'static str, Vec<LoggedScan>)> {
    static LOGS_READ: OnceLock<Vec<(&'static str, Vec<LoggedScan>)>> = OnceLock::new();
    LOGS_READ.get_or_init(|| {
        LOGS.iter()
            .map(|&name| {
                let events = read_log_file(&log_path(name)).expect("read the log");
                let scans = scans_with_odometry(&events, OdometrySource::OdomIncrements)
                    .expect("odometry increments");
                (name, scans)
            })
            .collect()
    })
}

#[test]
fn the_logs_read_with_their_odometry_rebuilt() {
    let want = [440, 395, 406, 488, 292];
    for ((name, scans), n) in logs().iter().zip(want) {
        assert_eq!(scans.len(), n, "{name}");
        // The rebuilt odometry starts at the first corrected pose and drifts away from the
        // reference: by the end it is metres off, though each step is small.
        assert_eq!(scans[0].record.odom, scans[0].logged, "{name}");
        let last = scans.last().expect("scans");
        let drift = last.record.odom.position().dist(last.logged.position());
        assert!(
            drift > 0.5,
            "{name}: odometry ends {drift:.2} m from the reference"
        );
        let steps = scans.windows(2).map(|w| {
            let (a, b) = (&w[0].record.odom, &w[1].record.odom);
            a.position().dist(b.position())
        });
        let longest = steps.fold(0.0, f64::max);
        assert!(longest < 3.0, "{name}: an odometry step of {longest:.2} m");
    }
}

/// Which FLASER beam geometry fits a log best: its corrected poses are fixed, so the map its
/// scans build is sharpest (fewest distinct cells hit) with the right spacing.
#[test]
fn flaser_spacing_that_builds_the_sharpest_map() {
    use std::f64::consts::PI;
    for (name, scans) in logs() {
        let cells = |increment: f64, first: f64| {
            let rescaled: Vec<_> = scans
                .iter()
                .map(|s| {
                    let mut scan = s.record.scan.clone();
                    scan.angle_increment_rad = increment;
                    scan.angle_min_rad = first;
                    (s.logged.compose(s.record.laser_in_base), scan)
                })
                .collect();
            let refs: Vec<(Pose2, &robot::laser::LaserScan)> =
                rescaled.iter().map(|(p, s)| (*p, s)).collect();
            distinct_hit_cells(&refs, 0.05, 30.0)
        };
        let n = scans[0].record.scan.ranges.len();
        let ours = cells(flaser_increment(n), -PI / 2.0);
        let others = [
            cells(PI / n as f64, -PI / 2.0),
            cells(PI / (n - 1) as f64, -PI / 2.0),
            cells(PI / n as f64, -PI / 2.0 + 0.5 * PI / n as f64),
        ];
        eprintln!(
            "{name}: {n} beams, ours {ours} cells; 180/n, 180/(n-1), 180/n centred: {others:?}"
        );
        assert!(
            others.iter().all(|&c| c >= ours) && others.iter().any(|&c| c > ours),
            "{name}: ours {ours}, others {others:?}"
        );
    }
}

/// Each log's map, ray-cast from its corrected scans, built once per test binary.
fn maps() -> &'static Vec<OccupancyGrid> {
    static MAPS: OnceLock<Vec<OccupancyGrid>> = OnceLock::new();
    MAPS.get_or_init(|| {
        logs()
            .iter()
            .map(|(name, scans)| {
                let input: Vec<(Pose2, &robot::laser::LaserScan)> = scans
                    .iter()
                    .map(|s| (s.logged.compose(s.record.laser_in_base), &s.record.scan))
                    .collect();
                map_from_scans(&input, &RaycastParams::default())
                    .unwrap_or_else(|e| panic!("{name}: {e}"))
            })
            .collect()
    })
}

#[test]
fn maps_built_from_the_corrected_scans_hold_walls_and_free_space() {
    for ((name, _), grid) in logs().iter().zip(maps()) {
        let (free, occupied, _) = grid.counts();
        let area = |cells: usize| cells as f64 * grid.resolution().powi(2);
        // Buildings of several hundred to a few thousand m², walls a few hundred metres long.
        assert!(area(free) > 400.0, "{name}: {:.0} m² free", area(free));
        assert!(
            (8_000..30_000).contains(&occupied),
            "{name}: {occupied} occupied cells"
        );
    }
}

/// From the first corrected pose, on raw odometry, the filter stays with the reference on
/// every log (one seed here; the bench runs five). Bounds sit above the bench's worst figures
/// so a regression fails, not noise.
#[test]
fn every_log_is_localized_from_its_first_pose() {
    for ((name, scans), grid) in logs().iter().zip(maps()) {
        let records: Vec<ScanRecord> = scans.iter().map(|s| s.record.clone()).collect();
        let reference: Vec<Pose2> = scans.iter().map(|s| s.logged).collect();
        let rows = localize_log(
            grid,
            &records,
            Start::Pose(reference[0]),
            AmclParams::default(),
            0,
        )
        .expect("localize");
        let estimates: Vec<Pose2> = rows.iter().map(|r| r.estimate.pose).collect();
        let e = TrackError::between(&estimates, &reference).expect("poses");
        let odometry = TrackError::between(&dead_reckoning(&records, reference[0]), &reference)
            .expect("poses");
        eprintln!(
            "{name}: {} | odometry alone: {}",
            e.summary(),
            odometry.summary()
        );
        assert!(e.median_m < 0.06, "{name}: {}", e.summary());
        assert!(e.p95_m < 0.2, "{name}: {}", e.summary());
        assert!(e.max_m < 0.5, "{name}: {}", e.summary());
        assert!(e.heading_rmse_deg < 2.0, "{name}: {}", e.summary());
        assert!(
            odometry.median_m > 1.0,
            "{name}: odometry alone {}",
            odometry.summary()
        );
    }
}

/// The same through the binary: `robot map from-log`, then `robot localize --truth`; and the
/// wrong odometry source is refused with the right one named.
#[test]
fn the_cli_maps_and_localizes_a_corrected_log() {
    use std::process::Command;
    let dir = tempfile::tempdir().expect("tempdir");
    let log = log_path("freiburg-101");
    let out = Command::new(env!("CARGO_BIN_EXE_robot"))
        .args(["map", "from-log"])
        .arg(&log)
        .arg("--out")
        .arg(dir.path())
        .output()
        .expect("run robot");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let first = &logs()
        .iter()
        .find(|(n, _)| *n == "freiburg-101")
        .expect("log")
        .1[0]
        .logged;
    let init = format!("{},{},{}", first.x, first.y, first.theta);
    let localize = |odometry: &str, truth: bool| {
        Command::new(env!("CARGO_BIN_EXE_robot"))
            .arg("localize")
            .arg("--map")
            .arg(dir.path().join("map.yaml"))
            .arg("--carmen")
            .arg(&log)
            .args(["--odometry", odometry, "--init", &init])
            .args(truth.then_some("--truth"))
            .arg("--out")
            .arg(dir.path().join("poses.tsv"))
            .output()
            .expect("run robot")
    };
    let refused = localize("flaser", false);
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(
        !refused.status.success() && err.contains("this is a corrected log"),
        "{err}"
    );
    let done = localize("odom-increments", true);
    assert!(
        done.status.success(),
        "{}",
        String::from_utf8_lossy(&done.stderr)
    );
    let text = String::from_utf8_lossy(&done.stdout);
    let median: f64 = text
        .lines()
        .find_map(|l| l.strip_prefix("filter against the reference:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no figures in: {text}"));
    assert!(median < 0.06, "{text}");
    let rows = std::fs::read_to_string(dir.path().join("poses.tsv")).expect("poses");
    assert_eq!(rows.lines().count(), 292);
}
