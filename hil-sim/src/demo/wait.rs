//! Waiting for the dock to process a run (C2): `GET /api/v1/runs/{id}` is polled until its
//! status is "processed", the bar following the run's job counts; "failed" is an error that
//! carries the dead jobs' reasons.

use super::dock::Api;
use super::progress::Bar;
use anyhow::{Context, Result};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

const POLL: Duration = Duration::from_millis(500);

/// One kind's job counts of a run.
#[derive(Debug, Clone, Copy, Default, Deserialize, PartialEq, Eq)]
pub struct JobCounts {
    #[serde(default)]
    pub pending: u64,
    #[serde(default)]
    pub running: u64,
    #[serde(default)]
    pub done: u64,
    #[serde(default)]
    pub dead: u64,
}

/// A run's processing state as `GET /api/v1/runs/{id}` reports it.
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct RunState {
    pub id: i64,
    pub name: String,
    #[serde(default)]
    pub store: Option<String>,
    #[serde(default)]
    pub status: Option<String>,
    #[serde(default)]
    pub jobs: BTreeMap<String, JobCounts>,
}

/// Where a run's processing stands.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Phase {
    /// `finished` of `total` jobs so far (done or dead).
    Working {
        finished: u64,
        total: u64,
    },
    Processed,
    Failed,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum WaitError {
    #[error("the dock reports no processing status for run {0} (it predates run status)")]
    NoStatus(String),
    #[error("the dock reports status {status:?} for run {run}, not one this demo knows")]
    UnknownStatus { run: String, status: String },
    #[error("processing run {run} failed:\n{reasons}")]
    Failed { run: String, reasons: String },
    #[error(
        "run {run} was not processed within {seconds:.0} s ({finished} of {total} jobs finished)"
    )]
    TimedOut {
        run: String,
        seconds: f64,
        finished: u64,
        total: u64,
    },
}

/// What the run's state means for the demo.
pub fn phase(s: &RunState) -> Result<Phase, WaitError> {
    let status = s
        .status
        .as_deref()
        .ok_or_else(|| WaitError::NoStatus(s.name.clone()))?;
    let (finished, total) = s.jobs.values().fold((0, 0), |(f, t), c| {
        (
            f + c.done + c.dead,
            t + c.pending + c.running + c.done + c.dead,
        )
    });
    match status {
        "processed" => Ok(Phase::Processed),
        "failed" => Ok(Phase::Failed),
        "receiving" | "processing" => Ok(Phase::Working { finished, total }),
        other => Err(WaitError::UnknownStatus {
            run: s.name.clone(),
            status: other.to_string(),
        }),
    }
}

/// A dead job as `GET /api/v1/jobs?state=dead` lists it.
#[derive(Debug, Clone, Deserialize)]
pub struct DeadJob {
    pub id: i64,
    pub kind: String,
    #[serde(default)]
    pub last_error: Option<String>,
}

/// One line per dead job: its kind, id and last error.
pub fn dead_reasons(jobs: &[DeadJob]) -> String {
    if jobs.is_empty() {
        return "  (no dead jobs listed)".into();
    }
    jobs.iter()
        .map(|j| {
            format!(
                "  {} job {}: {}",
                j.kind,
                j.id,
                j.last_error.as_deref().unwrap_or("no error recorded")
            )
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// How long processing may take: generous per frame (recognition takes up to about a second a
/// frame), with a floor for the ingestion and the semantic map.
#[derive(Debug, Clone, Copy)]
pub struct WaitLimits {
    pub total: Duration,
}

impl WaitLimits {
    pub fn for_frames(frames: u64) -> Self {
        Self {
            total: Duration::from_secs(120 + 3 * frames),
        }
    }
}

/// Polls until the dock's run `dock_id` is processed; `label` names it on the progress bar.
pub fn wait_processed(
    api: &Api,
    dock_id: i64,
    label: &str,
    limits: WaitLimits,
) -> Result<RunState> {
    let started = Instant::now();
    let mut bar = Bar::new(label, 1, "jobs");
    loop {
        let s: RunState = api
            .get(&format!("/api/v1/runs/{dock_id}"))
            .with_context(|| format!("cannot read the status of run {dock_id}"))?;
        match phase(&s)? {
            Phase::Processed => {
                bar.finish("processed");
                return Ok(s);
            }
            Phase::Failed => {
                bar.finish("failed");
                let dead: Vec<DeadJob> = api.get("/api/v1/jobs?state=dead")?;
                return Err(WaitError::Failed {
                    run: s.name,
                    reasons: dead_reasons(&dead),
                }
                .into());
            }
            Phase::Working { finished, total } => {
                if started.elapsed() > limits.total {
                    return Err(WaitError::TimedOut {
                        run: s.name,
                        seconds: limits.total.as_secs_f64(),
                        finished,
                        total,
                    }
                    .into());
                }
                let status = s.status.unwrap_or_default();
                bar.set(finished, total.max(1), &status);
            }
        }
        std::thread::sleep(POLL);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(json: &str) -> RunState {
        serde_json::from_str(json).unwrap()
    }

    #[test]
    fn job_counts_add_up_across_kinds() {
        let s = state(
            r#"{"id":3,"name":"r","store":"demo-store","status":"processing","segments":2,
               "jobs":{"ingest":{"pending":0,"running":0,"done":2,"dead":0},
                       "recognize":{"pending":30,"running":2,"done":10,"dead":1}}}"#,
        );
        assert_eq!(
            phase(&s),
            Ok(Phase::Working {
                finished: 13,
                total: 45
            })
        );
    }

    #[test]
    fn processed_failed_and_unknown_statuses() {
        let s = state(r#"{"id":3,"name":"r","status":"processed","jobs":{}}"#);
        assert_eq!(phase(&s), Ok(Phase::Processed));
        let s = state(r#"{"id":3,"name":"r","status":"failed","jobs":{}}"#);
        assert_eq!(phase(&s), Ok(Phase::Failed));
        let s = state(r#"{"id":3,"name":"r","status":"exploded"}"#);
        assert!(matches!(phase(&s), Err(WaitError::UnknownStatus { .. })));
        let s = state(r#"{"id":3,"name":"r","segments":4}"#);
        assert_eq!(phase(&s), Err(WaitError::NoStatus("r".into())));
    }

    #[test]
    fn dead_jobs_are_listed_with_their_reasons() {
        let jobs: Vec<DeadJob> = serde_json::from_str(
            r#"[{"id":9,"kind":"recognize","state":"dead","last_error":"frame 4: not a JPEG"},
                {"id":12,"kind":"semantic","state":"dead","last_error":null}]"#,
        )
        .unwrap();
        let text = dead_reasons(&jobs);
        assert!(
            text.contains("recognize job 9: frame 4: not a JPEG"),
            "{text}"
        );
        assert!(
            text.contains("semantic job 12: no error recorded"),
            "{text}"
        );
        assert!(dead_reasons(&[]).contains("no dead jobs"));
    }

    #[test]
    fn the_limit_grows_with_the_frames() {
        assert!(WaitLimits::for_frames(300).total > WaitLimits::for_frames(10).total);
    }
}
