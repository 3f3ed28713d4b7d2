//! `hil-sim demo`: the whole product in one command. A store is made (or taken) and stocked, its
//! tour planned, a dock started in this process, the real `robot` binary driven over
//! pseudo-terminals with the simulated camera and made to upload, the run processed by the dock,
//! and the figures of the paper's tables printed; then the dock keeps serving the viewer.
//!
//! Each stage is a module: [`store`], [`dock`], [`hil`], [`wait`], [`results`]; [`progress`]
//! draws their bars.

pub mod dock;
pub mod hil;
pub mod progress;
pub mod results;
pub mod store;
pub mod wait;

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The robot's name at the demo's dock.
pub const ROBOT_NAME: &str = "demo-robot";
/// The store's name at the demo's dock and in the run logs' headers.
pub const STORE_NAME: &str = "demo-store";
/// The paper's tour speed (0.5 m/s keeps the frames sharp); `--speedup` scales it.
pub const BASE_SPEED_MPS: f64 = 0.5;
/// The platform's top speed, m/s.
pub const MAX_SPEED_MPS: f64 = 1.4;

/// Flags of `hil-sim demo`.
#[derive(clap::Parser, Debug, Clone)]
#[command(name = "hil-sim demo")]
pub struct DemoArgs {
    /// Seed of the store layout, catalog, stocking and simulation.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The store map (ROS map_server YAML); default: a synthesised corner shop.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Products in the generated catalog (the paper's model store: over 60).
    #[arg(long, default_value_t = 64)]
    pub products: usize,
    /// Departments in the generated catalog, 1–12 (the paper's model store: 6).
    #[arg(long, default_value_t = 6)]
    pub departments: usize,
    /// Folder that keeps everything (must not hold an earlier demo).
    #[arg(long, default_value = "demo")]
    pub out: PathBuf,
    /// Days to run; from the second on the store is restocked first, so the dock has run-to-run
    /// changes to show.
    #[arg(long, default_value_t = 1)]
    pub days: usize,
    /// Drive this many times faster than the paper's 0.5 m/s (the pty transport runs in real
    /// time, so only the tour itself can be quicker; the camera rate scales too, keeping the
    /// frames per metre). At most 2.8 (the platform's 1.4 m/s).
    #[arg(long, default_value_t = 1.0)]
    pub speedup: f64,
    /// Exit after printing the figures instead of serving the viewer until Ctrl-C.
    #[arg(long)]
    pub no_serve: bool,
    /// Loopback port of the dock (0: any free port).
    #[arg(long, default_value_t = 0)]
    pub port: u16,
    /// Camera frames per second at 0.5 m/s (2: a frame every 0.25 m, so every product is
    /// seen in three or four frames).
    #[arg(long, default_value_t = 2.0)]
    pub camera_rate: f64,
    /// Camera image size, WIDTHxHEIGHT.
    #[arg(long, default_value = "640x480")]
    pub camera_size: String,
    /// Camera tilt from level, radians, negative looking down. Level (the paper's mounting)
    /// sees the second shelf whole and the top of the bottom one's packages; -0.26 reaches the
    /// bottom board (docs/recognition-accuracy.md, "Session 13: tilting the camera down").
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub camera_pitch: f64,
    /// People walking the store.
    #[arg(long, default_value_t = 2)]
    pub people: usize,
    /// Boxes left on the route.
    #[arg(long, default_value_t = 1)]
    pub boxes: usize,
    /// The robot binary (default: next to this one).
    #[arg(long)]
    pub robot_bin: Option<PathBuf>,
    /// Stop after this stage (for checking the first stages alone).
    #[arg(long, value_enum)]
    pub until: Option<StageKind>,
}

/// The kinds of stage, in the order they first run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, clap::ValueEnum)]
pub enum StageKind {
    /// Map, catalog, plan and stocking.
    Store,
    /// The dock started, the robot registered, the store profile added.
    Dock,
    /// A store restocked for the next day.
    Restock,
    /// The HIL run and the robot's upload.
    Drive,
    /// Waiting for the dock to process the run.
    Process,
    /// Evaluation and figures of one run.
    Results,
    /// Run-to-run changes against the previous day.
    Changes,
    /// Serving the viewer until Ctrl-C.
    Serve,
}

/// One step of the plan; `day` counts from 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stage {
    pub kind: StageKind,
    pub day: usize,
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = match self.kind {
            StageKind::Store => "store",
            StageKind::Dock => "dock",
            StageKind::Restock => "restock",
            StageKind::Drive => "drive",
            StageKind::Process => "process",
            StageKind::Results => "results",
            StageKind::Changes => "changes",
            StageKind::Serve => "serve",
        };
        match self.kind {
            StageKind::Store | StageKind::Dock | StageKind::Serve => write!(f, "{name}"),
            _ => write!(f, "{name} (day {})", self.day),
        }
    }
}

/// The checked settings of one demo.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoConfig {
    pub seed: u64,
    pub map: Option<PathBuf>,
    pub products: usize,
    pub departments: usize,
    pub out: PathBuf,
    pub days: usize,
    pub speed_mps: f64,
    pub camera_rate_hz: f64,
    pub camera_size: (u32, u32),
    pub camera_pitch_rad: f64,
    pub people: usize,
    pub boxes: usize,
    pub serve: bool,
    pub port: u16,
    pub robot_bin: Option<PathBuf>,
    pub until: Option<StageKind>,
}

impl DemoConfig {
    /// Refuses flags that would fail a later stage, before anything is written.
    pub fn from_args(a: &DemoArgs) -> Result<Self> {
        anyhow::ensure!(
            (1..=7).contains(&a.days),
            "--days {}: expected 1 to 7",
            a.days
        );
        let top = MAX_SPEED_MPS / BASE_SPEED_MPS;
        anyhow::ensure!(
            a.speedup.is_finite() && a.speedup >= 1.0 && a.speedup <= top,
            "--speedup {}: expected 1 to {top:.1} (the pty transport runs in real time; the tour \
             speed is what goes faster)",
            a.speedup
        );
        anyhow::ensure!(
            (1..=12).contains(&a.departments),
            "--departments {}: expected 1 to 12",
            a.departments
        );
        anyhow::ensure!(
            a.products >= a.departments,
            "--products {}: need at least one per department ({})",
            a.products,
            a.departments
        );
        anyhow::ensure!(
            a.camera_rate.is_finite() && a.camera_rate > 0.0,
            "--camera-rate {}: expected a positive rate",
            a.camera_rate
        );
        let max_pitch = crate::run::CameraConfig::MAX_PITCH_RAD;
        anyhow::ensure!(
            a.camera_pitch.is_finite() && a.camera_pitch.abs() <= max_pitch,
            "--camera-pitch {}: expected -{max_pitch} to {max_pitch} radians",
            a.camera_pitch
        );
        let camera_size = crate::camera::parse_size(&a.camera_size).with_context(|| {
            format!(
                "--camera-size {:?}: expected WIDTHxHEIGHT, e.g. 640x480",
                a.camera_size
            )
        })?;
        let cfg = Self {
            seed: a.seed,
            map: a.map.clone(),
            products: a.products,
            departments: a.departments,
            out: a.out.clone(),
            days: a.days,
            speed_mps: BASE_SPEED_MPS * a.speedup,
            camera_rate_hz: a.camera_rate * a.speedup,
            camera_size,
            camera_pitch_rad: a.camera_pitch,
            people: a.people,
            boxes: a.boxes,
            serve: !a.no_serve,
            port: a.port,
            robot_bin: a.robot_bin.clone(),
            until: a.until,
        };
        cfg.camera().check()?;
        Ok(cfg)
    }

    /// The simulated camera's settings for one day's stocking.
    pub fn camera_for(&self, stock: &Path) -> crate::run::CameraConfig {
        crate::run::CameraConfig {
            stock: stock.to_path_buf(),
            catalog: self.catalog_dir(),
            width: self.camera_size.0,
            height: self.camera_size.1,
            rate_hz: self.camera_rate_hz,
            pitch_rad: self.camera_pitch_rad,
        }
    }

    fn camera(&self) -> crate::run::CameraConfig {
        self.camera_for(&self.stock_path(1))
    }

    pub fn catalog_dir(&self) -> PathBuf {
        self.out.join("catalog")
    }

    pub fn plan_dir(&self) -> PathBuf {
        self.out.join("plan")
    }

    pub fn dock_dir(&self) -> PathBuf {
        self.out.join("dock")
    }

    /// Day 1's files sit in `out/`, later days' in `out/dayN/`.
    pub fn day_dir(&self, day: usize) -> PathBuf {
        if day <= 1 {
            self.out.clone()
        } else {
            self.out.join(format!("day{day}"))
        }
    }

    pub fn stock_path(&self, day: usize) -> PathBuf {
        self.day_dir(day).join("stock.json")
    }

    pub fn hil_dir(&self, day: usize) -> PathBuf {
        self.day_dir(day).join("hil")
    }
}

/// The stages `cfg` runs, in order: cut after the first stage of `--until`'s kind.
pub fn stage_plan(cfg: &DemoConfig) -> Vec<Stage> {
    let mut plan = vec![
        Stage {
            kind: StageKind::Store,
            day: 1,
        },
        Stage {
            kind: StageKind::Dock,
            day: 1,
        },
    ];
    for day in 1..=cfg.days {
        let mut kinds = Vec::new();
        if day > 1 {
            kinds.push(StageKind::Restock);
        }
        kinds.extend([StageKind::Drive, StageKind::Process, StageKind::Results]);
        if day > 1 {
            kinds.push(StageKind::Changes);
        }
        plan.extend(kinds.into_iter().map(|kind| Stage { kind, day }));
    }
    if cfg.serve {
        plan.push(Stage {
            kind: StageKind::Serve,
            day: cfg.days,
        });
    }
    if let Some(until) = cfg.until {
        if let Some(i) = plan.iter().position(|s| s.kind == until) {
            plan.truncate(i + 1);
        }
    }
    plan
}

/// What one demo left behind, for the caller and the tests.
#[derive(Debug, Default)]
pub struct Outcome {
    pub dock_url: Option<String>,
    /// Per day: the run's id at the dock and in its log header.
    pub runs: Vec<hil::DayRun>,
    pub stage_times: Vec<(String, Duration)>,
}

/// Runs the demo's stages; a failure names its stage.
pub fn run(cfg: &DemoConfig) -> Result<Outcome> {
    prepare_out(&cfg.out)?;
    let mut out = Outcome::default();
    let mut store: Option<store::Store> = None;
    let mut dock: Option<dock::Dock> = None;
    let mut results = Vec::new();
    for stage in stage_plan(cfg) {
        let started = Instant::now();
        progress::announce(&stage);
        match stage.kind {
            StageKind::Store => store = Some(store::prepare(cfg)?),
            StageKind::Dock => {
                let s = store.as_ref().context("the dock stage needs the store")?;
                let d = dock::Dock::start(cfg, s)?;
                out.dock_url = Some(d.url());
                dock = Some(d);
            }
            StageKind::Restock => {
                let s = store.as_ref().context("restocking needs the store")?;
                store::restock(cfg, s, stage.day)?;
            }
            StageKind::Drive => {
                let s = store.as_ref().context("driving needs the store")?;
                let d = dock.as_ref().context("driving needs the dock")?;
                out.runs.push(hil::drive(cfg, s, d, stage.day)?);
            }
            StageKind::Process => {
                let d = dock.as_ref().context("processing needs the dock")?;
                let r = day_run(&out, stage.day)?;
                let label = format!("process day {}", stage.day);
                let limits = wait::WaitLimits::for_frames(r.frames);
                wait::wait_processed(&d.api(), r.dock_id, &label, limits)?;
            }
            StageKind::Results => {
                let s = store.as_ref().context("the results need the store")?;
                let r = day_run(&out, stage.day)?;
                let figures = results::collect(cfg, s, r, stage.day)?;
                print!("{}", results::render(&figures));
                results.push(figures);
            }
            StageKind::Changes => {
                let d = dock.as_ref().context("the changes need the dock")?;
                let r = day_run(&out, stage.day)?;
                let changes = d
                    .api()
                    .get_json(&format!("/api/v1/runs/{}/changes", r.dock_id))?;
                let path = cfg.day_dir(stage.day).join("changes.json");
                std::fs::write(&path, serde_json::to_string_pretty(&changes)? + "\n")
                    .with_context(|| format!("cannot write {}", path.display()))?;
                print!("{}", results::render_changes(&changes)?);
                let prev = day_run(&out, stage.day - 1)?;
                let score = results::score_changes(cfg, prev, r, &changes)?;
                let path = cfg.day_dir(stage.day).join("changes_score.json");
                std::fs::write(&path, serde_json::to_string_pretty(&score)? + "\n")
                    .with_context(|| format!("cannot write {}", path.display()))?;
                print!("{}", results::render_change_score(&score));
            }
            StageKind::Serve => {
                out.stage_times
                    .push(("total".into(), total(&out.stage_times)));
                print!("{}", progress::stage_table(&out.stage_times));
                let d = dock.as_ref().context("serving needs the dock")?;
                if let Some(r) = out.runs.last() {
                    println!("viewer: {}/runs/{}", d.url(), r.dock_id);
                }
                println!(
                    "serving until Ctrl-C; later, `dock serve --data {}` shows it again",
                    cfg.dock_dir().display()
                );
                dock::wait_for_ctrl_c()?;
                continue;
            }
        }
        out.stage_times.push((stage.to_string(), started.elapsed()));
    }
    if !cfg.serve {
        out.stage_times
            .push(("total".into(), total(&out.stage_times)));
        print!("{}", progress::stage_table(&out.stage_times));
        if let (Some(url), Some(r)) = (&out.dock_url, out.runs.last()) {
            println!(
                "viewer (after `dock serve --data {}`): {url}/runs/{}",
                cfg.dock_dir().display(),
                r.dock_id
            );
        }
    }
    if let Some(d) = dock {
        d.stop()?;
    }
    Ok(out)
}

fn total(times: &[(String, Duration)]) -> Duration {
    times.iter().map(|(_, d)| *d).sum()
}

fn day_run(out: &Outcome, day: usize) -> Result<&hil::DayRun> {
    out.runs
        .iter()
        .find(|r| r.day == day)
        .with_context(|| format!("day {day} has no run"))
}

/// The demo writes into a fresh folder: a second demo in the same one would meet the first's
/// robot registration and runs.
fn prepare_out(out: &Path) -> Result<()> {
    if out.exists() {
        let mut entries =
            std::fs::read_dir(out).with_context(|| format!("cannot read {}", out.display()))?;
        anyhow::ensure!(
            entries.next().is_none(),
            "{} is not empty: give --out a new folder or remove it",
            out.display()
        );
    }
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    fn cfg(args: &[&str]) -> Result<DemoConfig> {
        let mut v = vec!["hil-sim demo"];
        v.extend_from_slice(args);
        DemoConfig::from_args(&DemoArgs::try_parse_from(v)?)
    }

    #[test]
    fn defaults_are_the_model_store_at_the_papers_speed() {
        let c = cfg(&[]).unwrap();
        assert_eq!((c.products, c.departments, c.days), (64, 6, 1));
        assert!((c.speed_mps - 0.5).abs() < 1e-12);
        assert!(c.serve);
        assert_eq!(c.camera_size, (640, 480));
    }

    #[test]
    fn speedup_scales_speed_and_camera_rate_together() {
        let c = cfg(&["--speedup", "2", "--camera-rate", "1.5"]).unwrap();
        assert!((c.speed_mps - 1.0).abs() < 1e-12);
        assert!((c.camera_rate_hz - 3.0).abs() < 1e-12);
    }

    #[test]
    fn bad_flags_are_refused_with_the_flag_named() {
        for (args, flag) in [
            (&["--days", "0"][..], "--days"),
            (&["--speedup", "3"][..], "--speedup"),
            (&["--speedup", "NaN"][..], "--speedup"),
            (&["--departments", "13"][..], "--departments"),
            (&["--products", "3", "--departments", "4"][..], "--products"),
            (&["--camera-size", "640by480"][..], "--camera-size"),
            (&["--camera-rate", "0"][..], "--camera-rate"),
            (&["--camera-pitch", "-1.2"][..], "--camera-pitch"),
        ] {
            let err = format!("{:#}", cfg(args).unwrap_err());
            assert!(err.contains(flag), "{args:?}: {err}");
        }
    }

    #[test]
    fn two_days_restock_and_compare_then_serve() {
        let c = cfg(&["--days", "2"]).unwrap();
        let names: Vec<String> = stage_plan(&c).iter().map(Stage::to_string).collect();
        assert_eq!(
            names,
            [
                "store",
                "dock",
                "drive (day 1)",
                "process (day 1)",
                "results (day 1)",
                "restock (day 2)",
                "drive (day 2)",
                "process (day 2)",
                "results (day 2)",
                "changes (day 2)",
                "serve"
            ]
        );
        assert_eq!(c.stock_path(2), c.out.join("day2").join("stock.json"));
        assert_eq!(c.hil_dir(1), c.out.join("hil"));
    }

    #[test]
    fn until_cuts_the_plan_and_no_serve_drops_serving() {
        let c = cfg(&["--until", "drive", "--days", "2"]).unwrap();
        let plan = stage_plan(&c);
        assert_eq!(plan.len(), 3);
        assert_eq!(
            plan.last(),
            Some(&Stage {
                kind: StageKind::Drive,
                day: 1
            })
        );
        let c = cfg(&["--no-serve"]).unwrap();
        assert!(stage_plan(&c).iter().all(|s| s.kind != StageKind::Serve));
    }

    #[test]
    fn a_used_output_folder_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        prepare_out(&dir.path().join("fresh")).unwrap();
        std::fs::write(dir.path().join("fresh").join("x"), "1").unwrap();
        let err = prepare_out(&dir.path().join("fresh"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("not empty"), "{err}");
    }
}
