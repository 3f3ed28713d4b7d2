//! The drive's plain-text record: one line per cycle (`poses.tsv`) and one per event
//! (`events.tsv`), so the simulator can score a run of the real binary against its ground truth
//! and an engineer can plot it. The crash-safe binary run log (`crate::runlog`) records everything else.

use super::follow::FollowEvent;
use super::live::{CycleRecord, CycleSink};
use super::step::{CycleOutput, Event, Mode, StopReason};
use shared::geometry::Pose2;
use std::io::{self, BufRead, Write};
use std::path::{Path, PathBuf};

pub const POSES_HEADER: &str = "t_ns\tx\ty\tyaw\tvar_x\tvar_y\tvar_yaw\tv\tw\tmode\tcycle_us";

pub fn mode_name(mode: Mode) -> &'static str {
    match mode {
        Mode::Driving => "driving",
        Mode::Finished => "finished",
        Mode::Stopped(r) => match r {
            StopReason::StaleScan => "stopped:stale_scan",
            StopReason::StaleOdometry => "stopped:stale_odometry",
            StopReason::DeviceFault => "stopped:device_fault",
            StopReason::LocalizationLost => "stopped:localization_lost",
            StopReason::Obstacle => "stopped:obstacle",
        },
    }
}

/// Writes both files; the first write error is kept and reported by [`TsvRecorder::finish`]
/// (a full disk must not stop the loop).
pub struct TsvRecorder<W: Write> {
    poses: W,
    events: W,
    error: Option<io::Error>,
}

impl TsvRecorder<io::BufWriter<std::fs::File>> {
    /// Both files in `dir` (created if missing), as `robot drive` and the simulator keep them.
    pub fn create_in(dir: &Path) -> Result<Self, RecordError> {
        let io_err = |path: &Path| {
            let path = path.to_owned();
            move |source| RecordError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        let open = |name: &str| -> Result<io::BufWriter<std::fs::File>, RecordError> {
            let p = dir.join(name);
            let f = std::fs::File::create(&p).map_err(io_err(&p))?;
            Ok(io::BufWriter::new(f))
        };
        Ok(Self::new(open("poses.tsv")?, open("events.tsv")?))
    }
}

impl<W: Write> TsvRecorder<W> {
    pub fn new(mut poses: W, events: W) -> Self {
        let error = writeln!(poses, "{POSES_HEADER}").err();
        Self {
            poses,
            events,
            error,
        }
    }

    pub fn finish(mut self) -> io::Result<()> {
        if let Some(e) = self.error.take() {
            return Err(e);
        }
        self.poses.flush()?;
        self.events.flush()
    }

    fn write(&mut self, now_ns: u64, out: &CycleOutput, cycle_ns: u64) -> io::Result<()> {
        let p = out.pose;
        writeln!(
            self.poses,
            "{now_ns}\t{:.5}\t{:.5}\t{:.6}\t{:.3e}\t{:.3e}\t{:.3e}\t{:.4}\t{:.4}\t{}\t{}",
            p.x,
            p.y,
            p.theta,
            out.cov[0][0],
            out.cov[1][1],
            out.cov[2][2],
            out.twist.v_mps,
            out.twist.w_radps,
            mode_name(out.mode),
            cycle_ns / 1000
        )?;
        for e in &out.events {
            match e {
                Event::Waypoint(FollowEvent::Reached(i)) => {
                    writeln!(self.events, "{now_ns}\treached\t{i}")?
                }
                Event::Waypoint(FollowEvent::Skipped { index, shelf_m }) => {
                    writeln!(self.events, "{now_ns}\tskipped\t{index}\t{shelf_m:.3}")?
                }
                Event::Waypoint(FollowEvent::Finished) => {
                    writeln!(self.events, "{now_ns}\tfinished")?
                }
                Event::Stopped(r) => writeln!(
                    self.events,
                    "{now_ns}\tstopped\t{}",
                    mode_name(Mode::Stopped(*r))
                )?,
                Event::Resumed => writeln!(self.events, "{now_ns}\tresumed")?,
            }
        }
        Ok(())
    }
}

impl<W: Write> CycleSink for TsvRecorder<W> {
    fn cycle(&mut self, c: &CycleRecord) {
        if self.error.is_none() {
            self.error = self.write(c.input.now_ns, c.out, c.cycle_ns).err();
        }
    }
}

/// One line of `poses.tsv`.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseRecord {
    pub t_ns: u64,
    pub pose: Pose2,
    pub var: [f64; 3],
    pub v: f64,
    pub w: f64,
    pub mode: String,
    pub cycle_us: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("cannot read {path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("{path}:{line}: {problem}")]
    Malformed {
        path: PathBuf,
        line: usize,
        problem: String,
    },
}

/// Reads `poses.tsv`. A truncated last line (the process was killed mid-write) is dropped;
/// a malformed line elsewhere is an error.
pub fn read_poses(path: &Path) -> Result<Vec<PoseRecord>, RecordError> {
    let io_err = |source| RecordError::Io {
        path: path.to_owned(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io_err)?;
    let lines: Vec<String> = io::BufReader::new(file)
        .lines()
        .collect::<Result<_, _>>()
        .map_err(io_err)?;
    let mut out = Vec::with_capacity(lines.len());
    let last = lines.len().saturating_sub(1);
    for (n, line) in lines.iter().enumerate().skip(1) {
        match parse_pose_line(line) {
            Ok(r) => out.push(r),
            Err(_) if n == last => break,
            Err(problem) => {
                return Err(RecordError::Malformed {
                    path: path.to_owned(),
                    line: n + 1,
                    problem,
                })
            }
        }
    }
    Ok(out)
}

fn parse_pose_line(line: &str) -> Result<PoseRecord, String> {
    let f: Vec<&str> = line.split('\t').collect();
    if f.len() != 11 {
        return Err(format!("{} fields, expected 11", f.len()));
    }
    let num = |i: usize| -> Result<f64, String> {
        f[i].parse::<f64>()
            .map_err(|e| format!("field {}: {e}", i + 1))
    };
    let int = |i: usize| -> Result<u64, String> {
        f[i].parse::<u64>()
            .map_err(|e| format!("field {}: {e}", i + 1))
    };
    Ok(PoseRecord {
        t_ns: int(0)?,
        pose: Pose2::new(num(1)?, num(2)?, num(3)?),
        var: [num(4)?, num(5)?, num(6)?],
        v: num(7)?,
        w: num(8)?,
        mode: f[9].to_owned(),
        cycle_us: int(10)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::navigate::avoid::Twist;

    #[test]
    fn round_trip_and_truncation() {
        let dir = tempfile::tempdir().unwrap();
        let (pp, ep) = (dir.path().join("poses.tsv"), dir.path().join("events.tsv"));
        let mut rec = TsvRecorder::new(
            std::fs::File::create(&pp).unwrap(),
            std::fs::File::create(&ep).unwrap(),
        );
        let mut out = CycleOutput {
            wheels: Default::default(),
            twist: Twist {
                v_mps: 0.5,
                w_radps: -0.1,
            },
            pose: Pose2::new(1.0, 2.0, 0.5),
            cov: [[1e-4, 0.0, 0.0], [0.0, 2e-4, 0.0], [0.0, 0.0, 3e-5]],
            mode: Mode::Stopped(StopReason::Obstacle),
            localization_updated: true,
            events: heapless::Vec::new(),
        };
        out.events.push(Event::Resumed).unwrap();
        let cycle = |now_ns: u64, out: &CycleOutput, cycle_ns: u64, rec: &mut TsvRecorder<_>| {
            let input = crate::control::step::CycleInput {
                now_ns,
                scan: None,
                encoders: None,
                device_fault: false,
            };
            rec.cycle(&CycleRecord {
                input: &input,
                out,
                odometry: Pose2::default(),
                cycle_start_ns: now_ns,
                cycle_ns,
                missed: false,
            });
        };
        cycle(25_000_000, &out, 1234, &mut rec);
        out.mode = Mode::Driving;
        out.events.clear();
        cycle(50_000_000, &out, 999, &mut rec);
        rec.finish().unwrap();
        let poses = read_poses(&pp).unwrap();
        assert_eq!(poses.len(), 2);
        assert_eq!(poses[0].mode, "stopped:obstacle");
        assert_eq!(poses[1].t_ns, 50_000_000);
        assert!((poses[1].pose.y - 2.0).abs() < 1e-9 && poses[1].cycle_us == 0);
        assert_eq!(std::fs::read_to_string(&ep).unwrap(), "25000000\tresumed\n");
        // Killed mid-line: the partial last line is dropped, earlier lines survive.
        let mut text = std::fs::read_to_string(&pp).unwrap();
        text.push_str("75000000\t1.0\t2.");
        std::fs::write(&pp, &text).unwrap();
        assert_eq!(read_poses(&pp).unwrap().len(), 2);
        // A damaged line in the middle is an error with its line number.
        let bad = text.replacen("\t1.00000\t", "\tx\t", 1);
        std::fs::write(&pp, bad).unwrap();
        let e = read_poses(&pp).unwrap_err().to_string();
        assert!(e.contains(":2:"), "{e}");
    }
}
