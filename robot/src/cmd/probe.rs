//! `robot probe lidar|motor`: connect to one device, print its identity and a few readings, and
//! fail with a clear message when it does not answer properly. For the real robot and the fakes.

use crate::devices::odometry::WheelGeometry;
use crate::devices::roboclaw::{MotorConfig, RoboClaw};
use crate::devices::scip2::{LidarConfig, Utm30lx};
use crate::devices::{Battery, Lidar, WheelDrive};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use std::time::Instant;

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
    },
}

pub fn run(args: Args) -> Result<()> {
    match args.device {
        Device::Lidar {
            port,
            scans,
            intensities,
        } => probe_lidar(port, scans, intensities),
        Device::Motor {
            port,
            address,
            wheel_radius_m,
            wheel_base_m,
            counts_per_rev,
        } => {
            let geometry = WheelGeometry {
                wheel_radius_m,
                wheel_base_m,
                counts_per_rev,
            };
            probe_motor(port, address, geometry)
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
