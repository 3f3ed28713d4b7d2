//! Segment files: a fixed segment header, then frames of `length (u32 LE) | CRC-32C (u32 LE) |
//! postcard payload`. Decoding stops at the first frame that is incomplete (the file was cut
//! there) or fails its check (the bytes are damaged), and says which and where; nothing after
//! that point is interpreted.

use super::record::Record;
use alloc::string::String;
use alloc::vec::Vec;
use crc::{Crc, CRC_32_ISCSI};

/// The first eight bytes of every segment file.
pub const MAGIC: [u8; 8] = *b"RBTRLOG\n";
pub const FORMAT_VERSION: u16 = 1;
/// A frame claiming more payload than this is damage, not a record: no allocation or read is
/// ever sized from an unchecked length beyond it.
pub const MAX_RECORD_BYTES: u32 = 16 << 20;
pub const MAX_RUN_ID_BYTES: usize = 255;
/// Length and checksum in front of every payload.
pub const FRAME_OVERHEAD: usize = 8;

/// CRC-32C (Castagnoli, the iSCSI polynomial): hardware-accelerated on most CPUs and a better
/// burst-error detector than the Ethernet CRC-32.
const CASTAGNOLI: Crc<u32> = Crc::<u32>::new(&CRC_32_ISCSI);

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SegmentHeader {
    pub format_version: u16,
    pub segment_index: u32,
    pub run_id: String,
}

impl SegmentHeader {
    /// Bytes the header takes in the file.
    pub fn encoded_len(&self) -> usize {
        16 + self.run_id.len()
    }
}

#[derive(Debug, Clone, PartialEq, Eq)]
#[cfg_attr(feature = "std", derive(thiserror::Error))]
pub enum FrameError {
    #[cfg_attr(feature = "std", error("not a run-log segment (bad magic)"))]
    BadMagic,
    #[cfg_attr(
        feature = "std",
        error("segment format version {0}, this software reads {FORMAT_VERSION}")
    )]
    UnsupportedVersion(u16),
    #[cfg_attr(feature = "std", error("the segment header is incomplete"))]
    ShortHeader,
    #[cfg_attr(feature = "std", error("the segment header's run id is not UTF-8"))]
    BadRunId,
    #[cfg_attr(feature = "std", error("run id longer than {MAX_RUN_ID_BYTES} bytes"))]
    RunIdTooLong,
    #[cfg_attr(
        feature = "std",
        error("a record of {0} bytes is over the {MAX_RECORD_BYTES}-byte limit")
    )]
    RecordTooLarge(usize),
    #[cfg_attr(feature = "std", error("cannot encode a record: {0}"))]
    Encode(String),
}

/// Where a segment stops being readable.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Damage {
    /// The frame starting here runs past the end of the data: the writer stopped mid-frame.
    Truncated { offset: usize },
    /// The frame starting here fails its checks (length, CRC or payload).
    Corrupt {
        offset: usize,
        problem: &'static str,
    },
}

impl Damage {
    pub fn offset(&self) -> usize {
        match self {
            Damage::Truncated { offset } | Damage::Corrupt { offset, .. } => *offset,
        }
    }
}

impl core::fmt::Display for Damage {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Damage::Truncated { offset } => write!(f, "truncated frame at byte {offset}"),
            Damage::Corrupt { offset, problem } => {
                write!(f, "corrupt frame at byte {offset}: {problem}")
            }
        }
    }
}

/// Everything readable in one segment.
#[derive(Debug, Clone, PartialEq)]
pub struct SegmentContents {
    pub header: SegmentHeader,
    /// Each record with the offset of its frame.
    pub records: Vec<(usize, Record)>,
    /// Bytes up to the end of the last good frame: truncating the file here leaves a valid
    /// segment.
    pub valid_len: usize,
    /// Why reading stopped before the end of the data, if it did.
    pub damage: Option<Damage>,
}

/// `magic (8) | format version (u16 LE) | segment index (u32 LE) | run id length (u16 LE) |
/// run id (UTF-8)`.
pub fn encode_segment_header(h: &SegmentHeader) -> Result<Vec<u8>, FrameError> {
    if h.run_id.len() > MAX_RUN_ID_BYTES {
        return Err(FrameError::RunIdTooLong);
    }
    let mut out = Vec::with_capacity(h.encoded_len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&h.format_version.to_le_bytes());
    out.extend_from_slice(&h.segment_index.to_le_bytes());
    out.extend_from_slice(&(h.run_id.len() as u16).to_le_bytes());
    out.extend_from_slice(h.run_id.as_bytes());
    Ok(out)
}

/// The segment header at the start of `bytes` (a file's first bytes suffice: uploaders name a
/// segment's run from it without reading the records).
pub fn decode_segment_header(bytes: &[u8]) -> Result<SegmentHeader, FrameError> {
    let fixed = bytes.get(..16).ok_or_else(|| {
        if bytes.len() >= 8 && bytes[..8] != MAGIC {
            FrameError::BadMagic
        } else {
            FrameError::ShortHeader
        }
    })?;
    if fixed[..8] != MAGIC {
        return Err(FrameError::BadMagic);
    }
    let version = u16::from_le_bytes([fixed[8], fixed[9]]);
    if version != FORMAT_VERSION {
        return Err(FrameError::UnsupportedVersion(version));
    }
    let segment_index = u32::from_le_bytes([fixed[10], fixed[11], fixed[12], fixed[13]]);
    let id_len = usize::from(u16::from_le_bytes([fixed[14], fixed[15]]));
    if id_len > MAX_RUN_ID_BYTES {
        return Err(FrameError::RunIdTooLong);
    }
    let id = bytes.get(16..16 + id_len).ok_or(FrameError::ShortHeader)?;
    let run_id = core::str::from_utf8(id)
        .map_err(|_| FrameError::BadRunId)?
        .into();
    Ok(SegmentHeader {
        format_version: version,
        segment_index,
        run_id,
    })
}

/// Appends one frame holding `record` to `out`; returns the frame's length.
pub fn encode_frame(record: &Record, out: &mut Vec<u8>) -> Result<usize, FrameError> {
    let start = out.len();
    out.extend_from_slice(&[0; FRAME_OVERHEAD]);
    let encoded = postcard::to_extend(record, core::mem::take(out));
    let mut buf = match encoded {
        Ok(b) => b,
        Err(e) => return Err(FrameError::Encode(alloc::format!("{e}"))),
    };
    let len = buf.len() - start - FRAME_OVERHEAD;
    if len > MAX_RECORD_BYTES as usize {
        buf.truncate(start);
        *out = buf;
        return Err(FrameError::RecordTooLarge(len));
    }
    let crc = CASTAGNOLI.checksum(&buf[start + FRAME_OVERHEAD..]);
    buf[start..start + 4].copy_from_slice(&(len as u32).to_le_bytes());
    buf[start + 4..start + 8].copy_from_slice(&crc.to_le_bytes());
    *out = buf;
    Ok(len + FRAME_OVERHEAD)
}

/// Reads a segment's header and every frame up to the first damage. Errors only when the
/// segment header itself is unreadable.
pub fn decode_segment(bytes: &[u8]) -> Result<SegmentContents, FrameError> {
    let header = decode_segment_header(bytes)?;
    let mut offset = header.encoded_len();
    let mut records = Vec::new();
    let damage = loop {
        let rest = &bytes[offset..];
        if rest.is_empty() {
            break None;
        }
        match decode_frame(rest) {
            Ok((record, used)) => {
                records.push((offset, record));
                offset += used;
            }
            Err(FrameFault::Truncated) => break Some(Damage::Truncated { offset }),
            Err(FrameFault::Corrupt(problem)) => break Some(Damage::Corrupt { offset, problem }),
        }
    };
    Ok(SegmentContents {
        header,
        records,
        valid_len: offset,
        damage,
    })
}

enum FrameFault {
    Truncated,
    Corrupt(&'static str),
}

fn decode_frame(bytes: &[u8]) -> Result<(Record, usize), FrameFault> {
    let Some(prefix) = bytes.get(..FRAME_OVERHEAD) else {
        return Err(FrameFault::Truncated);
    };
    let len = u32::from_le_bytes([prefix[0], prefix[1], prefix[2], prefix[3]]);
    let crc = u32::from_le_bytes([prefix[4], prefix[5], prefix[6], prefix[7]]);
    // Zero is what a filesystem leaves in a file extended but never written (power loss
    // between the size update and the data): damage, never an empty record.
    if len == 0 {
        return Err(FrameFault::Corrupt("zero length"));
    }
    if len > MAX_RECORD_BYTES {
        return Err(FrameFault::Corrupt("length over the record limit"));
    }
    let end = FRAME_OVERHEAD + len as usize;
    let Some(payload) = bytes.get(FRAME_OVERHEAD..end) else {
        return Err(FrameFault::Truncated);
    };
    if CASTAGNOLI.checksum(payload) != crc {
        return Err(FrameFault::Corrupt("checksum mismatch"));
    }
    match postcard::from_bytes::<Record>(payload) {
        Ok(record) => Ok((record, end)),
        Err(_) => Err(FrameFault::Corrupt("payload does not decode")),
    }
}

#[cfg(test)]
mod tests {
    use super::super::record::*;
    use super::*;
    use crate::geometry::Pose2;
    use alloc::vec;

    fn header() -> SegmentHeader {
        SegmentHeader {
            format_version: FORMAT_VERSION,
            segment_index: 3,
            run_id: "run-42".into(),
        }
    }

    /// A small segment with one of most record kinds, and the records in it.
    fn sample() -> (Vec<u8>, Vec<Record>) {
        let records = vec![
            Record::Scan(Scan {
                stamp_ns: 10,
                seq: 1,
                angle_min: -2.35,
                angle_increment: 0.0043,
                range_max: 30.0,
                ranges: Ranges::from_metres(&[1.234, f32::NAN, 29.999, 0.5]),
            }),
            Record::Cycle(Cycle {
                now_ns: 25,
                scan_seq: Some(1),
                encoders: Some(EncoderReading {
                    stamp_ns: 24,
                    left: 7,
                    right: u32::MAX,
                }),
                device_fault: false,
            }),
            Record::PoseEstimate(PoseEstimate {
                stamp_ns: 25,
                pose: Pose2::new(1.0, -2.0, 0.3),
                cov: [[1e-3, 0.0, 0.0], [0.0, 2e-3, 1e-5], [0.0, 1e-5, 4e-4]],
                filter_updated: true,
            }),
            Record::Event(Event {
                stamp_ns: 25,
                kind: EventKind::WaypointSkipped {
                    index: 4,
                    shelf_m: 1.5,
                },
            }),
            Record::CameraFrame(CameraFrame {
                stamp_ns: 30,
                seq: 0,
                width: 4,
                height: 2,
                jpeg: (0u8..=255).collect(),
            }),
            Record::End(End {
                stamp_ns: 40,
                reason: EndReason::StorageFull,
                frames_dropped: 3,
                records_dropped: 0,
            }),
        ];
        let mut bytes = encode_segment_header(&header()).unwrap();
        for r in &records {
            encode_frame(r, &mut bytes).unwrap();
        }
        (bytes, records)
    }

    #[test]
    fn round_trip() {
        let (bytes, records) = sample();
        let seg = decode_segment(&bytes).unwrap();
        assert_eq!(seg.header, header());
        assert_eq!(seg.damage, None);
        assert_eq!(seg.valid_len, bytes.len());
        let got: Vec<Record> = seg.records.into_iter().map(|(_, r)| r).collect();
        assert_eq!(got.len(), records.len());
        // NaN != NaN: compare the scan's encoding, the rest by value.
        for (a, b) in got.iter().zip(&records) {
            assert_eq!(
                postcard::to_allocvec(a).unwrap(),
                postcard::to_allocvec(b).unwrap()
            );
        }
    }

    #[test]
    fn millimetre_ranges_only_when_lossless() {
        assert!(matches!(
            Ranges::from_metres(&[1.234, f32::NAN, 0.023]),
            Ranges::Millimetres(_)
        ));
        let odd = [1.2345f32, 2.0];
        let r = Ranges::from_metres(&odd);
        assert!(matches!(r, Ranges::Metres(_)));
        let mut back = Vec::new();
        r.to_metres(&mut back);
        assert_eq!(back, odd);
        let mm = Ranges::from_metres(&[1.234, f32::NAN]);
        mm.to_metres(&mut back);
        assert_eq!(back[0], 1.234f32);
        assert!(back[1].is_nan());
        // Beyond u16 millimetres, or non-positive: raw.
        assert!(matches!(Ranges::from_metres(&[70.0]), Ranges::Metres(_)));
        assert!(matches!(Ranges::from_metres(&[0.0]), Ranges::Metres(_)));
    }

    #[test]
    fn a_recycled_ranges_buffer_encodes_as_a_fresh_one() {
        let scans: [&[f32]; 4] = [
            &[1.234, f32::NAN],
            &[1.2345, 2.0, 3.0],
            &[0.5],
            &[0.7, 0.25],
        ];
        let mut reused = Ranges::from_metres(&[9.0; 1081]);
        for s in scans {
            reused.set_from_metres(s);
            let fresh = Ranges::from_metres(s);
            assert_eq!(
                postcard::to_allocvec(&reused).unwrap(),
                postcard::to_allocvec(&fresh).unwrap(),
                "{s:?}"
            );
        }
        // Same kind again: the buffer is kept.
        let Ranges::Millimetres(v) = &reused else {
            panic!("{reused:?}")
        };
        let (ptr, cap) = (v.as_ptr(), v.capacity());
        reused.set_from_metres(&[0.1]);
        let Ranges::Millimetres(v) = &reused else {
            panic!("{reused:?}")
        };
        assert_eq!((v.as_ptr(), v.capacity()), (ptr, cap));
    }

    #[test]
    fn every_truncation_keeps_the_complete_frames_and_nothing_else() {
        let (bytes, records) = sample();
        let full = decode_segment(&bytes).unwrap();
        let ends: Vec<usize> = full
            .records
            .iter()
            .skip(1)
            .map(|(o, _)| *o)
            .chain([bytes.len()])
            .collect();
        let header_len = header().encoded_len();
        for cut in 0..bytes.len() {
            let part = &bytes[..cut];
            if cut < header_len {
                assert!(decode_segment(part).is_err(), "cut {cut}");
                continue;
            }
            let seg = decode_segment(part).unwrap();
            let complete = ends.iter().filter(|&&e| e <= cut).count();
            assert_eq!(seg.records.len(), complete, "cut {cut}");
            assert_eq!(seg.records[..], full.records[..complete]);
            let boundary = if complete == 0 {
                header_len
            } else {
                ends[complete - 1]
            };
            assert_eq!(seg.valid_len, boundary, "cut {cut}");
            if cut == boundary {
                assert_eq!(seg.damage, None, "cut {cut}");
            } else {
                assert_eq!(seg.damage, Some(Damage::Truncated { offset: boundary }));
                // Salvage: the file cut back to the valid length reads clean.
                let again = decode_segment(&part[..seg.valid_len]).unwrap();
                assert_eq!(again.damage, None);
                assert_eq!(again.records.len(), complete);
            }
        }
        assert_eq!(full.records.len(), records.len());
    }

    #[test]
    fn flipped_bytes_are_detected_and_earlier_records_survive() {
        let (bytes, _) = sample();
        let full = decode_segment(&bytes).unwrap();
        let header_len = header().encoded_len();
        for pos in header_len..bytes.len() {
            for mask in [0x01u8, 0x80, 0xff] {
                let mut bad = bytes.clone();
                bad[pos] ^= mask;
                let seg = decode_segment(&bad).unwrap();
                // The frame holding the flipped byte, and all after it, are not returned.
                let hit = full.records.iter().rposition(|(o, _)| *o <= pos).unwrap();
                assert_eq!(
                    seg.records[..],
                    full.records[..hit],
                    "pos {pos} mask {mask}"
                );
                let damage = seg.damage.expect("damage reported");
                assert_eq!(damage.offset(), full.records[hit].0, "pos {pos}");
            }
        }
    }

    #[test]
    fn absurd_lengths_and_bad_headers_are_errors() {
        let mut bytes = encode_segment_header(&header()).unwrap();
        let at = bytes.len();
        bytes.extend_from_slice(&u32::MAX.to_le_bytes());
        bytes.extend_from_slice(&[0; 4]);
        let seg = decode_segment(&bytes).unwrap();
        assert!(matches!(seg.damage, Some(Damage::Corrupt { offset, .. }) if offset == at));
        // Zero fill (an extended, never-written tail) is damage too.
        bytes.truncate(at);
        bytes.extend_from_slice(&[0; 64]);
        let seg = decode_segment(&bytes).unwrap();
        assert!(matches!(seg.damage, Some(Damage::Corrupt { .. })));
        assert_eq!(seg.valid_len, at);

        let mut other = bytes.clone();
        other[0] = b'X';
        assert_eq!(decode_segment(&other), Err(FrameError::BadMagic));
        let mut newer = bytes.clone();
        newer[8] = 9;
        assert_eq!(
            decode_segment(&newer),
            Err(FrameError::UnsupportedVersion(9))
        );
        let long = SegmentHeader {
            run_id: "x".repeat(300),
            ..header()
        };
        assert_eq!(encode_segment_header(&long), Err(FrameError::RunIdTooLong));
        let mut frame = Vec::new();
        let huge = Record::CameraFrame(CameraFrame {
            stamp_ns: 0,
            seq: 0,
            width: 1,
            height: 1,
            jpeg: vec![0; MAX_RECORD_BYTES as usize + 1],
        });
        assert!(matches!(
            encode_frame(&huge, &mut frame),
            Err(FrameError::RecordTooLarge(_))
        ));
        assert!(frame.is_empty());
    }
}
