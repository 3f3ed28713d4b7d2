//! The upload client: create (or find) the upload, continue from the dock's offset in checksummed
//! chunks, retry failures with bounded exponential backoff and jitter.

use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::time::Duration;

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use sha2::{Digest, Sha256};
use shared::upload::{
    checksum_header, to_hex, CreateUpload, ErrorBody, Receipt, UploadStatus, CHUNK_CONTENT_TYPE,
    UPLOADS_PATH, UPLOAD_CHECKSUM, UPLOAD_OFFSET,
};
use ureq::http::StatusCode;

use super::Segment;

/// Errors of an upload.
#[derive(Debug, thiserror::Error)]
pub enum UploadError {
    #[error("dock unreachable: {0}")]
    Transport(String),
    #[error("dock answered {status}: {message}")]
    Rejected { status: u16, message: String },
    #[error("reading {0}: {1}")]
    Local(std::path::PathBuf, std::io::Error),
    #[error("the dock's receipt does not confirm the segment: {0}")]
    BadReceipt(String),
    #[error("gave up after {attempts} attempts; last error: {last}")]
    GaveUp {
        attempts: u32,
        last: Box<UploadError>,
    },
}

impl UploadError {
    /// Whether trying again may succeed: transport failures, the dock's own errors, timeouts,
    /// a moved offset and checksum mismatches; not bad requests, tokens or limits.
    fn retryable(&self) -> bool {
        match self {
            UploadError::Transport(_) => true,
            UploadError::Rejected { status, .. } => {
                *status >= 500 || matches!(status, 408 | 409 | 422 | 429 | 460)
            }
            _ => false,
        }
    }
}

/// Bounded retries: `max_attempts` tries without progress, waits doubling from `initial` to
/// `max`, each drawn uniformly from its upper half so robots do not retry in step.
#[derive(Debug, Clone, Copy)]
pub struct RetryPolicy {
    pub max_attempts: u32,
    pub initial: Duration,
    pub max: Duration,
}

impl Default for RetryPolicy {
    fn default() -> Self {
        Self {
            max_attempts: 8,
            initial: Duration::from_millis(250),
            max: Duration::from_secs(15),
        }
    }
}

impl RetryPolicy {
    /// The wait after the `failures`-th consecutive failure (1-based).
    pub fn delay(&self, failures: u32, rng: &mut impl Rng) -> Duration {
        let full = self
            .initial
            .saturating_mul(1u32 << failures.saturating_sub(1).min(20))
            .min(self.max);
        let half = full / 2;
        half + half.mul_f64(rng.random::<f64>())
    }
}

/// Client settings.
#[derive(Debug, Clone)]
pub struct UploaderConfig {
    /// Base URL of the dock, e.g. `http://10.0.0.2:8470`.
    pub dock: String,
    pub token: String,
    pub chunk_bytes: usize,
    pub retry: RetryPolicy,
    /// Longest silence from the dock on an open connection.
    pub read_timeout: Duration,
}

impl UploaderConfig {
    pub fn new(dock: &str, token: &str) -> Self {
        Self {
            dock: dock.trim_end_matches('/').to_string(),
            token: token.to_string(),
            chunk_bytes: 1 << 20,
            retry: RetryPolicy::default(),
            read_timeout: Duration::from_secs(60),
        }
    }
}

/// Where an upload stands, reported after every chunk.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    pub offset: u64,
    pub size: u64,
}

/// Uploads segments to one dock.
pub struct Uploader {
    agent: ureq::Agent,
    config: UploaderConfig,
    rng: SmallRng,
}

fn header_u64(resp: &ureq::http::Response<ureq::Body>, name: &str) -> Option<u64> {
    resp.headers()
        .get(name)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.trim().parse().ok())
}

/// The error a non-success answer stands for, with the dock's offset when it told us.
fn rejected(mut resp: ureq::http::Response<ureq::Body>) -> (UploadError, Option<u64>) {
    let status = resp.status().as_u16();
    let text = resp.body_mut().read_to_string().unwrap_or_default();
    match serde_json::from_str::<ErrorBody>(&text) {
        Ok(b) => (
            UploadError::Rejected {
                status,
                message: format!("{}: {}", b.error, b.message),
            },
            b.offset,
        ),
        Err(_) => (
            UploadError::Rejected {
                status,
                message: text,
            },
            None,
        ),
    }
}

fn transport(e: ureq::Error) -> UploadError {
    UploadError::Transport(e.to_string())
}

impl Uploader {
    pub fn new(config: UploaderConfig) -> Self {
        let agent = ureq::Agent::config_builder()
            .http_status_as_error(false)
            .timeout_connect(Some(Duration::from_secs(5)))
            .timeout_per_read(Some(config.read_timeout))
            .build()
            .new_agent();
        let seed = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64)
            ^ u64::from(std::process::id());
        Self {
            agent,
            config,
            rng: SmallRng::seed_from_u64(seed),
        }
    }

    fn auth(&self) -> String {
        format!("Bearer {}", self.config.token)
    }

    /// Uploads a segment and returns the dock's receipt once it confirms this exact content.
    pub fn upload(
        &mut self,
        segment: &Segment,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Receipt, UploadError> {
        let mut failures = 0;
        loop {
            let mut advanced = false;
            match self.attempt(segment, progress, &mut advanced) {
                Ok(receipt) => return check_receipt(segment, receipt),
                Err(e) if e.retryable() => {
                    failures = if advanced { 1 } else { failures + 1 };
                    if failures >= self.config.retry.max_attempts {
                        return Err(UploadError::GaveUp {
                            attempts: failures,
                            last: Box::new(e),
                        });
                    }
                    let wait = self.config.retry.delay(failures, &mut self.rng);
                    std::thread::sleep(wait);
                }
                Err(e) => return Err(e),
            }
        }
    }

    /// Uploads and, unless `keep`, deletes the local file after a confirming receipt.
    pub fn upload_and_remove(
        &mut self,
        segment: &Segment,
        keep: bool,
        progress: &mut dyn FnMut(Progress),
    ) -> Result<Receipt, UploadError> {
        let receipt = self.upload(segment, progress)?;
        if !keep {
            std::fs::remove_file(&segment.path)
                .map_err(|e| UploadError::Local(segment.path.clone(), e))?;
        }
        Ok(receipt)
    }

    fn create(&self, segment: &Segment) -> Result<UploadStatus, UploadError> {
        let name = segment
            .path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or_default()
            .to_string();
        let body = serde_json::to_vec(&CreateUpload {
            run_id: segment.run_id.clone(),
            segment_id: segment.segment_id.clone(),
            name,
            size: segment.size,
            sha256: segment.sha256.clone(),
        })
        .map_err(|e| UploadError::BadReceipt(e.to_string()))?;
        let mut resp = self
            .agent
            .post(format!("{}{UPLOADS_PATH}", self.config.dock))
            .header("authorization", self.auth())
            .content_type("application/json")
            .send(&body[..])
            .map_err(transport)?;
        if !resp.status().is_success() {
            return Err(rejected(resp).0);
        }
        let text = resp.body_mut().read_to_string().map_err(transport)?;
        serde_json::from_str(&text)
            .map_err(|e| UploadError::Transport(format!("unreadable create answer: {e}")))
    }

    /// One pass: create, then chunks from the dock's offset until the receipt.
    fn attempt(
        &self,
        segment: &Segment,
        progress: &mut dyn FnMut(Progress),
        advanced: &mut bool,
    ) -> Result<Receipt, UploadError> {
        let status = self.create(segment)?;
        if let Some(receipt) = status.receipt {
            return Ok(receipt);
        }
        let local = |e| UploadError::Local(segment.path.clone(), e);
        let url = format!("{}{UPLOADS_PATH}/{}", self.config.dock, status.upload_id);
        let mut file = File::open(&segment.path).map_err(local)?;
        let mut offset = status.offset;
        let mut buf = vec![0u8; self.config.chunk_bytes.max(1)];
        progress(Progress {
            offset,
            size: segment.size,
        });
        loop {
            file.seek(SeekFrom::Start(offset)).map_err(local)?;
            let want = usize::try_from(segment.size - offset.min(segment.size))
                .unwrap_or(usize::MAX)
                .min(buf.len());
            file.read_exact(&mut buf[..want]).map_err(local)?;
            let chunk = &buf[..want];
            let digest = to_hex(&Sha256::digest(chunk));
            let mut resp = self
                .agent
                .patch(&url)
                .header("authorization", self.auth())
                .header(UPLOAD_OFFSET, offset.to_string())
                .header(UPLOAD_CHECKSUM, checksum_header(&digest))
                .content_type(CHUNK_CONTENT_TYPE)
                .send(chunk)
                .map_err(transport)?;
            match resp.status() {
                StatusCode::NO_CONTENT => {
                    let next = header_u64(&resp, UPLOAD_OFFSET).ok_or_else(|| {
                        UploadError::Transport("answer without Upload-Offset".into())
                    })?;
                    if next <= offset {
                        return Err(UploadError::Transport(format!(
                            "the dock's offset went from {offset} to {next}"
                        )));
                    }
                    offset = next;
                    *advanced = true;
                    progress(Progress {
                        offset,
                        size: segment.size,
                    });
                }
                StatusCode::OK => {
                    let text = resp.body_mut().read_to_string().map_err(transport)?;
                    progress(Progress {
                        offset: segment.size,
                        size: segment.size,
                    });
                    return serde_json::from_str(&text)
                        .map_err(|e| UploadError::BadReceipt(format!("unreadable: {e}")));
                }
                StatusCode::CONFLICT => {
                    // The dock holds a different offset (e.g. our last answer was lost): take
                    // its word and continue from there.
                    let (e, at) = rejected(resp);
                    match at {
                        Some(at) if at < segment.size => offset = at,
                        _ => return Err(e),
                    }
                }
                _ => return Err(rejected(resp).0),
            }
        }
    }
}

/// A receipt confirms the segment only if durably stored with our size and SHA-256.
fn check_receipt(segment: &Segment, receipt: Receipt) -> Result<Receipt, UploadError> {
    if !receipt.stored_durably {
        return Err(UploadError::BadReceipt("not durably stored".into()));
    }
    if receipt.sha256 != segment.sha256 || receipt.size != segment.size {
        return Err(UploadError::BadReceipt(format!(
            "dock holds {} bytes with SHA-256 {}, we have {} bytes with {}",
            receipt.size, receipt.sha256, segment.size, segment.sha256
        )));
    }
    if receipt.run_id != segment.run_id || receipt.segment_id != segment.segment_id {
        return Err(UploadError::BadReceipt(format!(
            "receipt for {}/{}, expected {}/{}",
            receipt.run_id, receipt.segment_id, segment.run_id, segment.segment_id
        )));
    }
    Ok(receipt)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_to_its_bound_with_jitter_in_the_upper_half() {
        let p = RetryPolicy {
            max_attempts: 5,
            initial: Duration::from_millis(100),
            max: Duration::from_millis(700),
        };
        let mut rng = SmallRng::seed_from_u64(3);
        for (failures, full) in [(1, 100), (2, 200), (3, 400), (4, 700), (30, 700)] {
            for _ in 0..50 {
                let d = p.delay(failures, &mut rng).as_millis() as u64;
                assert!((full / 2..=full).contains(&d), "{failures}: {d} ms");
            }
        }
    }

    #[test]
    fn a_receipt_for_other_bytes_is_refused() {
        let seg = Segment {
            path: "x.rlog".into(),
            run_id: "r".into(),
            segment_id: "x".into(),
            size: 3,
            sha256: "a".repeat(64),
        };
        let good = Receipt {
            run_id: "r".into(),
            segment_id: "x".into(),
            size: 3,
            sha256: "a".repeat(64),
            stored_durably: true,
            stored_at_ms: 1,
        };
        assert!(check_receipt(&seg, good.clone()).is_ok());
        let mut other = good.clone();
        other.sha256 = "b".repeat(64);
        assert!(check_receipt(&seg, other).is_err());
        let mut volatile = good;
        volatile.stored_durably = false;
        assert!(check_receipt(&seg, volatile).is_err());
    }
}
