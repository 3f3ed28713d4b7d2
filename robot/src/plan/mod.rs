//! Tour planning (paper IV-A): shelves from the occupancy map, the shelf-side segments the camera
//! must see, travel costs between them, the tour, waypoints, and the plan's outputs.

pub mod clearance;
pub mod costs;
pub mod denoise;
pub mod planner;

pub mod render;
pub mod report;
pub mod segments;
pub mod shelves;
pub mod waypoints;
