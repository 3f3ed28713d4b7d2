//! The Hokuyo UTM-30LX over SCIP 2.0: a [`client::ScipClient`] session, and [`Utm30lx`], which
//! keeps a scan stream going across stalls and lost devices.

pub mod client;
pub mod clock;

use super::backoff::Backoff;
use super::port::SerialLink;
use super::{Lidar, LidarError, Scan};
use client::{ScipClient, ScipStats, SensorInfo, SensorParams, SCIP_TIMEOUT};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// How to reach and run the laser; from the robot's configuration.
#[derive(Debug, Clone)]
pub struct LidarConfig {
    pub port: PathBuf,
    /// Ignored by CDC-ACM devices and ptys; hosts still set 115200.
    pub baud: u32,
    /// Stream with ME (distances and intensities) instead of MD.
    pub intensities: bool,
    /// TM1 round trips for the clock offset estimate at connect.
    pub clock_rounds: usize,
    /// The longest gap between scans before the stream counts as stalled.
    pub scan_timeout: Duration,
}

impl LidarConfig {
    pub fn new(port: impl Into<PathBuf>) -> Self {
        Self {
            port: port.into(),
            baud: 115_200,
            intensities: false,
            clock_rounds: 5,
            scan_timeout: SCIP_TIMEOUT,
        }
    }
}

/// Counters over the driver's lifetime, for logs and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LidarHealth {
    pub scans: u64,
    pub stalls: u64,
    /// Successful connects after the first.
    pub reconnects: u64,
    pub failed_connects: u64,
    pub wire: ScipStats,
}

/// A UTM-30LX streaming scans, reconnecting with backoff whenever the stream breaks.
pub struct Utm30lx {
    config: LidarConfig,
    session: Option<ScipClient<SerialLink>>,
    backoff: Backoff,
    health: LidarHealth,
    info: Option<SensorInfo>,
    connects: u64,
}

impl Utm30lx {
    pub fn new(config: LidarConfig) -> Self {
        Self {
            config,
            session: None,
            backoff: Backoff::default(),
            health: LidarHealth::default(),
            info: None,
            connects: 0,
        }
    }

    /// Opens the port, runs the handshake, reads VV/PP/II, syncs the clock, starts the stream.
    pub fn connect(&mut self) -> Result<(), LidarError> {
        self.end_session();
        let link = SerialLink::open(&self.config.port, self.config.baud)?;
        let mut session = ScipClient::new(link);
        let result = (|| {
            let params = session.handshake()?;
            let info = session.sensor_info()?;
            session.sync_clock(self.config.clock_rounds)?;
            session.start_stream(params.amin, params.amax, self.config.intensities)?;
            Ok(info)
        })();
        match result {
            Ok(info) => {
                self.info = Some(info);
                self.session = Some(session);
                self.backoff.succeeded();
                if self.connects > 0 {
                    self.health.reconnects += 1;
                }
                self.connects += 1;
                Ok(())
            }
            Err(e) => {
                add_stats(&mut self.health.wire, session.stats);
                Err(e)
            }
        }
    }

    /// VV/PP/II of the last connect.
    pub fn info(&self) -> Option<&SensorInfo> {
        self.info.as_ref()
    }

    pub fn params(&self) -> Option<SensorParams> {
        self.session.as_ref().and_then(|s| s.params())
    }

    pub fn health(&self) -> LidarHealth {
        let mut h = self.health;
        if let Some(s) = &self.session {
            add_stats(&mut h.wire, s.stats);
        }
        h
    }

    /// Stops the stream and closes the port.
    pub fn shutdown(&mut self) -> Result<(), LidarError> {
        let result = match self.session.as_mut() {
            Some(s) => s.stop(),
            None => Ok(()),
        };
        self.end_session();
        result
    }

    fn end_session(&mut self) {
        if let Some(s) = self.session.take() {
            add_stats(&mut self.health.wire, s.stats);
        }
    }
}

fn add_stats(total: &mut ScipStats, s: ScipStats) {
    total.bad_replies += s.bad_replies;
    total.stray_replies += s.stray_replies;
    total.garbage_bytes += s.garbage_bytes;
}

impl Lidar for Utm30lx {
    /// Blocks for at most the backoff delay (≤ 1 s) plus one connect, or the scan timeout.
    fn next_scan(&mut self) -> Result<Scan, LidarError> {
        if self.session.is_none() {
            std::thread::sleep(self.backoff.wait(Instant::now()));
            if let Err(e) = self.connect() {
                self.health.failed_connects += 1;
                self.backoff.failed(Instant::now());
                return Err(e);
            }
        }
        let Some(session) = self.session.as_mut() else {
            return Err(LidarError::Disconnected(self.backoff.wait(Instant::now())));
        };
        match session.next_scan(self.config.scan_timeout) {
            Ok(scan) => {
                self.health.scans += 1;
                Ok(scan)
            }
            Err(e) => {
                if matches!(e, LidarError::Stalled(_)) {
                    self.health.stalls += 1;
                }
                // Whatever broke, a fresh session (reopen, QT, PP, MD) is the way back.
                self.end_session();
                Err(e)
            }
        }
    }
}

impl Drop for Utm30lx {
    fn drop(&mut self) {
        // Best effort: leave the laser off; the device may already be gone.
        let _ = self.shutdown();
    }
}
