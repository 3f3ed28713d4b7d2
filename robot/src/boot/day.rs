//! The day loop: wait for the window, self-check, tour, upload, report, and remember the day
//! as done (in `LOG_DIR/boot/state.json`) so a restart later that day neither drives the tour
//! twice nor reports it missed.

use super::check::{self_check, CheckReport};
use super::clock::WallClock;
use super::config::RobotConfig;
use super::report::{self, Flushed, Outbox, Report, ReportKind};
use super::schedule::Window;
use crate::cmd::drive::{drive_tour, TourOutcome, TourSpec};
use anyhow::{Context, Result};
use jiff::civil::Date;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

/// How one day went.
#[derive(Debug, Clone, PartialEq)]
pub enum DayOutcome {
    /// Started after the window's latest start.
    Missed(Date),
    CheckFailed(Date, CheckReport),
    /// The tour ran (or failed on the way: see the report).
    Ran(Date, Option<TourOutcome>),
    /// A signal arrived: nothing more today.
    Stopped,
}

#[derive(Debug, Default, Serialize, Deserialize)]
struct State {
    /// The last opening day dealt with (toured, failed or missed).
    done: Option<String>,
}

pub struct DayLoop<'a> {
    pub cfg: &'a RobotConfig,
    pub clock: &'a dyn WallClock,
    pub stop: &'a AtomicBool,
    /// The tour file (see [`super::tour_file`]).
    pub tour: PathBuf,
}

impl DayLoop<'_> {
    fn boot_dir(&self) -> PathBuf {
        self.cfg.log_dir.join("boot")
    }

    fn state_path(&self) -> PathBuf {
        self.boot_dir().join("state.json")
    }

    fn done(&self) -> Result<Option<Date>> {
        let path = self.state_path();
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
        };
        let state: State = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a boot state", path.display()))?;
        state
            .done
            .map(|d| d.parse::<Date>())
            .transpose()
            .with_context(|| format!("{}: bad date", path.display()))
    }

    fn mark_done(&self, date: Date) -> Result<()> {
        let path = self.state_path();
        std::fs::create_dir_all(self.boot_dir())
            .with_context(|| format!("cannot create {}", self.boot_dir().display()))?;
        let tmp = path.with_extension("json.tmp");
        let state = State {
            done: Some(date.to_string()),
        };
        std::fs::write(&tmp, serde_json::to_string(&state)? + "\n")
            .with_context(|| format!("cannot write {}", tmp.display()))?;
        std::fs::rename(&tmp, &path).with_context(|| format!("cannot write {}", path.display()))
    }

    /// Keeps the report in the outbox, then sends what waits there, this one last; a dock that
    /// is down only delays it (the line in `events.jsonl` says so).
    fn report(&self, kind: ReportKind, detail: String) -> Result<()> {
        let r = Report::new(
            &self.cfg.robot,
            &self.cfg.store,
            kind,
            detail,
            self.clock.now(),
        );
        eprintln!("robot run: {kind:?}: {}", r.detail);
        Outbox::new(&self.cfg.log_dir).put(&r)?;
        self.deliver(Some(&r))
    }

    /// Sends the outbox to the dock and records what happened; `new` is the report just made
    /// (its first attempt), every other one delivered is a resend.
    fn deliver(&self, new: Option<&Report>) -> Result<()> {
        let outbox = Outbox::new(&self.cfg.log_dir);
        let flushed = match self.cfg.read_token() {
            Ok(token) => outbox.flush(|r| report::send(&self.cfg.dock.url, &token, r))?,
            Err(e) => Flushed {
                pending: outbox.pending()?.len(),
                error: Some(format!("{e:#}")),
                ..Flushed::default()
            },
        };
        let is_new = |id: &str| new.is_some_and(|n| n.id == id);
        for r in &flushed.delivered {
            if !is_new(&r.id) {
                eprintln!("robot run: the dock got the earlier report {}", r.id);
            }
            report::record(&self.cfg.log_dir, r, &Ok(()), !is_new(&r.id))?;
        }
        let mut new_outcome = None;
        for (path, why) in &flushed.rejected {
            eprintln!("robot run: {} was refused for good: {why}", path.display());
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if new.is_some_and(|n| name == format!("{}.json.rejected", n.id)) {
                new_outcome = Some(why.clone());
            }
        }
        if let Some(e) = &flushed.error {
            eprintln!(
                "robot run: {} report(s) wait for the dock: {e}",
                flushed.pending
            );
            new_outcome.get_or_insert_with(|| e.clone());
        }
        if let Some(n) = new {
            if !flushed.delivered.iter().any(|r| r.id == n.id) {
                let why = new_outcome.unwrap_or_else(|| "not sent".to_string());
                report::record(&self.cfg.log_dir, n, &Err(why), false)?;
            }
        }
        Ok(())
    }

    /// Uploads the segments of earlier tours still under `LOG_DIR/runlog` (the dock was down
    /// after them). A failure only leaves them for the next boot or `robot upload`.
    fn upload_pending(&self) {
        let dir = self.cfg.log_dir.join("runlog");
        if !dir.is_dir() {
            return;
        }
        match crate::upload::find_segments(std::slice::from_ref(&dir)) {
            Ok(paths) if paths.is_empty() => return,
            Ok(_) => {}
            Err(e) => {
                eprintln!("robot run: cannot list the pending run logs: {e}");
                return;
            }
        }
        match self.cfg.read_token() {
            Ok(token) => {
                crate::cmd::drive::upload_run(&self.cfg.dock.url, &token, &dir);
            }
            Err(e) => eprintln!("robot run: pending run logs not uploaded: {e:#}"),
        }
    }

    fn missed(&self, w: &Window, why: &str) -> Result<DayOutcome> {
        self.report(
            ReportKind::MissedWindow,
            format!(
                "{why} at {}: the tour of {} had to start between {} and {} (opening {})",
                report::stamp(self.clock.now()),
                w.date,
                w.start.strftime("%H:%M %Z"),
                w.latest.strftime("%H:%M %Z"),
                w.opening.strftime("%H:%M")
            ),
        )?;
        self.mark_done(w.date)?;
        Ok(DayOutcome::Missed(w.date))
    }

    /// One opening day: from now to the end of that day's tour (or its failure).
    pub fn run_day(&self) -> Result<DayOutcome> {
        // Reports and run logs an earlier day could not deliver go first.
        if !Outbox::new(&self.cfg.log_dir).pending()?.is_empty() {
            self.deliver(None)?;
        }
        self.upload_pending();
        let next = self
            .cfg
            .schedule
            .next(self.clock.now(), self.done()?)
            .context("no next opening day")?;
        if let Some(w) = &next.missed {
            return self.missed(w, "started after the latest start");
        }
        let w = next.upcoming;
        eprintln!(
            "robot run: next tour {} {} (until {}), opening {}",
            w.date,
            w.start.strftime("%H:%M %Z"),
            w.latest.strftime("%H:%M %Z"),
            w.opening.strftime("%H:%M")
        );
        if !self.clock.sleep_until(w.start.timestamp(), self.stop) {
            return Ok(DayOutcome::Stopped);
        }
        if self.clock.now() > w.latest.timestamp() {
            return self.missed(&w, "woke after the latest start");
        }
        let checks = self_check(self.cfg);
        let path = self.boot_dir().join(format!("self-check-{}.json", w.date));
        std::fs::create_dir_all(self.boot_dir())
            .with_context(|| format!("cannot create {}", self.boot_dir().display()))?;
        std::fs::write(&path, serde_json::to_string_pretty(&checks)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
        if !checks.passed() {
            self.report(ReportKind::SelfCheckFailed, checks.describe())?;
            self.mark_done(w.date)?;
            return Ok(DayOutcome::CheckFailed(w.date, checks));
        }
        if self.stop.load(Ordering::Relaxed) {
            return Ok(DayOutcome::Stopped);
        }
        let spec = self.tour_spec(w.date);
        match drive_tour(&spec, self.stop) {
            // Interrupted: the motors are stopped and the log closed; a restart inside the
            // window tours again, so the day is not marked done.
            Ok(o) if o.interrupted => Ok(DayOutcome::Stopped),
            Ok(o) => {
                self.report(
                    ReportKind::RunDone,
                    format!(
                        "run {} {} after {:.0} s; {}",
                        o.run_id,
                        if o.finished {
                            "finished"
                        } else {
                            "stopped early"
                        },
                        o.duration_s,
                        o.upload.as_deref().unwrap_or("not uploaded")
                    ),
                )?;
                self.mark_done(w.date)?;
                Ok(DayOutcome::Ran(w.date, Some(o)))
            }
            Err(e) => {
                self.report(ReportKind::RunDone, format!("the tour failed: {e:#}"))?;
                self.mark_done(w.date)?;
                Ok(DayOutcome::Ran(w.date, None))
            }
        }
    }

    fn tour_spec(&self, date: Date) -> TourSpec {
        let cfg = self.cfg;
        TourSpec {
            map: cfg.map.clone(),
            tour: self.tour.clone(),
            lidar: cfg.devices.lidar.clone(),
            motor: cfg.devices.motor.clone(),
            out: cfg.log_dir.join("days").join(date.to_string()),
            // A folder per tour under one root: a run whose upload failed stays beside the
            // next (which the writer would refuse in the same folder) until `upload_pending`.
            log: cfg
                .log_dir
                .join("runlog")
                .join(crate::runlog::header::compact_stamp(&report::stamp(
                    self.clock.now(),
                ))),
            seed: cfg.seed,
            realtime_priority: cfg.realtime_priority,
            max_duration: cfg.max_duration_s,
            speed: cfg.speed_mps,
            robot_id: cfg.robot.clone(),
            store_id: cfg.store.clone(),
            camera: cfg.devices.camera.clone(),
            camera_rate: cfg.devices.camera_rate_hz,
            wheels: cfg.wheels,
            calibration: cfg.calibration,
            dock: cfg.read_token().ok().map(|t| (cfg.dock.url.clone(), t)),
        }
    }

    /// Runs day after day until a signal, or `days` opening days when given.
    pub fn run(&self, days: Option<u32>) -> Result<()> {
        let mut n = 0;
        while days.is_none_or(|d| n < d) {
            match self.run_day()? {
                DayOutcome::Stopped => break,
                _ => n += 1,
            }
            if self.stop.load(Ordering::Relaxed) {
                break;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boot::clock::TestClock;
    use jiff::Timestamp;
    use std::path::Path;

    /// A config on `dir` whose devices do not exist and whose dock does not answer.
    fn config(dir: &Path) -> RobotConfig {
        let text = format!(
            r#"
store = "s1"
robot = "r1"
map = "store.yaml"
tour = "tour.json"
log_dir = "{}"
[schedule]
time_zone = "Europe/Berlin"
lead_minutes = 60
window_minutes = 20
[schedule.hours]
mon = "08:00-20:00"
tue = "08:00-20:00"
wed = "08:00-20:00"
thu = "08:00-20:00"
fri = "08:00-20:00"
sat = "closed"
sun = "closed"
[devices]
lidar = "{0}/no-lidar"
motor = "{0}/no-motor"
[dock]
url = "http://127.0.0.1:9"
token_file = "token"
[checks]
battery_min_v = 20.0
disk_min_mb = 1
"#,
            dir.display()
        );
        RobotConfig::parse(&text, &dir.join("robot.toml")).unwrap()
    }

    fn events(dir: &Path) -> Vec<serde_json::Value> {
        std::fs::read_to_string(report::events_path(dir))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    }

    #[test]
    fn a_failed_self_check_is_recorded_and_the_day_is_done() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = config(dir.path());
        // Friday 2026-12-18, 03:00 local: the window opens at 07:00 local (06:00 UTC).
        let clock = TestClock::new("2026-12-18T02:00:00Z".parse().unwrap());
        let stop = AtomicBool::new(false);
        let day = DayLoop {
            cfg: &cfg,
            clock: &clock,
            stop: &stop,
            tour: dir.path().join("tour.json"),
        };
        let DayOutcome::CheckFailed(date, checks) = day.run_day().unwrap() else {
            panic!("the devices do not exist")
        };
        assert_eq!(date.to_string(), "2026-12-18");
        assert_eq!(
            clock.now(),
            "2026-12-18T06:00:00Z".parse::<Timestamp>().unwrap()
        );
        let failed: Vec<&str> = checks
            .items
            .iter()
            .filter(|i| !i.ok)
            .map(|i| i.name)
            .collect();
        assert_eq!(failed, ["lidar", "motor", "battery"]);
        assert!(checks.items.iter().any(|i| i.name == "disk" && i.ok));
        let ev = events(dir.path());
        assert_eq!(ev.len(), 1);
        assert_eq!(ev[0]["kind"], "self_check_failed");
        assert!(ev[0]["detail"].as_str().unwrap().contains("no-lidar"));
        // No token file: the report stayed local, and says why.
        assert_eq!(ev[0]["reported"], false);
        assert!(dir.path().join("boot/self-check-2026-12-18.json").is_file());
        // The next day skips the weekend: Monday's window, and that check fails too.
        let DayOutcome::CheckFailed(date, _) = day.run_day().unwrap() else {
            panic!("Monday")
        };
        assert_eq!(date.to_string(), "2026-12-21");
    }

    #[test]
    fn booting_after_the_latest_start_reports_the_missed_window_once() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = config(dir.path());
        // Monday 2026-12-14, 10:00 local: the window ended at 07:20.
        let clock = TestClock::new("2026-12-14T09:00:00Z".parse().unwrap());
        let stop = AtomicBool::new(false);
        let day = DayLoop {
            cfg: &cfg,
            clock: &clock,
            stop: &stop,
            tour: dir.path().join("tour.json"),
        };
        assert_eq!(
            day.run_day().unwrap(),
            DayOutcome::Missed("2026-12-14".parse().unwrap())
        );
        let ev = events(dir.path());
        assert_eq!(ev[0]["kind"], "missed_window");
        assert!(
            ev[0]["detail"].as_str().unwrap().contains("07:20"),
            "{}",
            ev[0]["detail"]
        );
        // A stop during the wait for Tuesday's window ends the day loop with nothing more.
        stop.store(true, Ordering::Relaxed);
        day.run(None).unwrap();
        assert_eq!(events(dir.path()).len(), 1);
        assert_eq!(
            clock.now(),
            "2026-12-14T09:00:00Z".parse::<Timestamp>().unwrap()
        );
    }
}
