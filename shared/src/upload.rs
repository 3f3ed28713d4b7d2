//! Wire types of the resumable segment upload (robot → dock), shared by both ends so they cannot
//! drift apart. The protocol is described in docs/upload-protocol.md.

use alloc::string::String;
// The schema derive expands to code that expects std's prelude.
use serde::{Deserialize, Serialize};
#[cfg(feature = "openapi")]
use std::{format, prelude::rust_2021::*, vec};

/// Prefix of every upload route.
pub const UPLOADS_PATH: &str = "/api/v1/uploads";
/// Header carrying the byte offset a chunk starts at (request) or the bytes stored (response).
pub const UPLOAD_OFFSET: &str = "upload-offset";
/// Header carrying the total segment size in a HEAD answer.
pub const UPLOAD_LENGTH: &str = "upload-length";
/// Header carrying the chunk's checksum: `sha256 <lowercase hex>`.
pub const UPLOAD_CHECKSUM: &str = "upload-checksum";
/// Content type of a PATCH body (tus's).
pub const CHUNK_CONTENT_TYPE: &str = "application/offset+octet-stream";
/// Status answered when a chunk's checksum does not match its bytes (tus's "checksum mismatch").
pub const STATUS_CHECKSUM_MISMATCH: u16 = 460;
/// Longest run, segment or robot name accepted.
pub const MAX_NAME_LEN: usize = 64;

/// `POST /api/v1/uploads`: announce a finished segment.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct CreateUpload {
    /// The run the segment belongs to; scoped to the authenticated robot.
    pub run_id: String,
    /// Unique within the run; uploading the same id again is idempotent.
    pub segment_id: String,
    /// File name on the robot, informative only (never used as a path by the dock).
    pub name: String,
    /// Total bytes of the segment.
    pub size: u64,
    /// SHA-256 of the whole segment, lowercase hex.
    pub sha256: String,
}

/// Answer to a create or `GET` of an upload: where it stands.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct UploadStatus {
    /// Identifier of the upload, used in `/api/v1/uploads/{upload_id}`.
    pub upload_id: u64,
    /// Bytes the dock holds (checksummed chunks only).
    pub offset: u64,
    pub size: u64,
    /// Present once the segment is complete, verified and durably stored.
    pub receipt: Option<Receipt>,
}

/// Proof that the dock durably stored a segment: the robot may delete its copy when `sha256`
/// matches its own and `stored_durably` is true.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Receipt {
    pub run_id: String,
    pub segment_id: String,
    pub size: u64,
    pub sha256: String,
    /// True only after the file was fsynced and the segment committed in the dock's database.
    pub stored_durably: bool,
    /// Unix time of storage, milliseconds.
    pub stored_at_ms: u64,
}

/// Body of every error answer.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ErrorBody {
    /// Machine-readable kind, e.g. `offset_mismatch`, `checksum_mismatch`, `unauthorized`.
    pub error: String,
    pub message: String,
    /// The dock's offset when the error concerns it, so a client can resume without a HEAD.
    pub offset: Option<u64>,
}

/// Whether a client-supplied name is safe to use in a file path and a URL: 1 to
/// [`MAX_NAME_LEN`] of `[A-Za-z0-9_.-]`, not starting with `.` (so no `..`, no hidden files, no
/// separators).
pub fn valid_name(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= MAX_NAME_LEN
        && !s.starts_with('.')
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-' || b == b'.')
}

/// Lowercase hex of a digest.
pub fn to_hex(bytes: &[u8]) -> String {
    const DIGITS: &[u8; 16] = b"0123456789abcdef";
    let mut s = String::with_capacity(bytes.len() * 2);
    for b in bytes {
        s.push(char::from(DIGITS[usize::from(b >> 4)]));
        s.push(char::from(DIGITS[usize::from(b & 0x0f)]));
    }
    s
}

/// Whether `s` looks like a SHA-256 in lowercase hex.
pub fn valid_sha256_hex(s: &str) -> bool {
    s.len() == 64
        && s.bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

/// The `Upload-Checksum` header value for a chunk digest.
pub fn checksum_header(digest_hex: &str) -> String {
    let mut s = String::from("sha256 ");
    s.push_str(digest_hex);
    s
}

/// The hex digest from an `Upload-Checksum` header value, if it names SHA-256 in hex.
pub fn parse_checksum_header(value: &str) -> Option<&str> {
    let (alg, digest) = value.trim().split_once(' ')?;
    let digest = digest.trim();
    (alg.eq_ignore_ascii_case("sha256") && valid_sha256_hex(digest)).then_some(digest)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_reject_traversal_and_separators() {
        for bad in [
            "", "..", "../x", "a/b", "a\\b", ".hidden", "a b", "é", "x\0",
        ] {
            assert!(!valid_name(bad), "{bad:?} accepted");
        }
        assert!(!valid_name(&"a".repeat(MAX_NAME_LEN + 1)));
        for good in ["run-2026-12-14", "seg_0001.rlog", "A9"] {
            assert!(valid_name(good), "{good:?} rejected");
        }
    }

    #[test]
    fn checksum_header_round_trips_and_rejects_other_forms() {
        let d = to_hex(&[0xab; 32]);
        assert_eq!(
            parse_checksum_header(&checksum_header(&d)),
            Some(d.as_str())
        );
        assert_eq!(parse_checksum_header("md5 abcd"), None);
        assert_eq!(parse_checksum_header("sha256 ABCD"), None);
        assert_eq!(parse_checksum_header("sha256"), None);
    }

    #[test]
    fn hex_is_lowercase_two_digits_per_byte() {
        assert_eq!(to_hex(&[0x00, 0x0f, 0xa0, 0xff]), "000fa0ff");
    }
}
