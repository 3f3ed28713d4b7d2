//! What the robot tells about its day: every report is kept in `LOG_DIR/boot/outbox/` until
//! the dock's `POST /api/v1/robots/self/reports` (with the robot's bearer token) takes it, so a
//! dock that is down or unreachable delays reports but loses none; each attempt is appended to
//! `LOG_DIR/boot/events.jsonl`. A report carries an id, so the dock stores a resent one once.

use jiff::Timestamp;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The dock's route for a robot's own reports.
pub const REPORTS_PATH: &str = "/api/v1/robots/self/reports";

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReportKind {
    SelfCheckFailed,
    MissedWindow,
    RunDone,
}

/// The report as the dock takes it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Unique per robot: the dock stores a report sent twice once. Zero-padded nanoseconds
    /// first, so ids sort in time order.
    pub id: String,
    pub robot: String,
    pub store: String,
    pub kind: ReportKind,
    pub detail: String,
    /// RFC 3339.
    pub at: String,
}

impl Report {
    pub fn new(robot: &str, store: &str, kind: ReportKind, detail: String, at: Timestamp) -> Self {
        let kind_name = serde_json::to_value(kind)
            .ok()
            .and_then(|v| v.as_str().map(str::to_string))
            .unwrap_or_default();
        Self {
            id: format!("{:020}-{kind_name}", at.as_nanosecond().max(0)),
            robot: robot.to_string(),
            store: store.to_string(),
            kind,
            detail,
            at: stamp(at),
        }
    }
}

/// `at` to the second, RFC 3339: what reports and their details show.
pub fn stamp(at: Timestamp) -> String {
    at.round(jiff::Unit::Second).unwrap_or(at).to_string()
}

#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    #[error("cannot write {path}: {source}")]
    Local {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("dock {url}: {message}")]
    Dock { url: String, message: String },
    /// The dock answered and said no.
    #[error("dock {url}: {status}: {message}")]
    Refused {
        url: String,
        status: u16,
        message: String,
    },
    #[error("{path} is not a report: {message}")]
    Malformed { path: PathBuf, message: String },
}

impl ReportError {
    /// The dock will never take this report as it is (resending cannot help); a wrong token
    /// (401/403) or a dock in trouble (5xx) may yet be fixed, so those are kept.
    pub fn is_permanent(&self) -> bool {
        matches!(self, ReportError::Refused { status, .. } if matches!(status, 400 | 413 | 422))
    }
}

/// The line of `events.jsonl`: the report and whether the dock took it.
#[derive(Debug, Serialize)]
struct Event<'a> {
    #[serde(flatten)]
    report: &'a Report,
    reported: bool,
    /// Delivered from the outbox after an earlier attempt failed.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    resent: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<&'a str>,
}

/// The events file of a log directory.
pub fn events_path(log_dir: &Path) -> PathBuf {
    log_dir.join("boot").join("events.jsonl")
}

/// Sends `report` to the dock at `url` with `token`.
pub fn send(url: &str, token: &str, report: &Report) -> Result<(), ReportError> {
    let dock = |message: String| ReportError::Dock {
        url: url.to_string(),
        message,
    };
    let agent = ureq::Agent::config_builder()
        .http_status_as_error(false)
        .timeout_global(Some(Duration::from_secs(15)))
        .build()
        .new_agent();
    let body = serde_json::to_vec(report).map_err(|e| dock(e.to_string()))?;
    let mut resp = agent
        .post(format!("{url}{REPORTS_PATH}"))
        .header("authorization", format!("Bearer {token}"))
        .content_type("application/json")
        .send(&body[..])
        .map_err(|e| dock(e.to_string()))?;
    if resp.status().is_success() {
        return Ok(());
    }
    let text = resp.body_mut().read_to_string().unwrap_or_default();
    Err(ReportError::Refused {
        url: url.to_string(),
        status: resp.status().as_u16(),
        message: text.trim().to_string(),
    })
}

/// Appends `report` to the events file with the outcome of sending it (`resent`: from the
/// outbox, after an earlier attempt).
pub fn record(
    log_dir: &Path,
    report: &Report,
    sent: &Result<(), String>,
    resent: bool,
) -> Result<(), ReportError> {
    let path = events_path(log_dir);
    let local = |source| ReportError::Local {
        path: path.clone(),
        source,
    };
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(local)?;
    }
    let event = Event {
        report,
        reported: sent.is_ok(),
        resent,
        error: sent.as_ref().err().map(String::as_str),
    };
    let mut line =
        serde_json::to_string(&event).map_err(|e| local(std::io::Error::other(e.to_string())))?;
    line.push('\n');
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(local)?;
    f.write_all(line.as_bytes()).map_err(local)?;
    f.sync_data().map_err(local)
}

fn local(path: &Path) -> impl FnOnce(std::io::Error) -> ReportError {
    let path = path.to_path_buf();
    move |source| ReportError::Local { path, source }
}

/// Reports the dock has not taken yet: one JSON file each in `LOG_DIR/boot/outbox/`, named by
/// the report's id, written and synced before the first attempt to send it.
pub struct Outbox {
    dir: PathBuf,
}

/// What one [`Outbox::flush`] did.
#[derive(Debug, Default)]
pub struct Flushed {
    /// Taken by the dock, in the order sent.
    pub delivered: Vec<Report>,
    /// Refused for good, or unreadable: moved aside as `NAME.rejected`, with why.
    pub rejected: Vec<(PathBuf, String)>,
    /// Still waiting, with the error that stopped the flush.
    pub pending: usize,
    pub error: Option<String>,
}

impl Outbox {
    pub fn new(log_dir: &Path) -> Self {
        Self {
            dir: log_dir.join("boot").join("outbox"),
        }
    }

    /// Keeps `report` until the dock takes it.
    pub fn put(&self, report: &Report) -> Result<(), ReportError> {
        std::fs::create_dir_all(&self.dir).map_err(local(&self.dir))?;
        let path = self.dir.join(format!("{}.json", report.id));
        let tmp = path.with_extension("json.tmp");
        let text = serde_json::to_vec(report)
            .map_err(|e| local(&path)(std::io::Error::other(e.to_string())))?;
        let mut f = std::fs::File::create(&tmp).map_err(local(&tmp))?;
        f.write_all(&text).map_err(local(&tmp))?;
        f.sync_all().map_err(local(&tmp))?;
        std::fs::rename(&tmp, &path).map_err(local(&path))?;
        // The new name must survive a power loss too.
        std::fs::File::open(&self.dir)
            .and_then(|d| d.sync_all())
            .map_err(local(&self.dir))
    }

    /// The waiting reports' files, oldest first.
    pub fn pending(&self) -> Result<Vec<PathBuf>, ReportError> {
        let entries = match std::fs::read_dir(&self.dir) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(local(&self.dir)(e)),
        };
        let mut paths = Vec::new();
        for entry in entries {
            let path = entry.map_err(local(&self.dir))?.path();
            if path.extension().is_some_and(|x| x == "json") {
                paths.push(path);
            }
        }
        paths.sort();
        Ok(paths)
    }

    fn reject(&self, path: &Path, why: String, out: &mut Flushed) -> Result<(), ReportError> {
        let aside = path.with_extension("json.rejected");
        std::fs::rename(path, &aside).map_err(local(path))?;
        out.rejected.push((aside, why));
        Ok(())
    }

    /// Sends the waiting reports oldest first with `send`, removing each the dock took. Stops
    /// at the first failure that resending may cure (the dock down, a wrong token), so order
    /// is kept; a report refused for good or a file that is not a report is moved aside.
    pub fn flush(
        &self,
        mut send: impl FnMut(&Report) -> Result<(), ReportError>,
    ) -> Result<Flushed, ReportError> {
        let mut out = Flushed::default();
        let paths = self.pending()?;
        for (k, path) in paths.iter().enumerate() {
            let text = std::fs::read(path).map_err(local(path))?;
            let report: Report = match serde_json::from_slice(&text) {
                Ok(r) => r,
                Err(e) => {
                    let why = ReportError::Malformed {
                        path: path.clone(),
                        message: e.to_string(),
                    };
                    self.reject(path, why.to_string(), &mut out)?;
                    continue;
                }
            };
            match send(&report) {
                Ok(()) => {
                    std::fs::remove_file(path).map_err(local(path))?;
                    out.delivered.push(report);
                }
                Err(e) if e.is_permanent() => self.reject(path, e.to_string(), &mut out)?,
                Err(e) => {
                    out.pending = paths.len() - k;
                    out.error = Some(e.to_string());
                    break;
                }
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_are_appended_with_their_outcome_and_the_kind_in_snake_case() {
        let dir = tempfile::tempdir().unwrap();
        let at: Timestamp = "2026-12-14T05:30:00Z".parse().unwrap();
        let r = Report::new("r1", "s1", ReportKind::SelfCheckFailed, "lidar".into(), at);
        assert_eq!(
            stamp("2026-12-14T05:30:00.6Z".parse().unwrap()),
            "2026-12-14T05:30:01Z"
        );
        record(dir.path(), &r, &Ok(()), false).unwrap();
        record(dir.path(), &r, &Err("dock down".into()), false).unwrap();
        let text = std::fs::read_to_string(events_path(dir.path())).unwrap();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(lines[0]["kind"], "self_check_failed");
        assert_eq!(lines[0]["at"], "2026-12-14T05:30:00Z");
        assert_eq!(lines[0]["reported"], true);
        assert_eq!(lines[1]["reported"], false);
        assert_eq!(lines[1]["error"], "dock down");
    }

    fn refused(status: u16) -> ReportError {
        ReportError::Refused {
            url: "http://dock".into(),
            status,
            message: "no".into(),
        }
    }

    #[test]
    fn the_outbox_keeps_reports_in_order_until_the_dock_takes_them() {
        let dir = tempfile::tempdir().unwrap();
        let outbox = Outbox::new(dir.path());
        let at = |s: &str| s.parse::<Timestamp>().unwrap();
        let reports = [
            Report::new(
                "r1",
                "s1",
                ReportKind::MissedWindow,
                "a".into(),
                at("2026-12-14T06:00:00Z"),
            ),
            Report::new(
                "r1",
                "s1",
                ReportKind::SelfCheckFailed,
                "b".into(),
                at("2026-12-15T06:00:00Z"),
            ),
            Report::new(
                "r1",
                "s1",
                ReportKind::RunDone,
                "c".into(),
                at("2026-12-16T06:00:00Z"),
            ),
        ];
        // Put out of order: the ids still sort by time.
        for k in [2, 0, 1] {
            outbox.put(&reports[k]).unwrap();
        }
        assert_eq!(outbox.pending().unwrap().len(), 3);
        // The dock is down: nothing is lost, nothing sent past the first failure.
        let mut tried = 0;
        let f = outbox
            .flush(|_| {
                tried += 1;
                Err(ReportError::Dock {
                    url: "http://dock".into(),
                    message: "connection refused".into(),
                })
            })
            .unwrap();
        assert_eq!((tried, f.pending, f.delivered.len()), (1, 3, 0));
        assert!(f.error.unwrap().contains("connection refused"));
        // A wrong token (401) is kept too; the second report fails after the first went.
        let mut n = 0;
        let f = outbox
            .flush(|_| {
                n += 1;
                if n == 1 {
                    Ok(())
                } else {
                    Err(refused(401))
                }
            })
            .unwrap();
        assert_eq!(f.delivered, [reports[0].clone()]);
        assert_eq!(f.pending, 2);
        // The dock back: the rest in order, and the outbox is empty.
        let mut sent = Vec::new();
        let f = outbox
            .flush(|r| {
                sent.push(r.detail.clone());
                Ok(())
            })
            .unwrap();
        assert_eq!(sent, ["b", "c"]);
        assert_eq!((f.pending, f.error), (0, None));
        assert!(outbox.pending().unwrap().is_empty());
    }

    #[test]
    fn a_report_refused_for_good_or_unreadable_is_set_aside_and_the_rest_go_on() {
        let dir = tempfile::tempdir().unwrap();
        let outbox = Outbox::new(dir.path());
        let at: Timestamp = "2026-12-14T06:00:00Z".parse().unwrap();
        let bad = Report::new("r1", "s1", ReportKind::RunDone, "x".into(), at);
        let good = Report::new(
            "r1",
            "s1",
            ReportKind::RunDone,
            "y".into(),
            at + jiff::SignedDuration::from_secs(1),
        );
        outbox.put(&bad).unwrap();
        outbox.put(&good).unwrap();
        let box_dir = dir.path().join("boot/outbox");
        std::fs::write(box_dir.join("00000000000000000000-junk.json"), "{not json").unwrap();
        let f = outbox
            .flush(|r| {
                if r.detail == "x" {
                    Err(refused(400))
                } else {
                    Ok(())
                }
            })
            .unwrap();
        assert_eq!(f.delivered, [good]);
        assert_eq!(f.rejected.len(), 2, "{:?}", f.rejected);
        assert!(
            f.rejected[0].1.contains("is not a report"),
            "{:?}",
            f.rejected
        );
        assert!(f.rejected[1].1.contains("400"), "{:?}", f.rejected);
        // Kept beside the outbox for an engineer, never sent again.
        assert!(box_dir.join(format!("{}.json.rejected", bad.id)).is_file());
        assert!(outbox.pending().unwrap().is_empty());
    }

    #[test]
    fn an_unreachable_dock_is_an_error_naming_it() {
        let at = Timestamp::UNIX_EPOCH;
        let r = Report::new("r1", "s1", ReportKind::RunDone, String::new(), at);
        // Port 9 (discard) on loopback: nothing listens there in the test environment.
        let e = send("http://127.0.0.1:9", "t", &r).unwrap_err().to_string();
        assert!(e.contains("127.0.0.1:9"), "{e}");
    }
}
