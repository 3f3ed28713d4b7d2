//! The onboard control loop: a deterministic step ([`step::Controller`]) that localizes, follows
//! the tour and avoids obstacles, and the runners that feed it — live devices ([`live`]) or a
//! simulation (hil-sim) — on an injectable clock.

pub mod clock;
pub mod follow;
pub mod live;
pub mod realtime;
pub mod record;
pub mod step;
pub mod timing;
pub mod tour_file;
