//! `hil-sim run` on the in-process transport: a small synthetic store with people and boxes,
//! driven by the robot's control step; the run is scored, repeatable by seed, and writes its
//! report, picture and CARMEN log.

use hil_sim::run::{run, RunConfig, Transport};
use robot::synth::{generate, SynthParams};
use std::path::{Path, PathBuf};

/// A 14 m × 10 m shop with two aisles, saved as a ROS map.
fn small_store(dir: &Path) -> PathBuf {
    let store = generate(&SynthParams::corner_shop()).unwrap();
    shared::map_io::save_ros_map(&store.grid, dir, "store").unwrap()
}

fn config(map: PathBuf, out: PathBuf, seed: u64) -> RunConfig {
    RunConfig {
        slip: Default::default(),
        map,
        tour: None,
        seed,
        people: 3,
        boxes: 2,
        transport: Transport::Inproc,
        out,
        carmen: None,
        max_duration_s: None,
        speed_mps: 0.5,
        robot_bin: None,
        control: None,
        camera: None,
    }
}

#[test]
fn a_tour_with_people_and_boxes_is_driven_safely_and_repeatably() {
    let dir = tempfile::tempdir().unwrap();
    let map = small_store(dir.path());
    let mut cfg = config(map.clone(), dir.path().join("a"), 7);
    cfg.carmen = Some(dir.path().join("a.carmen"));
    let a = run(&cfg).unwrap();
    eprintln!("{a:#?}");
    assert!(a.finished, "the tour was not finished");
    assert_eq!(a.collisions, 0);
    assert!(a.min_clearance_m > 0.0);
    assert!(a.coverage >= 0.93, "coverage {}", a.coverage);
    assert!(a.loc_rmse_m <= 0.05, "loc rmse {}", a.loc_rmse_m);
    assert!(
        a.heading_rmse_deg <= 2.0,
        "heading rmse {}",
        a.heading_rmse_deg
    );
    assert!(a.planned_length_m > 20.0);
    assert!(
        a.driven_vs_planned_pct.abs() <= 10.0,
        "driven {} vs planned {}",
        a.driven_length_m,
        a.planned_length_m
    );
    assert!(a.cycles as f64 >= a.duration_s * 39.0);
    for f in ["report.json", "trajectory.png", "plan/tour.json"] {
        assert!(cfg.out.join(f).is_file(), "{f} missing");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cfg.out.join("report.json")).unwrap())
            .unwrap();
    for key in [
        "collisions",
        "min_clearance_m",
        "loc_rmse_m",
        "loc_max_error_m",
        "heading_rmse_deg",
        "coverage",
        "skipped_m",
        "planned_length_m",
        "driven_length_m",
        "duration_s",
        "loop_p50_ms",
        "loop_p99_ms",
        "deadline_misses",
    ] {
        assert!(report.get(key).is_some(), "report.json lacks {key}");
    }
    let carmen = std::fs::read_to_string(dir.path().join("a.carmen")).unwrap();
    let scans = carmen
        .lines()
        .filter(|l| l.starts_with("ROBOTLASER1"))
        .count();
    assert!(scans as f64 >= a.duration_s * 35.0, "{scans} scans");

    // Same seed, same run: everything but the wall-clock timing is identical.
    let b = run(&config(map.clone(), dir.path().join("b"), 7)).unwrap();
    let strip = |mut r: hil_sim::run::Report| {
        r.loop_p50_ms = 0.0;
        r.loop_p99_ms = 0.0;
        r.loop_max_ms = 0.0;
        r.deadline_misses = 0;
        r
    };
    assert_eq!(strip(a.clone()), strip(b));
    // Another seed puts people and boxes elsewhere.
    let c = run(&config(map, dir.path().join("c"), 8)).unwrap();
    assert_ne!(strip(a).driven_length_m, strip(c).driven_length_m);
}
