//! `robot probe lidar|motor`: connect to one device, print its identity and a few readings, and
//! fail with a clear message when it does not answer properly. For the real robot and the fakes.

use crate::devices::odometry::WheelGeometry;
use crate::devices::roboclaw::{MotorConfig, RoboClaw};
use crate::devices::scip2::{LidarConfig, Utm30lx};
use crate::devices::{Battery, Lidar, WheelDrive};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub device: Device,
}

#[derive(clap::Subcommand)]
pub enum Device {
    /// A Hokuyo UTM-30LX (SCIP 2.0): VV/PP/II, then a few streamed scans.
    Lidar {
        /// Serial device, e.g. /dev/ttyACM0 or a hil-sim link.
        #[arg(long)]
        port: PathBuf,
        /// Scans to read.
        #[arg(long, default_value_t = 5)]
        scans: usize,
        /// Stream with intensities (ME).
        #[arg(long)]
        intensities: bool,
        /// Instead of a few scans, hold the stream this many seconds through whatever the
        /// device does (stalls, disconnects), then print what was received and recovered.
        #[arg(long)]
        soak: Option<f64>,
    },
    /// A RoboClaw (packet serial): version, battery, encoders, speeds, status.
    Motor {
        #[arg(long)]
        port: PathBuf,
        /// Packet-serial address (128–135).
        #[arg(long, default_value_t = 0x80)]
        address: u8,
        #[arg(long, default_value_t = 0.1)]
        wheel_radius_m: f64,
        #[arg(long, default_value_t = 0.5)]
        wheel_base_m: f64,
        #[arg(long, default_value_t = 2000.0)]
        counts_per_rev: f64,
        /// Also run a 40 Hz command/odometry exchange (slow forward) for this many seconds,
        /// through whatever the device does, then print what was exchanged and recovered.
        #[arg(long)]
        soak: Option<f64>,
    },
}

pub fn run(args: Args) -> Result<()> {
    match args.device {
        Device::Lidar {
            port,
            scans,
            intensities,
            soak,
        } => match soak {
            Some(seconds) => soak_lidar(port, intensities, seconds),
            None => probe_lidar(port, scans, intensities),
        },
        Device::Motor {
            port,
            address,
            wheel_radius_m,
            wheel_base_m,
            counts_per_rev,
            soak,
        } => {
            let geometry = WheelGeometry {
                wheel_radius_m,
                wheel_base_m,
                counts_per_rev,
            };
            probe_motor(port.clone(), address, geometry)?;
            match soak {
                Some(seconds) => soak_motor(port, address, geometry, seconds),
                None => Ok(()),
            }
        }
    }
}

fn probe_lidar(port: PathBuf, scans: usize, intensities: bool) -> Result<()> {
    let mut config = LidarConfig::new(&port);
    config.intensities = intensities;
    let mut lidar = Utm30lx::new(config);
    lidar
        .connect()
        .with_context(|| format!("laser at {} did not answer properly", port.display()))?;
    if let Some(info) = lidar.info() {
        for (k, v) in info
            .version
            .iter()
            .chain(&info.parameters)
            .chain(&info.state)
        {
            println!("{k}: {v}");
        }
    }
    let mut first: Option<Instant> = None;
    for n in 0..scans {
        let scan = lidar
            .next_scan()
            .with_context(|| format!("scan {} from {} failed", n + 1, port.display()))?;
        first.get_or_insert_with(Instant::now);
        let valid: Vec<f64> = scan.valid_beams().map(|b| b.range_m).collect();
        if valid.is_empty() {
            bail!("scan {} has no valid beam", n + 1);
        }
        let ahead = scan
            .beams
            .iter()
            .min_by(|a, b| a.angle_rad.abs().total_cmp(&b.angle_rad.abs()))
            .filter(|b| b.valid)
            .map_or("invalid".to_owned(), |b| format!("{:.3} m", b.range_m));
        println!(
            "scan {}: t={} ms, {} beams, {} valid, range {:.3}–{:.3} m, ahead {ahead}",
            n + 1,
            scan.sensor_ms,
            scan.beams.len(),
            valid.len(),
            valid.iter().copied().fold(f64::INFINITY, f64::min),
            valid.iter().copied().fold(0.0, f64::max),
        );
    }
    if let Some(t0) = first.filter(|_| scans > 1) {
        let rate = (scans - 1) as f64 / t0.elapsed().as_secs_f64();
        println!("rate: {rate:.1} Hz");
    }
    let h = lidar.health();
    println!(
        "health: {} scans, {} stalls, {} reconnects, {} bad replies",
        h.scans, h.stalls, h.reconnects, h.wire.bad_replies
    );
    lidar.shutdown().context("stopping the stream")?;
    Ok(())
}

/// Holds the scan stream for `seconds`, letting the driver recover from every fault.
fn soak_lidar(port: PathBuf, intensities: bool, seconds: f64) -> Result<()> {
    let mut config = LidarConfig::new(&port);
    config.intensities = intensities;
    let mut lidar = Utm30lx::new(config);
    let t0 = Instant::now();
    let (mut scans, mut errors) = (0u64, 0u64);
    let mut last = Instant::now();
    let mut worst_gap = Duration::ZERO;
    while t0.elapsed().as_secs_f64() < seconds {
        match lidar.next_scan() {
            Ok(_) => {
                scans += 1;
                worst_gap = worst_gap.max(last.elapsed());
                last = Instant::now();
            }
            Err(e) => {
                errors += 1;
                eprintln!("{:>7.2} s: {e}", t0.elapsed().as_secs_f64());
            }
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    let h = lidar.health();
    println!(
        "soak: {secs:.1} s, {scans} scans ({:.1} Hz), worst gap {:.3} s, {errors} errors reported, \
         {} stalls, {} reconnects, {} failed connects, {} bad replies",
        scans as f64 / secs,
        worst_gap.as_secs_f64(),
        h.stalls,
        h.reconnects,
        h.failed_connects,
        h.wire.bad_replies
    );
    lidar.shutdown().context("stopping the stream")?;
    if scans == 0 {
        bail!("no scan in {secs:.1} s from {}", port.display());
    }
    Ok(())
}

/// A 40 Hz loop of speed command + encoder read for `seconds`, as the control loop will run it.
fn soak_motor(port: PathBuf, address: u8, geometry: WheelGeometry, seconds: f64) -> Result<()> {
    let mut config = MotorConfig::new(&port, geometry);
    config.address = address;
    let mut m = RoboClaw::new(config);
    let period = Duration::from_millis(25);
    let t0 = Instant::now();
    let (mut cycles, mut ok, mut errors) = (0u64, 0u64, 0u64);
    let mut last_ok = Instant::now();
    let mut worst_gap = Duration::ZERO;
    let speeds = crate::devices::WheelSpeeds {
        left_mps: 0.3,
        right_mps: 0.3,
    };
    while t0.elapsed().as_secs_f64() < seconds {
        let due = t0 + period * (cycles as u32 + 1);
        cycles += 1;
        let step = m.set_wheel_speeds(speeds).and_then(|()| m.read_encoders());
        match step {
            Ok(_) => {
                ok += 1;
                worst_gap = worst_gap.max(last_ok.elapsed());
                last_ok = Instant::now();
            }
            Err(_) => errors += 1,
        }
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    let stopped = m.stop();
    let secs = t0.elapsed().as_secs_f64();
    let h = m.health();
    println!(
        "soak: {secs:.1} s, {cycles} cycles ({:.1} Hz), {ok} ok, {errors} failed, worst gap {:.3} s, \
         {} reconnects, {} lost, {} bad-CRC replies, {} timeouts",
        cycles as f64 / secs,
        worst_gap.as_secs_f64(),
        h.reconnects,
        h.lost,
        h.wire.bad_replies,
        h.wire.timeouts
    );
    stopped.context("stopping the wheels")?;
    if ok == 0 {
        bail!(
            "no successful exchange in {secs:.1} s with {}",
            port.display()
        );
    }
    Ok(())
}

fn probe_motor(port: PathBuf, address: u8, geometry: WheelGeometry) -> Result<()> {
    if !(0x80..=0x87).contains(&address) {
        bail!("address {address} is not a packet-serial address (128–135)");
    }
    let mut config = MotorConfig::new(&port, geometry);
    config.address = address;
    let mut m = RoboClaw::new(config);
    let context = || {
        format!(
            "motor controller at {} did not answer properly",
            port.display()
        )
    };
    m.connect().with_context(context)?;
    println!("version: {}", m.version().unwrap_or_default().trim_end());
    println!("battery: {:.1} V", m.battery_volts().with_context(context)?);
    let e = m.read_encoders().with_context(context)?;
    println!("encoders: left {} right {}", e.left, e.right);
    let s = m.read_wheel_speeds().with_context(context)?;
    println!(
        "speeds: left {:.3} m/s right {:.3} m/s",
        s.left_mps, s.right_mps
    );
    println!("status: 0x{:08x}", m.status_flags().with_context(context)?);
    Ok(())
}
