//! Product recognition: dense SIFT, NBNN matching, Hough voting, template libraries.

pub mod nbnn;
pub mod vote;
