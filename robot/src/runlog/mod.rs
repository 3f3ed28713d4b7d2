//! The robot's side of the run log (`docs/runlog-format.md`): the writer thread behind a bounded
//! queue, salvage of segments a crash left open, the reader, the control loop's sink that turns
//! each cycle into records, and replay of a log through the control step.

pub mod export;
pub mod header;
pub mod reader;
pub mod replay;
pub mod sink;
pub mod summary;
pub mod writer;

#[cfg(test)]
mod tests;

pub use reader::{read_segment, segment_paths, Problem, RunReader, SegmentStatus};
pub use sink::RunLogSink;
pub use writer::{salvage_dir, RunLogWriter, Salvaged, StorageFaults, WriterConfig, WriterReport};

use shared::runlog::FrameError;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum RunLogError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{}: {source}", path.display())]
    Segment { path: PathBuf, source: FrameError },
    #[error("{0}")]
    Frame(#[from] FrameError),
    #[error(
        "{} already holds a run log ({}; {salvaged} unfinished segment(s) salvaged): give each run its own directory",
        dir.display(), existing.display()
    )]
    NotEmpty {
        dir: PathBuf,
        existing: PathBuf,
        salvaged: usize,
    },
    #[error("{}: no run-log segments", .0.display())]
    NoSegments(PathBuf),
    #[error("the run-log writer thread panicked")]
    WriterPanicked,
}

impl RunLogError {
    /// `map_err` adapter naming the file.
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |source| RunLogError::Io {
            path: path.to_owned(),
            source,
        }
    }
}
