//! Finding the segments to upload and the identity the dock knows them by.

use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};
use shared::runlog::{decode_segment_header, MAX_RUN_ID_BYTES};
use shared::upload::{to_hex, valid_name};

/// Bytes that hold any segment header (fixed part and the longest run id).
const HEADER_PREFIX: usize = 16 + MAX_RUN_ID_BYTES;

/// Extension of finished segments (unfinished ones are temporary files with another name).
pub const SEGMENT_EXTENSION: &str = "rlog";

/// Errors finding or reading segments.
#[derive(Debug, thiserror::Error)]
pub enum SegmentError {
    #[error("{0}: {1}")]
    Io(PathBuf, std::io::Error),
    #[error("{0}: not a segment file (*.rlog) nor a directory")]
    NotASegment(PathBuf),
    #[error("{path}: {what} {name:?} is not a valid dock name (1-64 of A-Z a-z 0-9 _ . -)")]
    BadName {
        path: PathBuf,
        what: &'static str,
        name: String,
    },
}

/// A finished segment file and what the dock's create request needs of it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Segment {
    pub path: PathBuf,
    /// The run id of the segment header (the directory's name for other files).
    pub run_id: String,
    /// The file's stem.
    pub segment_id: String,
    pub size: u64,
    pub sha256: String,
}

fn name_of(
    path: &Path,
    what: &'static str,
    name: Option<&std::ffi::OsStr>,
) -> Result<String, SegmentError> {
    let name = name
        .and_then(|n| n.to_str())
        .unwrap_or_default()
        .to_string();
    if valid_name(&name) {
        Ok(name)
    } else {
        Err(SegmentError::BadName {
            path: path.to_path_buf(),
            what,
            name,
        })
    }
}

impl Segment {
    /// Reads a segment's size and SHA-256. The run id is the one in the run-log segment header,
    /// so the dock names the run as its log does; a file without one (not a run-log segment) is
    /// named after its directory.
    pub fn describe(path: &Path) -> Result<Segment, SegmentError> {
        let io = |e| SegmentError::Io(path.to_path_buf(), e);
        let abs = std::path::absolute(path).map_err(io)?;
        let segment_id = name_of(path, "segment id", abs.file_stem())?;
        let mut f = File::open(path).map_err(io)?;
        let mut h = Sha256::new();
        let mut buf = vec![0u8; 1 << 20];
        let mut size = 0u64;
        let mut first: Vec<u8> = Vec::new();
        loop {
            let n = f.read(&mut buf).map_err(io)?;
            if n == 0 {
                break;
            }
            if first.len() < HEADER_PREFIX {
                let take = n.min(HEADER_PREFIX - first.len());
                first.extend_from_slice(&buf[..take]);
            }
            h.update(&buf[..n]);
            size += n as u64;
        }
        let run_id = match decode_segment_header(&first) {
            Ok(header) => name_of(path, "run id", Some(std::ffi::OsStr::new(&header.run_id)))?,
            Err(_) => name_of(path, "run id", abs.parent().and_then(Path::file_name))?,
        };
        Ok(Segment {
            path: path.to_path_buf(),
            run_id,
            segment_id,
            size,
            sha256: to_hex(&h.finalize()),
        })
    }
}

/// The segment files named by `paths`: files as given, directories searched (recursively) for
/// `*.rlog`, in path order.
pub fn find_segments(paths: &[PathBuf]) -> Result<Vec<PathBuf>, SegmentError> {
    let mut out = Vec::new();
    for p in paths {
        let meta = std::fs::metadata(p).map_err(|e| SegmentError::Io(p.clone(), e))?;
        if meta.is_dir() {
            collect(p, &mut out)?;
        } else if p.extension().is_some_and(|e| e == SEGMENT_EXTENSION) {
            out.push(p.clone());
        } else {
            return Err(SegmentError::NotASegment(p.clone()));
        }
    }
    out.sort();
    out.dedup();
    Ok(out)
}

fn collect(dir: &Path, out: &mut Vec<PathBuf>) -> Result<(), SegmentError> {
    let entries = std::fs::read_dir(dir).map_err(|e| SegmentError::Io(dir.to_path_buf(), e))?;
    for entry in entries {
        let entry = entry.map_err(|e| SegmentError::Io(dir.to_path_buf(), e))?;
        let path = entry.path();
        let kind = entry
            .file_type()
            .map_err(|e| SegmentError::Io(path.clone(), e))?;
        if kind.is_dir() {
            collect(&path, out)?;
        } else if kind.is_file() && path.extension().is_some_and(|e| e == SEGMENT_EXTENSION) {
            out.push(path);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn directories_yield_their_segments_and_names_are_checked() {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("run-7");
        std::fs::create_dir(&run).unwrap();
        std::fs::write(run.join("s1.rlog"), b"abc").unwrap();
        std::fs::write(run.join("s0.rlog"), b"").unwrap();
        std::fs::write(run.join("s2.rlog.tmp"), b"x").unwrap();
        let found = find_segments(&[dir.path().to_path_buf()]).unwrap();
        assert_eq!(found, vec![run.join("s0.rlog"), run.join("s1.rlog")]);
        let s = Segment::describe(&found[1]).unwrap();
        assert_eq!(
            (s.run_id.as_str(), s.segment_id.as_str(), s.size),
            ("run-7", "s1", 3)
        );
        // SHA-256("abc"), FIPS 180-2 appendix B.1.
        assert_eq!(
            s.sha256,
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        // A real segment is named by the run id in its header, wherever it lies.
        let header = shared::runlog::encode_segment_header(&shared::runlog::SegmentHeader {
            format_version: shared::runlog::FORMAT_VERSION,
            segment_index: 0,
            run_id: "2026-12-14T10-00-00".into(),
        })
        .unwrap();
        std::fs::write(run.join("s3.rlog"), &header).unwrap();
        let s = Segment::describe(&run.join("s3.rlog")).unwrap();
        assert_eq!(s.run_id, "2026-12-14T10-00-00");
        let bad = dir.path().join("bad run");
        std::fs::create_dir(&bad).unwrap();
        std::fs::write(bad.join("s.rlog"), b"x").unwrap();
        assert!(matches!(
            Segment::describe(&bad.join("s.rlog")),
            Err(SegmentError::BadName { what: "run id", .. })
        ));
        assert!(matches!(
            find_segments(&[run.join("s2.rlog.tmp")]),
            Err(SegmentError::NotASegment(_))
        ));
    }
}
