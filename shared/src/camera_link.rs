//! The simulated camera's link: the simulator streams JPEG frames to the robot over a Unix-domain
//! stream socket. Both ends use this codec, so they agree by construction. Format:
//! `docs/camera-link.md`.
//!
//! A record on the wire is `magic "CF"`, `u32` body length (little-endian), the body (postcard),
//! and the body's CRC-32 (ISO-HDLC, little-endian). The decoder skips to the next magic after a
//! damaged record, so one corrupt frame costs that frame only.

use alloc::vec::Vec;
use serde::{Deserialize, Serialize};

/// Bumped whenever a message changes shape; the robot refuses a simulator with another version.
pub const CAMERA_LINK_VERSION: u32 = 1;

pub const MAGIC: [u8; 2] = *b"CF";
/// Magic, length.
pub const HEADER_LEN: usize = 6;
pub const CRC_LEN: usize = 4;
/// A 1280×1024 JPEG is well under 1 MiB; anything this large is a damaged length field.
pub const MAX_BODY_LEN: usize = 16 << 20;

const CRC: crc::Crc<u32> = crc::Crc::<u32>::new(&crc::CRC_32_ISO_HDLC);

/// What the simulator sends.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub enum Message {
    /// First on every connection: what the stream will carry.
    Hello {
        version: u32,
        width: u32,
        height: u32,
        /// Frames per second × 1000.
        rate_millihz: u32,
    },
    Frame(FrameMsg),
}

/// One JPEG frame, stamped on CLOCK_MONOTONIC at render time (the robot reads the same clock).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameMsg {
    pub seq: u64,
    pub stamp_ns: u64,
    pub width: u32,
    pub height: u32,
    pub jpeg: Vec<u8>,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkError {
    /// Bytes that do not start a record were skipped (a damaged length or a stream joined midway).
    Resync {
        skipped: usize,
    },
    /// A record whose CRC does not match its body; the record was dropped.
    Crc {
        len: usize,
    },
    /// A record with a good CRC whose body is not a message (a newer or broken sender).
    Body {
        len: usize,
    },
    /// The message does not fit the size limit.
    TooLarge {
        len: usize,
    },
    Encode,
}

impl core::fmt::Display for LinkError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Resync { skipped } => write!(f, "skipped {skipped} bytes to the next record"),
            Self::Crc { len } => write!(f, "dropped a {len}-byte record with a bad CRC"),
            Self::Body { len } => write!(f, "a {len}-byte record is not a camera-link message"),
            Self::TooLarge { len } => {
                write!(
                    f,
                    "a {len}-byte message exceeds the {MAX_BODY_LEN}-byte limit"
                )
            }
            Self::Encode => write!(f, "cannot encode the message"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for LinkError {}

/// Appends one framed record holding `msg` to `out`.
pub fn encode(msg: &Message, out: &mut Vec<u8>) -> Result<(), LinkError> {
    let body = postcard::to_allocvec(msg).map_err(|_| LinkError::Encode)?;
    if body.len() > MAX_BODY_LEN {
        return Err(LinkError::TooLarge { len: body.len() });
    }
    out.extend_from_slice(&MAGIC);
    // Fits: bounded by MAX_BODY_LEN above.
    out.extend_from_slice(&(body.len() as u32).to_le_bytes());
    out.extend_from_slice(&body);
    out.extend_from_slice(&CRC.checksum(&body).to_le_bytes());
    Ok(())
}

/// Reassembles records from a byte stream delivered in arbitrary pieces.
#[derive(Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
}

impl Decoder {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// Bytes held that do not yet form a record.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }

    /// The next complete message, `Ok(None)` when more bytes are needed, or an error for
    /// skipped or dropped bytes (call again: decoding goes on after the damage).
    pub fn next_message(&mut self) -> Result<Option<Message>, LinkError> {
        let start = find_magic(&self.buf);
        if start > 0 {
            self.buf.drain(..start);
            return Err(LinkError::Resync { skipped: start });
        }
        if self.buf.len() < HEADER_LEN {
            return Ok(None);
        }
        let len = u32::from_le_bytes([self.buf[2], self.buf[3], self.buf[4], self.buf[5]]) as usize;
        if len > MAX_BODY_LEN {
            // Not a record after all: drop the magic and look for the next one.
            let skipped = 1 + find_magic(&self.buf[1..]);
            self.buf.drain(..skipped);
            return Err(LinkError::Resync { skipped });
        }
        let total = HEADER_LEN + len + CRC_LEN;
        if self.buf.len() < total {
            return Ok(None);
        }
        let body = &self.buf[HEADER_LEN..HEADER_LEN + len];
        let crc_at = HEADER_LEN + len;
        let want = u32::from_le_bytes([
            self.buf[crc_at],
            self.buf[crc_at + 1],
            self.buf[crc_at + 2],
            self.buf[crc_at + 3],
        ]);
        if CRC.checksum(body) != want {
            // The length may be the damaged part: only the magic is certainly consumed.
            let skipped = 1 + find_magic(&self.buf[1..]);
            self.buf.drain(..skipped);
            return Err(LinkError::Crc { len });
        }
        let parsed = postcard::from_bytes::<Message>(body);
        self.buf.drain(..total);
        parsed.map(Some).map_err(|_| LinkError::Body { len })
    }
}

/// Index of the first possible record start; a trailing lone `C` may begin one.
fn find_magic(buf: &[u8]) -> usize {
    let mut i = 0;
    while i < buf.len() {
        if buf[i] == MAGIC[0] && (i + 1 == buf.len() || buf[i + 1] == MAGIC[1]) {
            return i;
        }
        i += 1;
    }
    buf.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;

    fn frame(seq: u64, n: usize) -> Message {
        Message::Frame(FrameMsg {
            seq,
            stamp_ns: 1_000_000_007 * seq,
            width: 640,
            height: 480,
            jpeg: (0..n).map(|i| (i * 7 + seq as usize) as u8).collect(),
        })
    }

    #[test]
    fn records_round_trip_in_any_pieces() {
        let msgs = vec![
            Message::Hello {
                version: CAMERA_LINK_VERSION,
                width: 640,
                height: 480,
                rate_millihz: 10_000,
            },
            frame(1, 5000),
            frame(2, 0),
            frame(3, 70_000),
        ];
        let mut wire = Vec::new();
        for m in &msgs {
            encode(m, &mut wire).unwrap();
        }
        for piece in [1, 3, 4096, wire.len()] {
            let mut d = Decoder::new();
            let mut got = Vec::new();
            for chunk in wire.chunks(piece) {
                d.push(chunk);
                while let Some(m) = d.next_message().unwrap() {
                    got.push(m);
                }
            }
            assert_eq!(got, msgs, "pieces of {piece}");
            assert_eq!(d.pending(), 0);
        }
    }

    #[test]
    fn a_damaged_record_is_dropped_and_the_next_one_decodes() {
        let mut wire = Vec::new();
        encode(&frame(1, 300), &mut wire).unwrap();
        let second = wire.len();
        encode(&frame(2, 300), &mut wire).unwrap();
        // A flipped body byte in the first record, garbage in front of everything.
        wire[HEADER_LEN + 40] ^= 0x10;
        let mut input = b"xxCyy".to_vec();
        input.extend_from_slice(&wire);
        let mut d = Decoder::new();
        d.push(&input);
        let mut errors = Vec::new();
        let mut got = Vec::new();
        for _ in 0..100 {
            match d.next_message() {
                Ok(Some(m)) => got.push(m),
                Ok(None) => break,
                Err(e) => errors.push(e),
            }
        }
        assert_eq!(got, vec![frame(2, 300)]);
        assert!(matches!(errors[0], LinkError::Resync { skipped: 5 }));
        assert!(errors.iter().any(|e| matches!(e, LinkError::Crc { .. })));
        assert!(second > 0 && d.pending() == 0);
    }

    #[test]
    fn a_huge_length_is_not_waited_for() {
        let mut input = vec![b'C', b'F', 0xff, 0xff, 0xff, 0x7f];
        encode(&frame(5, 10), &mut input).unwrap();
        let mut d = Decoder::new();
        d.push(&input);
        assert!(matches!(d.next_message(), Err(LinkError::Resync { .. })));
        let mut got = None;
        for _ in 0..10 {
            if let Ok(Some(m)) = d.next_message() {
                got = Some(m);
                break;
            }
        }
        assert_eq!(got, Some(frame(5, 10)));
    }
}
