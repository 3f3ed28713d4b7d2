//! Shortest paths on the lattice: Dijkstra from one source to many targets for the cost matrix,
//! A* to one goal for the path itself. Both use the same integer edge lengths, so they agree
//! exactly on every length.

use super::lattice::{Lattice, NO_COMPONENT, UNITS_PER_CELL};
use shared::geometry::Point2;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// A straight hop between an off-lattice point and a node: node index and length in units.
pub(super) type Hop = (usize, u32);

/// Per-search buffers, reused across the sources one thread handles.
pub(super) struct Workspace {
    dist: Vec<u32>,
    parent: Vec<u32>,
    closed: Vec<bool>,
    heap: BinaryHeap<Reverse<u64>>,
    /// Ring of distance buckets for [`distances`]: (node, distance) entries.
    buckets: Vec<Vec<(u32, u32)>>,
}

const UNSET: u32 = u32::MAX;

impl Workspace {
    pub(super) fn new(nodes: usize) -> Self {
        Self {
            dist: vec![UNSET; nodes],
            parent: vec![UNSET; nodes],
            closed: vec![false; nodes],
            heap: BinaryHeap::new(),
            buckets: Vec::new(),
        }
    }

    fn reset(&mut self) {
        self.dist.fill(UNSET);
        self.parent.fill(UNSET);
        self.closed.fill(false);
        self.heap.clear();
        self.buckets.iter_mut().for_each(Vec::clear);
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

/// Bucket width: the shortest possible move, one map cell (nodes sit on distinct map cells).
const BUCKET: u32 = UNITS_PER_CELL as u32;

/// Dijkstra from `seeds` until `needed` (a mark per node) has `remaining` nodes settled — the
/// caller counts only marks in the seeds' components, which are the only ones that can settle.
///
/// Exact despite using buckets (Dial's scheme): a bucket is no wider than the shortest move, so
/// no node in it can improve another in it, and its nodes settle in any order.
pub(super) fn distances(
    lattice: &Lattice,
    seeds: &[Hop],
    needed: &[bool],
    mut remaining: usize,
    ws: &mut Workspace,
) {
    ws.reset();
    let Some(lowest) = seeds.iter().map(|&(_, d)| d / BUCKET).min() else {
        return;
    };
    let highest = seeds
        .iter()
        .map(|&(_, d)| d / BUCKET)
        .max()
        .unwrap_or(lowest);
    // Entries live at most this many buckets ahead of the one being settled.
    let ahead = (lattice.longest_move() / BUCKET).max(highest - lowest) as usize + 2;
    let ring = ahead.next_power_of_two();
    if ws.buckets.len() < ring {
        ws.buckets.resize_with(ring, Vec::new);
    }
    let mask = ring - 1;
    let mut pending = 0usize;
    for &(n, d) in seeds {
        if d < ws.dist[n] {
            ws.dist[n] = d;
            ws.buckets[(d / BUCKET) as usize & mask].push((n as u32, d));
            pending += 1;
        }
    }
    let mut current = lowest as usize;
    while pending > 0 {
        let slot = current & mask;
        while let Some((n, d)) = ws.buckets[slot].pop() {
            pending -= 1;
            let n = n as usize;
            if d != ws.dist[n] {
                continue;
            }
            if needed.get(n).copied().unwrap_or(false) {
                remaining = remaining.saturating_sub(1);
                if remaining == 0 {
                    return;
                }
            }
            let (dist, buckets) = (&mut ws.dist, &mut ws.buckets);
            lattice.for_each_move(n, |m, w| {
                let nd = d.saturating_add(w);
                if let Some(dm) = dist.get_mut(m) {
                    if nd < *dm {
                        *dm = nd;
                        buckets[(nd / BUCKET) as usize & mask].push((m as u32, nd));
                        pending += 1;
                    }
                }
            });
        }
        current += 1;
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
    // Plain square root: libm's overflow-safe hypot made this the slowest part of the search.
    let h = |i: usize| {
        lattice.position(i).map_or(0, |p| {
            let (dx, dy) = (p.x - goal.x, p.y - goal.y);
            // Truncation rounds down, as admissibility needs.
            ((dx * dx + dy * dy).sqrt() * UNITS_PER_CELL) as u32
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
        let (dist, parent, heap) = (&mut ws.dist, &mut ws.parent, &mut ws.heap);
        lattice.for_each_move(i, |j, w| {
            let nd = d.saturating_add(w);
            if nd < dist[j] {
                dist[j] = nd;
                parent[j] = i as u32;
                heap.push(key(nd.saturating_add(h(j)), j));
            }
        });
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
