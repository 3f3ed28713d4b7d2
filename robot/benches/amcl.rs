//! Cost and accuracy of the localizer on a simulated store tour.
//!
//! `cargo bench -p robot --bench amcl` (needs `../shared/data/maps` beside the checkout).
//!
//! The tour follows the upstream planner's waypoints on vrai_store28 (0.05 m cells), driven at
//! 0.5 m/s with a UTM-30LX-like laser at 40 Hz and odometry that reads 1 % long and drifts
//! 0.3°/m. It prints (1) the time of one `update()` with 2000 particles × 60 beams, every scan,
//! single thread: p50/p99/max; (2) position and heading RMSE along the tour for ROS1-like,
//! Nav2-like and our defaults, and for variants of ours that each change one choice.

use robot::localize::drive::{connect, pixel_waypoints, Drive, DriveParams, Errors, Frame};
use robot::localize::{Amcl, AmclParams, BeamCombination, ScanMatchParams};
use shared::geometry::Pose2;
use shared::map::OccupancyGrid;
use shared::map_io::load_ros_map;
use std::path::PathBuf;
use std::time::Instant;

/// Waypoints of the upstream tour used (of 242): about 230 m of driving.
const WAYPOINTS: usize = 80;
/// Scans skipped before errors count: the filter starts from a 10 cm / 3° guess.
const SETTLE_SCANS: usize = 80;
const TIMED_UPDATES: usize = 2000;

fn main() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/maps/vrai_store28");
    let grid = match load_ros_map(&dir.join("map.yaml")) {
        Ok(m) => m.grid,
        Err(e) => {
            println!("skipped: {e}");
            return;
        }
    };
    let text = match std::fs::read_to_string(dir.join("final_path.txt")) {
        Ok(t) => t,
        Err(e) => {
            println!("skipped: final_path.txt: {e}");
            return;
        }
    };
    let waypoints = pixel_waypoints(&text, &grid);
    let path = connect(&grid, &waypoints[..WAYPOINTS.min(waypoints.len())]);
    let t0 = Instant::now();
    let frames: Vec<Frame> = Drive::new(&grid, &path, DriveParams::default(), 7).collect();
    println!(
        "vrai_store28: {} x {} cells at {} m; tour of {} waypoints, {:.0} s, {} scans (simulated in {:.1} s)",
        grid.width(),
        grid.height(),
        grid.resolution(),
        WAYPOINTS,
        frames.last().map_or(0.0, |f| f.t_s),
        frames.len(),
        t0.elapsed().as_secs_f64()
    );
    timing(&grid, &frames);
    println!();
    accuracy(&grid, &frames);
}

/// This thread's CPU time in seconds: on a machine shared with other jobs, wall-clock time
/// counts their time slices too.
fn cpu_time_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant the kernel knows.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn start(frames: &[Frame]) -> (Pose2, [[f64; 3]; 3]) {
    let p = frames[0].truth;
    let cov = [[0.01, 0.0, 0.0], [0.0, 0.01, 0.0], [0.0, 0.0, 0.0025]];
    (Pose2::new(p.x + 0.07, p.y - 0.07, p.theta + 0.03), cov)
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

/// Every scan updates, always 2000 particles.
fn timing(grid: &OccupancyGrid, frames: &[Frame]) {
    for (combination, scan_match) in [
        (BeamCombination::LogProduct, ScanMatchParams::default()),
        (BeamCombination::LogProduct, ScanMatchParams::off()),
        (BeamCombination::SumOfCubes, ScanMatchParams::off()),
    ] {
        let params = AmclParams {
            scan_match,
            min_particles: 2000,
            max_particles: 2000,
            update_min_d: 0.0,
            update_min_a: 0.0,
            beam_combination: combination,
            ..AmclParams::default()
        };
        let Ok(mut amcl) = Amcl::new(grid, params, 1) else {
            println!("cannot build the filter");
            return;
        };
        let (mean, cov) = start(frames);
        amcl.init_pose(mean, cov);
        let (mut cpu, mut wall) = (Vec::new(), Vec::new());
        for f in frames.iter().take(TIMED_UPDATES) {
            let (c, t) = (cpu_time_s(), Instant::now());
            let updated = amcl.update(f.odom, &f.scan);
            let (dc, dt) = (cpu_time_s() - c, t.elapsed().as_secs_f64());
            if updated {
                cpu.push(dc * 1e6);
                wall.push(dt * 1e6);
            }
        }
        cpu.sort_by(f64::total_cmp);
        wall.sort_by(f64::total_cmp);
        println!(
            "update(), 2000 particles x 60 beams, {combination:?}, scan matching {}, {} updates, \
             thread CPU time: p50 {:.0} us  p99 {:.0} us  max {:.0} us   (wall clock: p50 {:.0} us  p99 {:.0} us  max {:.0} us)",
            if scan_match.beams == 0 { "off" } else { "on" },
            cpu.len(),
            percentile(&cpu, 0.5),
            percentile(&cpu, 0.99),
            cpu.last().copied().unwrap_or(f64::NAN),
            percentile(&wall, 0.5),
            percentile(&wall, 0.99),
            wall.last().copied().unwrap_or(f64::NAN),
        );
    }
}

fn configs() -> Vec<(&'static str, AmclParams)> {
    let ours = AmclParams::default();
    // ROS1 amcl's documented defaults (wiki.ros.org/amcl). Its default `diff` model draws with
    // standard deviation α·δ² (no square root): at its 0.2 m / π/6 gating that is our variance
    // model with α' = (α·δ)², 0.0016 per metre terms and 0.011 per radian terms.
    let ros1 = AmclParams {
        min_particles: 100,
        max_particles: 5000,
        kld_err: 0.01,
        kld_z: 0.99,
        alpha: [0.011, 0.0016, 0.0016, 0.011],
        laser_max_beams: 30,
        z_hit: 0.95,
        z_rand: 0.05,
        sigma_hit: 0.2,
        likelihood_max_dist: 2.0,
        update_min_d: 0.2,
        update_min_a: std::f64::consts::PI / 6.0,
        resample_interval: 2,
        recovery_alpha_slow: 0.0,
        recovery_alpha_fast: 0.0,
        beam_combination: BeamCombination::SumOfCubes,
        odom_scale_gain: 0.0,
        unmapped_beam_m: 0.0,
        scan_match: ScanMatchParams::off(),
        ..ours.clone()
    };
    // Nav2's documented defaults (docs.nav2.org, configuring AMCL; nav2_bringup params).
    let nav2 = AmclParams {
        min_particles: 500,
        max_particles: 2000,
        kld_err: 0.05,
        kld_z: 0.99,
        alpha: [0.2; 4],
        laser_max_beams: 60,
        z_hit: 0.5,
        z_rand: 0.5,
        sigma_hit: 0.2,
        likelihood_max_dist: 2.0,
        update_min_d: 0.25,
        update_min_a: 0.2,
        resample_interval: 1,
        recovery_alpha_slow: 0.0,
        recovery_alpha_fast: 0.0,
        beam_combination: BeamCombination::SumOfCubes,
        odom_scale_gain: 0.0,
        unmapped_beam_m: 0.0,
        scan_match: ScanMatchParams::off(),
        ..ours.clone()
    };
    vec![
        ("ROS1-like", ros1),
        ("Nav2-like", nav2),
        ("ours", ours.clone()),
        (
            "ours, no odometry scale",
            AmclParams {
                odom_scale_gain: 0.0,
                ..ours.clone()
            },
        ),
        (
            "ours, every beam (no unmapped-beam test)",
            AmclParams {
                unmapped_beam_m: 0.0,
                ..ours.clone()
            },
        ),
        (
            "ours, beam_exponent 1",
            AmclParams {
                beam_exponent: 1.0,
                ..ours.clone()
            },
        ),
        (
            "ours, beam_exponent 0.3",
            AmclParams {
                beam_exponent: 0.3,
                ..ours.clone()
            },
        ),
        (
            "ours, beam_exponent 0.05",
            AmclParams {
                beam_exponent: 0.05,
                ..ours.clone()
            },
        ),
        (
            "ours, sum of cubes",
            AmclParams {
                beam_combination: BeamCombination::SumOfCubes,
                ..ours.clone()
            },
        ),
        (
            "ours, sigma_hit 0.2",
            AmclParams {
                sigma_hit: 0.2,
                ..ours.clone()
            },
        ),
        (
            "ours, sigma_hit 0.05",
            AmclParams {
                sigma_hit: 0.05,
                ..ours.clone()
            },
        ),
        (
            "ours, update_min_d 0.25",
            AmclParams {
                update_min_d: 0.25,
                update_min_a: 0.2,
                ..ours.clone()
            },
        ),
        (
            "ours, every scan",
            AmclParams {
                update_min_d: 0.0,
                update_min_a: 0.0,
                ..ours.clone()
            },
        ),
        (
            "ours, alpha 0.2",
            AmclParams {
                alpha: [0.2; 4],
                ..ours.clone()
            },
        ),
        (
            "ours, 30 beams",
            AmclParams {
                laser_max_beams: 30,
                ..ours.clone()
            },
        ),
        (
            "ours, recovery on",
            AmclParams {
                recovery_alpha_slow: 0.001,
                recovery_alpha_fast: 0.1,
                ..ours.clone()
            },
        ),
        (
            "ours, no scan matching",
            AmclParams {
                scan_match: ScanMatchParams::off(),
                ..ours
            },
        ),
    ]
}

fn accuracy(grid: &OccupancyGrid, frames: &[Frame]) {
    println!(
        "{:<26} {:>9} {:>9} {:>8} {:>8} {:>9} {:>9} {:>9}",
        "config", "rmse m", "rmse deg", "max m", "updates", "particles", "cpu us", "p99 us"
    );
    for (name, params) in configs() {
        let Ok(mut amcl) = Amcl::new(grid, params, 3) else {
            println!("{name:<26} cannot build the filter");
            continue;
        };
        let (mean, cov) = start(frames);
        amcl.init_pose(mean, cov);
        let (mut pairs, mut times, mut particles) = (Vec::new(), Vec::new(), 0usize);
        for (k, f) in frames.iter().enumerate() {
            let c = cpu_time_s();
            let updated = amcl.update(f.odom, &f.scan);
            let dt = (cpu_time_s() - c) * 1e6;
            if updated {
                times.push(dt);
                particles += amcl.estimate().particles;
            }
            if k >= SETTLE_SCANS {
                pairs.push((amcl.predict(f.odom), f.truth));
            }
        }
        let e = Errors::of(pairs);
        let n = times.len();
        let mean_us = times.iter().sum::<f64>() / n.max(1) as f64;
        times.sort_by(f64::total_cmp);
        println!(
            "{name:<26} {:>9.4} {:>9.3} {:>8.3} {:>8} {:>9.0} {:>9.0} {:>9.0}",
            e.rmse_m,
            e.rmse_yaw_rad.to_degrees(),
            e.max_m,
            n,
            particles as f64 / n.max(1) as f64,
            mean_us,
            percentile(&times, 0.99)
        );
    }
}
