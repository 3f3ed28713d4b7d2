//! `report.json` and the paper's Table I, from a finished plan.

use crate::plan::planner::{DockChoice, ModePlan, Unreachable};
use crate::plan::segments::DroppedSide;
use serde::Serialize;

/// One mode's row group of Table I.
#[derive(Debug, Clone, Serialize)]
pub struct ModeFigures {
    pub segments: usize,
    pub shelf_length_m: f64,
    pub greedy_length_m: f64,
    pub optimal_length_m: f64,
    pub lower_bound_m: f64,
    pub proven_optimal: bool,
    /// (greedy − optimal) / greedy, in percent, as the paper's "% diff GO".
    pub diff_go_percent: f64,
    pub cost_seconds: f64,
    pub solve_seconds: f64,
}

impl ModeFigures {
    pub fn of(p: &ModePlan) -> Self {
        Self {
            segments: p.segments.len(),
            shelf_length_m: p.shelf_length_m,
            greedy_length_m: p.greedy.length_m,
            optimal_length_m: p.optimal.length_m,
            lower_bound_m: p.lower_bound_m,
            proven_optimal: p.proven_optimal,
            diff_go_percent: diff_go(p.greedy.length_m, p.optimal.length_m),
            cost_seconds: p.cost_seconds,
            solve_seconds: p.solve_seconds,
        }
    }
}

fn diff_go(greedy: f64, optimal: f64) -> f64 {
    if greedy > 0.0 {
        100.0 * (greedy - optimal) / greedy
    } else {
        0.0
    }
}

/// `report.json`: the selected mode's figures at the top level, both modes under `modes`.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub map: String,
    pub mode: &'static str,
    pub shelves: usize,
    pub segments: usize,
    pub shelf_length_m: f64,
    pub greedy_length_m: f64,
    pub optimal_length_m: f64,
    pub lower_bound_m: f64,
    /// (optimal − lower bound) / optimal.
    pub gap: f64,
    pub proven_optimal: bool,
    /// Length of the driven polylines in `tour.json` (connections smoothed by line of sight).
    pub tour_length_m: f64,
    pub waypoints: usize,
    pub plan_seconds: f64,
    pub extract_seconds: f64,
    pub dock: DockChoice,
    pub dropped_sides: Vec<DroppedSide>,
    pub unreachable_segments: Vec<Unreachable>,
    pub modes: Modes,
}

#[derive(Debug, Clone, Serialize)]
pub struct Modes {
    pub line: ModeFigures,
    pub contour: ModeFigures,
}

/// Table I of the paper (Shelf / Greedy / Optimal / % diff GO) for both modes.
pub fn table_one(m: &Modes) -> String {
    let mut s = String::new();
    s.push_str("                 Line [m]   Contour [m]\n");
    let row = |name: &str, a: f64, b: f64| format!("  {name:<12} {a:>10.1} {b:>13.1}\n");
    s += &row("Shelf", m.line.shelf_length_m, m.contour.shelf_length_m);
    s += &row("Greedy", m.line.greedy_length_m, m.contour.greedy_length_m);
    s += &row(
        "Optimal",
        m.line.optimal_length_m,
        m.contour.optimal_length_m,
    );
    s += &format!(
        "  {:<12} {:>10.2} {:>13.2}\n",
        "% diff GO", m.line.diff_go_percent, m.contour.diff_go_percent
    );
    s += &format!(
        "  {:<12} {:>10} {:>13}\n",
        "proven",
        if m.line.proven_optimal { "yes" } else { "no" },
        if m.contour.proven_optimal {
            "yes"
        } else {
            "no"
        }
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diff_go_matches_the_papers_convention() {
        // Table I, row 1D Line: greedy 325.4, optimal 295.6 → 9.15 %.
        assert!((diff_go(325.4, 295.6) - 9.158).abs() < 0.01);
        assert_eq!(diff_go(0.0, 0.0), 0.0);
    }
}
