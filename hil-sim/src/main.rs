//! `hil-sim`: run one fake device on a pseudo-terminal until Ctrl-C/SIGTERM, so the real robot
//! binary (or a third-party client) can be pointed at its link.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use hil_sim::fakes::faults::{Fault, Faults};
use hil_sim::fakes::pty::Pty;
use hil_sim::fakes::roboclaw::{RoboClaw, RoboClawModel};
use hil_sim::fakes::runner::run;
use hil_sim::fakes::utm30lx::Utm30lx;
use hil_sim::world::scene::RectRoom;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "hil-sim",
    version,
    about = "Fake robot devices on pseudo-terminals"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// A fake Hokuyo UTM-30LX (SCIP 2.0) scanning an 8 m × 5 m room.
    Lidar(DeviceArgs),
    /// A fake RoboClaw motor controller (packet serial, address 0x80).
    Motor(DeviceArgs),
}

#[derive(clap::Args)]
struct DeviceArgs {
    /// Symlink to create for the device, e.g. /tmp/hil/lidar.
    #[arg(long)]
    link: PathBuf,
    /// Fault to inject (repeatable): latency=MS, drop=P, corrupt=P, badsum=P, echo=P (wrong
    /// SCIP echo), stall=PERIOD_MS/LEN_MS, vanish=PERIOD_MS/LEN_MS.
    #[arg(long = "fault")]
    faults: Vec<Fault>,
    /// Seed for the sensor noise and the fault injector.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("cannot install the signal handler")?;
    }
    let (name, args) = match &cli.command {
        Command::Lidar(a) => ("lidar", a),
        Command::Motor(a) => ("motor", a),
    };
    let faults: Faults = args.faults.iter().copied().collect();
    let pty = Pty::create(&args.link)
        .with_context(|| format!("cannot create the {name} pty at {}", args.link.display()))?;
    eprintln!(
        "hil-sim: fake {name} on {} linked at {} (faults: {faults:?}); Ctrl-C stops",
        pty.slave_path().display(),
        args.link.display()
    );
    let (link, seed) = (args.link.clone(), args.seed);
    let result = match &cli.command {
        Command::Lidar(_) => {
            let dev = Mutex::new(Utm30lx::new(Box::new(RectRoom::default()), Instant::now()));
            run(&dev, pty, link, faults, seed, &stop)
        }
        Command::Motor(_) => {
            let dev = Mutex::new(RoboClaw::new(RoboClawModel::default(), Instant::now()));
            run(&dev, pty, link, faults, seed, &stop)
        }
    };
    result.with_context(|| format!("fake {name} failed"))?;
    eprintln!("hil-sim: stopped, removed {}", args.link.display());
    Ok(())
}
