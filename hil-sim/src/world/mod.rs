//! The simulated store and what the fake sensors see of it.

pub mod body;
pub mod boxes;
pub mod lidar;
pub mod people;
pub mod scene;
pub mod store;
