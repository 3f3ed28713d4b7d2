//! RoboClaw packet serial: CRC-16/XMODEM, command packets and their replies (big-endian).
//!
//! Pure byte handling shared by the robot's driver and hil-sim's fake controller
//! (docs/roboclaw.md; byte layouts checked against the vendor's `basicmicro` client).
//! Write commands carry a CRC and are acknowledged with 0xFF; read commands are only
//! `address command`, and their reply carries a CRC over address, command and reply data.

use alloc::string::String;
use alloc::vec::Vec;
use core::fmt;

/// CRC-16/XMODEM: poly 0x1021, init 0, no reflection.
pub const CRC: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_XMODEM);
/// The one-byte acknowledgement of a write command.
pub const ACK: u8 = 0xFF;
/// Packet-serial addresses.
pub const ADDRESSES: core::ops::RangeInclusive<u8> = 0x80..=0x87;
/// Longest version string, including its NUL.
pub const VERSION_MAX: usize = 48;

pub fn crc16(bytes: &[u8]) -> u16 {
    CRC.checksum(bytes)
}

/// The commands the product uses (numbers as in the vendor client).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Command {
    /// 14: motors stop when no valid packet arrives within this many tenths of a second.
    SetSerialTimeout {
        tenths: u8,
    },
    /// 16 / 17.
    ReadEncoderM1,
    ReadEncoderM2,
    /// 18 / 19.
    ReadSpeedM1,
    ReadSpeedM2,
    /// 20.
    ResetEncoders,
    /// 21.
    ReadVersion,
    /// 24.
    ReadMainBattery,
    /// 34: signed duty, ±32767 full scale.
    DutyM1M2 {
        m1: i16,
        m2: i16,
    },
    /// 35 / 36 / 37: signed encoder pulses per second.
    SpeedM1(i32),
    SpeedM2(i32),
    SpeedM1M2 {
        m1: i32,
        m2: i32,
    },
    /// 40: accel in pulses per second², then both speeds.
    SpeedAccelM1M2 {
        accel: u32,
        m1: i32,
        m2: i32,
    },
    /// 78.
    ReadEncoders,
    /// 90.
    ReadStatus,
}

/// How a command's reply is framed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReplyShape {
    /// One 0xFF byte.
    Ack,
    /// This many data bytes, then a 2-byte CRC.
    Fixed(usize),
    /// Text up to a NUL (at most 48 bytes with it), then a 2-byte CRC.
    NulTerminated,
}

impl ReplyShape {
    /// The longest reply in bytes, for timeouts.
    pub fn max_len(self) -> usize {
        match self {
            Self::Ack => 1,
            Self::Fixed(n) => n + 2,
            Self::NulTerminated => VERSION_MAX + 2,
        }
    }
}

impl Command {
    pub fn code(&self) -> u8 {
        match self {
            Self::SetSerialTimeout { .. } => 14,
            Self::ReadEncoderM1 => 16,
            Self::ReadEncoderM2 => 17,
            Self::ReadSpeedM1 => 18,
            Self::ReadSpeedM2 => 19,
            Self::ResetEncoders => 20,
            Self::ReadVersion => 21,
            Self::ReadMainBattery => 24,
            Self::DutyM1M2 { .. } => 34,
            Self::SpeedM1(_) => 35,
            Self::SpeedM2(_) => 36,
            Self::SpeedM1M2 { .. } => 37,
            Self::SpeedAccelM1M2 { .. } => 40,
            Self::ReadEncoders => 78,
            Self::ReadStatus => 90,
        }
    }

    pub fn reply_shape(&self) -> ReplyShape {
        match self {
            Self::ReadEncoderM1 | Self::ReadEncoderM2 | Self::ReadSpeedM1 | Self::ReadSpeedM2 => {
                ReplyShape::Fixed(5)
            }
            Self::ReadVersion => ReplyShape::NulTerminated,
            Self::ReadMainBattery => ReplyShape::Fixed(2),
            Self::ReadEncoders => ReplyShape::Fixed(8),
            Self::ReadStatus => ReplyShape::Fixed(4),
            _ => ReplyShape::Ack,
        }
    }

    pub fn is_read(&self) -> bool {
        self.reply_shape() != ReplyShape::Ack
    }

    /// Appends the packet: `address command [data crc]`; reads carry no data and no CRC.
    pub fn encode(&self, address: u8, out: &mut Vec<u8>) {
        let start = out.len();
        out.push(address);
        out.push(self.code());
        match *self {
            Self::SetSerialTimeout { tenths } => out.push(tenths),
            Self::DutyM1M2 { m1, m2 } => {
                out.extend_from_slice(&m1.to_be_bytes());
                out.extend_from_slice(&m2.to_be_bytes());
            }
            Self::SpeedM1(v) | Self::SpeedM2(v) => out.extend_from_slice(&v.to_be_bytes()),
            Self::SpeedM1M2 { m1, m2 } => {
                out.extend_from_slice(&m1.to_be_bytes());
                out.extend_from_slice(&m2.to_be_bytes());
            }
            Self::SpeedAccelM1M2 { accel, m1, m2 } => {
                out.extend_from_slice(&accel.to_be_bytes());
                out.extend_from_slice(&m1.to_be_bytes());
                out.extend_from_slice(&m2.to_be_bytes());
            }
            _ => {}
        }
        if !self.is_read() {
            let crc = crc16(&out[start..]);
            out.extend_from_slice(&crc.to_be_bytes());
        }
    }

    /// Data bytes a write command carries after `address command` (before the CRC).
    fn write_data_len(code: u8) -> Option<usize> {
        Some(match code {
            14 => 1,
            20 => 0,
            34..=36 => 4,
            37 => 8,
            40 => 12,
            _ => return None,
        })
    }

    fn read_from_code(code: u8) -> Option<Self> {
        Some(match code {
            16 => Self::ReadEncoderM1,
            17 => Self::ReadEncoderM2,
            18 => Self::ReadSpeedM1,
            19 => Self::ReadSpeedM2,
            21 => Self::ReadVersion,
            24 => Self::ReadMainBattery,
            78 => Self::ReadEncoders,
            90 => Self::ReadStatus,
            _ => return None,
        })
    }
}

/// Why a request could not be taken from the front of the controller's input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RequestError {
    /// More bytes are needed.
    Incomplete,
    /// The first byte is not an address: drop it.
    NotAnAddress,
    /// A command this controller does not know; the packet length is unknown, so drop a byte.
    UnknownCommand(u8),
    /// A whole write packet with a wrong CRC: drop `len` bytes and do not answer.
    BadCrc { len: usize },
}

/// A decoded request: who it is for, what it asks, and how many bytes it took.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Request {
    pub address: u8,
    pub command: Command,
    pub len: usize,
}

/// Reads one request from the front of `buf` (the controller's side).
pub fn decode_request(buf: &[u8]) -> Result<Request, RequestError> {
    let &address = buf.first().ok_or(RequestError::Incomplete)?;
    if !ADDRESSES.contains(&address) {
        return Err(RequestError::NotAnAddress);
    }
    let &code = buf.get(1).ok_or(RequestError::Incomplete)?;
    if let Some(command) = Command::read_from_code(code) {
        return Ok(Request {
            address,
            command,
            len: 2,
        });
    }
    let n = Command::write_data_len(code).ok_or(RequestError::UnknownCommand(code))?;
    let len = 2 + n + 2;
    let packet = buf.get(..len).ok_or(RequestError::Incomplete)?;
    let body = &packet[..2 + n];
    let crc = u16::from_be_bytes([packet[2 + n], packet[3 + n]]);
    if crc16(body) != crc {
        return Err(RequestError::BadCrc { len });
    }
    let d = &body[2..];
    let command = match code {
        14 => Command::SetSerialTimeout { tenths: d[0] },
        20 => Command::ResetEncoders,
        34 => Command::DutyM1M2 {
            m1: i16::from_be_bytes([d[0], d[1]]),
            m2: i16::from_be_bytes([d[2], d[3]]),
        },
        35 => Command::SpeedM1(be_i32(&d[0..4])),
        36 => Command::SpeedM2(be_i32(&d[0..4])),
        37 => Command::SpeedM1M2 {
            m1: be_i32(&d[0..4]),
            m2: be_i32(&d[4..8]),
        },
        _ => Command::SpeedAccelM1M2 {
            accel: be_u32(&d[0..4]),
            m1: be_i32(&d[4..8]),
            m2: be_i32(&d[8..12]),
        },
    };
    Ok(Request {
        address,
        command,
        len,
    })
}

fn be_u32(b: &[u8]) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[..4]);
    u32::from_be_bytes(a)
}

fn be_i32(b: &[u8]) -> i32 {
    be_u32(b) as i32
}

/// A decoded reply.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    Ack,
    /// Raw 32-bit count (wraps) and the status byte (underflow/overflow/direction bits).
    Encoder {
        count: u32,
        status: u8,
    },
    /// Signed pulses per second and the direction byte (1 = backwards).
    Speed {
        pps: i32,
        direction: u8,
    },
    Encoders {
        m1: u32,
        m2: u32,
    },
    Version(String),
    /// Tenths of a volt.
    Battery(u16),
    Status(u32),
}

impl Reply {
    /// Appends the controller's reply to `command` sent to `address`.
    pub fn encode(&self, address: u8, command: u8, out: &mut Vec<u8>) {
        if *self == Self::Ack {
            out.push(ACK);
            return;
        }
        let start = out.len();
        out.push(address);
        out.push(command);
        match self {
            Self::Ack => {}
            Self::Encoder { count, status } => {
                out.extend_from_slice(&count.to_be_bytes());
                out.push(*status);
            }
            Self::Speed { pps, direction } => {
                out.extend_from_slice(&pps.to_be_bytes());
                out.push(*direction);
            }
            Self::Encoders { m1, m2 } => {
                out.extend_from_slice(&m1.to_be_bytes());
                out.extend_from_slice(&m2.to_be_bytes());
            }
            Self::Version(text) => {
                // Room for the NUL; longer text is cut, as the device's buffer is fixed.
                out.extend(text.bytes().filter(|&b| b != 0).take(VERSION_MAX - 1));
                out.push(0);
            }
            Self::Battery(v) => out.extend_from_slice(&v.to_be_bytes()),
            Self::Status(v) => out.extend_from_slice(&v.to_be_bytes()),
        }
        let crc = crc16(&out[start..]);
        // The address and command are only in the CRC, not on the wire.
        out.drain(start..start + 2);
        out.extend_from_slice(&crc.to_be_bytes());
    }
}

/// Why bytes could not be read as the reply to a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReplyError {
    /// More bytes are needed.
    Incomplete,
    /// A whole reply whose CRC does not match: drop it.
    BadCrc,
    /// A write was answered with something other than 0xFF.
    NotAck(u8),
    /// No NUL within 48 bytes of version text.
    VersionTooLong,
}

impl fmt::Display for ReplyError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Incomplete => write!(f, "incomplete reply"),
            Self::BadCrc => write!(f, "reply CRC mismatch"),
            Self::NotAck(b) => write!(f, "expected ack 0xFF, got 0x{b:02x}"),
            Self::VersionTooLong => write!(f, "version text without NUL"),
        }
    }
}

impl core::error::Error for ReplyError {}

impl fmt::Display for RequestError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Incomplete => write!(f, "incomplete request"),
            Self::NotAnAddress => write!(f, "not a packet-serial address"),
            Self::UnknownCommand(c) => write!(f, "unknown command {c}"),
            Self::BadCrc { .. } => write!(f, "request CRC mismatch"),
        }
    }
}

impl core::error::Error for RequestError {}

/// Reads the reply to `command` (sent to `address`) from the front of `buf`; returns it and the
/// bytes it took (the host's side).
pub fn decode_reply(
    address: u8,
    command: &Command,
    buf: &[u8],
) -> Result<(Reply, usize), ReplyError> {
    let data_len = match command.reply_shape() {
        ReplyShape::Ack => {
            return match buf.first() {
                None => Err(ReplyError::Incomplete),
                Some(&ACK) => Ok((Reply::Ack, 1)),
                Some(&b) => Err(ReplyError::NotAck(b)),
            };
        }
        ReplyShape::Fixed(n) => n,
        ReplyShape::NulTerminated => match buf.iter().take(VERSION_MAX).position(|&b| b == 0) {
            Some(p) => p + 1,
            None if buf.len() >= VERSION_MAX => return Err(ReplyError::VersionTooLong),
            None => return Err(ReplyError::Incomplete),
        },
    };
    let packet = buf.get(..data_len + 2).ok_or(ReplyError::Incomplete)?;
    let (data, crc) = packet.split_at(data_len);
    let mut digest = CRC.digest();
    digest.update(&[address, command.code()]);
    digest.update(data);
    if digest.finalize() != u16::from_be_bytes([crc[0], crc[1]]) {
        return Err(ReplyError::BadCrc);
    }
    let reply = match command {
        Command::ReadEncoderM1 | Command::ReadEncoderM2 => Reply::Encoder {
            count: be_u32(data),
            status: data[4],
        },
        Command::ReadSpeedM1 | Command::ReadSpeedM2 => Reply::Speed {
            pps: be_i32(data),
            direction: data[4],
        },
        Command::ReadEncoders => Reply::Encoders {
            m1: be_u32(&data[0..4]),
            m2: be_u32(&data[4..8]),
        },
        Command::ReadVersion => Reply::Version(
            data[..data_len - 1]
                .iter()
                .map(|&b| if b.is_ascii() { char::from(b) } else { '?' })
                .collect(),
        ),
        Command::ReadMainBattery => Reply::Battery(u16::from_be_bytes([data[0], data[1]])),
        _ => Reply::Status(be_u32(data)),
    };
    Ok((reply, data_len + 2))
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;
    use proptest::prelude::*;

    #[test]
    fn crc_check_value() {
        assert_eq!(crc16(b"123456789"), 0x31C3);
    }

    #[test]
    fn write_packets_are_big_endian_with_crc() {
        let mut out = Vec::new();
        Command::SpeedM1M2 { m1: 1000, m2: -1 }.encode(0x80, &mut out);
        assert_eq!(
            &out[..10],
            &[0x80, 37, 0, 0, 0x03, 0xE8, 0xFF, 0xFF, 0xFF, 0xFF]
        );
        let crc = crc16(&out[..10]);
        assert_eq!(&out[10..], &crc.to_be_bytes());
        let mut read = Vec::new();
        Command::ReadEncoders.encode(0x80, &mut read);
        assert_eq!(read, vec![0x80, 78]);
    }

    #[test]
    fn requests_decode_and_bad_crc_is_rejected() {
        let mut out = Vec::new();
        Command::SetSerialTimeout { tenths: 5 }.encode(0x81, &mut out);
        let req = decode_request(&out).unwrap();
        assert_eq!(req.command, Command::SetSerialTimeout { tenths: 5 });
        assert_eq!(req.len, out.len());
        assert_eq!(decode_request(&out[..3]), Err(RequestError::Incomplete));
        out[2] = 6;
        assert_eq!(decode_request(&out), Err(RequestError::BadCrc { len: 5 }));
        assert_eq!(decode_request(&[0x10]), Err(RequestError::NotAnAddress));
        assert_eq!(
            decode_request(&[0x80, 200]),
            Err(RequestError::UnknownCommand(200))
        );
    }

    #[test]
    fn replies_carry_crc_over_address_and_command() {
        let mut out = Vec::new();
        Reply::Battery(124).encode(0x80, 24, &mut out);
        assert_eq!(&out[..2], &[0, 124]);
        assert_eq!(
            u16::from_be_bytes([out[2], out[3]]),
            crc16(&[0x80, 24, 0, 124])
        );
        assert_eq!(
            decode_reply(0x80, &Command::ReadMainBattery, &out),
            Ok((Reply::Battery(124), 4))
        );
        // Same bytes from another address: the CRC does not match.
        assert_eq!(
            decode_reply(0x81, &Command::ReadMainBattery, &out),
            Err(ReplyError::BadCrc)
        );
        assert_eq!(
            decode_reply(0x80, &Command::SpeedM1(0), &[0x00]),
            Err(ReplyError::NotAck(0))
        );
        assert_eq!(
            decode_reply(0x80, &Command::ReadVersion, &[b'x'; 20]),
            Err(ReplyError::Incomplete)
        );
        assert_eq!(
            decode_reply(0x80, &Command::ReadVersion, &[b'x'; 60]),
            Err(ReplyError::VersionTooLong)
        );
    }

    fn any_command() -> impl Strategy<Value = Command> {
        prop_oneof![
            any::<u8>().prop_map(|tenths| Command::SetSerialTimeout { tenths }),
            Just(Command::ReadEncoderM1),
            Just(Command::ReadEncoderM2),
            Just(Command::ReadSpeedM1),
            Just(Command::ReadSpeedM2),
            Just(Command::ResetEncoders),
            Just(Command::ReadVersion),
            Just(Command::ReadMainBattery),
            (any::<i16>(), any::<i16>()).prop_map(|(m1, m2)| Command::DutyM1M2 { m1, m2 }),
            any::<i32>().prop_map(Command::SpeedM1),
            any::<i32>().prop_map(Command::SpeedM2),
            (any::<i32>(), any::<i32>()).prop_map(|(m1, m2)| Command::SpeedM1M2 { m1, m2 }),
            (any::<u32>(), any::<i32>(), any::<i32>())
                .prop_map(|(accel, m1, m2)| Command::SpeedAccelM1M2 { accel, m1, m2 }),
            Just(Command::ReadEncoders),
            Just(Command::ReadStatus),
        ]
    }

    fn reply_for(command: &Command, a: u32, b: u32, c: u8, text: &str) -> Reply {
        match command {
            Command::ReadEncoderM1 | Command::ReadEncoderM2 => Reply::Encoder {
                count: a,
                status: c,
            },
            Command::ReadSpeedM1 | Command::ReadSpeedM2 => Reply::Speed {
                pps: a as i32,
                direction: c,
            },
            Command::ReadEncoders => Reply::Encoders { m1: a, m2: b },
            Command::ReadVersion => Reply::Version(text.into()),
            Command::ReadMainBattery => Reply::Battery(a as u16),
            Command::ReadStatus => Reply::Status(b),
            _ => Reply::Ack,
        }
    }

    proptest! {
        #[test]
        fn requests_round_trip(cmd in any_command(), addr in 0x80u8..=0x87) {
            let mut out = Vec::new();
            cmd.encode(addr, &mut out);
            let req = decode_request(&out).unwrap();
            prop_assert_eq!(req, Request { address: addr, command: cmd, len: out.len() });
        }

        #[test]
        fn replies_round_trip(cmd in any_command(), a in any::<u32>(), b in any::<u32>(),
                              c in any::<u8>(), text in "[ -~]{0,47}") {
            let reply = reply_for(&cmd, a, b, c, &text);
            let mut out = Vec::new();
            reply.encode(0x80, cmd.code(), &mut out);
            prop_assert!(out.len() <= cmd.reply_shape().max_len());
            prop_assert_eq!(decode_reply(0x80, &cmd, &out), Ok((reply, out.len())));
            // Any single flipped bit is caught by the CRC (or the ack check).
            let mut bad = out.clone();
            let k = (a as usize) % bad.len();
            bad[k] ^= 1 << (b % 8);
            prop_assert!(decode_reply(0x80, &cmd, &bad).map(|(r, _)| r) != Ok(reply_for(&cmd, a, b, c, &text)));
        }

        #[test]
        fn arbitrary_bytes_never_panic(cmd in any_command(), bytes in proptest::collection::vec(any::<u8>(), 0..80)) {
            let _ = decode_reply(0x80, &cmd, &bytes);
            if let Ok(req) = decode_request(&bytes) {
                prop_assert!(req.len <= bytes.len());
            }
        }
    }
}
