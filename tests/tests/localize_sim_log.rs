//! `robot localize` on a log the simulator wrote: a run in the simulated store with shoppers,
//! recorded as CARMEN (ROBOTLASER1 + ODOM), localized offline, and compared with the ground
//! truth the simulator kept.

use hil_sim::run::score::truth_at;
use hil_sim::run::{run, RunConfig, Transport};
use robot::cmd::localize::{localize_log, Start};
use robot::control::step::ControlConfig;
use robot::localize::carmen::{read_log, scans_with_odometry, OdometrySource};
use robot::synth::{generate, SynthParams};
use shared::geometry::{wrap_angle, Pose2};

#[test]
fn offline_localization_of_a_simulated_run_tracks_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let store = generate(&SynthParams::corner_shop()).unwrap();
    let map = shared::map_io::save_ros_map(&store.grid, dir.path(), "store").unwrap();
    let log = dir.path().join("run.carmen");
    let cfg = RunConfig {
        slip: Default::default(),
        map: map.clone(),
        tour: None,
        seed: 2,
        people: 2,
        boxes: 0,
        transport: Transport::Inproc,
        out: dir.path().join("run"),
        carmen: Some(log.clone()),
        max_duration_s: Some(60.0),
        speed_mps: 0.5,
        robot_bin: None,
        control: None,
        camera: None,
    };
    run(&cfg).unwrap();

    let events = read_log(std::io::BufReader::new(std::fs::File::open(&log).unwrap())).unwrap();
    let scans: Vec<_> = scans_with_odometry(&events, OdometrySource::Flaser)
        .unwrap()
        .into_iter()
        .map(|s| s.record)
        .collect();
    let tour = robot::control::tour_file::read_tour(&cfg.out.join("plan/tour.json")).unwrap();
    let rows = localize_log(
        &store.grid,
        &scans,
        Start::Pose(tour.dock),
        ControlConfig::default().amcl,
        5,
    )
    .unwrap();
    assert!(rows.len() >= 60 * 39, "{} scans localized", rows.len());

    let truth: Vec<(f64, Pose2)> = std::fs::read_to_string(cfg.out.join("truth.tsv"))
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<f64> = l.split('\t').map(|x| x.parse().unwrap()).collect();
            (v[0], Pose2::new(v[1], v[2], v[3]))
        })
        .collect();
    let (mut se, mut sh, mut n) = (0.0, 0.0, 0.0);
    for r in &rows {
        let t = truth_at(&truth, r.t_s).unwrap();
        se += t.position().dist(r.estimate.pose.position()).powi(2);
        sh += wrap_angle(t.theta - r.estimate.pose.theta).powi(2);
        n += 1.0;
    }
    let (rmse, heading) = ((se / n).sqrt(), (sh / n).sqrt().to_degrees());
    eprintln!(
        "offline: {} scans, rmse {rmse:.4} m, heading rmse {heading:.3} deg",
        rows.len()
    );
    assert!(rmse < 0.05, "rmse {rmse}");
    assert!(heading < 1.5, "heading rmse {heading}");
}
