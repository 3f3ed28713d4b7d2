//! The `ingest` job kind: queued with a stored segment, handled by a function of the segment's
//! path that the caller provides (the run-log parsing).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::{JobContext, JobHandler, ResultWriter};

/// Kind name of ingestion jobs.
pub const INGEST: &str = "ingest";

/// Payload of an ingestion job, written when the segment is recorded.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct IngestPayload {
    /// Row id in `segments`.
    pub segment_id: i64,
    pub robot: String,
    pub run: String,
    /// Relative to the data directory.
    pub path: String,
}

/// What an ingestion function is given.
#[derive(Debug, Clone)]
pub struct IngestInput {
    pub segment_id: i64,
    pub robot: String,
    pub run: String,
    /// Absolute path of the stored segment.
    pub path: PathBuf,
    pub attempt: u32,
}

/// Unique key of a segment's ingestion job: one per segment however often it is recorded.
pub fn unique_key(segment_id: i64) -> String {
    format!("{INGEST}:segment:{segment_id}")
}

/// Adapts an ingestion function to a [`JobHandler`] for the `ingest` kind.
pub fn handler<F>(f: F) -> impl JobHandler
where
    F: Fn(&IngestInput) -> Result<ResultWriter, String> + Send + Sync,
{
    move |ctx: &JobContext<'_>| {
        let p: IngestPayload =
            serde_json::from_str(ctx.payload).map_err(|e| format!("bad ingest payload: {e}"))?;
        f(&IngestInput {
            segment_id: p.segment_id,
            robot: p.robot,
            run: p.run,
            path: ctx.data_dir.join(p.path),
            attempt: ctx.attempt,
        })
    }
}
