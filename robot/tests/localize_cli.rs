//! `robot localize` end to end: a drive on a real store map is written as a CARMEN log with
//! our writer, the binary localizes over it, and its poses are compared with the truth.

use robot::localize::carmen::CarmenWriter;
use robot::localize::drive::{connect, pixel_waypoints, Drive, DriveParams, Errors, Frame};
use shared::geometry::Pose2;
use shared::map_io::load_ros_map;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::Command;

fn map_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/maps/vrai_store28")
}

fn write_log(path: &Path, frames: &[Frame], laser: Pose2) {
    let file = std::fs::File::create(path).expect("log");
    let mut w = CarmenWriter::new(BufWriter::new(file));
    w.write_header().expect("header");
    for f in frames {
        w.write_odom(f.odom, f.v, f.w, f.t_s).expect("odom");
        w.write_scan(&f.scan, f.odom, laser, f.t_s).expect("scan");
    }
    w.flush().expect("flush");
}

/// `t x y yaw cov_xx cov_yy cov_yawyaw particles` lines.
fn read_poses(path: &Path) -> Vec<(f64, Pose2, [f64; 3], usize)> {
    std::fs::read_to_string(path)
        .expect("poses")
        .lines()
        .map(|l| {
            let v: Vec<&str> = l.split('\t').collect();
            assert_eq!(v.len(), 8, "{l}");
            let n = |i: usize| v[i].parse::<f64>().expect("number");
            (
                n(0),
                Pose2::new(n(1), n(2), n(3)),
                [n(4), n(5), n(6)],
                v[7].parse().expect("count"),
            )
        })
        .collect()
}

fn localize(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_robot"))
        .arg("localize")
        .args(args)
        .output()
        .expect("run robot")
}

#[test]
fn localizes_a_simulated_log() {
    let dir = map_dir();
    let yaml = dir.join("map.yaml");
    let grid = load_ros_map(&yaml).expect("map").grid;
    let text = std::fs::read_to_string(dir.join("final_path.txt")).expect("tour");
    let path = connect(&grid, &pixel_waypoints(&text, &grid)[..9]);
    let drive = DriveParams::default();
    let laser = drive.laser_pose;
    let frames: Vec<Frame> = Drive::new(&grid, &path, drive, 21).collect();
    let tmp = tempfile::tempdir().expect("tmp");
    let log = tmp.path().join("drive.clf");
    write_log(&log, &frames, laser);

    // Started from the first odometry pose, which the simulator puts at the truth.
    let out = tmp.path().join("poses.tsv");
    let run = localize(&[
        "--map",
        yaml.to_str().expect("utf-8"),
        "--carmen",
        log.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let poses = read_poses(&out);
    assert_eq!(poses.len(), frames.len(), "one line per scan");
    for (p, f) in poses.iter().zip(&frames) {
        assert!((p.0 - f.t_s).abs() < 1e-5);
        assert!(p.2.iter().all(|c| c.is_finite() && *c >= 0.0));
        assert!(p.3 >= 500 && p.3 <= 2000);
    }
    let e = Errors::of(
        poses
            .iter()
            .zip(&frames)
            .skip(40)
            .map(|(p, f)| (p.1, f.truth)),
    );
    let last = frames.last().expect("frames");
    println!(
        "{} scans: rmse {:.4} m, {:.3} deg, max {:.3} m; odometry off by {:.2} m",
        e.samples,
        e.rmse_m,
        e.rmse_yaw_rad.to_degrees(),
        e.max_m,
        last.odom.position().dist(last.truth.position())
    );
    assert!(e.rmse_m < 0.04, "{e:?}");
    assert!(e.rmse_yaw_rad.to_degrees() < 1.5, "{e:?}");

    // From a start given 30 cm and 5° off.
    let t0 = frames[0].truth;
    let init = format!("{},{},{}", t0.x + 0.3, t0.y - 0.1, t0.theta + 0.09);
    let out2 = tmp.path().join("poses2.tsv");
    let run = localize(&[
        "--map",
        yaml.to_str().expect("utf-8"),
        "--carmen",
        log.to_str().expect("utf-8"),
        "--init",
        &init,
        "--seed",
        "3",
        "--out",
        out2.to_str().expect("utf-8"),
    ]);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let poses2 = read_poses(&out2);
    let e2 = Errors::of(
        poses2
            .iter()
            .zip(&frames)
            .skip(200)
            .map(|(p, f)| (p.1, f.truth)),
    );
    assert!(e2.rmse_m < 0.04, "{e2:?}");
}

#[test]
fn a_malformed_log_is_refused_with_its_line() {
    let tmp = tempfile::tempdir().expect("tmp");
    let log = tmp.path().join("bad.clf");
    let mut f = std::fs::File::create(&log).expect("log");
    writeln!(
        f,
        "# CARMEN Logfile\nODOM 1 2 0 0 0 0 5.0 h 5.0\nFLASER 3 1.0 2.0"
    )
    .expect("write");
    drop(f);
    let yaml = map_dir().join("map.yaml");
    let out = tmp.path().join("poses.tsv");
    let run = localize(&[
        "--map",
        yaml.to_str().expect("utf-8"),
        "--carmen",
        log.to_str().expect("utf-8"),
        "--out",
        out.to_str().expect("utf-8"),
    ]);
    assert!(!run.status.success());
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(
        err.contains("line 3") && err.contains("num_readings"),
        "{err}"
    );
    assert!(!out.exists());
}
