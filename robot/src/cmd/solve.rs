//! `robot solve FILE`: solves a TSPLIB instance and reports the tour length, the lower bound
//! that proves it (or bounds the gap), and the greedy baseline of the paper.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;

/// Command-line arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// TSPLIB file (ATSP, or TSP with explicit weights or EUC_2D/CEIL_2D/ATT/GEO coordinates).
    pub file: PathBuf,
    /// Wall-clock limit in seconds; the best tour so far is reported, unproven, when it ends.
    #[arg(long, default_value_t = 10.0)]
    pub time_limit: f64,
    /// Seed of the randomised heuristics.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Print one JSON object instead of a line of text.
    #[arg(long)]
    pub json: bool,
}

/// The JSON report.
#[derive(serde::Serialize)]
struct Report<'a> {
    name: &'a str,
    kind: tsp::tsplib::Kind,
    n: usize,
    length: i64,
    lower_bound: i64,
    proven_optimal: bool,
    /// (length − lower_bound) / lower_bound, 0 when proven.
    gap: f64,
    greedy_length: i64,
    seconds: f64,
    tour: &'a [usize],
}

/// Runs the command.
pub fn run(args: Args) -> anyhow::Result<()> {
    if !(args.time_limit.is_finite() && args.time_limit >= 0.0) {
        anyhow::bail!("--time-limit must be a non-negative number of seconds");
    }
    let inst = tsp::tsplib::read(&args.file)
        .with_context(|| format!("cannot load TSPLIB instance {}", args.file.display()))?;
    let m = &inst.matrix;
    let opts = tsp::SolveOptions {
        time_limit: Duration::from_secs_f64(args.time_limit.min(1e9)),
        seed: args.seed,
    };
    let sol = tsp::solve(m, &opts);
    let greedy_length = tsp::tour_length(m, &tsp::greedy(m, 0));
    let gap = if sol.lower_bound > 0 {
        (sol.length - sol.lower_bound) as f64 / sol.lower_bound as f64
    } else {
        0.0
    };
    let name = if inst.name.is_empty() {
        args.file.display().to_string()
    } else {
        inst.name.clone()
    };
    if args.json {
        let r = Report {
            name: &name,
            kind: inst.kind,
            n: m.n(),
            length: sol.length,
            lower_bound: sol.lower_bound,
            proven_optimal: sol.proven_optimal,
            gap,
            greedy_length,
            seconds: sol.seconds,
            tour: &sol.tour,
        };
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "{name}: n={} length={} lower_bound={} {} (gap {:.3}%), greedy {} (+{:.1}%), {:.3} s",
            m.n(),
            sol.length,
            sol.lower_bound,
            if sol.proven_optimal {
                "optimal"
            } else {
                "not proven"
            },
            100.0 * gap,
            greedy_length,
            100.0 * (greedy_length - sol.length) as f64 / sol.length.max(1) as f64,
            sol.seconds
        );
    }
    Ok(())
}
