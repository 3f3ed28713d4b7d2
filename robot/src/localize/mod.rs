//! Localization on the store map: adaptive Monte Carlo localization (paper IV-B runs ROS amcl;
//! this is our own), the CARMEN logs it is replayed from, and a simulated drive to judge it by.
//!
//! The filter ([`Amcl`]) follows Thrun, Burgard & Fox, *Probabilistic Robotics* (2005): the
//! odometry motion model (table 5.6), the likelihood-field sensor model (table 6.3), low-variance
//! resampling (table 4.4) and Augmented MCL's random-particle recovery (table 8.3), with the
//! particle count set by KLD-sampling (Fox, "Adapting the sample size in particle filters through
//! KLD-sampling", IJRR 2003). docs/amcl.md gives the defaults, why, and what they were measured
//! against.

mod amcl;
pub mod carmen;
pub mod drive;
mod field;
mod kld;
pub mod motion;
mod scan_match;
pub mod track_error;

pub use amcl::Amcl;
pub use scan_match::ScanMatchParams;

use shared::geometry::Pose2;

/// How the beams of one scan combine into a particle's weight.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum BeamCombination {
    /// The product of the per-beam likelihoods (Thrun's table 6.3), summed in log space.
    LogProduct,
    /// ROS amcl's heuristic: the sum of the cubed per-beam likelihoods. Flatter than the
    /// product, so it forgives correlated beams but pins the pose down less tightly.
    SumOfCubes,
}

/// The filter's knobs. `Default` holds our defaults; docs/amcl.md says why each was chosen.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AmclParams {
    /// Particle count bounds for KLD-sampling.
    pub min_particles: usize,
    pub max_particles: usize,
    /// KLD-sampling's bound on the Kullback-Leibler error (Fox's ε).
    pub kld_err: f64,
    /// The standard normal quantile z_{1−δ} of KLD-sampling (Fox's formula takes the quantile
    /// itself: 2.33 for δ = 0.01). ROS amcl's `kld_z: 0.99` is plugged into the same formula as
    /// a quantile, so it means z = 0.99 there.
    pub kld_z: f64,
    /// Odometry motion model noise, differential drive (Thrun table 5.6), as variances per unit
    /// motion squared: σ_rot1 = √(a1·rot1² + a2·trans²), σ_trans = √(a3·trans² + a4·(rot1² +
    /// rot2²)), σ_rot2 = √(a1·rot2² + a2·trans²).
    pub alpha: [f64; 4],
    /// Beams used per update, evenly subsampled from the scan's valid returns.
    pub laser_max_beams: usize,
    /// Likelihood-field mixture: weight of the Gaussian around the nearest obstacle, weight of
    /// the uniform over [0, laser_max_range], and the Gaussian's σ (m).
    pub z_hit: f64,
    pub z_rand: f64,
    pub sigma_hit: f64,
    /// Beams at or beyond this (m), or beyond the scan's own maximum, are skipped.
    pub laser_max_range: f64,
    /// The distance field saturates here (m): an endpoint farther from every obstacle scores
    /// as one at this distance.
    pub likelihood_max_dist: f64,
    /// The filter updates only after the base moved this far (m) or turned this much (rad)
    /// since the last update.
    pub update_min_d: f64,
    pub update_min_a: f64,
    /// Resample every this many updates.
    pub resample_interval: u32,
    /// Augmented MCL's averaging rates of the measurement likelihood; random particles are
    /// injected while the fast average is below the slow one. Either at 0 turns recovery off,
    /// the default: people around the robot drag the fit down as a lost robot's does, and an
    /// injected particle that happens to fit the scan better elsewhere takes the estimate
    /// metres away (in the simulated store a shopper filling the scan; on the shared museum
    /// log, FHW, a turn in place among visitors, from 0.2 m error to 30 m). ROS1 amcl ships
    /// with it off too.
    pub recovery_alpha_slow: f64,
    pub recovery_alpha_fast: f64,
    /// The laser in the robot base frame.
    pub laser_pose: Pose2,
    /// How beams combine into a weight.
    pub beam_combination: BeamCombination,
    /// With [`BeamCombination::LogProduct`], the scan's log-likelihood is scaled by this (each
    /// beam's likelihood raised to this power): neighbouring beams share map errors, so 60 of
    /// them carry less evidence than 60 independent ones, and full weight makes the particle
    /// weights so uneven that resampling collapses the set onto a few particles even where
    /// the scan cannot tell poses apart.
    pub beam_exponent: f64,
    /// Online odometry scale calibration: wheels slip and their radii are not the nominal
    /// ones, so odometry measures distance a little long or short and the estimate runs ahead
    /// of (or behind) the robot between corrections, most where the map constrains the
    /// position along the track weakly (a long wall). Each converged update moves the scale
    /// applied to odometry translation by this fraction of the along-track correction per
    /// metre driven (0 turns calibration off) ...
    pub odom_scale_gain: f64,
    /// ... within 1 ± this.
    pub odom_scale_limit: f64,
    /// Beams that end farther than this (m) from every mapped obstacle, seen from where a
    /// converged filter predicts the robot is, hit something the map does not have (a person,
    /// a box) and are left out of the update; 0 keeps every beam. Kept in, a box standing
    /// 0.2–0.5 m off a shelf scored best for particles that put its face on the shelf, and
    /// dragged the estimate up to 14 cm toward it. ROS amcl's `do_beamskip` has the same aim
    /// (off by default there), decided per particle.
    pub unmapped_beam_m: f64,
    /// ... unless more than this fraction of the valid beams would go: then the pose, not the
    /// scene, is what disagrees, and every beam counts. At 0.35 or 0.5 a kidnapped filter
    /// that had settled 0.1–0.2 m off stayed there (`recovers_from_kidnapping`): the beams
    /// that said so were the ones left out.
    pub unmapped_max_fraction: f64,
    /// Scan-to-map matching of each odometry step before the motion model
    /// ([`ScanMatchParams`]); logs recorded without it replay without it.
    #[serde(default = "ScanMatchParams::off")]
    pub scan_match: ScanMatchParams,
}

impl Default for AmclParams {
    fn default() -> Self {
        Self {
            min_particles: 500,
            max_particles: 2000,
            kld_err: 0.05,
            kld_z: 2.33,
            alpha: [0.05, 0.002, 0.02, 0.0005],
            laser_max_beams: 60,
            z_hit: 0.95,
            z_rand: 0.05,
            sigma_hit: 0.08,
            laser_max_range: 30.0,
            likelihood_max_dist: 1.0,
            update_min_d: 0.05,
            update_min_a: 0.05,
            resample_interval: 1,
            recovery_alpha_slow: 0.0,
            recovery_alpha_fast: 0.0,
            laser_pose: Pose2::new(0.20, 0.0, 0.0),
            beam_combination: BeamCombination::LogProduct,
            beam_exponent: 0.1,
            odom_scale_gain: 0.005,
            odom_scale_limit: 0.05,
            unmapped_beam_m: 0.15,
            unmapped_max_fraction: 0.25,
            scan_match: ScanMatchParams::default(),
        }
    }
}

impl AmclParams {
    /// The defaults for a filter that does not know where it starts. Random-particle recovery
    /// is on (the rates the ROS docs suggest): the set can settle on a place that only looks
    /// like the right one, and only injected particles find the right one again
    /// (`global_localization_converges_in_a_distinctive_room`). Up to 60 000 particles: spread
    /// over a building of a few thousand m², 2000 rarely put one near enough to the truth to
    /// be kept, and on three of the five shared logs some seed never converged
    /// (`cargo bench -p robot --bench laser_logs`); KLD-sampling brings the count down as soon
    /// as the belief narrows.
    pub fn global() -> Self {
        Self {
            max_particles: 60_000,
            recovery_alpha_slow: 0.001,
            recovery_alpha_fast: 0.1,
            ..Self::default()
        }
    }
}

/// The filter's belief: the particles' weighted mean and covariance (x, y, yaw; yaw by circular
/// mean, its deviations wrapped), and how many particles it rests on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseEstimate {
    pub pose: Pose2,
    pub cov: [[f64; 3]; 3],
    pub particles: usize,
}

/// Why a filter could not be built.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum AmclError {
    #[error("bad parameter `{name}`: {msg}")]
    BadParameter { name: &'static str, msg: String },
    #[error("the map has no free cell to put a particle in")]
    NoFreeSpace,
    #[error("the map is too large for the likelihood field ({0} cells)")]
    MapTooLarge(usize),
}
