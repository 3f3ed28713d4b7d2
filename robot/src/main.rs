//! The `robot` command: store-map tools and the tour planner (later: probes, the control loop).

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "robot",
    version,
    about = "Shelf-scanning robot: map tools, tour planner"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Store-map tools.
    Map {
        #[command(subcommand)]
        command: MapCommand,
    },
    /// Plan the tour that photographs every shelf side: map → shelves → segments → optimal tour.
    Plan(robot::cmd::plan::Args),
    /// Solve a TSPLIB instance (ATSP or TSP) and report the tour length and its lower bound.
    Solve(robot::cmd::solve::Args),
    /// Connect to a device (laser or motor controller), print its identity and a few readings.
    Probe(robot::cmd::probe::Args),
    /// Drive a tour on the laser and motor controller: localize, follow, avoid; record the run.
    Drive(Box<robot::cmd::drive::Args>),
    /// Localize offline: run AMCL over a CARMEN log on a map and write the pose at every scan.
    Localize(robot::cmd::localize::Args),
    /// Inspect a run log: summary, integrity check and salvage, MCAP export.
    Log {
        #[command(subcommand)]
        command: robot::cmd::log::Command,
    },
    /// Rerun a run log's control inputs through the control step and check its outputs match.
    Replay(robot::cmd::replay::Args),
    /// The robot's service: wait for the store's tour window, self-check, tour, upload, report.
    Run(robot::cmd::run::Args),
    /// Upload finished run-log segments to the dock (resumable; deletes them after its receipt).
    Upload(robot::cmd::upload::Args),
}

#[derive(Subcommand)]
enum MapCommand {
    /// Write a synthetic drugstore map (ROS PGM + YAML) and its ground-truth shelves.
    Synth(robot::cmd::synth::Args),
    /// Ray-cast a ROS map from a CARMEN log's scans at the poses their lines carry.
    FromLog(robot::cmd::map_from_log::Args),
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Map {
            command: MapCommand::Synth(a),
        } => robot::cmd::synth::run(a),
        Command::Map {
            command: MapCommand::FromLog(a),
        } => robot::cmd::map_from_log::run(a),
        Command::Plan(a) => robot::cmd::plan::run(a),
        Command::Solve(a) => robot::cmd::solve::run(a),
        Command::Probe(a) => robot::cmd::probe::run(a),
        Command::Drive(a) => robot::cmd::drive::run(*a),
        Command::Localize(a) => robot::cmd::localize::run(a),
        Command::Log { command } => robot::cmd::log::run(command),
        Command::Replay(a) => robot::cmd::replay::run(a),
        Command::Run(a) => robot::cmd::run::run(a),
        Command::Upload(a) => robot::cmd::upload::run(a),
    }
}
