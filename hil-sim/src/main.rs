//! `hil-sim`: run one fake device on a pseudo-terminal until Ctrl-C/SIGTERM, so the real robot
//! binary (or a third-party client) can be pointed at its link; drive a tour in the simulated
//! store; make the store's product catalog and stock its shelves.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use hil_sim::catalog::{self, CatalogParams, Preset};
use hil_sim::fakes::faults::{Fault, Faults};
use hil_sim::fakes::pty::Pty;
use hil_sim::fakes::roboclaw::{RoboClaw, RoboClawModel};
use hil_sim::fakes::runner::run;
use hil_sim::fakes::utm30lx::Utm30lx;
use hil_sim::run::{CameraConfig, RunConfig, Transport};
use hil_sim::stock::{self, RestockParams, StockParams};
use hil_sim::world::scene::RectRoom;
use robot::plan::planner::PlanParams;
use robot::plan::shelves::extract_shelves;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::Instant;

#[derive(Parser)]
#[command(
    name = "hil-sim",
    version,
    about = "Hardware-in-the-loop simulation: fake robot devices on pseudo-terminals, a simulated store"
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
    /// Drive one tour in the simulated store (people, boxes, fake devices) and score it.
    Run(RunArgs),
    /// Generate a synthetic product catalog (catalog.json + templates/*.png).
    Catalog(CatalogArgs),
    /// Stock the photographed shelf sides of a store from a catalog (stock.json).
    Stock(StockArgs),
    /// Render what the simulated camera sees from one robot pose.
    Render(RenderArgs),
    /// The whole product in one command: store, plan, dock, HIL run, upload, processing, figures.
    Demo(hil_sim::demo::DemoArgs),
    /// The demo over fresh seeds of each store size, or its frames processed again
    /// (`--reprocess`): per-seed recognition figures and their spread.
    DemoSweep(hil_sim::demo_sweep::SweepArgs),
}

#[derive(clap::Args)]
struct CatalogArgs {
    /// Start from a named size: `model` (64 products, 6 departments) or `aisle` (520, 8).
    #[arg(long, value_enum)]
    preset: Option<Preset>,
    /// Number of products (overrides the preset's).
    #[arg(long)]
    products: Option<usize>,
    /// Number of departments, 1–12 (overrides the preset's).
    #[arg(long)]
    departments: Option<usize>,
    /// Products each related department pair shares (overrides the preset's; default 3).
    #[arg(long)]
    shared: Option<usize>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Folder for catalog.json and templates/.
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args)]
struct StockArgs {
    /// The store map (ROS map_server YAML).
    #[arg(long)]
    map: PathBuf,
    /// The catalog folder (or its catalog.json).
    #[arg(long)]
    catalog: PathBuf,
    /// The tour whose shelf sides are stocked; without it one is planned as `hil-sim run` does.
    #[arg(long)]
    tour: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Make a later day of this stocking instead: a few departments resized, moved or swapped.
    #[arg(long)]
    restock_of: Option<PathBuf>,
    /// Number of changes for --restock-of.
    #[arg(long, default_value_t = 3)]
    changes: usize,
    /// Where stock.json goes (with --restock-of, the changes also go to OUT's stem + .changes.json).
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args)]
struct RenderArgs {
    /// The store map (ROS map_server YAML).
    #[arg(long)]
    map: PathBuf,
    /// The stocking ground truth (`stock.json`).
    #[arg(long)]
    stock: PathBuf,
    /// The product catalog: its folder or its `catalog.json`.
    #[arg(long)]
    catalog: PathBuf,
    /// The robot's pose in the map frame: X,Y,YAW (metres, radians).
    #[arg(long, allow_hyphen_values = true)]
    pose: String,
    /// Image size, WIDTHxHEIGHT (65° horizontal field of view, the paper's mounting).
    #[arg(long, default_value = "640x480")]
    size: String,
    /// Forward speed for the motion blur, m/s.
    #[arg(long, default_value_t = 0.0)]
    speed: f64,
    /// Seed of the sensor noise and exposure drift.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Time of the frame, s (the exposure drift and noise depend on it).
    #[arg(long, default_value_t = 0.0)]
    time: f64,
    /// Output image; PNG or JPEG by its extension.
    #[arg(long)]
    out: PathBuf,
}

fn make_catalog(a: CatalogArgs) -> Result<()> {
    let base = a.preset.unwrap_or(Preset::Model).params(a.seed);
    let p = CatalogParams {
        products: a.products.unwrap_or(base.products),
        departments: a.departments.unwrap_or(base.departments),
        seed: a.seed,
        shared: a.shared.unwrap_or(base.shared),
    };
    let g = catalog::generate(&p)?;
    catalog::write(&g, &a.out)?;
    println!(
        "{}: {} products in {} departments, {} brand families",
        g.catalog.name,
        g.catalog.products.len(),
        g.catalog.departments.len(),
        g.families.len()
    );
    for (from, into, n) in &g.shared {
        println!("  {n} {from} products also in {into}");
    }
    println!("catalog: {}", a.out.join("catalog.json").display());
    Ok(())
}

fn stock_store(a: StockArgs) -> Result<()> {
    let (catalog, _) = shared::catalog::load_catalog(&a.catalog)?;
    let map_name = a
        .map
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    let stocking = if let Some(old) = &a.restock_of {
        let prev = stock::load_stocking(old)?;
        anyhow::ensure!(
            prev.map == map_name,
            "{} was stocked for map {:?}, not {:?}",
            old.display(),
            prev.map,
            map_name
        );
        let r = stock::restock(
            &prev,
            &catalog,
            &RestockParams {
                seed: a.seed,
                changes: a.changes,
                ..RestockParams::default()
            },
        )?;
        for c in &r.changes {
            println!("  {}", serde_json::to_string(c)?);
        }
        println!(
            "{} of {} changes made, {:.2} m of shelf changed department",
            r.changes.len(),
            a.changes,
            r.changed_m()
        );
        let path = a.out.with_extension("changes.json");
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
        }
        std::fs::write(&path, serde_json::to_string_pretty(&r.changes)? + "\n")
            .with_context(|| format!("cannot write {}", path.display()))?;
        println!("changes: {}", path.display());
        r.stocking
    } else {
        let map = shared::map_io::load_ros_map(&a.map)?;
        let shelves = extract_shelves(&map.grid, &PlanParams::default().shelves);
        anyhow::ensure!(
            !shelves.is_empty(),
            "{}: {}",
            a.map.display(),
            stock::StockError::NoShelves
        );
        let tour = match &a.tour {
            Some(p) => robot::control::tour_file::read_tour(p)?,
            None => hil_sim::run::plan(&map.grid, &a.map)?,
        };
        let sides = stock::photographed_sides(&tour, &shelves)?;
        let p = StockParams {
            seed: a.seed,
            ..StockParams::default()
        };
        stock::stock(&map_name, &shelves, &sides, &catalog, &p)?
    };
    stock::save_stocking(&stocking, &a.out)?;
    let sections: usize = stocking.sides.iter().map(|s| s.sections.len()).sum();
    let facings: usize = stocking.sides.iter().map(|s| s.facings.len()).sum();
    let glass: f64 = stocking
        .sides
        .iter()
        .flat_map(|s| &s.glass)
        .map(|g| g.end_m - g.start_m)
        .sum();
    println!(
        "{} sides, {sections} sections, {facings} facings, {glass:.2} m behind glass",
        stocking.sides.len()
    );
    println!("stock: {}", a.out.display());
    Ok(())
}

fn render_frame(a: RenderArgs) -> Result<()> {
    use hil_sim::camera::{calibration, parse_size, CameraParams, CameraView};
    let nums: Vec<f64> = a
        .pose
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()
        .filter(|v: &Vec<f64>| v.len() == 3 && v.iter().all(|x| x.is_finite()))
        .with_context(|| format!("--pose {:?}: expected X,Y,YAW (three numbers)", a.pose))?;
    let (w, h) = parse_size(&a.size)
        .filter(|(w, h)| *w <= 8192 && *h <= 8192)
        .with_context(|| format!("--size {:?}: expected WIDTHxHEIGHT, e.g. 640x480", a.size))?;
    anyhow::ensure!(
        a.speed.is_finite() && a.time.is_finite(),
        "--speed and --time must be numbers"
    );
    let map = shared::map_io::load_ros_map(&a.map)?;
    let stocking = stock::load_stocking(&a.stock)?;
    let (catalog, dir) = shared::catalog::load_catalog(&a.catalog)?;
    let walls = Arc::new(hil_sim::world::store::WallMap::new(Arc::new(map.grid)));
    let assets = hil_sim::camera::SceneAssets::load(walls, &stocking, &catalog, &dir)?;
    let params = CameraParams {
        seed: a.seed,
        ..CameraParams::default()
    };
    let cam = hil_sim::camera::SimCamera::new(calibration(w, h), Arc::new(assets), params)?;
    let view = CameraView {
        pose: shared::geometry::Pose2::new(nums[0], nums[1], nums[2]),
        speed_mps: a.speed,
        ..CameraView::default()
    };
    let started = Instant::now();
    let img = cam.render(&view, a.time);
    let ms = started.elapsed().as_secs_f64() * 1e3;
    img.save(&a.out)
        .with_context(|| format!("cannot write {}", a.out.display()))?;
    println!("{w}x{h} rendered in {ms:.1} ms: {}", a.out.display());
    Ok(())
}

#[derive(clap::Args)]
struct RunArgs {
    /// The store map (ROS map_server YAML).
    #[arg(long)]
    map: PathBuf,
    /// The tour to drive; without it one is planned (contour mode) into OUT/plan/.
    #[arg(long)]
    tour: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// People walking the store.
    #[arg(long, default_value_t = 4)]
    people: usize,
    /// Boxes (about 0.3 m × 0.3 m) left on the route, not in the map.
    #[arg(long, default_value_t = 3)]
    boxes: usize,
    #[arg(long, value_enum, default_value_t = Transport::Inproc)]
    transport: Transport,
    /// Where report.json and trajectory.png go.
    #[arg(long)]
    out: PathBuf,
    /// Also write the run as a CARMEN log (ROBOTLASER1 + ODOM; in-process transport).
    #[arg(long)]
    carmen: Option<PathBuf>,
    /// Give up after this many seconds (default: three times the tour at speed, plus 2 min).
    #[arg(long)]
    max_duration: Option<f64>,
    /// The wheels' slip: `gentle` (0.5–1 %) or `measured` (as bad as the shared real logs'
    /// odometry, with slip bursts).
    #[arg(long, value_enum, default_value_t)]
    slip: hil_sim::world::body::SlipModel,
    /// Localize without the scan matcher (in-process transport), to see what it buys.
    #[arg(long)]
    no_scan_match: bool,
    /// Match scans without the slip search (in-process transport), to see what it buys.
    #[arg(long, conflicts_with = "no_scan_match")]
    no_slip_search: bool,
    /// Tour speed, m/s.
    #[arg(long, default_value_t = 0.5)]
    speed: f64,
    /// The robot binary for the pty transport (default: next to this one).
    #[arg(long)]
    robot_bin: Option<PathBuf>,
    /// Simulate the camera on this stocking (`hil-sim stock`'s stock.json); needs --catalog.
    #[arg(long, requires = "catalog")]
    stock: Option<PathBuf>,
    /// The catalog the stocking uses: its folder or its catalog.json; needs --stock.
    #[arg(long, requires = "stock")]
    catalog: Option<PathBuf>,
    /// Camera image size, WIDTHxHEIGHT (65° horizontal field of view, the paper's mounting).
    #[arg(long, requires = "stock")]
    camera_size: Option<String>,
    /// Camera frames per second (simulated time in-process, real time on the pty transport).
    #[arg(long, requires = "stock")]
    camera_rate: Option<f64>,
    /// Camera tilt from level, radians (negative looks down; the paper's mounting is level).
    #[arg(
        long,
        requires = "stock",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    camera_pitch: f64,
}

fn run_tour(a: RunArgs) -> Result<()> {
    anyhow::ensure!(
        a.carmen.is_none() || a.transport == Transport::Inproc,
        "--carmen needs --transport inproc"
    );
    let camera = match (a.stock, a.catalog) {
        (Some(stock), Some(catalog)) => {
            let (width, height) = match &a.camera_size {
                Some(s) => hil_sim::camera::parse_size(s).with_context(|| {
                    format!("--camera-size {s:?}: expected WIDTHxHEIGHT, e.g. 640x480")
                })?,
                None => CameraConfig::DEFAULT_SIZE,
            };
            let cam = CameraConfig {
                stock,
                catalog,
                width,
                height,
                rate_hz: a.camera_rate.unwrap_or(CameraConfig::DEFAULT_RATE_HZ),
                pitch_rad: a.camera_pitch,
            };
            cam.check()?;
            Some(cam)
        }
        _ => None,
    };
    let cfg = RunConfig {
        slip: a.slip,
        map: a.map,
        tour: a.tour,
        seed: a.seed,
        people: a.people,
        boxes: a.boxes,
        transport: a.transport,
        out: a.out,
        carmen: a.carmen,
        max_duration_s: a.max_duration,
        speed_mps: a.speed,
        robot_bin: a.robot_bin,
        control: (a.no_scan_match || a.no_slip_search).then(|| {
            let mut c = robot::control::step::ControlConfig::default();
            if a.no_scan_match {
                c.amcl.scan_match = robot::localize::ScanMatchParams::off();
            } else {
                c.amcl.scan_match.slip_window_yaw_rad = 0.0;
            }
            c
        }),
        camera,
    };
    let r = hil_sim::run::run(&cfg)?;
    println!(
        "{} in {:.1} s: collisions {}, min clearance {:.3} m, loc rmse {:.3} m (max {:.3}), \
         heading rmse {:.2} deg, coverage {:.3}, skipped {:.2} m, driven {:.1} m of {:.1} m \
         planned ({:+.2} %), loop p50 {:.3} ms p99 {:.3} ms, {} deadline misses",
        if r.finished {
            "finished"
        } else {
            "NOT finished"
        },
        r.duration_s,
        r.collisions,
        r.min_clearance_m,
        r.loc_rmse_m,
        r.loc_max_error_m,
        r.heading_rmse_deg,
        r.coverage,
        r.skipped_m,
        r.driven_length_m,
        r.planned_length_m,
        r.driven_vs_planned_pct,
        r.loop_p50_ms,
        r.loop_p99_ms,
        r.deadline_misses
    );
    if cfg.camera.is_some() {
        println!("camera: {} frames in the run log", r.camera_frames);
    }
    println!("report: {}", cfg.out.join("report.json").display());
    Ok(())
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
    match Cli::parse().command {
        Command::Run(a) => run_tour(a),
        Command::Catalog(a) => make_catalog(a),
        Command::Stock(a) => stock_store(a),
        Command::Render(a) => render_frame(a),
        Command::Demo(a) => {
            hil_sim::demo::run(&hil_sim::demo::DemoConfig::from_args(&a)?)?;
            Ok(())
        }
        Command::DemoSweep(a) => {
            hil_sim::demo_sweep::run(&a)?;
            Ok(())
        }
        Command::Lidar(a) => run_fake(Fake::Lidar, &a),
        Command::Motor(a) => run_fake(Fake::Motor, &a),
    }
}

#[derive(Clone, Copy)]
enum Fake {
    Lidar,
    Motor,
}

fn run_fake(kind: Fake, args: &DeviceArgs) -> Result<()> {
    let name = match kind {
        Fake::Lidar => "lidar",
        Fake::Motor => "motor",
    };
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("cannot install the signal handler")?;
    }
    let faults: Faults = args.faults.iter().copied().collect();
    let pty = Pty::create(&args.link)
        .with_context(|| format!("cannot create the {name} pty at {}", args.link.display()))?;
    eprintln!(
        "hil-sim: fake {name} on {} linked at {} (faults: {faults:?}); Ctrl-C stops",
        pty.slave_path().display(),
        args.link.display()
    );
    let (link, seed) = (args.link.clone(), args.seed);
    let result = match kind {
        Fake::Lidar => {
            let dev = Mutex::new(Utm30lx::new(Box::new(RectRoom::default()), Instant::now()));
            run(&dev, pty, link, faults, seed, &stop)
        }
        Fake::Motor => {
            let dev = Mutex::new(RoboClaw::new(RoboClawModel::default(), Instant::now()));
            run(&dev, pty, link, faults, seed, &stop)
        }
    };
    result.with_context(|| format!("fake {name} failed"))?;
    eprintln!("hil-sim: stopped, removed {}", args.link.display());
    Ok(())
}
