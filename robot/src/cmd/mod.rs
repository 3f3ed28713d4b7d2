//! One module per `robot` subcommand: argument parsing and printing only; the work is elsewhere.

pub mod drive;
pub mod localize;
pub mod log;
pub mod map_from_log;
pub mod plan;
pub mod probe;
pub mod replay;
pub mod run;
pub mod solve;
pub mod synth;
pub mod upload;
