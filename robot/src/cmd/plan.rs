//! `robot plan`: plan the shelf tour for a map and write tour.json, plan.png and report.json.

use crate::plan::planner::{atsp_text, Maps, PlanParams, Planner};
use crate::plan::render::{render, PlanDrawing};
use crate::plan::report::{table_one, ModeFigures, Modes, Report};
use anyhow::{bail, Context, Result};
use shared::geometry::{Point2, Pose2};
use shared::map_io::load_ros_map;
use shared::tour::SegmentMode;
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct Args {
    /// The map's YAML file (ROS map_server format).
    pub map: PathBuf,
    /// Output folder for tour.json, plan.png and report.json.
    #[arg(long)]
    pub out: PathBuf,
    /// Dock pose `X,Y,YAW` in the map frame (metres, radians); default: see report.json.
    #[arg(long, value_parser = parse_pose, allow_hyphen_values = true)]
    pub dock: Option<Pose2>,
    /// Distance kept from the shelf face, in metres (the paper: 2 ft).
    #[arg(long, default_value_t = 0.61)]
    pub offset: f64,
    /// Waypoint spacing in metres (the paper compares 0.03 and 0.30).
    #[arg(long, default_value_t = 0.30)]
    pub spacing: f64,
    /// Segments along bounding boxes (`line`) or along shelf outlines (`contour`).
    #[arg(long, value_enum, default_value_t = ModeArg::Line)]
    pub mode: ModeArg,
    /// Robot footprint radius in metres.
    #[arg(long, default_value_t = 0.25)]
    pub radius: f64,
    /// Time limit for proving each tour optimal, in seconds.
    #[arg(long, default_value_t = 20.0)]
    pub time_limit: f64,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
pub enum ModeArg {
    Line,
    Contour,
}

impl From<ModeArg> for SegmentMode {
    fn from(m: ModeArg) -> Self {
        match m {
            ModeArg::Line => SegmentMode::Line,
            ModeArg::Contour => SegmentMode::Contour,
        }
    }
}

fn parse_pose(s: &str) -> Result<Pose2, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("expected X,Y,YAW: {e}"))?;
    match v[..] {
        [x, y, yaw] if v.iter().all(|c| c.is_finite()) => Ok(Pose2::new(x, y, yaw)),
        _ => Err("expected three finite numbers X,Y,YAW".into()),
    }
}

pub fn run(a: Args) -> Result<()> {
    if !(a.offset > 0.0 && a.spacing > 0.0 && a.radius > 0.0 && a.time_limit > 0.0) {
        bail!("--offset, --spacing, --radius and --time-limit must be positive");
    }
    let t0 = Instant::now();
    let map = load_ros_map(&a.map)?;
    let mut params = PlanParams {
        spacing_m: a.spacing,
        dock: a.dock,
        ..PlanParams::default()
    };
    params.segments.offset_m = a.offset;
    params.segments.robot_radius_m = a.radius;
    params.costs.robot_radius_m = a.radius;
    params.solver.time_limit = Duration::from_secs_f64(a.time_limit);
    let map_name = a
        .map
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    let maps = Maps::new(map.grid, &params);
    let planner = Planner::new(&maps, &map_name, params)
        .with_context(|| format!("planning {}", a.map.display()))?;
    let selected: SegmentMode = a.mode.into();
    let dock = planner.dock(&planner.segments(selected).segments)?;
    let line = planner.plan_mode(SegmentMode::Line, dock.pose)?;
    let contour = planner.plan_mode(SegmentMode::Contour, dock.pose)?;
    let plan_seconds = t0.elapsed().as_secs_f64();
    let chosen = match selected {
        SegmentMode::Line => &line,
        SegmentMode::Contour => &contour,
    };

    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let tour_path = a.out.join("tour.json");
    std::fs::write(&tour_path, serde_json::to_string_pretty(&chosen.tour)?)
        .with_context(|| format!("writing {}", tour_path.display()))?;
    // The faces the tour photographs, for the dock's store profile (`dock store add`).
    let boxes: Vec<[Point2; 4]> = planner.shelves().iter().map(|s| s.corners).collect();
    let sides = shared::stock::tour_sides(&chosen.tour, &boxes)?;
    let sides_path = a.out.join("sides.json");
    std::fs::write(&sides_path, serde_json::to_string_pretty(&sides)?)
        .with_context(|| format!("writing {}", sides_path.display()))?;

    for p in [&line, &contour] {
        let path = a.out.join(format!("{}.atsp", p.mode.as_str()));
        std::fs::write(
            &path,
            atsp_text(&format!("{map_name}-{}", p.mode.as_str()), &p.matrix),
        )
        .with_context(|| format!("writing {}", path.display()))?;
    }
    let seg_lines: Vec<&[Point2]> = chosen.tour.segments.iter().map(|s| &s.points[..]).collect();
    let con_lines: Vec<&[Point2]> = chosen
        .tour
        .connections
        .iter()
        .map(|c| &c.points[..])
        .collect();
    let img = render(&PlanDrawing {
        grid: &maps.grid,
        shelves: &boxes,
        segments: &seg_lines,
        connections: &con_lines,
        dock: dock.pose,
    });
    let png_path = a.out.join("plan.png");
    img.save(&png_path)
        .with_context(|| format!("writing {}", png_path.display()))?;

    let modes = Modes {
        line: ModeFigures::of(&line),
        contour: ModeFigures::of(&contour),
    };
    let report = Report {
        map: a.map.display().to_string(),
        mode: selected.as_str(),
        shelves: planner.shelves().len(),
        segments: chosen.segments.len(),
        shelf_length_m: chosen.shelf_length_m,
        greedy_length_m: chosen.greedy.length_m,
        optimal_length_m: chosen.optimal.length_m,
        lower_bound_m: chosen.lower_bound_m,
        gap: if chosen.optimal.length_m > 0.0 {
            (chosen.optimal.length_m - chosen.lower_bound_m) / chosen.optimal.length_m
        } else {
            0.0
        },
        proven_optimal: chosen.proven_optimal,
        tour_length_m: chosen.tour.total_length_m,
        waypoints: chosen.tour.waypoints.len(),
        plan_seconds,
        extract_seconds: planner.extract_seconds,
        dock: dock.clone(),
        dropped_sides: chosen.dropped.clone(),
        unreachable_segments: chosen.unreachable.clone(),
        modes,
    };
    let report_path = a.out.join("report.json");
    std::fs::write(&report_path, serde_json::to_string_pretty(&report)?)
        .with_context(|| format!("writing {}", report_path.display()))?;

    println!(
        "{}: {} shelves, {} segments ({} mode), dock ({:.2}, {:.2}) [{}]",
        a.map.display(),
        report.shelves,
        report.segments,
        report.mode,
        dock.pose.x,
        dock.pose.y,
        dock.source
    );
    print!("{}", table_one(&report.modes));
    println!(
        "  lower bound {:.1} m, {}; planned in {:.2} s",
        report.lower_bound_m,
        if report.proven_optimal {
            "tour proven optimal"
        } else {
            "optimality not proven within the time limit"
        },
        plan_seconds
    );
    if !report.unreachable_segments.is_empty() {
        println!(
            "  {} segments unreachable from the dock (see report.json)",
            report.unreachable_segments.len()
        );
    }
    println!(
        "  wrote {}, {}, {}",
        tour_path.display(),
        png_path.display(),
        report_path.display()
    );
    Ok(())
}
