//! The `dock` command line.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use clap::{Parser, Subcommand};
use dock::server::{self, ServeConfig};

#[derive(Parser)]
#[command(
    name = "dock",
    version,
    about = "Docking station: run-log uploads and processing"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve the upload protocol and the API, and run the job workers.
    Serve(ServeArgs),
    /// Manage the robots allowed to upload.
    Robot {
        #[command(subcommand)]
        command: RobotCommand,
    },
    #[command(flatten)]
    Tools(crate::cmd::Command),
}

#[derive(clap::Args)]
struct ServeArgs {
    /// Data directory (database and segment files).
    #[arg(long)]
    data: PathBuf,
    /// Address to listen on (port 0: any free port; the address is printed).
    #[arg(long, default_value = "0.0.0.0:8470")]
    listen: SocketAddr,
    /// Job worker threads.
    #[arg(long, default_value_t = 2)]
    workers: usize,
    /// Job lease in seconds (a crashed worker's job is re-run after it).
    #[arg(long, default_value_t = 30.0)]
    lease: f64,
    /// Seconds in-flight requests and jobs get after SIGTERM or ctrl-c.
    #[arg(long, default_value_t = 10.0)]
    shutdown_deadline: f64,
}

#[derive(Subcommand)]
enum RobotCommand {
    /// Register a robot and print its token (shown once: the dock keeps only its hash).
    Add {
        name: String,
        #[arg(long, default_value = "dock-data")]
        data: PathBuf,
    },
    /// List the registered robots.
    List {
        #[arg(long, default_value = "dock-data")]
        data: PathBuf,
    },
}

fn seconds(v: f64, what: &str) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(v).with_context(|| format!("--{what} {v}: not a duration"))
}

fn open(data: &std::path::Path) -> anyhow::Result<rusqlite::Connection> {
    std::fs::create_dir_all(data).with_context(|| format!("creating {}", data.display()))?;
    Ok(dock::db::open(&server::db_path(data))?)
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Serve(a) => serve(a),
        Command::Tools(c) => crate::cmd::run(c),
        Command::Robot {
            command: RobotCommand::Add { name, data },
        } => {
            let token = dock::auth::add_robot(&open(&data)?, &name)?;
            println!("robot {name} added; its token (shown only now):\n{token}");
            Ok(())
        }
        Command::Robot {
            command: RobotCommand::List { data },
        } => {
            for r in dock::auth::list_robots(&open(&data)?)? {
                println!("{}\t{}\tadded {} ms", r.id, r.name, r.created_ms);
            }
            Ok(())
        }
    }
}

fn serve(a: ServeArgs) -> anyhow::Result<()> {
    let mut config = ServeConfig::new(&a.data);
    config.pool.workers = a.workers;
    config.pool.lease = seconds(a.lease, "lease")?;
    config.shutdown_deadline = seconds(a.shutdown_deadline, "shutdown-deadline")?;
    let runtime = tokio::runtime::Runtime::new().context("starting the runtime")?;
    runtime.block_on(async {
        let listener = tokio::net::TcpListener::bind(a.listen)
            .await
            .with_context(|| format!("listening on {}", a.listen))?;
        println!("listening on {}", listener.local_addr()?);
        // Recognition jobs are queued by ingestion and wait for the recognition handler.
        let data_dir = a.data.clone();
        let ingest_config = dock::ingest::IngestConfig::default();
        let registry = dock::jobs::Registry::new().register(
            dock::jobs::ingest::INGEST,
            dock::jobs::ingest::handler(move |input| {
                dock::ingest::ingest_segment(input, &data_dir, &ingest_config)
            }),
        );
        server::serve(listener, config, registry, server::shutdown_signal()).await?;
        Ok(())
    })
}
