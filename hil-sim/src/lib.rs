//! Hardware-in-the-loop simulation: fake devices on pseudo-terminals that the real `robot`
//! binary talks to, and the world they sense.

pub mod camera;
pub mod catalog;
pub mod demo;
pub mod demo_sweep;
pub mod fakes;
pub mod render;
pub mod run;
pub mod stock;
pub mod world;
