//! The `dock` binary.

mod cmd;

use clap::Parser;

#[derive(Parser)]
#[command(name = "dock", about = "The docking-station service and its tools")]
struct Cli {
    #[command(subcommand)]
    command: cmd::Command,
}

fn main() -> anyhow::Result<()> {
    cmd::run(Cli::parse().command)
}
