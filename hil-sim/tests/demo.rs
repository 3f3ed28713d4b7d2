//! `hil-sim demo` end to end on the corner shop: the plan, the HIL report and the dock's data
//! land in the demo folder, the dock stored every segment of the run under the header's run id
//! and processed it; then the folder's dock is served again and headless Chromium opens the
//! run's page: every department of the ground truth is in the legend, and clicking a section
//! lists its products (screenshot `target/artifacts/demo-viewer.png`). Needs the `robot` binary
//! built (`cargo build -p robot`) and Debian's `chromium` (`.ci/test-deps`).

use browser_driver::Driver;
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
    // The robot drove the whole tour (a robot stuck on a wall once ran into the time limit here).
    assert_eq!(report["finished"], serde_json::json!(true), "{report}");

    assert_eq!(outcome.runs.len(), 1);
    let day = &outcome.runs[0];
    // The dock names the run by its log header's run id (the robot's name and the start).
    assert!(day.run_id.starts_with(ROBOT_NAME), "{}", day.run_id);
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
    // The run log carries the simulated camera's calibration, which the dock projects with.
    let calibration: String = db
        .query_row(
            "SELECT calibration_json FROM runs WHERE id = ?1",
            [day.dock_id],
            |r| r.get(0),
        )
        .unwrap();
    let calibration: serde_json::Value = serde_json::from_str(&calibration).unwrap();
    let k = &calibration["camera"]["intrinsics"];
    assert_eq!(
        (k["width"].as_u64(), k["height"].as_u64()),
        (Some(640), Some(480)),
        "{k}"
    );
    let stages: Vec<&str> = outcome
        .stage_times
        .iter()
        .map(|(s, _)| s.as_str())
        .collect();
    eprintln!("stages: {stages:?}");
    assert_eq!(stages.first(), Some(&"store"));
    assert_eq!(stages.last(), Some(&"total"));
    assert!(
        stages.iter().any(|s| s.starts_with("process")),
        "{stages:?}"
    );

    // Processed: the semantic map, its evaluation against the stocking, and the dock's rows.
    let status: String = db
        .query_row(
            "SELECT COUNT(*) FROM sections s JOIN runs r ON r.id = s.run_id WHERE r.id = ?1",
            [day.dock_id],
            |r| r.get::<_, i64>(0),
        )
        .map(|n| n.to_string())
        .unwrap();
    assert_ne!(status, "0", "no department sections stored");
    let png = std::fs::read(out.join("semantic_map.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let eval: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("evaluation.json")).unwrap())
            .unwrap();
    for key in [
        "overall_department_error",
        "mean_department_length_error_m",
        "misclassified_before",
        "misclassified_after",
        "precision",
        "recall",
        "per_department",
    ] {
        assert!(
            eval.get(key).is_some(),
            "evaluation.json lacks {key}: {eval}"
        );
    }
    let overall = eval["overall_department_error"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&overall), "{overall}");

    // The processed demo run in a real browser, served again from the demo's folder.
    let truth = hil_sim::stock::load_stocking(&out.join("stock.json")).unwrap();
    let truth_departments: std::collections::BTreeSet<String> = truth
        .sides
        .iter()
        .flat_map(|s| s.sections.iter().map(|x| x.department.clone()))
        .collect();
    // The section with the most products on the run's semantic map, to click.
    let map = semantic::SemanticMap::load(
        &dock::jobs::semantic::run_dir(&out.join("dock"), day.dock_id).join("semantic.json"),
    )
    .unwrap();
    let on = |s: &semantic::result::DepartmentSection| {
        map.objects
            .iter()
            .filter(|o| {
                o.shelf == s.shelf
                    && o.side == s.side
                    && o.along_m >= s.start_m
                    && o.along_m < s.end_m
            })
            .count()
    };
    let (k, section) = map
        .sections
        .iter()
        .enumerate()
        .max_by_key(|(_, s)| on(s))
        .unwrap();
    assert!(on(section) > 0, "no section has products");
    let name = map.department_name(&section.department).to_string();
    drop(db);
    let dock = hil_sim::demo::dock::Dock::open(&out.join("dock"), 0).unwrap();
    let mut page = browser_driver::Chromium::launch();
    page.navigate(&format!("{}/runs/{}", dock.url(), day.dock_id));
    page.wait_for(
        "the run page",
        "document.readyState === 'complete' && document.querySelector('#legend li') !== null",
    );
    let legend =
        page.eval("[...document.querySelectorAll('#legend li')].map(li => li.dataset.department)");
    let legend: Vec<String> = serde_json::from_value(legend).unwrap();
    for d in &truth_departments {
        assert!(
            legend.contains(d),
            "{d} of the stocking is not in the legend {legend:?}"
        );
    }
    page.click(&format!(".band[data-section=\"{k}\"]"));
    page.wait_for(
        "the section's products",
        "document.querySelectorAll('#products .product').length > 0",
    );
    let title = page.eval("document.querySelector('#panel .title').textContent");
    assert_eq!(title, serde_json::json!(name));
    let png = page.screenshot_png();
    let shot = browser_driver::artifacts_dir().join("demo-viewer.png");
    std::fs::write(&shot, &png).unwrap();
    eprintln!(
        "section {k} ({name}) clicked; screenshot {}",
        shot.display()
    );
    dock.stop().unwrap();
}
