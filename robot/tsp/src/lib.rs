//! Asymmetric travelling-salesman solver for the store tour: heuristics, lower bounds and a
//! proof of optimality, plus a TSPLIB reader for checking it against instances with known optima.
//!
//! [`solve`] combines an upper bound from iterated, direction-respecting local search with two
//! lower bounds — the assignment relaxation (exact, strong on stacker-crane-like instances) and
//! the Held–Karp 1-arborescence bound (the subtour LP value, strong where the assignment bound
//! collapses on 2-cycles) — and closes the gap by branch-and-bound.

mod arborescence;
mod assignment;
mod branch;
mod heldkarp;
mod localsearch;
mod matrix;
mod onetree;
mod solver;
mod symmetric_ls;
pub mod tsplib;
mod twins;

pub use matrix::{tour_length, Matrix, MAX_ABS_COST};
pub use solver::{greedy, solve, Solution, SolveOptions};

/// Why a matrix was rejected.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("a matrix needs at least one node")]
    Empty,
    #[error("dimension {0} is too large")]
    TooLarge(usize),
    #[error("{n}x{n} matrix needs {expected} costs, got {got}")]
    SizeMismatch {
        n: usize,
        expected: usize,
        got: usize,
    },
    #[error("cost({i},{j}) = {cost} is beyond ±2^40")]
    CostOutOfRange { i: usize, j: usize, cost: i64 },
}
