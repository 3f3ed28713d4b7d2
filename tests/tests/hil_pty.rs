//! The real `robot` binary against the fake laser and motor controller on pseudo-terminals, in
//! real time, for over a minute in a store with people walking about: the hardware-in-the-loop run
//! an engineer does before taking a build to a store.

use hil_sim::run::{run, RunConfig, Transport};
use hil_sim::world::body::SlipModel;
use robot::synth::{generate, SynthParams};

#[test]
fn robot_binary_drives_a_minute_over_ptys() {
    let dir = tempfile::tempdir().unwrap();
    let store = generate(&SynthParams {
        seed: 5,
        aisles: 3,
        width_m: 18.0,
        height_m: 12.0,
        ..SynthParams::default()
    })
    .unwrap();
    let map = shared::map_io::save_ros_map(&store.grid, dir.path(), "store").unwrap();
    let cfg = RunConfig {
        // The subject is the binary over ptys in real time; how localization copes with the
        // measured slip is the sweep's and the slip tests' (docs/amcl.md).
        slip: SlipModel::Gentle,
        map,
        tour: None,
        seed: 11,
        people: 3,
        boxes: 0,
        transport: Transport::Pty,
        out: dir.path().join("run"),
        carmen: None,
        max_duration_s: Some(70.0),
        speed_mps: 0.5,
        robot_bin: None,
        control: None,
        camera: None,
    };
    let r = run(&cfg).unwrap();
    eprintln!("{r:#?}");
    assert!(r.duration_s >= 60.0 || r.finished, "ran {} s", r.duration_s);
    assert_eq!(r.collisions, 0);
    assert!(r.loc_rmse_m <= 0.05, "loc rmse {}", r.loc_rmse_m);
    assert!(
        r.heading_rmse_deg <= 2.0,
        "heading rmse {}",
        r.heading_rmse_deg
    );
    // Real time on a shared 2-core machine: nearly every 25 ms cycle ran, few overran.
    assert!(
        r.cycles as f64 >= 0.9 * 40.0 * r.duration_s,
        "{} cycles",
        r.cycles
    );
    assert!(
        r.deadline_misses as f64 <= 0.01 * r.cycles as f64,
        "{} misses",
        r.deadline_misses
    );
    assert!(r.driven_length_m > 20.0, "drove {} m", r.driven_length_m);
    let robot = cfg.out.join("robot");
    for f in ["poses.tsv", "events.tsv", "summary.json"] {
        assert!(robot.join(f).is_file(), "{f} missing");
    }
    assert!(cfg.out.join("trajectory.png").is_file());
}
