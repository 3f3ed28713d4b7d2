//! Cost of one control cycle in a realistic run: AMCL pinned at 2000 particles × 60 beams and
//! updating on every scan (no gating), plus the obstacle avoidance over the full 1081-beam scan,
//! in the default synthetic store with people and boxes. One thread per run, so the figure is
//! one core's. Prints p50 / p99 / max of `Controller::step` next to the robot's default
//! configuration (KLD-adaptive particle count, gated updates), each also without the scan
//! matcher, to show its cost.
//!
//! `cargo bench -p hil-sim --bench cycle_cost` (env `CYCLE_SECONDS`, default 120 s simulated).

use hil_sim::run::{RunConfig, Transport};
use robot::control::step::ControlConfig;
use robot::localize::ScanMatchParams;
use robot::synth::{generate, SynthParams};
use std::path::PathBuf;

fn main() {
    let seconds: f64 = std::env::var("CYCLE_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(120.0);
    let out = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/cycle_cost");
    let store = match generate(&SynthParams::default()) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("cannot generate the store: {e}");
            return;
        }
    };
    let map = match shared::map_io::save_ros_map(&store.grid, &out, "store") {
        Ok(m) => m,
        Err(e) => {
            eprintln!("cannot save the store: {e}");
            return;
        }
    };
    let mut pinned = ControlConfig::default();
    pinned.amcl.min_particles = 2000;
    pinned.amcl.max_particles = 2000;
    pinned.amcl.laser_max_beams = 60;
    pinned.amcl.update_min_d = 0.0;
    pinned.amcl.update_min_a = 0.0;
    println!(
        "{:<44} {:>8} {:>9} {:>9} {:>9}",
        "configuration", "cycles", "p50_ms", "p99_ms", "max_ms"
    );
    let mut unmatched = pinned.clone();
    unmatched.amcl.scan_match = ScanMatchParams::off();
    let mut default_unmatched = ControlConfig::default();
    default_unmatched.amcl.scan_match = ScanMatchParams::off();
    for (k, (name, control)) in [
        ("2000 particles x 60 beams, every scan + HL", pinned),
        ("  the same without scan matching", unmatched),
        (
            "robot default (KLD 500-2000, gated) + HL",
            ControlConfig::default(),
        ),
        ("  the same without scan matching", default_unmatched),
    ]
    .into_iter()
    .enumerate()
    {
        let cfg = RunConfig {
            slip: Default::default(),
            map: map.clone(),
            tour: None,
            seed: 1,
            people: 4,
            boxes: 3,
            transport: Transport::Inproc,
            out: out.join(format!("run{k}")),
            carmen: None,
            max_duration_s: Some(seconds),
            speed_mps: 0.5,
            robot_bin: None,
            control: Some(control),
            camera: None,
        };
        match hil_sim::run::run(&cfg) {
            Ok(r) => println!(
                "{:<44} {:>8} {:>9.3} {:>9.3} {:>9.3}",
                name, r.cycles, r.loop_p50_ms, r.loop_p99_ms, r.loop_max_ms
            ),
            Err(e) => eprintln!("{name}: {e:#}"),
        }
    }
}
