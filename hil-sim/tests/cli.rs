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
            soak: None,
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
        soak: None,
    };
    let lidar_probe = |port| Device::Lidar {
        port,
        scans: 2,
        intensities: false,
        soak: None,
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

/// `--soak` keeps the stream and the exchange going through a stall and a vanishing device.
#[test]
fn soak_probes_ride_through_stalls_and_vanishing() {
    let dir = tempfile::tempdir().unwrap();
    let faults = Faults {
        stall: Some(hil_sim::fakes::faults::Window {
            period: Duration::from_millis(1500),
            length: Duration::from_millis(500),
        }),
        vanish: Some(hil_sim::fakes::faults::Window {
            period: Duration::from_millis(2300),
            length: Duration::from_millis(300),
        }),
        ..Faults::default()
    };
    let lidar = Arc::new(Mutex::new(Utm30lx::new(
        Box::new(RectRoom::default()),
        Instant::now(),
    )));
    let motor = Arc::new(Mutex::new(RoboClaw::new(
        RoboClawModel::default(),
        Instant::now(),
    )));
    let _l = spawn(lidar, &dir.path().join("lidar"), faults.clone(), 1).unwrap();
    let _m = spawn(motor, &dir.path().join("motor"), faults, 1).unwrap();
    // Plain probes give up at the first stall; the soak must ride through several.
    let plain = run(Args {
        device: Device::Lidar {
            port: dir.path().join("lidar"),
            scans: 200,
            intensities: false,
            soak: None,
        },
    });
    assert!(plain.is_err(), "the stall did not happen");
    let soak = run(Args {
        device: Device::Lidar {
            port: dir.path().join("lidar"),
            scans: 0,
            intensities: false,
            soak: Some(4.0),
        },
    });
    assert!(soak.is_ok(), "{soak:?}");
    let soak = run(Args {
        device: Device::Motor {
            port: dir.path().join("motor"),
            address: 0x80,
            wheel_radius_m: 0.1,
            wheel_base_m: 0.5,
            counts_per_rev: 2000.0,
            soak: Some(3.0),
        },
    });
    assert!(soak.is_ok(), "{soak:?}");
}
