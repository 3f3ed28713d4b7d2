//! SCIP 2.0, the line protocol of Hokuyo laser scanners (UTM-30LX): sums, the 6-bit character
//! encodings, reply framing, scan data blocks and status codes.
//!
//! Pure byte handling with no I/O, so the robot's driver and hil-sim's fake sensor share one
//! reading of the protocol (docs/hokuyo-scip2.md). Every decoder takes arbitrary bytes and answers
//! with an error rather than a wrong value.

use alloc::string::String;
use alloc::vec::Vec;
use core::fmt;

/// Longest payload of one data line; longer data is cut into blocks of this size (doc 1.3).
pub const BLOCK_LEN: usize = 64;
/// Line terminator the sensor sends.
pub const LF: u8 = b'\n';

/// Why bytes from the wire could not be read as SCIP.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ScipError {
    /// A line's sum character does not match its payload.
    BadSum,
    /// A character outside the 6-bit alphabet (0x30..=0x6F).
    BadCharacter(u8),
    /// An encoded value wider than the four characters SCIP uses.
    ValueTooWide,
    /// A value too large for the requested number of characters.
    ValueTooLarge,
    /// A line or reply is shorter than its format needs.
    Truncated,
    /// A data line longer than a 64-character block plus its sum.
    LineTooLong,
    /// The scan data has a length that is not a whole number of values.
    RaggedData,
    /// A line that does not have the expected shape.
    Malformed(&'static str),
}

impl fmt::Display for ScipError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BadSum => write!(f, "sum mismatch"),
            Self::BadCharacter(c) => write!(f, "byte 0x{c:02x} outside the SCIP character set"),
            Self::ValueTooWide => write!(f, "encoded value longer than 4 characters"),
            Self::ValueTooLarge => write!(f, "value does not fit the encoding"),
            Self::Truncated => write!(f, "truncated line or reply"),
            Self::LineTooLong => write!(f, "data line longer than 64 characters plus sum"),
            Self::RaggedData => write!(f, "scan data is not a whole number of values"),
            Self::Malformed(what) => write!(f, "malformed {what}"),
        }
    }
}

impl core::error::Error for ScipError {}

/// The SCIP sum: the low 6 bits of the byte sum, plus 0x30 (doc 1.4).
pub fn sum(payload: &[u8]) -> u8 {
    (payload.iter().fold(0u8, |acc, &b| acc.wrapping_add(b)) & 0x3F) + 0x30
}

/// Checks a `<payload><sum>` line and returns the payload.
pub fn check_line(line: &[u8]) -> Result<&[u8], ScipError> {
    let (&s, payload) = line.split_last().ok_or(ScipError::Truncated)?;
    if sum(payload) == s {
        Ok(payload)
    } else {
        Err(ScipError::BadSum)
    }
}

/// Appends `payload`, its sum and LF.
pub fn push_line(payload: &[u8], out: &mut Vec<u8>) {
    out.extend_from_slice(payload);
    out.push(sum(payload));
    out.push(LF);
}

/// Decodes a 1–4 character value: 6 bits per character, most significant first (doc 1.5).
pub fn decode_value(chars: &[u8]) -> Result<u32, ScipError> {
    if chars.len() > 4 {
        return Err(ScipError::ValueTooWide);
    }
    chars.iter().try_fold(0u32, |v, &c| {
        if (0x30..=0x6F).contains(&c) {
            Ok((v << 6) | u32::from(c - 0x30))
        } else {
            Err(ScipError::BadCharacter(c))
        }
    })
}

/// Appends `value` encoded in `width` characters (1–4).
pub fn encode_value(value: u32, width: usize, out: &mut Vec<u8>) -> Result<(), ScipError> {
    if !(1..=4).contains(&width) {
        return Err(ScipError::ValueTooWide);
    }
    if u64::from(value) >> (6 * width) != 0 {
        return Err(ScipError::ValueTooLarge);
    }
    for k in (0..width).rev() {
        out.push(((value >> (6 * k)) & 0x3F) as u8 + 0x30);
    }
    Ok(())
}

/// A two-character status code as sent (`00`, `99`, `0E`, ...).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Status(pub [u8; 2]);

impl Status {
    pub const OK: Self = Self(*b"00");
    pub const SCAN_DATA: Self = Self(*b"99");

    /// The code as a number when both characters are digits (`0E` and friends are not).
    pub fn number(self) -> Option<u8> {
        let [a, b] = self.0;
        (a.is_ascii_digit() && b.is_ascii_digit()).then(|| (a - b'0') * 10 + (b - b'0'))
    }

    /// Appends the status line: code, sum, LF.
    pub fn push_line(self, out: &mut Vec<u8>) {
        push_line(&self.0, out);
    }
}

impl fmt::Display for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}{}", char::from(self.0[0]), char::from(self.0[1]))
    }
}

/// A status that means the command was not carried out, by meaning (doc 1.6–1.8).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StatusError {
    /// `01`–`03` on a measurement command: start, end or cluster is not a number.
    NonNumeric(MeasureField),
    /// `04` on a measurement command: a step outside AMIN..=AMAX.
    EndOutOfRange,
    /// `05`: end before start.
    EndBeforeStart,
    /// `06`: interval not 0–9.
    BadInterval,
    /// `07`: count not 00–99.
    BadCount,
    /// `10` on GD/GS/GE: the laser is off (send BM first).
    LaserOff,
    /// `21`–`49`: the sensor stopped processing on an error.
    ProcessingStopped(u8),
    /// `50`–`97`: hardware trouble.
    Hardware(u8),
    /// `01` on BM: the laser cannot be switched on.
    LaserMalfunction,
    /// `04` on SS/CR, or TM1 outside adjust mode: not applicable to this sensor or state.
    NotApplicable,
    /// `01` on TM: an invalid control code.
    InvalidControlCode,
    /// `0G`: the `;` string is longer than 16 characters.
    StringTooLong,
    /// `0H`: the `;` string has characters outside the allowed set.
    StringBadCharacters,
    /// `0E`: the sensor does not know the command.
    UndefinedCommand,
    /// `0M` (hokuyolx): the sensor is not stable yet; skip the scan.
    Unstable,
    /// Any other code, kept verbatim with the command it answered.
    Other { command: [u8; 2], status: Status },
}

/// The parameter of a measurement command a status code blames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeasureField {
    Start,
    End,
    Cluster,
}

impl fmt::Display for StatusError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonNumeric(field) => write!(f, "{field:?} step is not a number"),
            Self::EndOutOfRange => write!(f, "step out of range"),
            Self::EndBeforeStart => write!(f, "end step before start step"),
            Self::BadInterval => write!(f, "bad scan interval"),
            Self::BadCount => write!(f, "bad scan count"),
            Self::LaserOff => write!(f, "laser is off"),
            Self::ProcessingStopped(c) => write!(f, "processing stopped on error {c}"),
            Self::Hardware(c) => write!(f, "hardware trouble {c}"),
            Self::LaserMalfunction => write!(f, "laser cannot be switched on"),
            Self::NotApplicable => write!(f, "not applicable to this sensor or mode"),
            Self::InvalidControlCode => write!(f, "invalid control code"),
            Self::StringTooLong => write!(f, "string part longer than 16 characters"),
            Self::StringBadCharacters => write!(f, "string part has bad characters"),
            Self::UndefinedCommand => write!(f, "undefined command"),
            Self::Unstable => write!(f, "sensor not stable"),
            Self::Other { command, status } => write!(
                f,
                "status {status} to {}{}",
                char::from(command[0]),
                char::from(command[1])
            ),
        }
    }
}

impl core::error::Error for StatusError {}

/// A status that means the command was accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Accepted {
    /// `00`.
    Done,
    /// The sensor was already in the requested state (BM `02`, SS `03`, TM0 `02`, TM2 `03`,
    /// SCIP2.0 `0E`) or the first half of a two-step command (RB `01`).
    AlreadyThere,
    /// `99`: a streamed scan.
    ScanData,
    /// `98`: the sensor resumed after recovering from an error.
    Resumed,
}

/// What a status code means for the command it answers (the first two characters of the echo).
pub fn interpret_status(command: [u8; 2], status: Status) -> Result<Accepted, StatusError> {
    let measure = matches!(&command, b"GD" | b"GS" | b"GE" | b"MD" | b"MS" | b"ME");
    match (&command, &status.0) {
        (_, b"00") => return Ok(Accepted::Done),
        (b"MD" | b"MS" | b"ME", b"99") => return Ok(Accepted::ScanData),
        (b"BM", b"02") | (b"SS", b"03") | (b"RB", b"01") => return Ok(Accepted::AlreadyThere),
        (b"TM", b"02") | (b"TM", b"03") => return Ok(Accepted::AlreadyThere),
        (b"SC", b"0E") => return Ok(Accepted::AlreadyThere),
        (b"BM", b"01") => return Err(StatusError::LaserMalfunction),
        (b"TM", b"01") => return Err(StatusError::InvalidControlCode),
        (b"TM" | b"SS" | b"CR", b"04") => return Err(StatusError::NotApplicable),
        (_, b"0G") => return Err(StatusError::StringTooLong),
        (_, b"0H") => return Err(StatusError::StringBadCharacters),
        (_, b"0E") => return Err(StatusError::UndefinedCommand),
        (_, b"0M") => return Err(StatusError::Unstable),
        _ => {}
    }
    let other = StatusError::Other { command, status };
    let Some(n) = status.number() else {
        return Err(other);
    };
    Err(match n {
        1 if measure => StatusError::NonNumeric(MeasureField::Start),
        2 if measure => StatusError::NonNumeric(MeasureField::End),
        3 if measure => StatusError::NonNumeric(MeasureField::Cluster),
        4 if measure => StatusError::EndOutOfRange,
        5 if measure => StatusError::EndBeforeStart,
        6 if measure => StatusError::BadInterval,
        7 if measure => StatusError::BadCount,
        10 if measure => StatusError::LaserOff,
        98 if measure => return Ok(Accepted::Resumed),
        21..=49 => StatusError::ProcessingStopped(n),
        50..=97 => StatusError::Hardware(n),
        _ => other,
    })
}

/// One reply as framed on the wire: the echo, the status, and the data lines (sums unchecked).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Reply<'a> {
    pub echo: &'a [u8],
    pub status: Status,
    pub data: Vec<&'a [u8]>,
}

impl<'a> Reply<'a> {
    /// Splits the lines of one reply (without the terminating empty line).
    ///
    /// The status line is `code sum`; a SCIP 1.1 one-character status has no sum and comes back
    /// as `Malformed`, which tells a client the sensor is not speaking SCIP 2.0.
    pub fn parse(lines: &[&'a [u8]]) -> Result<Self, ScipError> {
        let (&echo, rest) = lines.split_first().ok_or(ScipError::Truncated)?;
        let (&status_line, data) = rest.split_first().ok_or(ScipError::Truncated)?;
        if status_line.len() != 3 {
            return Err(ScipError::Malformed("status line"));
        }
        let code = check_line(status_line)?;
        Ok(Self {
            echo,
            status: Status([code[0], code[1]]),
            data: data.to_vec(),
        })
    }

    /// The command this reply answers, from its echo.
    pub fn command(&self) -> Option<[u8; 2]> {
        match self.echo {
            [a, b, ..] => Some([*a, *b]),
            _ => None,
        }
    }
}

/// Splits a byte buffer into the lines of one reply if it holds a whole one (ending in LF LF).
///
/// Returns the lines and the number of bytes the reply took. A CR before an LF is dropped, as
/// urg_library treats CR as a line end too.
pub fn split_reply(buf: &[u8]) -> Option<(Vec<&[u8]>, usize)> {
    let mut lines = Vec::new();
    let mut start = 0;
    for (i, &b) in buf.iter().enumerate() {
        if b == LF {
            let mut line = &buf[start..i];
            if let [head @ .., b'\r'] = line {
                line = head;
            }
            start = i + 1;
            if line.is_empty() {
                if lines.is_empty() {
                    // Blank lines between replies carry nothing.
                    continue;
                }
                return Some((lines, start));
            }
            lines.push(line);
        }
    }
    None
}

/// Reads an info line `KEY:VALUE;<sum>` (VV/PP/II) into key and value.
///
/// The standard sum excludes the `;`. Accepted too, as urg_library and hokuyoaist do for older
/// firmware: a sum that includes the `;`, and a sum that leaves out a `<-…` annotation.
pub fn parse_info_line(line: &[u8]) -> Result<(&[u8], &[u8]), ScipError> {
    let [body @ .., b';', s] = line else {
        return Err(ScipError::Malformed("info line"));
    };
    let with_semicolon = &line[..line.len() - 1];
    let annotated = body.windows(2).position(|w| w == b"<-").map(|p| &body[..p]);
    let ok =
        sum(body) == *s || sum(with_semicolon) == *s || annotated.is_some_and(|a| sum(a) == *s);
    if !ok {
        return Err(ScipError::BadSum);
    }
    let colon = body
        .iter()
        .position(|&b| b == b':')
        .ok_or(ScipError::Malformed("info line"))?;
    Ok((&body[..colon], &body[colon + 1..]))
}

/// Appends an info line in the standard form.
pub fn push_info_line(key: &str, value: &str, out: &mut Vec<u8>) {
    let start = out.len();
    out.extend_from_slice(key.as_bytes());
    out.push(b':');
    out.extend_from_slice(value.as_bytes());
    let s = sum(&out[start..]);
    out.push(b';');
    out.push(s);
    out.push(LF);
}

/// Key/value pairs of a VV/PP/II reply, in order, as text.
pub fn parse_info(data: &[&[u8]]) -> Result<Vec<(String, String)>, ScipError> {
    data.iter()
        .map(|line| {
            let (k, v) = parse_info_line(line)?;
            Ok((ascii(k)?, ascii(v)?))
        })
        .collect()
}

fn ascii(bytes: &[u8]) -> Result<String, ScipError> {
    match bytes.iter().find(|b| !b.is_ascii() || b.is_ascii_control()) {
        Some(&b) => Err(ScipError::BadCharacter(b)),
        None => Ok(bytes.iter().map(|&b| char::from(b)).collect()),
    }
}

/// How a scan's values are encoded, by command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ScanEncoding {
    /// GS/MS: 2 characters per distance.
    Short,
    /// GD/MD: 3 characters per distance.
    Distance,
    /// GE/ME: 3 characters of distance then 3 of intensity per step.
    DistanceIntensity,
}

impl ScanEncoding {
    fn chars_per_step(self) -> usize {
        match self {
            Self::Short => 2,
            Self::Distance => 3,
            Self::DistanceIntensity => 6,
        }
    }

    fn width(self) -> usize {
        match self {
            Self::Short => 2,
            _ => 3,
        }
    }
}

/// The measurement commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ScanCommand {
    Gd,
    Gs,
    Ge,
    Md,
    Ms,
    Me,
}

impl ScanCommand {
    pub fn from_name(name: [u8; 2]) -> Option<Self> {
        Some(match &name {
            b"GD" => Self::Gd,
            b"GS" => Self::Gs,
            b"GE" => Self::Ge,
            b"MD" => Self::Md,
            b"MS" => Self::Ms,
            b"ME" => Self::Me,
            _ => return None,
        })
    }

    pub fn name(self) -> [u8; 2] {
        match self {
            Self::Gd => *b"GD",
            Self::Gs => *b"GS",
            Self::Ge => *b"GE",
            Self::Md => *b"MD",
            Self::Ms => *b"MS",
            Self::Me => *b"ME",
        }
    }

    /// Streaming commands (M?) carry interval and count; single-scan ones (G?) do not.
    pub fn is_stream(self) -> bool {
        matches!(self, Self::Md | Self::Ms | Self::Me)
    }

    pub fn encoding(self) -> ScanEncoding {
        match self {
            Self::Gs | Self::Ms => ScanEncoding::Short,
            Self::Gd | Self::Md => ScanEncoding::Distance,
            Self::Ge | Self::Me => ScanEncoding::DistanceIntensity,
        }
    }
}

/// A measurement command's parameters (doc 1.7).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScanRequest {
    pub command: ScanCommand,
    pub start: u16,
    pub end: u16,
    /// 0–99; 0 counts as 1.
    pub cluster: u8,
    /// Streams only: send one scan every `interval + 1` rotations (0–9).
    pub interval: u8,
    /// Streams only: number of scans, 0 = until QT (0–99).
    pub count: u8,
}

impl ScanRequest {
    /// Values per scan: `ceil((end − start + 1) / cluster)`.
    pub fn steps(&self) -> usize {
        let span = usize::from(self.end.saturating_sub(self.start)) + 1;
        span.div_ceil(usize::from(self.cluster.max(1)))
    }

    /// When, after the timestamp, the sensor measures the middle of the requested steps, in
    /// microseconds: the mirror passes step `s` at `s / ares` of a revolution of
    /// `60 / scan_rpm` s after the stamp (the stamp marks step 0). One instant for the whole
    /// scan; at 0.5 m/s the beams' own times spread it by ±5 mm.
    pub fn middle_offset_us(&self, ares: u32, scan_rpm: u32) -> u64 {
        if ares == 0 || scan_rpm == 0 {
            return 0;
        }
        let middle = (u64::from(self.start) + u64::from(self.end)) / 2;
        middle * 60_000_000 / (u64::from(ares) * u64::from(scan_rpm))
    }

    /// The command line without terminator, e.g. `MD0000108001000`.
    pub fn format(&self) -> String {
        let [a, b] = self.command.name();
        let mut s = String::new();
        s.push(char::from(a));
        s.push(char::from(b));
        // Four digits each; values are clamped to what the field can hold.
        push_decimal(&mut s, u32::from(self.start.min(9999)), 4);
        push_decimal(&mut s, u32::from(self.end.min(9999)), 4);
        push_decimal(&mut s, u32::from(self.cluster.min(99)), 2);
        if self.command.is_stream() {
            push_decimal(&mut s, u32::from(self.interval.min(9)), 1);
            push_decimal(&mut s, u32::from(self.count.min(99)), 2);
        }
        s
    }

    /// Reads a measurement command line (without the `;` string), checking it as the sensor
    /// does; the error is the status code to answer with.
    pub fn parse(line: &[u8], amin: u16, amax: u16) -> Result<Self, Status> {
        let name = [
            *line.first().ok_or(Status(*b"0E"))?,
            *line.get(1).ok_or(Status(*b"0E"))?,
        ];
        let command = ScanCommand::from_name(name).ok_or(Status(*b"0E"))?;
        let params = &line[2..];
        let field = |from: usize, len: usize, code: &[u8; 2]| {
            params
                .get(from..from + len)
                .and_then(parse_decimal)
                .ok_or(Status(*code))
        };
        let start = field(0, 4, b"01")?;
        let end = field(4, 4, b"02")?;
        let cluster = field(8, 2, b"03")?;
        let expected = if command.is_stream() { 13 } else { 10 };
        let (interval, count) = if command.is_stream() {
            (field(10, 1, b"06")?, field(11, 2, b"07")?)
        } else {
            (0, 0)
        };
        if params.len() != expected {
            // A trailing or missing character is a bad count (streams) or cluster (single scans).
            return Err(Status(if command.is_stream() { *b"07" } else { *b"03" }));
        }
        let in_range = |v: u32| (u32::from(amin)..=u32::from(amax)).contains(&v);
        if !in_range(start) || !in_range(end) {
            return Err(Status(*b"04"));
        }
        if end < start {
            return Err(Status(*b"05"));
        }
        Ok(Self {
            command,
            // In range of amin..=amax, so these fit.
            start: start as u16,
            end: end as u16,
            cluster: cluster as u8,
            interval: interval as u8,
            count: count as u8,
        })
    }
}

fn push_decimal(s: &mut String, value: u32, digits: u32) {
    for k in (0..digits).rev() {
        let d = (value / 10u32.pow(k)) % 10;
        s.push(char::from(b'0' + d as u8));
    }
}

fn parse_decimal(chars: &[u8]) -> Option<u32> {
    chars.iter().try_fold(0u32, |v, &c| {
        c.is_ascii_digit().then(|| v * 10 + u32::from(c - b'0'))
    })
}

/// A decoded scan: the sensor's timestamp and one value per step (cluster).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScanData {
    /// The sensor's 24-bit millisecond clock.
    pub timestamp: u32,
    /// Millimetres; values ≤ DMIN are error codes.
    pub ranges: Vec<u32>,
    /// Present for GE/ME.
    pub intensities: Option<Vec<u32>>,
}

/// Decodes the data lines of a GD/MD-style reply: a timestamp line, then 64-character blocks,
/// each with its own sum. A value may straddle two blocks.
pub fn parse_scan_data(data: &[&[u8]], encoding: ScanEncoding) -> Result<ScanData, ScipError> {
    let (&stamp_line, blocks) = data.split_first().ok_or(ScipError::Truncated)?;
    let stamp = check_line(stamp_line)?;
    if stamp.len() != 4 {
        return Err(ScipError::Malformed("timestamp line"));
    }
    let timestamp = decode_value(stamp)?;
    let mut joined = Vec::with_capacity(blocks.len() * BLOCK_LEN);
    for line in blocks {
        if line.len() > BLOCK_LEN + 1 {
            return Err(ScipError::LineTooLong);
        }
        joined.extend_from_slice(check_line(line)?);
    }
    let per_step = encoding.chars_per_step();
    if joined.len() % per_step != 0 {
        return Err(ScipError::RaggedData);
    }
    let w = encoding.width();
    let mut ranges = Vec::with_capacity(joined.len() / per_step);
    let mut intensities = (encoding == ScanEncoding::DistanceIntensity)
        .then(|| Vec::with_capacity(joined.len() / per_step));
    for step in joined.chunks_exact(per_step) {
        ranges.push(decode_value(&step[..w])?);
        if let Some(i) = intensities.as_mut() {
            i.push(decode_value(&step[w..])?);
        }
    }
    Ok(ScanData {
        timestamp,
        ranges,
        intensities,
    })
}

/// Appends a scan's data lines: the timestamp line, then the values cut into 64-character blocks.
///
/// Values too large for the encoding are an error, so a caller clamps them first (GS/MS hold
/// at most 4095).
pub fn push_scan_data(
    timestamp: u32,
    ranges: &[u32],
    intensities: Option<&[u32]>,
    encoding: ScanEncoding,
    out: &mut Vec<u8>,
) -> Result<(), ScipError> {
    let mut stamp = Vec::with_capacity(4);
    encode_value(timestamp & 0xFF_FFFF, 4, &mut stamp)?;
    push_line(&stamp, out);
    let w = encoding.width();
    let mut joined = Vec::with_capacity(ranges.len() * encoding.chars_per_step());
    for (k, &r) in ranges.iter().enumerate() {
        encode_value(r, w, &mut joined)?;
        if encoding == ScanEncoding::DistanceIntensity {
            let i = intensities.and_then(|i| i.get(k)).copied().unwrap_or(0);
            encode_value(i, w, &mut joined)?;
        }
    }
    for block in joined.chunks(BLOCK_LEN) {
        push_line(block, out);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;
    use proptest::prelude::*;

    #[test]
    fn sums_match_the_spec_examples() {
        assert_eq!(sum(b"00"), b'P');
        assert_eq!(sum(b"99"), b'b');
        assert_eq!(sum(b"02"), b'R');
        assert_eq!(sum(b"04"), b'T');
    }

    #[test]
    fn encodings_match_the_spec_examples() {
        let mut out = Vec::new();
        encode_value(1234, 2, &mut out).unwrap();
        encode_value(5432, 3, &mut out).unwrap();
        encode_value(16_000_000, 4, &mut out).unwrap();
        assert_eq!(out, b"CB1Dhm2@0");
        assert_eq!(decode_value(b"CB"), Ok(1234));
        assert_eq!(decode_value(b"1Dh"), Ok(5432));
        assert_eq!(decode_value(b"m2@0"), Ok(16_000_000));
        // The real trace: scan timestamp BI9Y next to II TIME:4991D0.
        assert_eq!(decode_value(b"BI9Y"), Ok(4_821_609));
        assert_eq!(u32::from_str_radix("4991D0", 16), Ok(4_821_456));
        assert_eq!(decode_value(b"0\x7f"), Err(ScipError::BadCharacter(0x7f)));
        assert_eq!(decode_value(b"00000"), Err(ScipError::ValueTooWide));
        assert_eq!(
            encode_value(4096, 2, &mut out),
            Err(ScipError::ValueTooLarge)
        );
    }

    #[test]
    fn info_lines_from_the_real_trace() {
        assert_eq!(
            parse_info_line(b"DMIN:23;7"),
            Ok((&b"DMIN"[..], &b"23"[..]))
        );
        let scsp = b"SCSP:Initial(2400[rpm])<-Default setting by user;1";
        let (k, v) = parse_info_line(scsp).unwrap();
        assert_eq!(k, b"SCSP");
        assert!(v.starts_with(b"Initial(2400[rpm])<-"));
        let mut out = Vec::new();
        push_info_line("DMIN", "23", &mut out);
        assert_eq!(out, b"DMIN:23;7\n");
        assert_eq!(parse_info_line(b"DMIN:23;8"), Err(ScipError::BadSum));
    }

    #[test]
    fn info_lines_from_older_firmware_are_accepted() {
        // Sum including the ';' (urg_library's n−1 rule).
        let mut line = b"DMAX:60000;".to_vec();
        line.push(sum(&line));
        assert_eq!(parse_info_line(&line).unwrap().1, b"60000");
        // Sum leaving out the "<-…" annotation (hokuyoaist).
        let body = b"SCSP:Initial(2400[rpm])<-Default setting by user";
        let mut line = body.to_vec();
        line.push(b';');
        line.push(sum(b"SCSP:Initial(2400[rpm])"));
        assert!(parse_info_line(&line).is_ok());
    }

    #[test]
    fn reply_split_and_status() {
        let wire = b"QT\n00P\n\nVV\n00P\nVEND:x;";
        let (lines, used) = split_reply(wire).unwrap();
        assert_eq!(used, 8);
        let r = Reply::parse(&lines).unwrap();
        assert_eq!(r.echo, b"QT");
        assert_eq!(r.status, Status::OK);
        assert!(r.data.is_empty());
        assert!(split_reply(&wire[used..]).is_none());
        assert_eq!(Reply::parse(&[b"QT", b"00Q"]), Err(ScipError::BadSum));
        assert!(Reply::parse(&[b"QT", b"0"]).is_err());
    }

    #[test]
    fn status_codes_are_typed() {
        let s = |c: &[u8; 2]| Status(*c);
        assert_eq!(
            interpret_status(*b"BM", s(b"02")),
            Ok(Accepted::AlreadyThere)
        );
        assert_eq!(
            interpret_status(*b"BM", s(b"01")),
            Err(StatusError::LaserMalfunction)
        );
        assert_eq!(interpret_status(*b"MD", s(b"99")), Ok(Accepted::ScanData));
        assert_eq!(
            interpret_status(*b"MD", s(b"05")),
            Err(StatusError::EndBeforeStart)
        );
        assert_eq!(
            interpret_status(*b"GD", s(b"10")),
            Err(StatusError::LaserOff)
        );
        assert_eq!(
            interpret_status(*b"CR", s(b"04")),
            Err(StatusError::NotApplicable)
        );
        assert_eq!(
            interpret_status(*b"XX", s(b"0E")),
            Err(StatusError::UndefinedCommand)
        );
        assert_eq!(
            interpret_status(*b"MD", s(b"55")),
            Err(StatusError::Hardware(55))
        );
        assert_eq!(
            interpret_status(*b"MD", s(b"30")),
            Err(StatusError::ProcessingStopped(30))
        );
        assert!(matches!(
            interpret_status(*b"VV", s(b"01")),
            Err(StatusError::Other { .. })
        ));
    }

    #[test]
    fn the_middle_of_a_scan_is_its_middle_step() {
        let mut req = ScanRequest {
            command: ScanCommand::Md,
            start: 0,
            end: 1080,
            cluster: 1,
            interval: 0,
            count: 0,
        };
        // Step 540 of 1440 at 2400 rpm (25 ms a turn): 9.375 ms after the stamp.
        assert_eq!(req.middle_offset_us(1440, 2400), 9375);
        req.start = 540;
        assert_eq!(req.middle_offset_us(1440, 2400), 14_062);
        assert_eq!(req.middle_offset_us(0, 2400), 0);
        assert_eq!(req.middle_offset_us(1440, 0), 0);
    }

    #[test]
    fn scan_requests_format_and_parse() {
        let req = ScanRequest {
            command: ScanCommand::Me,
            start: 0,
            end: 1080,
            cluster: 1,
            interval: 0,
            count: 1,
        };
        // The real trace's ME command.
        assert_eq!(req.format(), "ME0000108001001");
        assert_eq!(ScanRequest::parse(b"ME0000108001001", 0, 1080), Ok(req));
        assert_eq!(
            ScanRequest::parse(b"MD0000108101000", 0, 1080),
            Err(Status(*b"04"))
        );
        assert_eq!(
            ScanRequest::parse(b"MD0500010001000", 0, 1080),
            Err(Status(*b"05"))
        );
        assert_eq!(
            ScanRequest::parse(b"MD00x0108001000", 0, 1080),
            Err(Status(*b"01"))
        );
        assert_eq!(
            ScanRequest::parse(b"MD000010800100x", 0, 1080),
            Err(Status(*b"07"))
        );
        assert_eq!(
            ScanRequest::parse(b"MD0000108001x00", 0, 1080),
            Err(Status(*b"06"))
        );
        let gd = ScanRequest::parse(b"GD0000108003", 0, 1080).unwrap();
        assert_eq!(gd.steps(), 361);
        assert_eq!(gd.format(), "GD0000108003");
    }

    #[test]
    fn full_scan_block_counts_match_the_trace() {
        let ranges: Vec<u32> = (0..1081).map(|k| 1000 + k).collect();
        let mut out = Vec::new();
        push_scan_data(5, &ranges, None, ScanEncoding::Distance, &mut out).unwrap();
        let lines: Vec<&[u8]> = out.split(|&b| b == LF).filter(|l| !l.is_empty()).collect();
        // Timestamp line, then 50 blocks of 64 and one of 43 (plus sums).
        assert_eq!(lines.len(), 52);
        assert!(lines[1..51].iter().all(|l| l.len() == 65));
        assert_eq!(lines[51].len(), 44);
        let scan = parse_scan_data(&lines, ScanEncoding::Distance).unwrap();
        assert_eq!(scan.timestamp, 5);
        assert_eq!(scan.ranges, ranges);

        let mut out = Vec::new();
        let inten: Vec<u32> = ranges.iter().map(|r| r * 2).collect();
        push_scan_data(
            7,
            &ranges,
            Some(&inten),
            ScanEncoding::DistanceIntensity,
            &mut out,
        )
        .unwrap();
        let lines: Vec<&[u8]> = out.split(|&b| b == LF).filter(|l| !l.is_empty()).collect();
        assert_eq!(lines.len(), 1 + 101 + 1);
        assert_eq!(lines[102].len(), 23);
        let scan = parse_scan_data(&lines, ScanEncoding::DistanceIntensity).unwrap();
        assert_eq!(scan.intensities, Some(inten));
    }

    #[test]
    fn a_bad_block_sum_is_reported() {
        let mut out = Vec::new();
        push_scan_data(1, &[100, 200, 300], None, ScanEncoding::Distance, &mut out).unwrap();
        let mut lines: Vec<Vec<u8>> = out
            .split(|&b| b == LF)
            .filter(|l| !l.is_empty())
            .map(|l| l.to_vec())
            .collect();
        lines[1][0] ^= 1;
        let refs: Vec<&[u8]> = lines.iter().map(|l| l.as_slice()).collect();
        assert_eq!(
            parse_scan_data(&refs, ScanEncoding::Distance),
            Err(ScipError::BadSum)
        );
        assert_eq!(
            parse_scan_data(&refs[..1], ScanEncoding::Distance).map(|s| s.ranges),
            Ok(vec![])
        );
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
            if let Some((lines, used)) = split_reply(&bytes) {
                prop_assert!(used <= bytes.len());
                if let Ok(reply) = Reply::parse(&lines) {
                    let _ = parse_info(&reply.data);
                    for enc in [ScanEncoding::Short, ScanEncoding::Distance, ScanEncoding::DistanceIntensity] {
                        let _ = parse_scan_data(&reply.data, enc);
                    }
                    if let Some(c) = reply.command() {
                        let _ = interpret_status(c, reply.status);
                    }
                }
            }
            for line in bytes.split(|&b| b == LF) {
                let _ = parse_info_line(line);
                let _ = ScanRequest::parse(line, 0, 1080);
                let _ = decode_value(line);
            }
        }

        #[test]
        fn scans_round_trip(
            stamp in 0u32..0x100_0000,
            ranges in proptest::collection::vec(0u32..262_144, 0..300),
            short in any::<bool>(),
        ) {
            let enc = if short { ScanEncoding::Short } else { ScanEncoding::Distance };
            let ranges: Vec<u32> = if short { ranges.iter().map(|r| r & 0xFFF).collect() } else { ranges };
            let mut out = Vec::new();
            push_scan_data(stamp, &ranges, None, enc, &mut out).unwrap();
            let lines: Vec<&[u8]> = out.split(|&b| b == LF).filter(|l| !l.is_empty()).collect();
            let scan = parse_scan_data(&lines, enc).unwrap();
            prop_assert_eq!(scan.timestamp, stamp);
            prop_assert_eq!(scan.ranges, ranges);
        }

        #[test]
        fn values_round_trip(v in any::<u32>(), width in 1usize..=4) {
            let v = v & ((1u32 << (6 * width)) - 1);
            let mut out = Vec::new();
            encode_value(v, width, &mut out).unwrap();
            prop_assert_eq!(out.len(), width);
            prop_assert_eq!(decode_value(&out), Ok(v));
        }

        #[test]
        fn requests_round_trip(start in 0u16..=1080, len in 0u16..=1080, cluster in 0u8..=99,
                               interval in 0u8..=9, count in 0u8..=99, stream in any::<bool>()) {
            let end = (start + len).min(1080);
            let command = if stream { ScanCommand::Md } else { ScanCommand::Gd };
            let (interval, count) = if stream { (interval, count) } else { (0, 0) };
            let req = ScanRequest { command, start, end, cluster, interval, count };
            prop_assert_eq!(ScanRequest::parse(req.format().as_bytes(), 0, 1080), Ok(req));
        }
    }
}
