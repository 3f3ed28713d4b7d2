//! The robot's onboard software as a library, so the simulator and the tests call the same code
//! the `robot` binary runs.

pub mod boot;
pub mod camera;
pub mod cmd;
pub mod control;
pub mod devices;
pub mod laser;
pub mod localize;
pub mod mapping;
pub mod navigate;
pub mod plan;
pub mod runlog;
pub mod synth;
pub mod upload;
