//! Product recognition: dense SIFT, NBNN matching, Hough voting, template libraries.

pub mod dsift;
pub mod nbnn;
pub mod vote;

pub use dsift::{dense_sift, Descriptors, DsiftError, DsiftParams, ImageView, Keypoint};
