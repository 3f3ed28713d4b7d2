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
    /// Manage store profiles (map, tour, shelf sides, catalog, library).
    Store {
        #[command(subcommand)]
        command: StoreCommand,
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

#[derive(Subcommand)]
enum StoreCommand {
    /// Check and copy what processing a store's runs needs into DIR/stores/STORE/.
    Add {
        /// The store id the robot's run-log header names.
        store: String,
        #[arg(long, default_value = "dock-data")]
        data: PathBuf,
        /// The store map's YAML (ROS map_server format).
        #[arg(long)]
        map: PathBuf,
        /// The plan folder with tour.json and sides.json (`robot plan --out`).
        #[arg(long)]
        plan: PathBuf,
        /// The product catalog (folder or catalog.json).
        #[arg(long)]
        catalog: PathBuf,
        /// A template library built from that catalog (built now when absent).
        #[arg(long)]
        library: Option<PathBuf>,
    },
    /// List the stores.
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
        Command::Store {
            command:
                StoreCommand::Add {
                    store,
                    data,
                    map,
                    plan,
                    catalog,
                    library,
                },
        } => {
            let info = dock::store::add_store(
                &open(&data)?,
                &data,
                &store,
                &dock::store::StoreSource {
                    map: &map,
                    plan: &plan,
                    catalog: &catalog,
                    library: library.as_deref(),
                },
            )?;
            println!(
                "store {} added: {} products, {} shelf sides, in {}",
                info.name,
                info.products,
                info.sides,
                data.join(&info.dir).display()
            );
            Ok(())
        }
        Command::Store {
            command: StoreCommand::List { data },
        } => {
            for s in dock::store::list_stores(&open(&data)?)? {
                println!(
                    "{}\t{} products\t{} sides\tadded {} ms",
                    s.name, s.products, s.sides, s.created_ms
                );
            }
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
        let registry = server::processing_registry(&a.data, config.pool.retry.max_attempts);
        server::serve(listener, config, registry, server::shutdown_signal()).await?;
        Ok(())
    })
}
