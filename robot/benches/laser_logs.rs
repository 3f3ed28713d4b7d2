//! The localizer on the five shared real-robot logs (`../shared/data/laserlogs`), as
//! docs/amcl.md quotes it: `cargo bench -p robot --bench laser_logs`.
//!
//! Each log's map is ray-cast from its corrected scans (`robot::mapping`), its raw odometry
//! rebuilt from the ODOM increments, and the filter run with the defaults from the first
//! corrected pose (five seeds, the worst of each figure printed) and globally (five seeds: the
//! scan after which the error stays within 0.3 m, or "never"), beside the same start with scan
//! matching off (seed 0) and odometry alone.
//!
//! The reference is GMapping's estimate, not the truth. To tell the filter's error from the
//! reference's, every 20th scan is left out of a map built from all the others, and the scan
//! matcher finds where that scan fits this map best near its reference pose: the median
//! distance ("reference vs its scans") is how far the reference disagrees with its own map,
//! a floor under any filter's median error measured against it.

use robot::cmd::localize::{dead_reckoning, localize_log, Start};
use robot::localize::carmen::{read_log_file, scans_with_odometry, OdometrySource, ScanRecord};
use robot::localize::track_error::{quantile, StepError, TrackError};
use robot::localize::{Amcl, AmclParams, ScanMatchParams};
use robot::mapping::{map_from_scans, RaycastParams};
use shared::geometry::Pose2;
use std::path::PathBuf;

const LOGS: [&str; 5] = ["aces", "belgioioso", "csail", "fhw", "freiburg-101"];
const SEEDS: u64 = 5;
/// Every this many scans one is left out to measure the reference's own disagreement.
const LEAVE_OUT_EVERY: usize = 20;
/// Global localization has converged once the error stays within this.
const CONVERGED_M: f64 = 0.3;
/// A scan step turning more than this (rad) counts as turning.
const TURNING_RAD: f64 = 0.2;

fn main() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/laserlogs");
    println!(
        "From the first corrected pose: the worst of {SEEDS} seeds for each figure (m, degrees)."
    );
    println!("Global: per seed, the scan after which the error stays within {CONVERGED_M} m.");
    println!(
        "{:<13} {:>6} {:>7} {:>7} {:>7} {:>8}  {:<28} {:>9}  {:>15}  odometry alone: median, max",
        "log",
        "scans",
        "median",
        "p95",
        "max",
        "heading",
        "global",
        "ref floor",
        "unmatched: med p95"
    );
    let mut steps = Vec::new();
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
        let run_with = |start: Start, params: AmclParams, seed: u64| -> Vec<Pose2> {
            match localize_log(&grid, &scans, start, params, seed) {
                Ok(rows) => rows.iter().map(|r| r.estimate.pose).collect(),
                Err(e) => {
                    println!("{name}: {e}");
                    Vec::new()
                }
            }
        };
        let run = |start: Start, seed: u64| -> Vec<Pose2> {
            let params = match start {
                Start::Global => AmclParams::global(),
                _ => AmclParams::default(),
            };
            run_with(start, params, seed)
        };
        let unmatched = AmclParams {
            scan_match: ScanMatchParams::off(),
            ..AmclParams::default()
        };
        let without_matching = TrackError::between(
            &run_with(Start::Pose(reference[0]), unmatched, 0),
            &reference,
        );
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
        let dead = dead_reckoning(&scans, reference[0]);
        steps.push((name, StepError::along(&dead, &reference)));
        let odometry = TrackError::between(&dead, &reference);
        let floor = reference_floor(&input, &scans);
        println!(
            "{:<13} {:>6} {:>7.3} {:>7.3} {:>7.3} {:>7.2}°  {:<28} {:>9.3}  {:>7.3} {:>7.3}  {:.2} m, {:.2} m",
            name,
            scans.len(),
            worst(|e| e.median_m),
            worst(|e| e.p95_m),
            worst(|e| e.max_m),
            worst(|e| e.heading_rmse_deg),
            global.join(" "),
            floor,
            without_matching.map_or(f64::NAN, |e| e.median_m),
            without_matching.map_or(f64::NAN, |e| e.p95_m),
            odometry.map_or(f64::NAN, |o| o.median_m),
            odometry.map_or(f64::NAN, |o| o.max_m),
        );
    }
    print_step_errors(&steps);
}

/// Odometry's error per scan step against the reference (what the simulator's slip model is
/// calibrated against): heading error quantiles in degrees and position error in metres, for
/// steps that mostly drive and steps that mostly turn.
fn print_step_errors(steps: &[(&str, Vec<StepError>)]) {
    println!();
    println!(
        "Odometry per scan step against the reference: |heading error| (deg) p50 p90 p99 max, position error (m) p50 p90 p99"
    );
    println!(
        "{:<13} {:<8} {:>5} {:>6} {:>6}  {:>6} {:>6} {:>6} {:>6}  {:>6} {:>6} {:>6}",
        "log", "steps", "n", "dist", "turn°", "p50", "p90", "p99", "max", "p50", "p90", "p99"
    );
    for (name, all) in steps {
        for (kind, turning) in [("driving", false), ("turning", true)] {
            let sel: Vec<&StepError> = all
                .iter()
                .filter(|e| (e.turn_rad > TURNING_RAD) == turning)
                .collect();
            let heading: Vec<f64> = sel
                .iter()
                .map(|e| e.heading_rad.abs().to_degrees())
                .collect();
            let position: Vec<f64> = sel.iter().map(|e| e.position_m).collect();
            let dist: Vec<f64> = sel.iter().map(|e| e.distance_m).collect();
            let turn: Vec<f64> = sel.iter().map(|e| e.turn_rad.to_degrees()).collect();
            println!(
                "{:<13} {:<8} {:>5} {:>6.2} {:>6.1}  {:>6.2} {:>6.2} {:>6.2} {:>6.2}  {:>6.3} {:>6.3} {:>6.3}",
                name,
                kind,
                sel.len(),
                quantile(&dist, 0.5),
                quantile(&turn, 0.5),
                quantile(&heading, 0.5),
                quantile(&heading, 0.9),
                quantile(&heading, 0.99),
                quantile(&heading, 1.0),
                quantile(&position, 0.5),
                quantile(&position, 0.9),
                quantile(&position, 0.99),
            );
        }
    }
}

/// The median distance from a reference pose to where its scan fits best on a map that does
/// not hold it or its neighbours: scans are taken in blocks of [`LEAVE_OUT_EVERY`], a map is
/// built from the even blocks and one from the odd, and each block's middle scan is fitted on
/// the other parity's map.
fn reference_floor(input: &[(Pose2, &robot::laser::LaserScan)], scans: &[ScanRecord]) -> f64 {
    let block = |j: usize| (j / LEAVE_OUT_EVERY) % 2;
    let maps: Vec<_> = (0..2)
        .map(|parity| {
            let part: Vec<_> = input
                .iter()
                .enumerate()
                .filter(|&(j, _)| block(j) == parity)
                .map(|(_, s)| *s)
                .collect();
            map_from_scans(&part, &RaycastParams::default()).ok()
        })
        .collect();
    let mut d = Vec::new();
    for parity in 0..2 {
        let Some(grid) = &maps[1 - parity] else {
            continue;
        };
        for k in (LEAVE_OUT_EVERY / 2..input.len()).step_by(LEAVE_OUT_EVERY) {
            if block(k) != parity {
                continue;
            }
            let params = AmclParams {
                laser_pose: scans[k].laser_in_base,
                min_particles: 1,
                max_particles: 1,
                ..AmclParams::default()
            };
            let Ok(mut amcl) = Amcl::new(grid, params, 0) else {
                continue;
            };
            let at = input[k].0.compose(scans[k].laser_in_base.inverse());
            if let Some(fit) = amcl.best_fit_near(at, &scans[k].scan) {
                d.push(fit.position().dist(at.position()));
            }
        }
    }
    d.sort_by(f64::total_cmp);
    d.get(d.len() / 2).copied().unwrap_or(f64::NAN)
}
