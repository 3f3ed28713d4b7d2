//! The robot's onboard software as a library, so the simulator and the tests call the same code
//! the `robot` binary runs.

pub mod cmd;
pub mod devices;
pub mod navigate;
pub mod plan;
pub mod synth;
