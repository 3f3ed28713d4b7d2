//! Local navigation (paper IV-B): the tour's waypoints are handed one at a time to a reactive
//! controller that drives toward them and around boxes and people seen in the laser scan.

pub mod avoid;
pub mod detour;
