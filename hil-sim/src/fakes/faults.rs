//! Fault injection for the fakes, selectable per device: what a real link and device do wrong
//! and a pseudo-terminal does not (latency, lost and damaged bytes, bad sums/CRCs, wrong
//! echoes, stalls, unplugging).

use rand::Rng;
use std::str::FromStr;
use std::time::Duration;

/// A recurring window: `length` out of every `period`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    pub period: Duration,
    pub length: Duration,
}

impl Window {
    /// Whether `elapsed` (since the fake started) falls in the window at the end of a period.
    pub fn active(&self, elapsed: Duration) -> bool {
        if self.period.is_zero() {
            return false;
        }
        let phase = elapsed.as_nanos() % self.period.as_nanos();
        phase >= self.period.saturating_sub(self.length).as_nanos()
    }
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct Faults {
    /// Delay added to every reply.
    pub latency: Duration,
    /// Probability that an output byte is lost.
    pub drop_rate: f64,
    /// Probability that an output byte has a bit flipped.
    pub corrupt_rate: f64,
    /// Probability that a reply or scan is sent with a wrong sum (SCIP) or CRC (RoboClaw).
    pub bad_checksum_rate: f64,
    /// Probability that a SCIP reply or scan comes back with a wrong echo line (doc: "the fake
    /// should inject ... wrong echoes"); packet serial has no echo, so the RoboClaw ignores it.
    pub wrong_echo_rate: f64,
    /// The device goes silent: no reading, no answers, no streamed scans.
    pub stall: Option<Window>,
    /// The device disappears (pty closed, link removed) and comes back as a new pty.
    pub vanish: Option<Window>,
}

impl Faults {
    /// Applies the byte-level faults to outgoing bytes.
    pub fn mangle(&self, data: &mut Vec<u8>, rng: &mut impl Rng) {
        if self.drop_rate <= 0.0 && self.corrupt_rate <= 0.0 {
            return;
        }
        data.retain(|_| self.drop_rate <= 0.0 || !rng.random_bool(self.drop_rate.min(1.0)));
        if self.corrupt_rate > 0.0 {
            for b in data.iter_mut() {
                if rng.random_bool(self.corrupt_rate.min(1.0)) {
                    *b ^= 1 << rng.random_range(0..8);
                }
            }
        }
    }

    /// Whether this reply should carry a wrong checksum.
    pub fn bad_checksum(&self, rng: &mut impl Rng) -> bool {
        self.bad_checksum_rate > 0.0 && rng.random_bool(self.bad_checksum_rate.min(1.0))
    }

    /// Whether this reply should carry a wrong echo.
    pub fn wrong_echo(&self, rng: &mut impl Rng) -> bool {
        self.wrong_echo_rate > 0.0 && rng.random_bool(self.wrong_echo_rate.min(1.0))
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
#[error("bad fault {0:?}: expected latency=MS, drop=P, corrupt=P, badsum=P, echo=P, stall=PERIOD_MS/LEN_MS or vanish=PERIOD_MS/LEN_MS")]
pub struct FaultParseError(String);

/// One `--fault` option, e.g. `drop=0.001` or `vanish=3000/500`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    Latency(Duration),
    Drop(f64),
    Corrupt(f64),
    BadChecksum(f64),
    WrongEcho(f64),
    Stall(Window),
    Vanish(Window),
}

impl FromStr for Fault {
    type Err = FaultParseError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let err = || FaultParseError(s.to_owned());
        let (key, value) = s.split_once('=').ok_or_else(err)?;
        let prob = || -> Result<f64, FaultParseError> {
            let p: f64 = value.parse().map_err(|_| err())?;
            (0.0..=1.0).contains(&p).then_some(p).ok_or_else(err)
        };
        let ms = |v: &str| {
            v.parse::<u64>()
                .map(Duration::from_millis)
                .map_err(|_| err())
        };
        let window = || -> Result<Window, FaultParseError> {
            let (p, l) = value.split_once('/').ok_or_else(err)?;
            let w = Window {
                period: ms(p)?,
                length: ms(l)?,
            };
            (w.length < w.period).then_some(w).ok_or_else(err)
        };
        Ok(match key {
            "latency" => Self::Latency(ms(value)?),
            "drop" => Self::Drop(prob()?),
            "corrupt" => Self::Corrupt(prob()?),
            "badsum" | "badcrc" => Self::BadChecksum(prob()?),
            "echo" => Self::WrongEcho(prob()?),
            "stall" => Self::Stall(window()?),
            "vanish" => Self::Vanish(window()?),
            _ => return Err(err()),
        })
    }
}

impl FromIterator<Fault> for Faults {
    fn from_iter<I: IntoIterator<Item = Fault>>(iter: I) -> Self {
        let mut f = Self::default();
        for fault in iter {
            match fault {
                Fault::Latency(d) => f.latency = d,
                Fault::Drop(p) => f.drop_rate = p,
                Fault::Corrupt(p) => f.corrupt_rate = p,
                Fault::BadChecksum(p) => f.bad_checksum_rate = p,
                Fault::WrongEcho(p) => f.wrong_echo_rate = p,
                Fault::Stall(w) => f.stall = Some(w),
                Fault::Vanish(w) => f.vanish = Some(w),
            }
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn parses_fault_options() {
        let faults: Faults = ["latency=5", "drop=0.01", "echo=0.2", "vanish=3000/500"]
            .iter()
            .map(|s| s.parse::<Fault>().unwrap())
            .collect();
        assert_eq!(faults.latency, Duration::from_millis(5));
        assert_eq!(faults.drop_rate, 0.01);
        assert_eq!(faults.wrong_echo_rate, 0.2);
        assert_eq!(
            faults.vanish,
            Some(Window {
                period: Duration::from_secs(3),
                length: Duration::from_millis(500)
            })
        );
        assert!("drop=2".parse::<Fault>().is_err());
        assert!("echo=-0.1".parse::<Fault>().is_err());
        assert!("stall=100/200".parse::<Fault>().is_err());
        assert!("noise=1".parse::<Fault>().is_err());
    }

    #[test]
    fn windows_and_mangling() {
        let w = Window {
            period: Duration::from_millis(100),
            length: Duration::from_millis(20),
        };
        assert!(!w.active(Duration::from_millis(50)));
        assert!(w.active(Duration::from_millis(85)));
        assert!(w.active(Duration::from_millis(185)));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let f = Faults {
            drop_rate: 0.5,
            ..Faults::default()
        };
        let mut data = vec![7u8; 1000];
        f.mangle(&mut data, &mut rng);
        assert!((350..650).contains(&data.len()), "{}", data.len());
        let f = Faults {
            corrupt_rate: 1.0,
            ..Faults::default()
        };
        let mut data = vec![7u8; 100];
        f.mangle(&mut data, &mut rng);
        assert!(data.iter().all(|&b| b != 7 && (b ^ 7).count_ones() == 1));
    }
}
