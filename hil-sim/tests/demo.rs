//! `hil-sim demo` end to end on the corner shop, up to the robot's upload: the plan, the HIL
//! report and the dock's data land in the demo folder, and the dock stored every segment of the
//! run under the header's run id. Needs the `robot` binary built (`cargo build -p robot`).

use clap::Parser;
use hil_sim::demo::{run, DemoArgs, DemoConfig, ROBOT_NAME, STORE_NAME};

#[test]
fn the_demo_plans_drives_and_uploads_into_its_folder() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demo");
    let args = DemoArgs::try_parse_from([
        "hil-sim demo",
        "--out",
        out.to_str().unwrap(),
        "--no-serve",
        "--until",
        // After the merge with the processing branch: drop `--until drive` and also assert
        // out/semantic_map.png, out/evaluation.json and outcome.runs[0] "processed".
        "drive",
        "--products",
        "12",
        "--departments",
        "3",
        "--speedup",
        "2",
        "--camera-rate",
        "0.5",
        "--people",
        "1",
        "--boxes",
        "0",
    ])
    .unwrap();
    let cfg = DemoConfig::from_args(&args).unwrap();
    let started = std::time::Instant::now();
    let outcome = run(&cfg).unwrap();
    eprintln!(
        "demo up to the upload in {:.1} s: {:?}",
        started.elapsed().as_secs_f64(),
        outcome.stage_times
    );

    for f in ["tour.json", "sides.json", "plan.png", "report.json"] {
        assert!(out.join("plan").join(f).is_file(), "plan/{f} missing");
    }
    assert!(out.join("stock.json").is_file());
    assert!(out.join("catalog").join("catalog.json").is_file());
    assert!(out.join("hil").join("report.json").is_file());
    assert!(out.join("hil").join("trajectory.png").is_file());
    let profile = out.join("dock").join("stores").join(STORE_NAME);
    for f in ["map.yaml", "tour.json", "sides.json", "library.bin"] {
        assert!(profile.join(f).is_file(), "store profile {f} missing");
    }
    assert!(profile.join("catalog").join("catalog.json").is_file());

    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("hil").join("report.json")).unwrap(),
    )
    .unwrap();
    assert!(report["camera_frames"].as_u64().unwrap() > 0, "{report}");

    assert_eq!(outcome.runs.len(), 1);
    let day = &outcome.runs[0];
    // The dock names the run; after the merge (runs named by their header's run id, C2) this
    // becomes `assert!(day.run_id.starts_with("demo-robot-"))`.
    assert!(!day.run_id.is_empty());
    assert!(day.segments > 0);
    let db = rusqlite::Connection::open(out.join("dock").join("dock.sqlite")).unwrap();
    let stored: i64 = db
        .query_row(
            "SELECT COUNT(*) FROM segments WHERE run_id = ?1",
            [day.dock_id],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(stored as u64, day.segments);
    let robot: String = db
        .query_row(
            "SELECT b.name FROM runs r JOIN robots b ON b.id = r.robot_id WHERE r.id = ?1",
            [day.dock_id],
            |r| r.get(0),
        )
        .unwrap();
    assert_eq!(robot, ROBOT_NAME);
    let stages: Vec<&str> = outcome
        .stage_times
        .iter()
        .map(|(s, _)| s.as_str())
        .collect();
    assert_eq!(stages, ["store", "dock", "drive (day 1)", "total"]);
}
