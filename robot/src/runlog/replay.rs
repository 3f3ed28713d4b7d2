//! Replay: the logged inputs of every cycle through [`Controller::step`], built as the header
//! says the robot built it, and each cycle's outputs compared with the logged ones as encoded
//! bytes. The step is deterministic, so any difference is a changed controller, a changed map
//! or a damaged log.

use super::header::control_config;
use super::reader::{Problem, RunReader};
use super::sink::{laser_scan, output_records};
use crate::control::step::{ControlError, Controller, CycleInput};
use crate::devices::EncoderCounts;
use crate::laser::LaserScan;
use shared::map::OccupancyGrid;
use shared::runlog::{Cycle, Header, Record};
use std::path::Path;
use std::time::Instant;

/// How many of the slowest cycles a replay reports.
const SLOWEST: usize = 5;

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Log(#[from] super::RunLogError),
    #[error("the log does not start with a header record")]
    NoHeader,
    #[error("the header's control configuration does not decode with this software: {0}")]
    Config(postcard::Error),
    #[error("cannot build the controller: {0}")]
    Controller(#[from] ControlError),
    #[error("cycle {cycle} (t = {now_ns} ns) uses scan {seq}, which is not in the log")]
    MissingScan { cycle: u64, now_ns: u64, seq: u64 },
    #[error(
        "first difference at cycle {cycle} (t = {now_ns} ns), output {index}:\n  logged:   {logged}\n  replayed: {replayed}"
    )]
    Differs {
        cycle: u64,
        now_ns: u64,
        index: usize,
        logged: String,
        replayed: String,
    },
    #[error("cannot encode a record: {0}")]
    Encode(postcard::Error),
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplayReport {
    pub cycles: u64,
    pub outputs_compared: u64,
    /// What is wrong with the log itself (damage, a missing End); replay covers what is
    /// readable.
    pub problems: Vec<String>,
    /// The cycles the robot took longest over, slowest first, each with what it costs again
    /// here: a cycle slow in both was slow computation, one slow only on the robot was the
    /// machine (preemption, I/O), which is what a deadline miss needs told apart.
    pub slowest_logged: Vec<CycleCost>,
    /// The cycles slowest in this replay, slowest first.
    pub slowest_replayed: Vec<CycleCost>,
}

/// One cycle's duration on the robot (from its LoopTiming record) and in the replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CycleCost {
    /// 1-based, as in [`ReplayError::Differs`].
    pub cycle: u64,
    pub now_ns: u64,
    pub logged_ns: Option<u64>,
    pub replayed_ns: u64,
}

/// The header of a run, for finding its map before replaying.
pub fn read_header(dir: &Path) -> Result<Header, ReplayError> {
    match RunReader::open(dir)?.next() {
        Some(Record::Header(h)) => Ok(*h),
        _ => Err(ReplayError::NoHeader),
    }
}

/// Replays the run in `dir` on `map` (the caller checks the map's hash against the header).
pub fn replay(dir: &Path, map: &OccupancyGrid) -> Result<ReplayReport, ReplayError> {
    let mut reader = RunReader::open(dir)?;
    let header = match reader.next() {
        Some(Record::Header(h)) => h,
        _ => return Err(ReplayError::NoHeader),
    };
    let config = control_config(&header).map_err(ReplayError::Config)?;
    let setup = &header.replay;
    let mut controller = Controller::new(
        map,
        &setup.tour,
        config,
        setup.seed,
        setup.controller_start_ns,
    )?;
    let mut report = ReplayReport::default();
    let mut scan = LaserScan::default();
    let mut scan_seq = None;
    let mut pending: Option<(Cycle, Vec<Record>)> = None;
    let mut logged: Vec<Record> = Vec::new();
    let mut costs: Vec<CycleCost> = Vec::new();
    for record in reader.by_ref() {
        match record {
            Record::Scan(s) => {
                laser_scan(&s, &mut scan);
                scan_seq = Some(s.seq);
            }
            Record::Cycle(c) => {
                if let Some((prev, expected)) = pending.take() {
                    compare(&mut report, prev, &expected, &logged)?;
                }
                logged.clear();
                report.cycles += 1;
                if c.scan_seq.is_some() && c.scan_seq != scan_seq {
                    return Err(ReplayError::MissingScan {
                        cycle: report.cycles,
                        now_ns: c.now_ns,
                        seq: c.scan_seq.unwrap_or_default(),
                    });
                }
                let input = CycleInput {
                    now_ns: c.now_ns,
                    scan: c.scan_seq.map(|_| &scan),
                    encoders: c.encoders.map(|e| {
                        (
                            e.stamp_ns,
                            EncoderCounts {
                                left: e.left,
                                right: e.right,
                            },
                        )
                    }),
                    device_fault: c.device_fault,
                };
                let clock = Instant::now();
                let out = controller.step(&input);
                costs.push(CycleCost {
                    cycle: report.cycles,
                    now_ns: c.now_ns,
                    logged_ns: None,
                    replayed_ns: u64::try_from(clock.elapsed().as_nanos()).unwrap_or(u64::MAX),
                });
                let mut expected = Vec::new();
                output_records(&c, &out, controller.odometry_pose(), |r| expected.push(r));
                pending = Some((c, expected));
            }
            r @ (Record::Odometry(_)
            | Record::PoseEstimate(_)
            | Record::WheelCommand(_)
            | Record::Event(_)) => logged.push(r),
            Record::LoopTiming(t) => {
                // Written right after its cycle's outputs.
                if let Some(cost) = costs.last_mut().filter(|c| c.now_ns == t.cycle_start_ns) {
                    cost.logged_ns = Some(t.duration_ns);
                }
            }
            Record::Header(_) | Record::CameraFrame(_) | Record::End(_) => {}
        }
    }
    if let Some((prev, expected)) = pending.take() {
        compare(&mut report, prev, &expected, &logged)?;
    }
    let (_, problems) = reader.finish();
    report.problems = problems
        .iter()
        .filter(|p| !matches!(p, Problem::NoHeader))
        .map(|p| p.to_string())
        .collect();
    costs.sort_by_key(|c| std::cmp::Reverse(c.replayed_ns));
    report.slowest_replayed = costs.iter().take(SLOWEST).copied().collect();
    costs.sort_by_key(|c| std::cmp::Reverse(c.logged_ns));
    report.slowest_logged = costs.iter().take(SLOWEST).copied().collect();
    Ok(report)
}

fn compare(
    report: &mut ReplayReport,
    cycle: Cycle,
    expected: &[Record],
    logged: &[Record],
) -> Result<(), ReplayError> {
    let n = expected.len().max(logged.len());
    for index in 0..n {
        let (a, b) = (logged.get(index), expected.get(index));
        let same = match (a, b) {
            (Some(a), Some(b)) => {
                postcard::to_allocvec(a).map_err(ReplayError::Encode)?
                    == postcard::to_allocvec(b).map_err(ReplayError::Encode)?
            }
            _ => false,
        };
        if !same {
            let show = |r: Option<&Record>| r.map_or("(nothing)".to_owned(), |r| format!("{r:?}"));
            return Err(ReplayError::Differs {
                cycle: report.cycles,
                now_ns: cycle.now_ns,
                index,
                logged: show(a),
                replayed: show(b),
            });
        }
        report.outputs_compared += 1;
    }
    Ok(())
}
