//! Uploading several segments in turn, as `robot upload` and `robot drive --dock` do: one
//! segment's failure leaves its file in place and does not stop the others.

use std::path::PathBuf;

use shared::upload::Receipt;

use super::{Progress, Segment, SegmentError, UploadError, Uploader};

/// What became of one segment.
#[derive(Debug)]
pub struct Outcome {
    pub segment: Segment,
    pub result: Result<Receipt, UploadError>,
}

impl Outcome {
    /// `run/segment`, as the dock names it.
    pub fn label(&self) -> String {
        format!("{}/{}", self.segment.run_id, self.segment.segment_id)
    }
}

/// Uploads `paths` in order, deleting each after its receipt unless `keep`. Every segment is
/// described (hashed) before the first byte is sent, so a bad name fails before any upload.
pub fn upload_segments(
    uploader: &mut Uploader,
    paths: &[PathBuf],
    keep: bool,
    progress: &mut dyn FnMut(&Segment, Progress),
) -> Result<Vec<Outcome>, SegmentError> {
    let segments = paths
        .iter()
        .map(|p| Segment::describe(p))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(segments
        .into_iter()
        .map(|segment| {
            let result = uploader.upload_and_remove(&segment, keep, &mut |p| progress(&segment, p));
            Outcome { segment, result }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use std::time::Duration;

    use super::*;
    use crate::upload::{RetryPolicy, UploaderConfig};

    #[test]
    fn an_unreachable_dock_leaves_every_segment_in_place() {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("run-9");
        std::fs::create_dir(&run).unwrap();
        let paths = vec![run.join("s0.rlog"), run.join("s1.rlog")];
        for p in &paths {
            std::fs::write(p, b"segment bytes").unwrap();
        }
        // A port that was just free: nothing listens there.
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let mut config = UploaderConfig::new(&format!("http://127.0.0.1:{port}"), "t");
        config.retry = RetryPolicy {
            max_attempts: 2,
            initial: Duration::from_millis(1),
            max: Duration::from_millis(2),
        };
        let mut uploader = Uploader::new(config);
        let outcomes = upload_segments(&mut uploader, &paths, false, &mut |_, _| {}).unwrap();
        assert_eq!(outcomes.len(), 2);
        for (o, p) in outcomes.iter().zip(&paths) {
            assert!(
                matches!(o.result, Err(UploadError::GaveUp { attempts: 2, .. })),
                "{:?}",
                o.result
            );
            assert!(p.exists(), "{} was removed", p.display());
        }
        assert_eq!(outcomes[1].label(), "run-9/s1");
        // A bad name is refused before anything is sent.
        let bad = dir.path().join("bad run");
        std::fs::create_dir(&bad).unwrap();
        std::fs::write(bad.join("s.rlog"), b"x").unwrap();
        let mixed = vec![paths[0].clone(), bad.join("s.rlog")];
        assert!(upload_segments(&mut uploader, &mixed, false, &mut |_, _| {}).is_err());
    }
}
