//! `robot replay LOG`: rerun the logged control inputs and check the outputs match exactly.

use crate::runlog::header::map_hash;
use crate::runlog::replay::{read_header, replay};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The run's log directory (`OUT/log`).
    pub log: PathBuf,
    /// The store map (ROS YAML); default: the path the header names.
    #[arg(long)]
    pub map: Option<PathBuf>,
}

pub fn run(args: Args) -> Result<()> {
    let header = read_header(&args.log)?;
    let map_path = args
        .map
        .clone()
        .unwrap_or_else(|| PathBuf::from(&header.replay.map_path));
    let map = shared::map_io::load_ros_map(&map_path)
        .with_context(|| format!("the run's map {}", map_path.display()))?;
    let hash = map_hash(&map_path, &map.image_path)?;
    if hash != header.map_hash {
        bail!(
            "{} is not the run's map (sha256 {hash}, the log has {})",
            map_path.display(),
            header.map_hash
        );
    }
    let report = replay(&args.log, &map.grid)?;
    for p in &report.problems {
        eprintln!("robot replay: note: {p}");
    }
    println!(
        "reproduced: {} cycles, {} outputs identical",
        report.cycles, report.outputs_compared
    );
    let ms = |ns: u64| ns as f64 * 1e-6;
    for (title, list) in [
        ("slowest on the robot", &report.slowest_logged),
        ("slowest in this replay", &report.slowest_replayed),
    ] {
        println!("{title}:");
        for c in list {
            let logged = c
                .logged_ns
                .map_or("(not logged)".to_owned(), |ns| format!("{:8.3} ms", ms(ns)));
            println!(
                "  cycle {:>7}  t = {:9.3} s  robot {logged}  replay {:8.3} ms",
                c.cycle,
                ms(c.now_ns) * 1e-3,
                ms(c.replayed_ns)
            );
        }
    }
    Ok(())
}
