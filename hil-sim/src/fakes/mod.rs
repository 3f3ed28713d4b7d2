//! Fake serial devices on pseudo-terminals: the UTM-30LX laser and the RoboClaw controller, the
//! pty plumbing they run on, and fault injection.

pub mod faults;
pub mod pty;
pub mod roboclaw;
pub mod runner;
pub mod utm30lx;
