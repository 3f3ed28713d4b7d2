//! Local search for symmetric instances, where reversing a path costs nothing: 2-opt and
//! Or-opt (a segment of up to three nodes moved, either way round) over candidate neighbours,
//! iterated with double-bridge kicks, which 2-opt cannot undo.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::localsearch::Tour;
use crate::Matrix;

impl Tour {
    /// Reverses positions `i..=j` (i ≤ j).
    fn reverse(&mut self, mut i: usize, mut j: usize) {
        while i < j {
            self.order.swap(i, j);
            self.pos[self.order[i]] = i;
            self.pos[self.order[j]] = j;
            i += 1;
            j -= 1;
        }
    }
    fn set(&mut self, order: Vec<usize>) {
        for (p, &x) in order.iter().enumerate() {
            self.pos[x] = p;
        }
        self.order = order;
    }
}

/// Improves the symmetric tour `order` in place; returns its length.
pub fn improve(
    m: &Matrix,
    order: &mut Vec<usize>,
    neighbours: &[Vec<usize>],
    rng: &mut ChaCha8Rng,
    kicks: usize,
    deadline: std::time::Instant,
) -> i64 {
    let n = m.n();
    if n < 8 {
        return crate::tour_length(m, order);
    }
    let mut cur = Tour::new(std::mem::take(order));
    let mut queue: Vec<usize> = (0..n).rev().collect();
    let mut queued = vec![true; n];
    descend(m, &mut cur, neighbours, &mut queue, &mut queued);
    let mut cur_len = crate::tour_length(m, &cur.order);
    let mut best = cur.order.clone();
    let mut best_len = cur_len;
    let mut trial = Tour::new(cur.order.clone());
    let window = n.min(100);
    for it in 0..kicks {
        if it % 64 == 0 && std::time::Instant::now() >= deadline {
            break;
        }
        // Double bridge A B C D → A C B D on a random window.
        let base = rng.random_range(0..n);
        let mut cuts = [
            rng.random_range(1..window),
            rng.random_range(1..window),
            rng.random_range(1..window),
        ];
        cuts.sort_unstable();
        let [p1, p2, p3] = cuts;
        if p1 == p2 || p2 == p3 {
            continue;
        }
        let at = |r: usize| cur.order[(base + r) % n];
        let mut next = Vec::with_capacity(n);
        next.extend((0..p1).map(at));
        next.extend((p2..p3).map(at));
        next.extend((p1..p2).map(at));
        next.extend((p3..n).map(at));
        for r in [0, p1 - 1, p1, p2 - 1, p2, p3 - 1, p3 % n] {
            let x = at(r);
            if !queued[x] {
                queued[x] = true;
                queue.push(x);
            }
        }
        trial.set(next);
        descend(m, &mut trial, neighbours, &mut queue, &mut queued);
        let len = crate::tour_length(m, &trial.order);
        if len <= cur_len {
            std::mem::swap(&mut cur, &mut trial);
            cur_len = len;
            if len < best_len {
                best_len = len;
                best.clone_from(&cur.order);
            }
        }
    }
    *order = best;
    best_len
}

fn push(queue: &mut Vec<usize>, queued: &mut [bool], xs: &[usize]) {
    for &x in xs {
        if !queued[x] {
            queued[x] = true;
            queue.push(x);
        }
    }
}

fn descend(
    m: &Matrix,
    t: &mut Tour,
    neighbours: &[Vec<usize>],
    queue: &mut Vec<usize>,
    queued: &mut [bool],
) {
    let d = |i: usize, j: usize| m.cost(i, j);
    let n = t.n();
    while let Some(a) = queue.pop() {
        queued[a] = false;
        let mut improved = false;
        // 2-opt, new edge a–c with the successors (or predecessors) joined.
        for &c in &neighbours[a] {
            let (sa, sc) = (t.succ(a), t.succ(c));
            if c != sa && sc != a && d(a, sa) + d(c, sc) - d(a, c) - d(sa, sc) > 0 {
                let (i, j) = (t.pos[a], t.pos[c]);
                if i < j {
                    t.reverse(i + 1, j);
                } else {
                    t.reverse(j + 1, i);
                }
                push(queue, queued, &[a, sa, c, sc]);
                improved = true;
                break;
            }
            let (pa, pc) = (t.pred(a), t.pred(c));
            if c != pa && pc != a && d(pa, a) + d(pc, c) - d(a, c) - d(pa, pc) > 0 {
                let (i, j) = (t.pos[a], t.pos[c]);
                if i < j {
                    t.reverse(i, j - 1);
                } else {
                    t.reverse(j, i - 1);
                }
                push(queue, queued, &[a, pa, c, pc]);
                improved = true;
                break;
            }
        }
        if improved {
            queued[a] = true;
            queue.push(a);
            continue;
        }
        // Or-opt: the segment starting at a, of 1..=3 nodes, moved next to a neighbour.
        'seg: for len in 1..=3usize.min(n - 3) {
            let s = a;
            let ps = t.pos[s];
            let e = t.order[(ps + len - 1) % n];
            let p = t.pred(s);
            let q = t.succ(e);
            let removed = d(p, s) + d(e, q) - d(p, q);
            for &c in neighbours[s].iter().chain(&neighbours[e]) {
                // c must be outside the segment and not p (inserting between p and s is a no-op).
                let rc = (t.pos[c] + n - ps) % n;
                if rc < len {
                    continue;
                }
                for (x, y) in [(c, t.succ(c)), (t.pred(c), c)] {
                    let ry = (t.pos[y] + n - ps) % n;
                    if ry < len || x == e || (x == p && y == q) {
                        continue;
                    }
                    let fwd = d(x, s) + d(e, y);
                    let rev = d(x, e) + d(s, y);
                    let add = fwd.min(rev);
                    if removed - (add - d(x, y)) > 0 {
                        let seg: Vec<usize> = (0..len).map(|k| t.order[(ps + k) % n]).collect();
                        let mut next = Vec::with_capacity(n);
                        // Walk the rest of the tour from q, placing the segment after x.
                        let mut z = q;
                        for _ in 0..n - len {
                            next.push(z);
                            if z == x {
                                if fwd <= rev {
                                    next.extend(seg.iter().copied());
                                } else {
                                    next.extend(seg.iter().rev().copied());
                                }
                            }
                            z = t.succ(z);
                        }
                        t.set(next);
                        push(queue, queued, &[s, e, p, q, x, y]);
                        break 'seg;
                    }
                }
            }
        }
    }
}
