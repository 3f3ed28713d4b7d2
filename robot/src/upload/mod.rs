//! Uploading finished run-log segments to the dock over its resumable protocol
//! (docs/upload-protocol.md). A segment is an opaque `*.rlog` file; its run is the run id of
//! its segment header (or, for other files, the directory it lies in). A local segment is deleted only after a receipt that says it is durably stored
//! with the same SHA-256; anything else stays for the next attempt.

mod batch;
mod client;
mod segments;

pub use batch::{upload_segments, Outcome};
pub use client::{Progress, RetryPolicy, UploadError, Uploader, UploaderConfig};
pub use segments::{find_segments, Segment, SegmentError};
