//! The HIL sweep: every shared map that has shelves × N seeds, 4 people and 3 boxes, in-process
//! transport, and the targets checked per map. Long (tens of minutes): a benchmark, not
//! a test.
//!
//! `cargo bench -p hil-sim --bench sweep` — env `SWEEP_SEEDS` (default 20), `SWEEP_FIRST_SEED`
//! (default 0), `SWEEP_SLIP` (`gentle` or `measured`, default the run's default), `SWEEP_MAPS`
//! (comma-separated names under ../shared/data/maps, default all), `SWEEP_OUT` (default
//! target/sweep), `SWEEP_THREADS` (default 2), `SWEEP_KEEP_LOGS=1`. A run's log is 30–150 MB
//! (every scan at 40 Hz), 12 GB for the whole sweep, so only the logs of runs that collided or
//! missed a deadline are kept for `robot replay` unless `SWEEP_KEEP_LOGS` asks for all; every
//! run keeps its report, tracks and trajectory picture.

use clap::ValueEnum;
use hil_sim::run::{Report, RunConfig, Transport};
use hil_sim::world::body::SlipModel;
use std::path::PathBuf;
use std::sync::Mutex;

fn maps() -> Vec<(String, PathBuf)> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/maps");
    let wanted: Option<Vec<String>> = std::env::var("SWEEP_MAPS")
        .ok()
        .map(|s| s.split(',').map(str::to_owned).collect());
    let mut out = Vec::new();
    let Ok(dirs) = std::fs::read_dir(&root) else {
        eprintln!("no maps at {}", root.display());
        return out;
    };
    for d in dirs.flatten() {
        let name = d.file_name().to_string_lossy().into_owned();
        if wanted.as_ref().is_some_and(|w| !w.contains(&name)) {
            continue;
        }
        let yaml = std::fs::read_dir(d.path()).ok().and_then(|files| {
            files
                .flatten()
                .map(|f| f.path())
                .find(|p| p.extension().is_some_and(|e| e == "yaml"))
        });
        if let Some(y) = yaml {
            out.push((name, y));
        }
    }
    out.sort();
    out
}

fn main() {
    let seeds: u64 = std::env::var("SWEEP_SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let threads: usize = std::env::var("SWEEP_THREADS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2);
    let first_seed: u64 = std::env::var("SWEEP_FIRST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let slip = match std::env::var("SWEEP_SLIP") {
        Ok(s) => match SlipModel::from_str(&s, true) {
            Ok(m) => m,
            Err(e) => {
                eprintln!("SWEEP_SLIP: {e}");
                return;
            }
        },
        Err(_) => SlipModel::default(),
    };
    println!("slip {slip:?}, seeds {first_seed}..{}", first_seed + seeds);
    let keep_logs = std::env::var_os("SWEEP_KEEP_LOGS").is_some();
    let out_root = std::env::var("SWEEP_OUT")
        .map(PathBuf::from)
        .unwrap_or_else(|_| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/sweep"));
    println!(
        "{:<24} {:>5} {:>4} {:>5} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>7} {:>7}",
        "map",
        "runs",
        "fin",
        "coll",
        "cov_min",
        "rmse_max",
        "rmse_avg",
        "err_max",
        "hdg_max",
        "p99_ms",
        "misses",
        "len%min",
        "len%max"
    );
    for (name, yaml) in maps() {
        // Plan once per map; runs share the tour.
        let base = out_root.join(&name);
        let plan_cfg = RunConfig {
            slip: Default::default(),
            map: yaml.clone(),
            tour: None,
            seed: 0,
            people: 0,
            boxes: 0,
            transport: Transport::Inproc,
            out: base.clone(),
            carmen: None,
            max_duration_s: None,
            speed_mps: 0.5,
            robot_bin: None,
            control: None,
            camera: None,
        };
        if let Err(e) = hil_sim::run::map_and_tour(&plan_cfg) {
            println!("{name:<24} skipped: {e:#}");
            continue;
        }
        let tour = base.join("plan").join("tour.json");
        let reports: Mutex<Vec<Report>> = Mutex::new(Vec::new());
        let next = Mutex::new(0u64);
        std::thread::scope(|s| {
            for _ in 0..threads {
                s.spawn(|| loop {
                    let seed = {
                        let Ok(mut n) = next.lock() else { return };
                        let k = *n;
                        *n += 1;
                        k
                    };
                    if seed >= seeds {
                        return;
                    }
                    let seed = first_seed + seed;
                    let cfg = RunConfig {
                        slip,
                        tour: Some(tour.clone()),
                        seed,
                        people: 4,
                        boxes: 3,
                        out: base.join(format!("seed{seed}")),
                        ..plan_cfg.clone()
                    };
                    match hil_sim::run::run(&cfg) {
                        Ok(r) => {
                            let replay = r.collisions > 0 || r.deadline_misses > 0;
                            if !(keep_logs || replay) {
                                let log = cfg.out.join("log");
                                if let Err(e) = std::fs::remove_dir_all(&log) {
                                    eprintln!("{name} seed {seed}: {}: {e}", log.display());
                                }
                            }
                            if let Ok(mut v) = reports.lock() {
                                v.push(r);
                            }
                        }
                        Err(e) => eprintln!("{name} seed {seed}: {e:#}"),
                    }
                });
            }
        });
        let r = reports.into_inner().unwrap_or_default();
        if r.is_empty() {
            println!("{name:<24} no run completed");
            continue;
        }
        let n = r.len() as f64;
        let fold = |f: fn(&Report) -> f64, pick: fn(f64, f64) -> f64, init: f64| {
            r.iter().map(f).fold(init, pick)
        };
        println!(
            "{:<24} {:>5} {:>4} {:>5} {:>8.4} {:>8.4} {:>8.4} {:>8.3} {:>8.3} {:>8.3} {:>9} {:>7.2} {:>7.2}",
            name,
            r.len(),
            r.iter().filter(|x| x.finished).count(),
            r.iter().map(|x| x.collisions).sum::<u64>(),
            fold(|x| x.coverage, f64::min, f64::INFINITY),
            fold(|x| x.loc_rmse_m, f64::max, 0.0),
            r.iter().map(|x| x.loc_rmse_m).sum::<f64>() / n,
            fold(|x| x.loc_max_error_m, f64::max, 0.0),
            fold(|x| x.heading_rmse_deg, f64::max, 0.0),
            fold(|x| x.loop_p99_ms, f64::max, 0.0),
            r.iter().map(|x| x.deadline_misses).sum::<u64>(),
            fold(|x| x.driven_vs_planned_pct, f64::min, f64::INFINITY),
            fold(|x| x.driven_vs_planned_pct, f64::max, f64::NEG_INFINITY),
        );
    }
}
