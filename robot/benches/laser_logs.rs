//! The localizer on the five shared real-robot logs (`../shared/data/laserlogs`), as
//! docs/amcl.md quotes it: `cargo bench -p robot --bench laser_logs`.
//!
//! Each log's map is ray-cast from its corrected scans (`robot::mapping`), its raw odometry
//! rebuilt from the ODOM increments, and the filter run with the defaults from the first
//! corrected pose (five seeds, the worst of each figure printed) and globally (five seeds: the
//! scan after which the error stays within 0.3 m, or "never"), beside odometry alone.

use robot::cmd::localize::{dead_reckoning, localize_log, Start};
use robot::localize::carmen::{read_log_file, scans_with_odometry, OdometrySource, ScanRecord};
use robot::localize::track_error::TrackError;
use robot::localize::AmclParams;
use robot::mapping::{map_from_scans, RaycastParams};
use shared::geometry::Pose2;
use std::path::PathBuf;

const LOGS: [&str; 5] = ["aces", "belgioioso", "csail", "fhw", "freiburg-101"];
const SEEDS: u64 = 5;
/// Global localization has converged once the error stays within this.
const CONVERGED_M: f64 = 0.3;

fn main() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/laserlogs");
    println!(
        "{:<13} {:>6} | from the first pose, worst of {SEEDS} seeds: {:>7} {:>7} {:>7} {:>8} | global: scans to converge | odometry alone: median, max",
        "log", "scans", "median", "p95", "max", "heading"
    );
    for name in LOGS {
        let path = dir.join(format!("{name}-corrected.log.gz"));
        let events = match read_log_file(&path) {
            Ok(e) => e,
            Err(e) => {
                println!("{name}: skipped: {e}");
                continue;
            }
        };
        let logged = match scans_with_odometry(&events, OdometrySource::OdomIncrements) {
            Ok(s) => s,
            Err(e) => {
                println!("{name}: skipped: {e}");
                continue;
            }
        };
        let (scans, reference): (Vec<ScanRecord>, Vec<Pose2>) =
            logged.into_iter().map(|s| (s.record, s.logged)).unzip();
        let input: Vec<_> = scans
            .iter()
            .zip(&reference)
            .map(|(s, r)| (r.compose(s.laser_in_base), &s.scan))
            .collect();
        let grid = match map_from_scans(&input, &RaycastParams::default()) {
            Ok(g) => g,
            Err(e) => {
                println!("{name}: skipped: {e}");
                continue;
            }
        };
        let run = |start: Start, seed: u64| -> Vec<Pose2> {
            let params = match start {
                Start::Global => AmclParams::global(),
                _ => AmclParams::default(),
            };
            match localize_log(&grid, &scans, start, params, seed) {
                Ok(rows) => rows.iter().map(|r| r.estimate.pose).collect(),
                Err(e) => {
                    println!("{name}: {e}");
                    Vec::new()
                }
            }
        };
        let tracked: Vec<TrackError> = (0..SEEDS)
            .filter_map(|seed| {
                TrackError::between(&run(Start::Pose(reference[0]), seed), &reference)
            })
            .collect();
        let worst = |f: fn(&TrackError) -> f64| tracked.iter().map(f).fold(0.0, f64::max);
        let global: Vec<String> = (0..SEEDS)
            .map(|seed| {
                let est = run(Start::Global, seed);
                let last_bad = est
                    .iter()
                    .zip(&reference)
                    .rposition(|(e, r)| e.position().dist(r.position()) > CONVERGED_M);
                match last_bad {
                    None => "0".to_string(),
                    Some(k) if k + 1 < est.len() => (k + 1).to_string(),
                    Some(_) => "never".to_string(),
                }
            })
            .collect();
        let odometry = TrackError::between(&dead_reckoning(&scans, reference[0]), &reference);
        println!(
            "{:<13} {:>6} | {:>44.3} {:>7.3} {:>7.3} {:>7.2}° | {:<25} | {:.2} m, {:.2} m",
            name,
            scans.len(),
            worst(|e| e.median_m),
            worst(|e| e.p95_m),
            worst(|e| e.max_m),
            worst(|e| e.heading_rmse_deg),
            global.join(" "),
            odometry.map_or(f64::NAN, |o| o.median_m),
            odometry.map_or(f64::NAN, |o| o.max_m),
        );
    }
}
