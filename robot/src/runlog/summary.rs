//! `robot log info`'s numbers: what a run holds, how long it lasted, how it ended.

use super::reader::{Problem, RunReader, SegmentStatus};
use shared::runlog::{End, Header, Record};
use std::collections::BTreeMap;

#[derive(Debug, Clone, Default)]
pub struct Summary {
    pub header: Option<Header>,
    /// Records per kind (`Record::kind`).
    pub counts: BTreeMap<&'static str, u64>,
    pub first_ns: Option<u64>,
    pub last_ns: Option<u64>,
    pub camera_bytes: u64,
    pub deadline_misses: u64,
    pub end: Option<End>,
    pub segments: Vec<SegmentStatus>,
    pub problems: Vec<Problem>,
}

impl Summary {
    pub fn duration_s(&self) -> f64 {
        match (self.first_ns, self.last_ns) {
            (Some(a), Some(b)) => b.saturating_sub(a) as f64 * 1e-9,
            _ => 0.0,
        }
    }
}

/// Reads the whole run once.
pub fn summarize(mut reader: RunReader) -> Summary {
    let mut s = Summary::default();
    for r in reader.by_ref() {
        *s.counts.entry(r.kind()).or_default() += 1;
        match &r {
            Record::Header(h) => s.header = Some((**h).clone()),
            Record::End(e) => s.end = Some(e.clone()),
            Record::CameraFrame(f) => s.camera_bytes += f.jpeg.len() as u64,
            Record::LoopTiming(t) => s.deadline_misses += u64::from(t.missed_deadline),
            _ => {}
        }
        if !matches!(r, Record::Header(_)) {
            let t = r.stamp_ns();
            s.first_ns = Some(s.first_ns.map_or(t, |f| f.min(t)));
            s.last_ns = Some(s.last_ns.map_or(t, |l| l.max(t)));
        }
    }
    let (segments, problems) = reader.finish();
    s.segments = segments;
    s.problems = problems;
    s
}
