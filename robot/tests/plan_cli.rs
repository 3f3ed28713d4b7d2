//! `robot map synth` then `robot plan` as a user runs them: files written, figures consistent.

use std::process::Command;

fn robot() -> Command {
    Command::new(env!("CARGO_BIN_EXE_robot"))
}

#[test]
fn synth_then_plan_writes_tour_png_and_report() {
    let dir = tempfile::tempdir().expect("tempdir");
    let store = dir.path().join("store");
    let out = dir.path().join("plan");
    let s = robot()
        .args(["map", "synth", "--seed", "3", "--out"])
        .arg(&store)
        .output()
        .expect("runs");
    assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
    let p = robot()
        .arg("plan")
        .arg(store.join("store.yaml"))
        .arg("--out")
        .arg(&out)
        .output()
        .expect("runs");
    let stdout = String::from_utf8_lossy(&p.stdout);
    assert!(p.status.success(), "{}", String::from_utf8_lossy(&p.stderr));
    for row in ["Shelf", "Greedy", "Optimal", "% diff GO"] {
        assert!(stdout.contains(row), "Table I row {row} missing:\n{stdout}");
    }
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).expect("report"))
            .expect("json");
    for key in [
        "shelves",
        "segments",
        "shelf_length_m",
        "greedy_length_m",
        "optimal_length_m",
        "lower_bound_m",
        "proven_optimal",
        "plan_seconds",
        "dock",
    ] {
        assert!(report.get(key).is_some(), "report.json lacks {key}");
    }
    let f = |k: &str| report[k].as_f64().expect("number");
    assert!(f("lower_bound_m") <= f("optimal_length_m") + 1e-6);
    assert!(f("optimal_length_m") <= f("greedy_length_m") + 1e-6);
    let tour: shared::tour::Tour =
        serde_json::from_slice(&std::fs::read(out.join("tour.json")).expect("tour")).expect("tour");
    assert_eq!(tour.version, shared::tour::TOUR_FORMAT_VERSION);
    assert_eq!(
        tour.segments.len() as u64,
        report["segments"].as_u64().expect("n")
    );
    let png = image::open(out.join("plan.png")).expect("plan.png decodes");
    assert!(png.width() > 100 && png.height() > 100);
}

#[test]
fn plan_of_a_map_without_shelves_fails_clearly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (w, h) = (120usize, 80usize);
    let mut pgm = format!("P5\n{w} {h}\n255\n").into_bytes();
    for y in 0..h {
        for x in 0..w {
            let wall = x == 0 || y == 0 || x == w - 1 || y == h - 1;
            pgm.push(if wall { 0 } else { 254 });
        }
    }
    std::fs::write(dir.path().join("empty.pgm"), pgm).expect("pgm");
    std::fs::write(
        dir.path().join("empty.yaml"),
        "image: empty.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    .expect("yaml");
    let p = robot()
        .arg("plan")
        .arg(dir.path().join("empty.yaml"))
        .arg("--out")
        .arg(dir.path().join("out"))
        .output()
        .expect("runs");
    assert!(!p.status.success());
    let err = String::from_utf8_lossy(&p.stderr);
    assert!(err.contains("no shelves"), "unclear error: {err}");
    assert!(
        !dir.path().join("out/tour.json").exists(),
        "an empty tour was written"
    );
}

#[test]
fn bad_map_path_names_the_file() {
    let p = robot()
        .args(["plan", "/nonexistent/store.yaml", "--out", "/tmp/never"])
        .output()
        .expect("runs");
    assert!(!p.status.success());
    assert!(String::from_utf8_lossy(&p.stderr).contains("/nonexistent/store.yaml"));
}
