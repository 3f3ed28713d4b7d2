//! Reading a run directory: its segments in order, every record across them, and what is
//! wrong with it (damage, a missing segment, an unfinished run).

use super::writer::{OPEN_SUFFIX, SEGMENT_SUFFIX};
use super::RunLogError;
use shared::runlog::{decode_segment, Damage, Record, SegmentContents};
use std::fs;
use std::path::{Path, PathBuf};

/// The closed segments (`NNNNNN.rlog`) and then any unfinished ones (`.rlog.tmp`), by index.
pub fn segment_paths(dir: &Path) -> Result<Vec<PathBuf>, RunLogError> {
    Ok(list(dir)?.into_iter().map(|(_, _, p)| p).collect())
}

/// (index, unfinished, path), sorted by index.
fn list(dir: &Path) -> Result<Vec<(u32, bool, PathBuf)>, RunLogError> {
    let mut out = Vec::new();
    for entry in fs::read_dir(dir).map_err(RunLogError::io(dir))? {
        let path = entry.map_err(RunLogError::io(dir))?.path();
        let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
            continue;
        };
        let (stem, open) = if let Some(s) = name.strip_suffix(OPEN_SUFFIX) {
            (s, true)
        } else if let Some(s) = name.strip_suffix(SEGMENT_SUFFIX) {
            (s, false)
        } else {
            continue;
        };
        if let Ok(index) = stem.parse::<u32>() {
            out.push((index, open, path));
        }
    }
    out.sort();
    Ok(out)
}

pub fn read_segment(path: &Path) -> Result<SegmentContents, RunLogError> {
    let bytes = fs::read(path).map_err(RunLogError::io(path))?;
    decode_segment(&bytes).map_err(|source| RunLogError::Segment {
        path: path.to_owned(),
        source,
    })
}

/// One segment's state, as `robot log check` reports it.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentStatus {
    pub path: PathBuf,
    pub index: u32,
    pub unfinished: bool,
    pub records: usize,
    pub bytes: u64,
    pub damage: Option<Damage>,
}

/// Something wrong with the run as a whole.
#[derive(Debug, Clone, PartialEq)]
pub enum Problem {
    Damaged {
        path: PathBuf,
        damage: Damage,
    },
    Unreadable {
        path: PathBuf,
        error: String,
    },
    /// The file's name and the index in its segment header disagree, or one is missing.
    Sequence {
        path: PathBuf,
        expected: u32,
    },
    WrongRun {
        path: PathBuf,
        run_id: String,
    },
    Unfinished {
        path: PathBuf,
    },
    NoHeader,
    NoEnd,
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Problem::Damaged { path, damage } => write!(f, "{}: {damage}", path.display()),
            Problem::Unreadable { path, error } => write!(f, "{}: {error}", path.display()),
            Problem::Sequence { path, expected } => write!(
                f,
                "{}: out of sequence (expected segment {expected})",
                path.display()
            ),
            Problem::WrongRun { path, run_id } => {
                write!(f, "{}: belongs to run {run_id}", path.display())
            }
            Problem::Unfinished { path } => {
                write!(f, "{}: unfinished segment (salvage it)", path.display())
            }
            Problem::NoHeader => write!(f, "the run has no header record"),
            Problem::NoEnd => write!(f, "the run has no End record (cut short)"),
        }
    }
}

/// Walks a run's records in order, one segment in memory at a time.
pub struct RunReader {
    segments: Vec<(u32, bool, PathBuf)>,
    next: usize,
    current: std::vec::IntoIter<(usize, Record)>,
    run_id: Option<String>,
    statuses: Vec<SegmentStatus>,
    problems: Vec<Problem>,
    saw_header: bool,
    saw_end: bool,
}

impl RunReader {
    pub fn open(dir: &Path) -> Result<Self, RunLogError> {
        let segments = list(dir)?;
        if segments.is_empty() {
            return Err(RunLogError::NoSegments(dir.to_owned()));
        }
        Ok(Self {
            segments,
            next: 0,
            current: Vec::new().into_iter(),
            run_id: None,
            statuses: Vec::new(),
            problems: Vec::new(),
            saw_header: false,
            saw_end: false,
        })
    }

    /// Reads everything and returns the per-segment state and the problems found.
    pub fn check(mut self) -> (Vec<SegmentStatus>, Vec<Problem>) {
        for _ in self.by_ref() {}
        self.finish()
    }

    /// After iterating: the segments seen and what is wrong.
    pub fn finish(mut self) -> (Vec<SegmentStatus>, Vec<Problem>) {
        if !self.saw_header {
            self.problems.push(Problem::NoHeader);
        }
        if !self.saw_end {
            self.problems.push(Problem::NoEnd);
        }
        (self.statuses, self.problems)
    }

    fn load_next(&mut self) -> bool {
        let Some((index, unfinished, path)) = self.segments.get(self.next).cloned() else {
            return false;
        };
        let expected = self.next as u32;
        self.next += 1;
        if index != expected {
            self.problems.push(Problem::Sequence {
                path: path.clone(),
                expected,
            });
        }
        if unfinished {
            self.problems
                .push(Problem::Unfinished { path: path.clone() });
        }
        let bytes = fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        match read_segment(&path) {
            Ok(seg) => {
                if seg.header.segment_index != index {
                    self.problems.push(Problem::Sequence {
                        path: path.clone(),
                        expected: index,
                    });
                }
                match &self.run_id {
                    None => self.run_id = Some(seg.header.run_id.clone()),
                    Some(id) if *id != seg.header.run_id => self.problems.push(Problem::WrongRun {
                        path: path.clone(),
                        run_id: seg.header.run_id.clone(),
                    }),
                    Some(_) => {}
                }
                if let Some(d) = &seg.damage {
                    self.problems.push(Problem::Damaged {
                        path: path.clone(),
                        damage: d.clone(),
                    });
                }
                self.statuses.push(SegmentStatus {
                    path,
                    index,
                    unfinished,
                    records: seg.records.len(),
                    bytes,
                    damage: seg.damage,
                });
                self.current = seg.records.into_iter();
            }
            Err(e) => {
                self.problems.push(Problem::Unreadable {
                    path: path.clone(),
                    error: e.to_string(),
                });
                self.current = Vec::new().into_iter();
            }
        }
        true
    }
}

impl Iterator for RunReader {
    type Item = Record;

    fn next(&mut self) -> Option<Record> {
        loop {
            if let Some((_, r)) = self.current.next() {
                match &r {
                    Record::Header(_) => self.saw_header = true,
                    Record::End(_) => self.saw_end = true,
                    _ => {}
                }
                return Some(r);
            }
            if !self.load_next() {
                return None;
            }
        }
    }
}
