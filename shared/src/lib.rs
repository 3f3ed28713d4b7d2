//! Types and codecs that more than one crate needs: geometry, the occupancy grid, the tour format.
//!
//! The core is `no_std` (with `alloc`) so firmware-style code can use it; the `std` feature adds
//! file formats (ROS map_server maps).
#![no_std]

extern crate alloc;
#[cfg(feature = "std")]
extern crate std;

pub mod camera;
pub mod camera_link;
pub mod catalog;
pub mod font;
pub mod geometry;
pub mod map;
#[cfg(feature = "std")]
pub mod map_io;
pub mod raycast;
pub mod roboclaw;
pub mod runlog;
pub mod scip2;
pub mod stock;
pub mod tour;
pub mod upload;
