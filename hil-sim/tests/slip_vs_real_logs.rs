//! The simulator's wheel slip against real odometry: the five shared CARMEN logs' reference
//! steps are driven by the simulated body, and its odometry's per-step heading error is
//! compared, quantile by quantile, with the logs' own (raw odometry against GMapping's
//! corrected poses), separately for steps that mostly drive and steps that mostly turn; the
//! position error too, with room for the reference's own.

use hil_sim::world::body::{odometry_errors, SlipParams};
use robot::cmd::localize::dead_reckoning;
use robot::localize::carmen::{read_log_file, scans_with_odometry, OdometrySource};
use robot::localize::track_error::{quantile, StepError};
use shared::geometry::Pose2;
use std::path::PathBuf;

const LOGS: [&str; 5] = ["aces", "belgioioso", "csail", "fhw", "freiburg-101"];
/// A step turning more than this (rad) is a turning step.
const TURNING_RAD: f64 = 0.2;
/// Replays of each log's steps (seeds).
const REPLAYS: u64 = 4;
const QUANTILES: [f64; 3] = [0.5, 0.9, 0.99];
/// Simulated over real quantile: within this factor either way at p50 and p90, and twice it
/// at p99 (a few dozen steps make each log's tail).
const TOLERANCE: f64 = 1.5;
/// How much smaller the simulated position error may be than the real one, whose reference
/// is itself a few centimetres off.
const POSITION_TOLERANCE: f64 = 2.5;

/// Every log's reference steps and its odometry's errors over them.
fn real_steps() -> (Vec<Pose2>, Vec<StepError>) {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/laserlogs");
    let (mut steps, mut errors) = (Vec::new(), Vec::new());
    for name in LOGS {
        let events = read_log_file(&dir.join(format!("{name}-corrected.log.gz"))).expect("log");
        let logged = scans_with_odometry(&events, OdometrySource::OdomIncrements).expect("odom");
        let reference: Vec<Pose2> = logged.iter().map(|s| s.logged).collect();
        let records: Vec<_> = logged.into_iter().map(|s| s.record).collect();
        let odometry = dead_reckoning(&records, reference[0]);
        errors.extend(StepError::along(&odometry, &reference));
        steps.extend(reference.windows(2).map(|w| w[0].inverse().compose(w[1])));
    }
    (steps, errors)
}

/// |heading error| quantiles (degrees) of the driving and of the turning steps.
fn heading_quantiles(errors: &[StepError]) -> [[f64; 3]; 2] {
    [false, true].map(|turning| {
        let h: Vec<f64> = errors
            .iter()
            .filter(|e| (e.turn_rad > TURNING_RAD) == turning)
            .map(|e| e.heading_rad.abs().to_degrees())
            .collect();
        QUANTILES.map(|q| quantile(&h, q))
    })
}

/// Position error quantiles (m) over all steps.
fn position_quantiles(errors: &[StepError]) -> [f64; 3] {
    let d: Vec<f64> = errors.iter().map(|e| e.position_m).collect();
    QUANTILES.map(|q| quantile(&d, q))
}

fn simulated(steps: &[Pose2], slip: SlipParams) -> ([[f64; 3]; 2], [f64; 3]) {
    let errors: Vec<StepError> = (0..REPLAYS)
        .flat_map(|seed| odometry_errors(steps, slip, seed).expect("replay"))
        .collect();
    (heading_quantiles(&errors), position_quantiles(&errors))
}

#[test]
fn measured_slip_reproduces_the_real_logs_heading_errors() {
    let (steps, errors) = real_steps();
    assert!(steps.len() > 1500, "{} steps", steps.len());
    let (real, real_position) = (heading_quantiles(&errors), position_quantiles(&errors));
    let (measured, measured_position) = simulated(&steps, SlipParams::measured());
    let (gentle, _) = simulated(&steps, SlipParams::default());
    println!(
        "position error p50 / p90 / p99 (m): real {real_position:.3?}, measured slip {measured_position:.3?}"
    );
    for (k, kind) in ["driving", "turning"].iter().enumerate() {
        println!(
            "{kind}: |heading error| p50 / p90 / p99 (deg): real {:.2?}, measured slip {:.2?}, default slip {:.2?}",
            real[k], measured[k], gentle[k]
        );
    }
    // The real position error holds the reference's own (about 2 cm per pose, the laser-log
    // bench's "ref floor"), so the simulated one may be up to that much smaller.
    for (i, q) in QUANTILES.iter().take(2).enumerate() {
        let ratio = measured_position[i] / real_position[i];
        assert!(
            ratio > 1.0 / POSITION_TOLERANCE && ratio < TOLERANCE,
            "position quantile {q}: simulated {:.3} m against real {:.3} m",
            measured_position[i],
            real_position[i]
        );
    }
    for k in 0..2 {
        for (i, q) in QUANTILES.iter().enumerate() {
            let tol = if *q > 0.95 {
                2.0 * TOLERANCE
            } else {
                TOLERANCE
            };
            let ratio = measured[k][i] / real[k][i];
            assert!(
                ratio > 1.0 / tol && ratio < tol,
                "step kind {k}, quantile {q}: simulated {:.2}° against real {:.2}°",
                measured[k][i],
                real[k][i]
            );
        }
        // The default slip is the gentle floor the simulator had: far better than any real
        // robot's odometry, which is what this test is for.
        assert!(gentle[k][1] < real[k][1] / 3.0, "{gentle:?} vs {real:?}");
    }
}
