//! A fake Hokuyo UTM-30LX speaking SCIP 2.0 as the real one does (docs/hokuyo-scip2.md, values
//! from the recorded P.1.05 trace): the command set, exact reply line counts, the MD/ME
//! acknowledgement and streaming sequence, and status codes for bad parameters.

use super::runner::{FakeDevice, Injector};
use crate::world::scene::Scene;
use rand::Rng;
use shared::scip2::{push_info_line, push_line, push_scan_data, ScanRequest, Status, LF};
use std::time::{Duration, Instant};

pub const DMIN_MM: u32 = 23;
pub const DMAX_MM: u32 = 60_000;
pub const AMIN: u16 = 0;
pub const AMAX: u16 = 1080;
pub const AFRT: u16 = 540;
pub const ARES: u32 = 1440;
pub const SCAN_RPM: u32 = 2400;
/// 2400 rpm.
pub const SCAN_PERIOD: Duration = Duration::from_millis(25);
/// Guaranteed range on the datasheet; beyond it the fake reports no return.
const MAX_RANGE_M: f64 = 30.0;
/// Error code sent for "no return" (any value ≤ DMIN is an error code).
const NO_RETURN: u32 = 1;
/// The longest input line kept; longer ones are garbage.
const LINE_LIMIT: usize = 256;

/// Which fixed answers the fake gives.
#[derive(Debug, Clone)]
pub struct Identity {
    pub serial: String,
}

impl Default for Identity {
    fn default() -> Self {
        Self {
            serial: "00903971".into(),
        }
    }
}

#[derive(Debug, Clone)]
struct Stream {
    request: ScanRequest,
    /// The echo without its last two characters (the count field) and with the `;` string
    /// kept aside.
    echo_head: String,
    echo_tail: String,
    /// Scans still to send; `None` = endless.
    remaining: Option<u8>,
    rotations: u32,
    next_rotation: Instant,
    /// When the last scan went out, to keep scans apart when the fake catches up.
    last_sent: Option<Instant>,
    /// The next scan's ranges and intensities, measured when the mirror passed the middle of
    /// the requested steps.
    measured: Option<Measured>,
}

/// One scan's values (mm) and intensities, clusters merged.
#[derive(Debug, Clone)]
struct Measured {
    ranges: Vec<u32>,
    intensities: Vec<u32>,
}

/// The fake sensor's state.
pub struct Utm30lx {
    scene: Box<dyn Scene>,
    identity: Identity,
    laser_on: bool,
    time_adjust: bool,
    /// Host instant at which the sensor's timer read `timer_base_ms`.
    timer_origin: Instant,
    timer_base_ms: u32,
    stream: Option<Stream>,
    reboot_armed: Option<Instant>,
    input: Vec<u8>,
    /// Scans sent (for tests and the standalone fake's log).
    pub scans_sent: u64,
}

impl Utm30lx {
    pub fn new(scene: Box<dyn Scene>, now: Instant) -> Self {
        Self {
            scene,
            identity: Identity::default(),
            laser_on: false,
            time_adjust: false,
            timer_origin: now,
            // The real trace's II TIME value, so clients see a sensor that has been up a while.
            timer_base_ms: 0x4991D0,
            stream: None,
            reboot_armed: None,
            input: Vec::new(),
            scans_sent: 0,
        }
    }

    /// Starts the sensor's timer at `ms`, e.g. just before the 24-bit wrap.
    pub fn with_timer(mut self, ms: u32, now: Instant) -> Self {
        self.timer_origin = now;
        self.timer_base_ms = ms & 0xFF_FFFF;
        self
    }

    pub fn set_scene(&mut self, scene: Box<dyn Scene>) {
        self.scene = scene;
    }

    /// The sensor's 24-bit millisecond timer.
    pub fn timer_ms(&self, now: Instant) -> u32 {
        let elapsed = now.saturating_duration_since(self.timer_origin).as_millis();
        ((u128::from(self.timer_base_ms) + elapsed) & 0xFF_FFFF) as u32
    }

    pub fn laser_on(&self) -> bool {
        self.laser_on
    }

    pub fn streaming(&self) -> bool {
        self.stream.is_some()
    }

    fn reset(&mut self, now: Instant) {
        self.laser_on = false;
        self.time_adjust = false;
        self.stream = None;
        self.timer_origin = now;
        self.timer_base_ms = 0;
    }

    /// One command line (without terminator).
    fn command(&mut self, line: &[u8], now: Instant, inj: &mut Injector, out: &mut Vec<u8>) {
        // Echo exactly as received, string part included.
        out.extend_from_slice(line);
        out.push(LF);
        let (cmd, tag) = match line.iter().position(|&b| b == b';') {
            Some(p) => (&line[..p], &line[p + 1..]),
            None => (line, &line[line.len()..]),
        };
        let status = |code: &[u8; 2], out: &mut Vec<u8>| {
            Status(*code).push_line(out);
            out.push(LF);
        };
        if tag.len() > 16 {
            return status(b"0G", out);
        }
        if !tag
            .iter()
            .all(|b| b.is_ascii_alphanumeric() || b" ._+@".contains(b))
        {
            return status(b"0H", out);
        }
        let reboot_armed = self.reboot_armed.take();
        if self.time_adjust && !matches!(cmd.get(..2), Some(b"TM" | b"QT" | b"RS" | b"RT")) {
            // Adjust mode refuses other commands (the exact code is not in our sources).
            return status(b"0E", out);
        }
        match cmd {
            b"SCIP2.0" => status(b"0E", out),
            b"VV" => {
                Status::OK.push_line(out);
                for (k, v) in [
                    ("VEND", "Hokuyo Automatic Co.,Ltd."),
                    ("PROD", "SOKUIKI Sensor TOP-URG UTM-30LX"),
                    ("FIRM", "P.1.05(17/Apr./2009)"),
                    ("PROT", "SCIP 2.0"),
                    ("SERI", self.identity.serial.as_str()),
                ] {
                    push_info_line(k, v, out);
                }
                out.push(LF);
            }
            b"PP" => {
                Status::OK.push_line(out);
                for (k, v) in [
                    ("MODL", "UTM-30LX(Hokuyo Automatic Co.,Ltd.)".to_owned()),
                    ("DMIN", DMIN_MM.to_string()),
                    ("DMAX", DMAX_MM.to_string()),
                    ("ARES", ARES.to_string()),
                    ("AMIN", AMIN.to_string()),
                    ("AMAX", AMAX.to_string()),
                    ("AFRT", AFRT.to_string()),
                    ("SCAN", SCAN_RPM.to_string()),
                ] {
                    push_info_line(k, &v, out);
                }
                out.push(LF);
            }
            b"II" => {
                Status::OK.push_line(out);
                let time = format!("{:06X}", self.timer_ms(now));
                for (k, v) in [
                    ("MODL", "UTM-30LX(Hokuyo Automatic Co.,Ltd.)"),
                    ("LASR", if self.laser_on { "ON" } else { "OFF" }),
                    ("SCSP", "Initial(2400[rpm])<-Default setting by user"),
                    ("MESM", "CLASSIC"),
                    ("SBPS", "USB Full Speed"),
                    ("TIME", time.as_str()),
                    ("STAT", "Sensor works well."),
                ] {
                    push_info_line(k, v, out);
                }
                out.push(LF);
            }
            b"BM" => {
                let code = if self.laser_on { b"02" } else { b"00" };
                self.laser_on = true;
                status(code, out);
            }
            b"QT" => {
                self.laser_on = false;
                self.stream = None;
                // Assumption: QT also ends time-adjust mode, so a client that died inside it
                // can still connect with the usual QT, PP handshake.
                self.time_adjust = false;
                status(b"00", out);
            }
            b"RS" => {
                self.reset(now);
                status(b"00", out);
            }
            b"RT" => {
                // Like RS but keeping motor speed and bit rate, which the fake does not vary.
                self.reset(now);
                status(b"00", out);
            }
            b"RB" => match reboot_armed {
                Some(t) if now.saturating_duration_since(t) <= Duration::from_secs(1) => {
                    self.reset(now);
                    status(b"00", out);
                }
                _ => {
                    self.reboot_armed = Some(now);
                    status(b"01", out);
                }
            },
            b"TM0" => {
                if self.time_adjust {
                    status(b"02", out);
                } else {
                    self.time_adjust = true;
                    self.laser_on = false;
                    self.stream = None;
                    status(b"00", out);
                }
            }
            b"TM1" => {
                if self.time_adjust {
                    Status::OK.push_line(out);
                    let mut t = Vec::with_capacity(4);
                    // A 24-bit value always fits four characters.
                    let _ = shared::scip2::encode_value(self.timer_ms(now), 4, &mut t);
                    push_line(&t, out);
                    out.push(LF);
                } else {
                    status(b"04", out);
                }
            }
            b"TM2" => {
                if self.time_adjust {
                    self.time_adjust = false;
                    status(b"00", out);
                } else {
                    status(b"03", out);
                }
            }
            [b'T', b'M', ..] => status(b"01", out),
            // USB model: no bit rate to change, no motor speed steps (the real one said 04).
            [b'S', b'S', ..] | [b'C', b'R', ..] => status(b"04", out),
            [b'G' | b'M', b'D' | b'S' | b'E', ..] => self.measure(line, cmd, now, inj, out),
            _ => status(b"0E", out),
        }
    }

    fn measure(
        &mut self,
        line: &[u8],
        cmd: &[u8],
        now: Instant,
        inj: &mut Injector,
        out: &mut Vec<u8>,
    ) {
        let request = match ScanRequest::parse(cmd, AMIN, AMAX) {
            Ok(r) => r,
            Err(code) => {
                code.push_line(out);
                out.push(LF);
                return;
            }
        };
        if !request.command.is_stream() {
            if !self.laser_on {
                Status(*b"10").push_line(out);
                out.push(LF);
                return;
            }
            Status::OK.push_line(out);
            // Measured now, stamped as the rotation in which the mirror passed the middle of
            // the steps now.
            let taken = now.checked_sub(middle_of_sweep(&request)).unwrap_or(now);
            let measured = self.sweep(&request, inj.rng());
            self.push_scan(&request, taken, &measured, inj, out);
            out.push(LF);
            return;
        }
        // Acknowledge now; scans follow on rotation boundaries.
        Status::OK.push_line(out);
        out.push(LF);
        self.laser_on = true;
        let text = String::from_utf8_lossy(line);
        let head_len = 2 + 13 - 2;
        self.stream = Some(Stream {
            echo_head: text[..head_len].to_owned(),
            echo_tail: text[cmd.len()..].to_owned(),
            remaining: (request.count > 0).then_some(request.count),
            request,
            rotations: 0,
            next_rotation: now + SCAN_PERIOD,
            last_sent: None,
            measured: None,
        });
    }

    /// One scan's values as the sensor reports them: each cluster's smallest valid value.
    fn sweep(&self, req: &ScanRequest, rng: &mut impl Rng) -> Measured {
        let cluster = u16::from(req.cluster.max(1));
        let short = matches!(req.command.encoding(), shared::scip2::ScanEncoding::Short);
        let mut ranges = Vec::with_capacity(req.steps());
        let mut intensities = Vec::with_capacity(req.steps());
        let mut step = req.start;
        while step <= req.end {
            // The smallest valid value of the cluster's steps, as the sensor merges them.
            let last = (step + cluster - 1).min(req.end);
            let mut best: Option<(u32, u32)> = None;
            for s in step..=last {
                let (r, i) = self.measure_step(s, rng);
                if r > DMIN_MM && best.is_none_or(|(b, _)| r < b) {
                    best = Some((r, i));
                }
            }
            let (r, i) = best.unwrap_or((NO_RETURN, 0));
            // GS/MS carry 12 bits: farther returns become the no-return code.
            ranges.push(if short && r > 4095 { NO_RETURN } else { r });
            intensities.push(i);
            step = last + 1;
        }
        Measured {
            ranges,
            intensities,
        }
    }

    /// The timestamp line and data blocks of one scan, stamped with the start of the rotation
    /// it was measured in.
    fn push_scan(
        &mut self,
        req: &ScanRequest,
        taken: Instant,
        measured: &Measured,
        inj: &mut Injector,
        out: &mut Vec<u8>,
    ) {
        let enc = req.command.encoding();
        let start = out.len();
        // Values were clamped to their encodings above, so this cannot fail.
        let _ = push_scan_data(
            self.timer_ms(taken),
            &measured.ranges,
            Some(&measured.intensities),
            enc,
            out,
        );
        if inj.bad_checksum() {
            // Damage the sum of the first data block (the line after the timestamp).
            if let Some(p) = out[start + 6..].iter().position(|&b| b == LF) {
                let sum_at = start + 6 + p - 1;
                out[sum_at] = if out[sum_at] == b'0' { b'1' } else { b'0' };
            }
        }
    }

    /// Range (mm) and intensity at one step, with UTM-30LX-like noise: the datasheet gives
    /// ±30 mm up to 10 m and ±50 mm up to 30 m, taken here as 3σ.
    fn measure_step(&self, step: u16, rng: &mut impl Rng) -> (u32, u32) {
        let angle = (f64::from(step) - f64::from(AFRT)) * std::f64::consts::TAU / f64::from(ARES);
        match self.scene.range(angle) {
            Some(r) if r <= MAX_RANGE_M => {
                let sigma = if r < 10.0 { 0.010 } else { 0.017 };
                let noisy = r + sigma * gaussian(rng);
                let mm = (noisy * 1000.0).round();
                if mm <= f64::from(DMIN_MM) {
                    // Too close to measure: an error code, not a distance.
                    return (2, 0);
                }
                // The trace shows about 1700–2400 next to a wall at 3.3 m.
                let intensity = 2000.0 * (3.3 / r.max(0.1)).sqrt() + 50.0 * gaussian(rng);
                (mm as u32, intensity.clamp(0.0, 262_143.0) as u32)
            }
            _ => (NO_RETURN, 0),
        }
    }

    /// Streams: one rotation every 25 ms, one scan every `interval + 1` rotations.
    fn stream_tick(&mut self, now: Instant, inj: &mut Injector, out: &mut Vec<u8>) {
        let Some(mut s) = self.stream.take() else {
            return;
        };
        // After a stall the sensor does not replay missed rotations.
        if now.saturating_duration_since(s.next_rotation) > SCAN_PERIOD * 4 {
            s.next_rotation = now;
            s.measured = None;
        }
        // The scan that goes out at the end of this rotation sees the world as it is when the
        // mirror passes the middle of its steps, which is what its stamp stands for.
        let sent_next = (s.rotations + 1) % (u32::from(s.request.interval) + 1) == 0;
        let middle = s.next_rotation - SCAN_PERIOD + middle_of_sweep(&s.request);
        if s.measured.is_none() && sent_next && now >= middle {
            s.measured = Some(self.sweep(&s.request, inj.rng()));
        }
        let mut keep = true;
        while keep && now >= s.next_rotation {
            // A real sensor's scans leave it 25 ms apart. A fake thread that fell behind sends
            // the scans it owes at most every half period rather than in one burst: hokuyolx
            // garbles two scans that reach it in one read (seen on a loaded machine).
            if s.last_sent.is_some_and(|t| now < t + SCAN_PERIOD / 2) {
                break;
            }
            s.next_rotation += SCAN_PERIOD;
            s.rotations += 1;
            if s.rotations % (u32::from(s.request.interval) + 1) != 0 {
                continue;
            }
            // Stamped with the rotation's own time, not the moment this thread got to it: a
            // real 2400 rpm sensor's stamps are 25 ms apart, where the fake's had host
            // scheduling jitter (hokuyolx's iter_dist showed a 30 ms step on a loaded machine).
            let taken = s.next_rotation - SCAN_PERIOD;
            let left = s.remaining.map(|n| n.saturating_sub(1));
            let echo_start = out.len();
            out.extend_from_slice(s.echo_head.as_bytes());
            out.extend_from_slice(format!("{:02}", left.unwrap_or(0)).as_bytes());
            out.extend_from_slice(s.echo_tail.as_bytes());
            out.push(LF);
            if inj.wrong_echo() {
                // The remaining-scans field is left alone: it changes legitimately.
                let head = echo_start..echo_start + s.echo_head.len();
                corrupt_echo(&mut out[head], inj.rng());
            }
            Status::SCAN_DATA.push_line(out);
            let req = s.request.clone();
            let measured = match s.measured.take() {
                Some(m) => m,
                None => self.sweep(&req, inj.rng()),
            };
            self.push_scan(&req, taken, &measured, inj, out);
            out.push(LF);
            self.scans_sent += 1;
            s.last_sent = Some(now);
            s.remaining = left;
            if left == Some(0) {
                keep = false;
                self.laser_on = false;
            }
        }
        if keep {
            self.stream = Some(s);
        }
    }
}

/// How long after a rotation starts the mirror passes the middle of `req`'s steps.
fn middle_of_sweep(req: &ScanRequest) -> Duration {
    Duration::from_micros(req.middle_offset_us(ARES, SCAN_RPM))
}

/// Replaces one character of an echo with a different, plausible one (a digit or capital), so
/// the reply looks well formed but answers something that was not asked.
fn corrupt_echo(echo: &mut [u8], rng: &mut impl Rng) {
    const CHARS: &[u8] = b"0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ";
    if echo.is_empty() {
        return;
    }
    let at = rng.random_range(0..echo.len());
    let mut k = rng.random_range(0..CHARS.len());
    if CHARS[k] == echo[at] {
        k = (k + 1) % CHARS.len();
    }
    echo[at] = CHARS[k];
}

/// A standard normal sample (Box–Muller).
fn gaussian(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

impl FakeDevice for Utm30lx {
    fn receive(&mut self, data: &[u8], now: Instant, inj: &mut Injector, out: &mut Vec<u8>) {
        for &b in data {
            if b == b'\n' || b == b'\r' {
                let line = std::mem::take(&mut self.input);
                // Empty lines (a bare LF, or the LF of CR LF) are ignored.
                if !line.is_empty() && line.iter().all(u8::is_ascii) {
                    let start = out.len();
                    self.command(&line, now, inj, out);
                    if inj.wrong_echo() {
                        let echo = start..start + line.len();
                        corrupt_echo(&mut out[echo], inj.rng());
                    }
                }
            } else if self.input.len() < LINE_LIMIT {
                self.input.push(b);
            }
        }
    }

    fn tick(&mut self, now: Instant, inj: &mut Injector, out: &mut Vec<u8>) {
        self.stream_tick(now, inj, out);
    }

    fn replugged(&mut self, _now: Instant) {
        self.input.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fakes::faults::Faults;
    use crate::world::scene::RectRoom;
    use shared::scip2::{parse_info, parse_scan_data, split_reply, Reply, ScanEncoding};

    fn fake() -> (Utm30lx, Injector, Instant) {
        let now = Instant::now();
        (
            Utm30lx::new(Box::new(RectRoom::default()), now),
            Injector::new(Faults::default(), 7),
            now,
        )
    }

    fn ask(dev: &mut Utm30lx, inj: &mut Injector, line: &str, now: Instant) -> Vec<u8> {
        let mut out = Vec::new();
        dev.receive(line.as_bytes(), now, inj, &mut out);
        out
    }

    /// Lines before the terminating blank one, as urg_library counts them.
    fn line_count(out: &[u8]) -> usize {
        assert!(out.ends_with(b"\n\n"));
        out.iter().filter(|&&b| b == LF).count() - 1
    }

    #[test]
    fn info_replies_have_the_exact_line_counts() {
        let (mut d, mut inj, now) = fake();
        let vv = ask(&mut d, &mut inj, "VV\n", now);
        assert_eq!(line_count(&vv), 7);
        let pp = ask(&mut d, &mut inj, "PP\r\n", now);
        assert_eq!(line_count(&pp), 10);
        let ii = ask(&mut d, &mut inj, "\nII\r", now);
        assert_eq!(line_count(&ii), 9);
        let (lines, _) = split_reply(&ii).unwrap();
        let info = parse_info(&Reply::parse(&lines).unwrap().data).unwrap();
        assert_eq!(info[6], ("STAT".into(), "Sensor works well.".into()));
        let (lines, _) = split_reply(&pp).unwrap();
        let pp = parse_info(&Reply::parse(&lines).unwrap().data).unwrap();
        assert!(pp.contains(&("DMIN".into(), "23".into())));
        assert!(pp.contains(&("AFRT".into(), "540".into())));
    }

    #[test]
    fn status_replies_match_the_trace() {
        let (mut d, mut inj, now) = fake();
        assert_eq!(ask(&mut d, &mut inj, "BM\n", now), b"BM\n00P\n\n");
        assert_eq!(ask(&mut d, &mut inj, "BM\n", now), b"BM\n02R\n\n");
        assert_eq!(ask(&mut d, &mut inj, "CR00\n", now), b"CR00\n04T\n\n");
        assert_eq!(
            ask(&mut d, &mut inj, "SS115200\n", now),
            b"SS115200\n04T\n\n"
        );
        assert_eq!(ask(&mut d, &mut inj, "QT\n", now), b"QT\n00P\n\n");
        assert!(ask(&mut d, &mut inj, "XY\n", now).starts_with(b"XY\n0E"));
        assert!(ask(&mut d, &mut inj, "GD0000108001\n", now).starts_with(b"GD0000108001\n10"));
        assert!(ask(&mut d, &mut inj, "MD0000108101000\n", now).starts_with(b"MD0000108101000\n04"));
        assert!(ask(&mut d, &mut inj, "VV;abcdefghijklmnopq\n", now)
            .starts_with(b"VV;abcdefghijklmnopq\n0G"));
        assert_eq!(
            ask(&mut d, &mut inj, "QT;hello\n", now),
            b"QT;hello\n00P\n\n"
        );
        assert!(ask(&mut d, &mut inj, "VV;a#b\n", now).starts_with(b"VV;a#b\n0H"));
    }

    #[test]
    fn time_adjust_mode() {
        let (mut d, mut inj, now) = fake();
        assert!(ask(&mut d, &mut inj, "TM1\n", now).starts_with(b"TM1\n04"));
        assert!(ask(&mut d, &mut inj, "TM2\n", now).starts_with(b"TM2\n03"));
        assert!(ask(&mut d, &mut inj, "TM0\n", now).starts_with(b"TM0\n00"));
        assert!(ask(&mut d, &mut inj, "TM0\n", now).starts_with(b"TM0\n02"));
        let t = ask(&mut d, &mut inj, "TM1\n", now + Duration::from_millis(100));
        let (lines, _) = split_reply(&t).unwrap();
        let r = Reply::parse(&lines).unwrap();
        assert_eq!(r.data.len(), 1);
        assert_eq!(r.data[0].len(), 5);
        let ms = shared::scip2::decode_value(&r.data[0][..4]).unwrap();
        assert_eq!(ms, 0x4991D0 + 100);
        assert!(ask(&mut d, &mut inj, "BM\n", now).starts_with(b"BM\n0E"));
        assert!(ask(&mut d, &mut inj, "TM2\n", now).starts_with(b"TM2\n00"));
        assert!(ask(&mut d, &mut inj, "RS\n", now).starts_with(b"RS\n00"));
        assert_eq!(d.timer_ms(now + Duration::from_millis(40)), 40);
    }

    #[test]
    fn stream_sequence_matches_the_trace() {
        let (mut d, mut inj, now) = fake();
        let ack = ask(&mut d, &mut inj, "ME0000108001101\n", now);
        assert_eq!(ack, b"ME0000108001101\n00P\n\n");
        let mut out = Vec::new();
        // Interval 1: the first rotation is skipped, the second carries the one scan.
        d.tick(now + SCAN_PERIOD, &mut inj, &mut out);
        assert!(out.is_empty());
        d.tick(now + SCAN_PERIOD * 2, &mut inj, &mut out);
        let (lines, used) = split_reply(&out).unwrap();
        assert_eq!(used, out.len());
        assert_eq!(lines[0], b"ME0000108001100");
        assert_eq!(lines[1], b"99b");
        // Timestamp, then 101 blocks of 64 and one of 22 characters.
        assert_eq!(lines.len(), 2 + 1 + 102);
        assert_eq!(lines[104].len(), 23);
        let scan = parse_scan_data(&lines[2..], ScanEncoding::DistanceIntensity).unwrap();
        assert_eq!(scan.ranges.len(), 1081);
        // Straight ahead (step 540) the default room's wall is 5 m away.
        assert!(
            (scan.ranges[540] as f64 - 5000.0).abs() < 60.0,
            "{}",
            scan.ranges[540]
        );
        assert!(!d.streaming() && !d.laser_on());
        out.clear();
        d.tick(now + SCAN_PERIOD * 10, &mut inj, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn endless_md_keeps_count_zero_until_qt() {
        let (mut d, mut inj, now) = fake();
        ask(&mut d, &mut inj, "MD0000108001000\n", now);
        let mut out = Vec::new();
        for k in 1..=4 {
            d.tick(now + SCAN_PERIOD * k, &mut inj, &mut out);
        }
        let mut rest = &out[..];
        let mut scans = 0;
        while let Some((lines, used)) = split_reply(rest) {
            assert_eq!(lines[0], b"MD0000108001000");
            // Timestamp + 50 blocks of 64 + one of 43.
            assert_eq!(lines.len(), 2 + 52);
            assert_eq!(lines[53].len(), 44);
            rest = &rest[used..];
            scans += 1;
        }
        assert_eq!(scans, 4);
        assert_eq!(ask(&mut d, &mut inj, "QT\n", now), b"QT\n00P\n\n");
        out.clear();
        d.tick(now + SCAN_PERIOD * 8, &mut inj, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn stream_stamps_follow_the_rotation_not_the_host() {
        let (mut d, mut inj, now) = fake();
        ask(&mut d, &mut inj, "MD0000108001000\n", now);
        // The fake's thread gets to the first rotation 9 ms late and to the second 1 ms late;
        // then it misses two rotations and gets going again 2 ms after the fifth.
        let ms = Duration::from_millis;
        let mut sent = Vec::new();
        for at in [25 + 9, 50 + 1, 125 + 2, 125 + 4, 125 + 15, 125 + 29] {
            let mut out = Vec::new();
            d.tick(now + ms(at), &mut inj, &mut out);
            let mut rest = &out[..];
            let mut stamps = Vec::new();
            while let Some((lines, used)) = split_reply(rest) {
                let scan = parse_scan_data(&lines[2..], ScanEncoding::Distance).unwrap();
                stamps.push(scan.timestamp - 0x4991D0);
                rest = &rest[used..];
            }
            sent.push(stamps);
        }
        // Stamped with the rotation times; the owed scans follow half a period apart.
        let want: [&[u32]; 6] = [&[25], &[50], &[75], &[], &[100], &[125]];
        assert_eq!(sent, want);
    }

    #[test]
    fn wrong_echoes_injected_into_replies_and_scans() {
        let (mut d, _, now) = fake();
        let mut inj = Injector::new(
            Faults {
                wrong_echo_rate: 1.0,
                ..Faults::default()
            },
            4,
        );
        let vv = ask(&mut d, &mut inj, "VV\n", now);
        let (lines, _) = split_reply(&vv).unwrap();
        let differing = |echo: &[u8], sent: &[u8]| {
            assert_eq!(echo.len(), sent.len());
            echo.iter().zip(sent).filter(|(a, b)| a != b).count()
        };
        assert_eq!(differing(lines[0], b"VV"), 1);
        // The rest of the reply is intact.
        assert_eq!(lines.len(), 7);
        assert!(parse_info(&Reply::parse(&lines).unwrap().data).is_ok());
        ask(&mut d, &mut inj, "MD0000108001000\n", now);
        let mut out = Vec::new();
        for k in 1..=5 {
            d.tick(now + SCAN_PERIOD * k, &mut inj, &mut out);
        }
        let mut rest = &out[..];
        let mut scans = 0;
        while let Some((lines, used)) = split_reply(rest) {
            assert_eq!(differing(&lines[0][..13], b"MD00001080010"), 1);
            assert_eq!(&lines[0][13..], b"00");
            assert!(parse_scan_data(&lines[2..], ScanEncoding::Distance).is_ok());
            rest = &rest[used..];
            scans += 1;
        }
        assert_eq!(scans, 5);
    }

    #[test]
    fn gd_with_cluster_and_bad_sums_injected() {
        let (mut d, mut inj, now) = fake();
        ask(&mut d, &mut inj, "BM\n", now);
        let out = ask(&mut d, &mut inj, "GD0000108003\n", now);
        let (lines, _) = split_reply(&out).unwrap();
        let r = Reply::parse(&lines).unwrap();
        assert_eq!(r.status, Status::OK);
        let scan = parse_scan_data(&r.data, ScanEncoding::Distance).unwrap();
        assert_eq!(scan.ranges.len(), 361);
        let mut bad = Injector::new(
            Faults {
                bad_checksum_rate: 1.0,
                ..Faults::default()
            },
            1,
        );
        let out = ask(&mut d, &mut bad, "GD0000108001\n", now);
        let (lines, _) = split_reply(&out).unwrap();
        let r = Reply::parse(&lines).unwrap();
        assert!(parse_scan_data(&r.data, ScanEncoding::Distance).is_err());
    }
}
