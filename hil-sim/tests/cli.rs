//! The standalone fakes and the robot's probes, as an engineer runs them.

use hil_sim::fakes::faults::Faults;
use hil_sim::fakes::roboclaw::{RoboClaw, RoboClawModel};
use hil_sim::fakes::runner::spawn;
use hil_sim::fakes::utm30lx::Utm30lx;
use hil_sim::world::scene::RectRoom;
use robot::cmd::probe::{run, Args, Device};
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

#[test]
fn standalone_fake_links_and_cleans_up_on_sigterm() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("hil/lidar");
    let mut child = Command::new(env!("CARGO_BIN_EXE_hil-sim"))
        .args(["lidar", "--link"])
        .arg(&link)
        .args(["--fault", "latency=2"])
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    while !link.exists() && t0.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(link.exists(), "link not created");
    assert!(std::fs::read_link(&link).unwrap().starts_with("/dev/pts"));
    let probe = run(Args {
        device: Device::Lidar {
            port: link.clone(),
            scans: 3,
            intensities: true,
        },
    });
    assert!(probe.is_ok(), "{probe:?}");
    // Only the PID this test started.
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}");
    assert!(link.symlink_metadata().is_err(), "link left behind");
}

#[test]
fn probes_fail_clearly_on_the_wrong_device() {
    let dir = tempfile::tempdir().unwrap();
    let lidar = Arc::new(Mutex::new(Utm30lx::new(
        Box::new(RectRoom::default()),
        Instant::now(),
    )));
    let motor = Arc::new(Mutex::new(RoboClaw::new(
        RoboClawModel::default(),
        Instant::now(),
    )));
    let _l = spawn(lidar, &dir.path().join("lidar"), Faults::default(), 1).unwrap();
    let _m = spawn(motor, &dir.path().join("motor"), Faults::default(), 1).unwrap();
    let motor_probe = |port| Device::Motor {
        port,
        address: 0x80,
        wheel_radius_m: 0.1,
        wheel_base_m: 0.5,
        counts_per_rev: 2000.0,
    };
    let lidar_probe = |port| Device::Lidar {
        port,
        scans: 2,
        intensities: false,
    };
    assert!(run(Args {
        device: motor_probe(dir.path().join("motor"))
    })
    .is_ok());
    let err = run(Args {
        device: motor_probe(dir.path().join("lidar")),
    })
    .unwrap_err();
    assert!(
        format!("{err:#}").contains("did not answer properly"),
        "{err:#}"
    );
    let err = run(Args {
        device: lidar_probe(dir.path().join("motor")),
    })
    .unwrap_err();
    assert!(
        format!("{err:#}").contains("did not answer properly"),
        "{err:#}"
    );
    let err = run(Args {
        device: lidar_probe(dir.path().join("absent")),
    })
    .unwrap_err();
    assert!(format!("{err:#}").contains("No such file"), "{err:#}");
}
