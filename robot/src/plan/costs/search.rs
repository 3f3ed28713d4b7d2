//! Shortest paths on the lattice: Dijkstra from one source to many targets for the cost matrix,
//! A* to one goal for the path itself. Both use the same integer edge lengths, so they agree
//! exactly on every length.

use super::lattice::{Lattice, NO_COMPONENT};
use shared::geometry::Point2;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// A straight hop between an off-lattice point and a node: node index and length in units.
pub(super) type Hop = (usize, u32);

/// Per-search buffers, reused across the sources one thread handles.
pub(super) struct Workspace {
    pub(super) dist: Vec<u32>,
    parent: Vec<u32>,
    closed: Vec<bool>,
    heap: BinaryHeap<Reverse<u64>>,
}

const UNSET: u32 = u32::MAX;

impl Workspace {
    pub(super) fn new(nodes: usize) -> Self {
        Self {
            dist: vec![UNSET; nodes],
            parent: vec![UNSET; nodes],
            closed: vec![false; nodes],
            heap: BinaryHeap::new(),
        }
    }

    fn reset(&mut self) {
        self.dist.fill(UNSET);
        self.parent.fill(UNSET);
        self.closed.fill(false);
        self.heap.clear();
    }

    /// Distance of node `i` from the last search's source, when it was reached.
    pub(super) fn reached(&self, i: usize) -> Option<u32> {
        self.dist.get(i).copied().filter(|&d| d != UNSET)
    }
}

/// Heap key: priority in the high half, node in the low half, so ties break by node index and
/// results do not depend on insertion order.
fn key(priority: u32, node: usize) -> Reverse<u64> {
    Reverse((u64::from(priority) << 32) | node as u64)
}

fn unkey(k: Reverse<u64>) -> (u32, usize) {
    ((k.0 >> 32) as u32, (k.0 & 0xffff_ffff) as usize)
}

/// Dijkstra from `seeds` until `needed` (a mark per node) has `remaining` nodes settled — the
/// caller counts only marks in the seeds' components, which are the only ones that can settle.
pub(super) fn distances(
    lattice: &Lattice,
    seeds: &[Hop],
    needed: &[bool],
    mut remaining: usize,
    ws: &mut Workspace,
) {
    ws.reset();
    for &(i, d) in seeds {
        if d < ws.dist[i] {
            ws.dist[i] = d;
            ws.heap.push(key(d, i));
        }
    }
    while let Some(k) = ws.heap.pop() {
        let (d, i) = unkey(k);
        if d != ws.dist[i] {
            continue;
        }
        if needed.get(i).copied().unwrap_or(false) {
            remaining = remaining.saturating_sub(1);
            if remaining == 0 {
                break;
            }
        }
        for (j, w) in lattice.moves(i) {
            let nd = d.saturating_add(w);
            if nd < ws.dist[j] {
                ws.dist[j] = nd;
                ws.heap.push(key(nd, j));
            }
        }
    }
}

/// A* from `seeds` to the point `goal` (grid coordinates), which nodes in `goal_hops` see
/// directly. Returns the length in units and the nodes passed, first to last.
pub(super) fn route(
    lattice: &Lattice,
    seeds: &[Hop],
    goal: Point2,
    goal_hops: &[Hop],
    ws: &mut Workspace,
) -> Option<(u32, Vec<usize>)> {
    let goal_components: Vec<u32> = goal_hops
        .iter()
        .map(|&(i, _)| lattice.component(i))
        .collect();
    if !seeds.iter().any(|&(i, _)| {
        let c = lattice.component(i);
        c != NO_COMPONENT && goal_components.contains(&c)
    }) {
        return None;
    }
    ws.reset();
    // Admissible and consistent: edge lengths are rounded up, this is rounded down.
    let h = |i: usize| {
        lattice.position(i).map_or(0, |p| {
            (p.dist(goal) * super::lattice::UNITS_PER_CELL).floor() as u32
        })
    };
    for &(i, d) in seeds {
        if d < ws.dist[i] {
            ws.dist[i] = d;
            ws.heap.push(key(d.saturating_add(h(i)), i));
        }
    }
    // Best arrival at the goal so far: total length and the last node.
    let mut best: Option<(u32, usize)> = None;
    while let Some(k) = ws.heap.pop() {
        let (f, i) = unkey(k);
        if best.is_some_and(|(b, _)| f >= b) {
            break;
        }
        if ws.closed[i] {
            continue;
        }
        ws.closed[i] = true;
        let d = ws.dist[i];
        if let Some(&(_, leg)) = goal_hops.iter().find(|&&(g, _)| g == i) {
            let total = d.saturating_add(leg);
            if best.is_none_or(|(b, _)| total < b) {
                best = Some((total, i));
            }
        }
        for (j, w) in lattice.moves(i) {
            let nd = d.saturating_add(w);
            if nd < ws.dist[j] {
                ws.dist[j] = nd;
                ws.parent[j] = i as u32;
                ws.heap.push(key(nd.saturating_add(h(j)), j));
            }
        }
    }
    let (total, last) = best?;
    let mut nodes = vec![last];
    let mut at = last;
    while ws.parent[at] != UNSET {
        at = ws.parent[at] as usize;
        nodes.push(at);
    }
    nodes.reverse();
    Some((total, nodes))
}
