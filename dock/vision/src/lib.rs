//! Product recognition: dense SIFT, NBNN matching, Hough voting, template libraries.

pub mod calibrate;
pub mod colour;
pub mod dsift;
pub mod ivf;
pub mod library;
pub mod nbnn;
pub mod recognize;
pub mod vote;

pub use dsift::{
    dense_sift, dense_sift_into, Descriptors, DsiftError, DsiftParams, ImageView, Keypoint,
};
