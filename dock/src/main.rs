//! The `dock` command: the docking-station service's tools.

use anyhow::Result;
use clap::{Parser, Subcommand};

mod cmd;

#[derive(Parser)]
#[command(name = "dock", version, about = "Docking station: semantic map tools")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Compare a run's semantic map with the stocked store's ground truth (Tables II–IV).
    Eval(cmd::eval::Args),
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Eval(a) => cmd::eval::run(a),
    }
}
