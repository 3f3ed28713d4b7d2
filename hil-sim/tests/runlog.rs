//! The robot's run log from an in-process run: `robot log check/info/export` read it, the MCAP
//! export reads back with the expected channels and counts, `robot replay` reproduces the run
//! exactly and catches a tampered log.

use hil_sim::run::{run, RunConfig, Transport};
use robot::cmd::log::Command;
use robot::runlog::replay::{replay, ReplayError};
use robot::runlog::summary::summarize;
use robot::runlog::{read_segment, segment_paths, RunReader};
use robot::synth::{generate, SynthParams};
use shared::runlog::{encode_frame, encode_segment_header, Record};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn small_store(dir: &Path) -> PathBuf {
    let store = generate(&SynthParams::corner_shop()).unwrap();
    shared::map_io::save_ros_map(&store.grid, dir, "store").unwrap()
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

/// Rewrites one segment with `edit` applied to its records (valid frames, changed content).
fn rewrite(path: &Path, edit: impl Fn(&mut Vec<(usize, Record)>)) {
    let mut seg = read_segment(path).unwrap();
    edit(&mut seg.records);
    let mut bytes = encode_segment_header(&seg.header).unwrap();
    for (_, r) in &seg.records {
        encode_frame(r, &mut bytes).unwrap();
    }
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn an_inprocess_run_log_checks_exports_and_replays() {
    let dir = tempfile::tempdir().unwrap();
    let map = small_store(dir.path());
    let out = dir.path().join("run");
    let cfg = RunConfig {
        slip: Default::default(),
        map: map.clone(),
        tour: None,
        seed: 5,
        people: 2,
        boxes: 1,
        transport: Transport::Inproc,
        out: out.clone(),
        carmen: None,
        max_duration_s: Some(12.0),
        speed_mps: 0.5,
        robot_bin: None,
        control: None,
        camera: None,
    };
    let report = run(&cfg).unwrap();
    let log = out.join("log");
    assert!(out.join("robot/poses.tsv").is_file());

    // check: intact, closed, ended.
    robot::cmd::log::run(Command::Check {
        log: log.clone(),
        salvage: false,
    })
    .unwrap();
    robot::cmd::log::run(Command::Info { log: log.clone() }).unwrap();
    let s = summarize(RunReader::open(&log).unwrap());
    assert!(s.problems.is_empty(), "{:?}", s.problems);
    assert_eq!(s.counts["header"], 1);
    assert_eq!(s.counts["cycle"], report.cycles);
    assert_eq!(s.counts["pose_estimate"], report.cycles);
    assert_eq!(s.counts["wheel_command"], report.cycles);
    assert_eq!(s.counts["loop_timing"], report.cycles);
    // 40 Hz scans over ~12 s.
    assert!(s.counts["scan"] >= report.cycles * 9 / 10, "{:?}", s.counts);
    assert!((s.duration_s() - 12.0).abs() < 0.5, "{}", s.duration_s());
    let end = s.end.as_ref().unwrap();
    assert_eq!(end.reason, shared::runlog::EndReason::Stopped);
    assert_eq!(end.records_dropped, 0);
    let header = s.header.as_ref().unwrap();
    assert_eq!(header.run_id, "sim-seed5");
    assert_eq!(header.replay.seed, 5);
    assert_eq!(header.map_hash.len(), 64);

    // export: MCAP that reads back with the expected channels and counts.
    let mcap_path = dir.path().join("run.mcap");
    robot::cmd::log::run(Command::Export {
        log: log.clone(),
        out: mcap_path.clone(),
        map: Some(map.clone()),
    })
    .unwrap();
    let bytes = std::fs::read(&mcap_path).unwrap();
    let mut per_topic: BTreeMap<String, (u64, String)> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap().name.clone();
        assert_eq!(m.channel.message_encoding, "json");
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        assert!(v["timestamp"]["sec"].is_u64(), "{}", m.channel.topic);
        let e = per_topic
            .entry(m.channel.topic.clone())
            .or_insert((0, schema));
        e.0 += 1;
    }
    let n = |t: &str| per_topic.get(t).map_or(0, |e| e.0);
    assert_eq!(per_topic["/scan"].1, "foxglove.LaserScan");
    assert_eq!(per_topic["/pose"].1, "foxglove.PoseInFrame");
    assert_eq!(per_topic["/tf"].1, "foxglove.FrameTransform");
    assert_eq!(per_topic["/map"].1, "foxglove.Grid");
    assert_eq!(n("/scan"), s.counts["scan"]);
    assert_eq!(n("/pose"), report.cycles);
    assert_eq!(n("/tf"), report.cycles + 1);
    assert_eq!(n("/map"), 1);
    assert_eq!(n("/camera"), 0);

    // replay: identical.
    let grid = shared::map_io::load_ros_map(&map).unwrap().grid;
    let r = replay(&log, &grid).unwrap();
    assert_eq!(r.cycles, report.cycles);
    assert!(r.outputs_compared >= 3 * report.cycles);
    // The slowest cycles, each paired with its logged duration, slowest first.
    assert_eq!(r.slowest_logged.len(), 5);
    assert_eq!(r.slowest_replayed.len(), 5);
    let logged: Vec<u64> = r
        .slowest_logged
        .iter()
        .map(|c| c.logged_ns.unwrap())
        .collect();
    assert!(logged.windows(2).all(|w| w[0] >= w[1]), "{logged:?}");
    assert!((report.loop_max_ms - logged[0] as f64 * 1e-6).abs() < 1e-6);
    let replayed: Vec<u64> = r.slowest_replayed.iter().map(|c| c.replayed_ns).collect();
    assert!(replayed.windows(2).all(|w| w[0] >= w[1]) && replayed[4] > 0);
    assert!(r
        .slowest_replayed
        .iter()
        .all(|c| c.logged_ns.is_some() && c.cycle >= 1 && c.cycle <= r.cycles));
    robot::cmd::replay::run(robot::cmd::replay::Args {
        log: log.clone(),
        map: None,
    })
    .unwrap();

    // A wheel command changed in the middle of the run: replay names that cycle.
    let tampered = dir.path().join("tampered");
    copy_dir(&log, &tampered);
    let seg = segment_paths(&tampered).unwrap()[0].clone();
    let target_cycle = report.cycles / 2;
    rewrite(&seg, |records| {
        let mut cycles = 0;
        for (_, r) in records.iter_mut() {
            match r {
                Record::Cycle(_) => cycles += 1,
                Record::WheelCommand(w) if cycles == target_cycle => {
                    w.left_mps += 1e-9;
                    return;
                }
                _ => {}
            }
        }
    });
    robot::cmd::log::run(Command::Check {
        log: tampered.clone(),
        salvage: false,
    })
    .unwrap();
    match replay(&tampered, &grid) {
        Err(ReplayError::Differs { cycle, .. }) => assert_eq!(cycle, target_cycle),
        other => panic!("tampering not detected: {other:?}"),
    }
    assert!(robot::cmd::replay::run(robot::cmd::replay::Args {
        log: tampered.clone(),
        map: Some(map.clone()),
    })
    .is_err());

    // A flipped byte: check fails; a wrong map: replay refuses.
    let damaged = dir.path().join("damaged");
    copy_dir(&log, &damaged);
    let seg = segment_paths(&damaged).unwrap()[0].clone();
    let mut b = std::fs::read(&seg).unwrap();
    let mid = b.len() / 2;
    b[mid] ^= 0x40;
    std::fs::write(&seg, b).unwrap();
    assert!(robot::cmd::log::run(Command::Check {
        log: damaged,
        salvage: false,
    })
    .is_err());
    let other = generate(&SynthParams {
        seed: 4,
        aisles: 2,
        width_m: 14.0,
        height_m: 10.0,
        ..SynthParams::default()
    })
    .unwrap();
    let other_map = shared::map_io::save_ros_map(&other.grid, dir.path(), "other").unwrap();
    let e = robot::cmd::replay::run(robot::cmd::replay::Args {
        log,
        map: Some(other_map),
    })
    .unwrap_err();
    assert!(e.to_string().contains("not the run's map"), "{e}");
}
