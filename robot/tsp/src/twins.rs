//! Twins: nodes with equal rows and columns. They multiply the optimal tours (p43 has 22
//! groups of up to four), which branch-and-bound would otherwise enumerate, and they give a
//! second lower bound: on the metric closure, a group of zero-cost twins may be visited in one
//! block, so the instance with each group contracted to one node bounds the original.

use crate::{solve, Matrix, SolveOptions};

/// Groups nodes so that swapping any two `a`, `b` of a group maps the cost matrix onto itself
/// (equal rows and columns off the pair, `c(a,b) = c(b,a)`, which must be 0 if `zero`).
/// Returns each node's group as its smallest member.
pub fn twin_classes(m: &Matrix, zero: bool) -> Vec<usize> {
    let n = m.n();
    let mut class: Vec<usize> = (0..n).collect();
    let twins = |a: usize, b: usize| {
        m.cost(a, b) == m.cost(b, a)
            && (!zero || m.cost(a, b) == 0)
            && (0..n)
                .filter(|&k| k != a && k != b)
                .all(|k| m.cost(a, k) == m.cost(b, k) && m.cost(k, a) == m.cost(k, b))
    };
    for a in 0..n {
        if class[a] != a {
            continue;
        }
        // Twinship need not be transitive: every pair in a group must be twins.
        let mut members = vec![a];
        for (b, &cb) in class.iter().enumerate().skip(a + 1) {
            if cb == b && members.iter().all(|&x| twins(x, b)) {
                members.push(b);
            }
        }
        for &b in &members[1..] {
            class[b] = a;
        }
    }
    class
}

/// Shortest-path costs (Floyd–Warshall); needs non-negative costs.
fn metric_closure(m: &Matrix) -> Vec<i64> {
    let n = m.n();
    let mut d: Vec<i64> = (0..n * n).map(|k| m.cost(k / n, k % n)).collect();
    for k in 0..n {
        for i in 0..n {
            let dik = d[i * n + k];
            for j in 0..n {
                let via = dik + d[k * n + j];
                if via < d[i * n + j] {
                    d[i * n + j] = via;
                }
            }
        }
    }
    d
}

/// A lower bound on the optimal tour of `m` from the contracted metric closure, with the
/// contracted instance's tour expanded group by group (a tour of `m`, often optimal), or
/// `None` when it does not apply (negative costs, or no group of zero-cost twins).
///
/// Why it is valid: shortest-path costs c* ≤ c, so OPT(c*) ≤ OPT(c). Under c* (which obeys
/// the triangle inequality) moving a block of a group G from between p and s to right after
/// another member of G changes the cost by c*(p,s) − c*(p,G) − c*(G,s) ≤ 0, since entering
/// or leaving any member costs the same and moving inside G costs 0; so some optimal c*-tour
/// visits each group in one block, and OPT(c*) is the optimum of the instance with one node per
/// group. Any lower bound of that smaller instance therefore bounds `m`.
pub fn contracted_bound(m: &Matrix, opts: &SolveOptions) -> Option<(i64, Vec<usize>)> {
    let n = m.n();
    if (0..n).any(|i| (0..n).any(|j| i != j && m.cost(i, j) < 0)) {
        return None;
    }
    // Only worth the cubic closure when the matrix itself has zero-cost twins.
    let own = twin_classes(m, true);
    if n > 1000 || own.iter().enumerate().all(|(v, &c)| c == v) {
        return None;
    }
    let closure = Matrix::new(n, metric_closure(m)).ok()?;
    let class = twin_classes(&closure, true);
    // Node 0's group stays node 0 of the contracted instance (0 is its smallest member).
    let reps: Vec<usize> = (0..n).filter(|&v| class[v] == v).collect();
    if reps.len() == n {
        return None;
    }
    let k = reps.len();
    let costs = (0..k * k)
        .map(|x| closure.cost(reps[x / k], reps[x % k]))
        .collect();
    let small = Matrix::new(k, costs).ok()?;
    let sol = solve(&small, opts);
    let (class, reps) = (&class, &reps);
    let tour = sol
        .tour
        .iter()
        .flat_map(|&r| (0..n).filter(move |&v| class[v] == reps[r]))
        .collect();
    Some((sol.lower_bound, tour))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_twin_groups_and_bounds() {
        // Nodes 1 and 2 are zero-cost twins; 3 has their row but a different column.
        #[rustfmt::skip]
        let costs = vec![
            0, 5, 5, 7,
            4, 0, 0, 3,
            4, 0, 0, 3,
            4, 1, 1, 0,
        ];
        let m = Matrix::new(4, costs.clone()).unwrap();
        assert_eq!(twin_classes(&m, true), vec![0, 1, 1, 3]);
        // Tours: 0-1-2-3-0 = 5+0+3+4 = 12, 0-1-3-2-0 = 5+3+1+4 = 13, 0-3-1-2-0 = 7+1+0+4 = 12.
        let (b, tour) = contracted_bound(&m, &SolveOptions::default()).unwrap();
        assert_eq!(b, 12);
        assert_eq!(crate::tour_length(&m, &tour), 12);
        // A cost between them disables the bound (a different column alone would not: the
        // closure through the zero arc between them restores it).
        let mut c2 = costs;
        c2[4 + 2] = 1;
        assert_eq!(
            contracted_bound(&Matrix::new(4, c2).unwrap(), &SolveOptions::default()),
            None
        );
    }
}
