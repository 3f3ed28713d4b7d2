//! `robot map synth`: write a synthetic drugstore map and its ground truth.

use crate::synth::{generate, SynthParams};
use anyhow::{Context, Result};
use std::path::PathBuf;

/// Command-line arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output folder: store.pgm, store.yaml (ROS map_server) and ground_truth.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Seed for the layout; the same seed gives byte-identical files.
    #[arg(long, default_value_t = SynthParams::default().seed)]
    pub seed: u64,
    /// Aisles running front to back (gondola columns = aisles − 1).
    #[arg(long, default_value_t = SynthParams::default().aisles)]
    pub aisles: usize,
    /// Outer size of the building in metres, WIDTHxHEIGHT (the door is in a WIDTH-long wall).
    #[arg(long, default_value = "30x20", value_parser = parse_size)]
    pub size: (f64, f64),
    /// Draw like a lidar SLAM map: outlined shelves, speckle, ragged walls.
    #[arg(long)]
    pub slam: bool,
    /// Metres per cell.
    #[arg(long, default_value_t = SynthParams::default().resolution)]
    pub resolution: f64,
}

fn parse_size(s: &str) -> Result<(f64, f64), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{s}` is not WIDTHxHEIGHT in metres, e.g. 30x20"))?;
    let num = |t: &str| {
        t.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("`{t}` in `{s}` is not a number of metres"))
    };
    Ok((num(w)?, num(h)?))
}

/// Runs the command.
pub fn run(args: Args) -> Result<()> {
    let params = SynthParams {
        seed: args.seed,
        aisles: args.aisles,
        width_m: args.size.0,
        height_m: args.size.1,
        resolution: args.resolution,
        slam_artefacts: args.slam,
    };
    let store = generate(&params)?;
    let yaml = shared::map_io::save_ros_map(&store.grid, &args.out, "store")?;
    let truth_path = args.out.join("ground_truth.json");
    let mut json = serde_json::to_string_pretty(&store.truth)?;
    json.push('\n');
    std::fs::write(&truth_path, json)
        .with_context(|| format!("{}: cannot write", truth_path.display()))?;
    let t = &store.truth;
    println!(
        "{}: {} x {} cells at {} m; {} shelves, {} pillars; dock at ({:.2}, {:.2})",
        yaml.display(),
        store.grid.width(),
        store.grid.height(),
        t.resolution,
        t.shelves.len(),
        t.pillars.len(),
        t.dock.x,
        t.dock.y
    );
    println!("{}", truth_path.display());
    Ok(())
}
