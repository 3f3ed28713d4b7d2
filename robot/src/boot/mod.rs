//! `robot run`: the robot's unattended day. It waits for the store's tour window, checks itself,
//! drives the tour as `robot drive` does, uploads it, and reports how the day went to the dock;
//! then it waits for the next opening day.

pub mod check;
pub mod clock;
pub mod config;
pub mod day;
pub mod report;
pub mod schedule;

use anyhow::{Context, Result};
use config::{RobotConfig, TourSource};
use std::path::PathBuf;

/// `robot plan`'s own flags and defaults, so planning at start plans exactly as it does.
#[derive(clap::Parser)]
struct PlanCommand {
    #[command(flatten)]
    args: crate::cmd::plan::Args,
}

/// The tour file to drive: the configured one, or one planned now into `LOG_DIR/plan/`.
pub fn tour_file(cfg: &RobotConfig) -> Result<PathBuf> {
    match &cfg.tour {
        TourSource::File(p) => Ok(p.clone()),
        TourSource::PlanOnStart => {
            let out = cfg.log_dir.join("plan");
            let parsed = <PlanCommand as clap::Parser>::try_parse_from([
                std::ffi::OsString::from("plan"),
                cfg.map.clone().into_os_string(),
                "--out".into(),
                out.clone().into_os_string(),
            ])
            .context("cannot set up the planner")?;
            crate::cmd::plan::run(parsed.args)
                .with_context(|| format!("planning the tour on {}", cfg.map.display()))?;
            Ok(out.join("tour.json"))
        }
    }
}
