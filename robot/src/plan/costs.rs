//! Travel costs: shortest collision-free paths on the map inflated by the robot radius.
