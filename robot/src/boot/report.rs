//! What the robot tells about its day: every event goes to `LOG_DIR/boot/events.jsonl` first
//! (so nothing is lost when the dock is down), then to the dock's
//! `POST /api/v1/robots/self/reports` with the robot's bearer token.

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
    pub robot: String,
    pub store: String,
    pub kind: ReportKind,
    pub detail: String,
    /// RFC 3339.
    pub at: String,
}

impl Report {
    pub fn new(robot: &str, store: &str, kind: ReportKind, detail: String, at: Timestamp) -> Self {
        Self {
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
}

/// The line of `events.jsonl`: the report and whether the dock took it.
#[derive(Debug, Serialize)]
struct Event<'a> {
    #[serde(flatten)]
    report: &'a Report,
    reported: bool,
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
    Err(dock(format!("{}: {}", resp.status(), text.trim())))
}

/// Appends `report` to the events file with the outcome of sending it.
pub fn record(
    log_dir: &Path,
    report: &Report,
    sent: &Result<(), String>,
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
        record(dir.path(), &r, &Ok(())).unwrap();
        record(dir.path(), &r, &Err("dock down".into())).unwrap();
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

    #[test]
    fn an_unreachable_dock_is_an_error_naming_it() {
        let at = Timestamp::UNIX_EPOCH;
        let r = Report::new("r1", "s1", ReportKind::RunDone, String::new(), at);
        // Port 9 (discard) on loopback: nothing listens there in the test environment.
        let e = send("http://127.0.0.1:9", "t", &r).unwrap_err().to_string();
        assert!(e.contains("127.0.0.1:9"), "{e}");
    }
}
