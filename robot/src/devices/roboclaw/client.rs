//! One packet-serial session with a RoboClaw: a request, its reply or ack, and retries.

use crate::devices::port::Port;
use crate::devices::MotorError;
use shared::roboclaw::{decode_reply, Command, Reply, ReplyError};
use std::time::{Duration, Instant};

/// Counted, not fatal.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RoboClawStats {
    pub transactions: u64,
    /// Replies dropped for a CRC mismatch (or a byte that should have been an ack).
    pub bad_replies: u64,
    /// Attempts that got no whole reply in time.
    pub timeouts: u64,
    /// Bytes skipped to find the start of a reply, e.g. a late reply to an abandoned request.
    pub skipped_bytes: u64,
}

/// Timing and retry policy.
#[derive(Debug, Clone, Copy)]
pub struct LinkTiming {
    pub baud: u32,
    /// Attempts after the first.
    pub retries: u32,
    /// Added to the wire time: the controller's turnaround and USB latency.
    pub turnaround: Duration,
}

impl LinkTiming {
    /// How long to wait for a reply: both packets' bytes at 10 bits each, plus turnaround.
    pub fn reply_timeout(&self, request_len: usize, reply_len: usize) -> Duration {
        let bits = 10 * (request_len + reply_len) as u64;
        Duration::from_micros(bits * 1_000_000 / u64::from(self.baud.max(1))) + self.turnaround
    }
}

pub struct RoboClawClient<P: Port> {
    port: P,
    address: u8,
    timing: LinkTiming,
    rx: Vec<u8>,
    pub stats: RoboClawStats,
}

impl<P: Port> RoboClawClient<P> {
    pub fn new(port: P, address: u8, timing: LinkTiming) -> Self {
        Self {
            port,
            address,
            timing,
            rx: Vec::new(),
            stats: RoboClawStats::default(),
        }
    }

    /// Sends `command` and returns its reply, retrying on timeouts and bad CRCs.
    ///
    /// Input is not flushed between attempts: a late reply to the previous attempt of the same
    /// request is as good as the one being waited for.
    pub fn transact(&mut self, command: Command) -> Result<Reply, MotorError> {
        self.stats.transactions += 1;
        // Whatever already sits in the input belongs to an abandoned request.
        self.discard_pending()?;
        let mut packet = Vec::with_capacity(16);
        command.encode(self.address, &mut packet);
        let timeout = self
            .timing
            .reply_timeout(packet.len(), command.reply_shape().max_len());
        for _ in 0..=self.timing.retries {
            self.port.write_all(&packet)?;
            let deadline = Instant::now() + timeout;
            if let Some(reply) = self.await_reply(&command, deadline)? {
                return Ok(reply);
            }
            self.stats.timeouts += 1;
        }
        Err(MotorError::NoReply {
            command: command.code(),
            attempts: self.timing.retries + 1,
        })
    }

    fn discard_pending(&mut self) -> Result<(), MotorError> {
        let mut buf = [0u8; 256];
        loop {
            let n = self.port.read_some(&mut buf, Duration::ZERO)?;
            if n == 0 {
                break;
            }
            self.rx.extend_from_slice(&buf[..n]);
        }
        self.stats.skipped_bytes += self.rx.len() as u64;
        self.rx.clear();
        Ok(())
    }

    /// Reads until a valid reply is at the front of the input, sliding past bytes that cannot
    /// start one; `None` at the deadline.
    fn await_reply(
        &mut self,
        command: &Command,
        deadline: Instant,
    ) -> Result<Option<Reply>, MotorError> {
        let mut buf = [0u8; 256];
        // One damaged reply is counted once, however many bytes are slid past it.
        let mut sliding = false;
        loop {
            while !self.rx.is_empty() {
                match decode_reply(self.address, command, &self.rx) {
                    Ok((reply, used)) => {
                        self.rx.drain(..used);
                        return Ok(Some(reply));
                    }
                    Err(ReplyError::Incomplete) => break,
                    Err(
                        ReplyError::BadCrc | ReplyError::NotAck(_) | ReplyError::VersionTooLong,
                    ) => {
                        if !sliding {
                            self.stats.bad_replies += 1;
                            sliding = true;
                        }
                        self.stats.skipped_bytes += 1;
                        self.rx.remove(0);
                    }
                }
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let n = self.port.read_some(&mut buf, deadline - now)?;
            self.rx.extend_from_slice(&buf[..n]);
        }
    }
}
