//! `robot map synth` writes a ROS map that loads back to the generated grid, plus its truth.

use robot::synth::{generate, GroundTruth, SynthParams};
use shared::map_io::load_ros_map;
use std::path::Path;
use std::process::{Command, Output};

fn synth(out: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_robot"))
        .args(["map", "synth", "--out"])
        .arg(out)
        .args(extra)
        .output()
        .expect("robot runs")
}

fn files(dir: &Path) -> [Vec<u8>; 3] {
    ["store.pgm", "store.yaml", "ground_truth.json"]
        .map(|f| std::fs::read(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}")))
}

#[test]
fn cli_files_load_back_to_the_generated_store() {
    let dir = tempfile::tempdir().expect("tempdir");
    let args = [
        "--seed",
        "9",
        "--aisles",
        "5",
        "--size",
        "26x18.5",
        "--resolution",
        "0.04",
        "--slam",
    ];
    let out = synth(dir.path(), &args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let want = generate(&SynthParams {
        seed: 9,
        aisles: 5,
        width_m: 26.0,
        height_m: 18.5,
        resolution: 0.04,
        slam_artefacts: true,
    })
    .expect("generates");
    let map = load_ros_map(&dir.path().join("store.yaml")).expect("map loads");
    assert_eq!(map.grid, want.grid);
    let json = std::fs::read_to_string(dir.path().join("ground_truth.json")).expect("truth");
    let truth: GroundTruth = serde_json::from_str(&json).expect("truth parses");
    assert_eq!(truth, want.truth);
    assert_eq!((truth.width_m, truth.height_m), (26.0, 18.52));
}

#[test]
fn cli_output_is_byte_identical_for_a_seed() {
    let a = tempfile::tempdir().expect("tempdir");
    let b = tempfile::tempdir().expect("tempdir");
    let c = tempfile::tempdir().expect("tempdir");
    for (dir, seed) in [(&a, "3"), (&b, "3"), (&c, "4")] {
        let out = synth(dir.path(), &["--seed", seed]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    assert_eq!(files(a.path()), files(b.path()));
    let (fa, fc) = (files(a.path()), files(c.path()));
    assert_ne!(fa[0], fc[0]);
    assert_ne!(fa[2], fc[2]);
}

#[test]
fn cli_refuses_bad_parameters_with_a_message() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (args, needle) in [
        (&["--aisles", "40"][..], "40 aisles"),
        (&["--size", "30"][..], "WIDTHxHEIGHT"),
        (&["--size", "30xabc"][..], "`abc`"),
        (&["--resolution", "1"][..], "resolution"),
        (&["--size", "6x6"][..], "width"),
    ] {
        let out = synth(&dir.path().join("never"), args);
        assert!(!out.status.success(), "{args:?} succeeded");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!dir.path().join("never").exists(), "{args:?} wrote files");
    }
}
