//! Approximate local NBNN (McCann & Lowe 2012, "Local Naive Bayes Nearest Neighbor") over one
//! inverted-file index of all library descriptors (IVF, as in Jégou et al. 2011) instead of a
//! scan of every class: a seeded k-means splits the descriptors into lists around centroids, a
//! query scans only the lists of its `probes` nearest centroids and keeps the k + 1 nearest
//! classes among what it saw. That is exactly what the exact path gives (its k best classes and
//! the background) whenever each of those classes' nearest descriptor lies in a probed list, at
//! a cost that grows with `probes / lists` of the library instead of all of it.
//!
//! The scans reuse the exact matcher's packed panels and micro-kernel.

use crate::nbnn::{ClassMatch, NnError, TileKernel, TopK, LANES, NO_MATCH, TILE_ROWS};
use rand::seq::index::sample;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Queries per parallel task: enough that each list gets whole micro-rows of them.
const QUERY_BLOCK: usize = 768;
/// k-means trains on this many points per centroid (a seeded sample), so building stays
/// linear in the library size.
const TRAIN_PER_LIST: usize = 64;
const KMEANS_ITERATIONS: usize = 10;

/// Vectors packed [`LANES`] at a time, dimension-major, padded with slots of infinite norm.
#[derive(Debug, Clone, Default)]
struct Panels {
    data: Vec<f32>,
    norms: Vec<f32>,
    /// Per slot: the caller's index (`NO_MATCH` for padding) and its class.
    index: Vec<u32>,
    class: Vec<u32>,
}

impl Panels {
    /// Appends the rows `members` of `source` (row-major, `dim` wide) as whole panels.
    fn push(&mut self, dim: usize, source: &[f32], members: &[u32], labels: &[u32]) {
        for chunk in members.chunks(LANES) {
            let base = self.data.len();
            self.data.resize(base + dim * LANES, 0.0);
            let panel = &mut self.data[base..];
            for (j, &i) in chunk.iter().enumerate() {
                let row = &source[i as usize * dim..(i as usize + 1) * dim];
                for (k, &v) in row.iter().enumerate() {
                    panel[k * LANES + j] = v;
                }
            }
            for j in 0..LANES {
                match chunk.get(j) {
                    Some(&i) => {
                        let row = &source[i as usize * dim..(i as usize + 1) * dim];
                        self.norms.push(row.iter().map(|v| v * v).sum());
                        self.index.push(i);
                        self.class.push(labels[i as usize]);
                    }
                    None => {
                        self.norms.push(f32::INFINITY);
                        self.index.push(NO_MATCH);
                        self.class.push(NO_MATCH);
                    }
                }
            }
        }
    }

    fn n_panels(&self) -> usize {
        self.norms.len() / LANES
    }
}

/// Rows packed into micro-rows of [`TILE_ROWS`] (element (k, i) at `k * TILE_ROWS + i`),
/// zero-padded, with their squared norms.
#[derive(Debug, Default)]
struct Packed {
    data: Vec<f32>,
    norms: Vec<f32>,
}

impl Packed {
    fn fill<'a>(&mut self, dim: usize, rows: impl Iterator<Item = &'a [f32]>) {
        self.data.clear();
        self.norms.clear();
        for (r, row) in rows.enumerate() {
            if r % TILE_ROWS == 0 {
                self.data.resize(self.data.len() + TILE_ROWS * dim, 0.0);
            }
            let base = (r / TILE_ROWS) * TILE_ROWS * dim;
            for (k, &v) in row.iter().enumerate() {
                self.data[base + k * TILE_ROWS + r % TILE_ROWS] = v;
            }
            self.norms.push(row.iter().map(|v| v * v).sum());
        }
    }
}

/// Calls `visit(row, slot, squared distance)` for every packed row against every slot of the
/// panels `from..to` (padding slots give `+inf`).
#[inline(always)]
fn scan<F>(
    kernel: TileKernel,
    dim: usize,
    rows: &Packed,
    panels: &Panels,
    from: usize,
    to: usize,
    mut visit: F,
) where
    F: FnMut(usize, usize, f32),
{
    let n = rows.norms.len();
    let mut acc = [[0.0f32; LANES]; TILE_ROWS];
    for p in from..to {
        let panel = &panels.data[p * dim * LANES..(p + 1) * dim * LANES];
        let norms = &panels.norms[p * LANES..(p + 1) * LANES];
        for (m, q) in rows.data.chunks_exact(TILE_ROWS * dim).enumerate() {
            kernel.dots(q, panel, &mut acc);
            for (i, a) in acc.iter().enumerate() {
                let r = m * TILE_ROWS + i;
                if r >= n {
                    break;
                }
                let qn = rows.norms[r];
                for (j, (&dn, &dot)) in norms.iter().zip(a).enumerate() {
                    // Same association as the exact path, so equal inputs give equal bits.
                    visit(r, p * LANES + j, ((dn - 2.0 * dot) + qn).max(0.0));
                }
            }
        }
    }
}

/// The `m` nearest centroids of each packed row (row-major `rows × m`, nearest first, ties to
/// the lower centroid).
fn nearest_centroids(
    kernel: TileKernel,
    dim: usize,
    coarse: &Panels,
    n_lists: usize,
    rows: &Packed,
    m: usize,
) -> Vec<u32> {
    let n = rows.norms.len();
    let m = m.clamp(1, n_lists);
    let mut dist = vec![f32::INFINITY; n * n_lists];
    scan(
        kernel,
        dim,
        rows,
        coarse,
        0,
        coarse.n_panels(),
        |r, s, d| {
            let c = coarse.index[s];
            if c != NO_MATCH {
                dist[r * n_lists + c as usize] = d;
            }
        },
    );
    let mut out = Vec::with_capacity(n * m);
    let mut order: Vec<u32> = Vec::with_capacity(n_lists);
    for row in dist.chunks_exact(n_lists) {
        order.clear();
        order.extend(0..n_lists as u32);
        let by = |a: &u32, b: &u32| row[*a as usize].total_cmp(&row[*b as usize]).then(a.cmp(b));
        if m < n_lists {
            order.select_nth_unstable_by(m - 1, by);
            order.truncate(m);
        }
        order.sort_unstable_by(by);
        out.extend_from_slice(&order);
    }
    out
}

/// Assigns every row of `data` to its nearest centroid, in parallel.
fn assign(kernel: TileKernel, dim: usize, centroids: &[f32], data: &[f32]) -> Vec<u32> {
    let n_lists = centroids.len() / dim;
    let mut coarse = Panels::default();
    let ids: Vec<u32> = (0..n_lists as u32).collect();
    coarse.push(dim, centroids, &ids, &ids);
    data.par_chunks(QUERY_BLOCK * dim)
        .flat_map_iter(|block| {
            let mut rows = Packed::default();
            rows.fill(dim, block.chunks_exact(dim));
            nearest_centroids(kernel, dim, &coarse, n_lists, &rows, 1)
        })
        .collect()
}

/// Per query, the k + 1 nearest classes seen so far (unordered), one entry per class.
struct Nearest<'a> {
    entries: &'a mut [ClassMatch],
    len: usize,
    /// Largest kept distance once full, `+inf` before: what a new match must not exceed.
    worst: f32,
}

impl Nearest<'_> {
    fn offer(&mut self, class: u32, dist: f32, index: u32) {
        let cap = self.entries.len();
        if let Some(e) = self.entries[..self.len]
            .iter_mut()
            .find(|e| e.class == class)
        {
            if dist < e.dist || (dist == e.dist && index < e.index) {
                e.dist = dist;
                e.index = index;
            }
        } else if self.len < cap {
            self.entries[self.len] = ClassMatch { class, dist, index };
            self.len += 1;
        } else if let Some(w) = self
            .entries
            .iter_mut()
            .max_by(|a, b| a.dist.total_cmp(&b.dist).then(a.class.cmp(&b.class)))
        {
            // Equal distances rank by class, as the exact path orders them.
            if dist < w.dist || (dist == w.dist && class < w.class) {
                *w = ClassMatch { class, dist, index };
            }
        }
        if self.len == cap {
            self.worst = self
                .entries
                .iter()
                .map(|e| e.dist)
                .fold(f32::NEG_INFINITY, f32::max);
        }
    }
}

/// An inverted-file index over one library's descriptors, by class.
#[derive(Debug, Clone)]
pub struct Ivf {
    dim: usize,
    n_classes: usize,
    centroids: Vec<f32>,
    list_of: Vec<u32>,
    coarse: Panels,
    lists: Panels,
    /// First panel of each list in `lists`, plus the end.
    list_start: Vec<usize>,
}

impl Ivf {
    /// Seeded k-means into `n_lists` lists (clamped to 1..=n), trained on a sample.
    pub fn train(
        dim: usize,
        descriptors: &[f32],
        labels: &[u32],
        n_classes: usize,
        n_lists: usize,
        seed: u64,
    ) -> Result<Self, NnError> {
        let n = crate::nbnn::check_input(dim, descriptors, labels, n_classes)?;
        let kernel = TileKernel::detect();
        let n_lists = n_lists.clamp(1, n.max(1));
        if n == 0 {
            return Self::from_lists(dim, descriptors, labels, n_classes, vec![0.0; dim], vec![]);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut train_ids = sample(&mut rng, n, (n_lists * TRAIN_PER_LIST).min(n)).into_vec();
        train_ids.sort_unstable();
        let mut train = Vec::with_capacity(train_ids.len() * dim);
        for &i in &train_ids {
            train.extend_from_slice(&descriptors[i * dim..(i + 1) * dim]);
        }
        let nt = train_ids.len();
        let mut centroids = Vec::with_capacity(n_lists * dim);
        for i in sample(&mut rng, nt, n_lists).into_vec() {
            centroids.extend_from_slice(&train[i * dim..(i + 1) * dim]);
        }
        for _ in 0..KMEANS_ITERATIONS {
            let owner = assign(kernel, dim, &centroids, &train);
            let mut sums = vec![0.0f64; n_lists * dim];
            let mut counts = vec![0usize; n_lists];
            for (row, &c) in train.chunks_exact(dim).zip(&owner) {
                counts[c as usize] += 1;
                for (s, &v) in sums[c as usize * dim..].iter_mut().zip(row) {
                    *s += f64::from(v);
                }
            }
            for (c, &count) in counts.iter().enumerate() {
                let out = &mut centroids[c * dim..(c + 1) * dim];
                if count == 0 {
                    // An empty cluster restarts at a random training point.
                    let i = rng.random_range(0..nt);
                    out.copy_from_slice(&train[i * dim..(i + 1) * dim]);
                } else {
                    for (o, s) in out.iter_mut().zip(&sums[c * dim..(c + 1) * dim]) {
                        *o = (s / count as f64) as f32;
                    }
                }
            }
        }
        let list_of = assign(kernel, dim, &centroids, descriptors);
        Self::from_lists(dim, descriptors, labels, n_classes, centroids, list_of)
    }

    /// An index from stored centroids and list assignments (as [`Ivf::centroids`] and
    /// [`Ivf::list_of`] return them).
    pub fn from_lists(
        dim: usize,
        descriptors: &[f32],
        labels: &[u32],
        n_classes: usize,
        centroids: Vec<f32>,
        list_of: Vec<u32>,
    ) -> Result<Self, NnError> {
        let n = crate::nbnn::check_input(dim, descriptors, labels, n_classes)?;
        if centroids.is_empty() || !centroids.len().is_multiple_of(dim) {
            return Err(NnError::Ivf("centroids are not whole descriptors"));
        }
        if centroids.iter().any(|v| !v.is_finite()) {
            return Err(NnError::Ivf("a centroid is not finite"));
        }
        let n_lists = centroids.len() / dim;
        if list_of.len() != n {
            return Err(NnError::Ivf("one list per descriptor expected"));
        }
        let mut members: Vec<Vec<u32>> = vec![Vec::new(); n_lists];
        for (i, &l) in list_of.iter().enumerate() {
            members
                .get_mut(l as usize)
                .ok_or(NnError::Ivf("list out of range"))?
                .push(i as u32);
        }
        let mut coarse = Panels::default();
        let ids: Vec<u32> = (0..n_lists as u32).collect();
        coarse.push(dim, &centroids, &ids, &ids);
        let mut lists = Panels::default();
        let mut list_start = Vec::with_capacity(n_lists + 1);
        for m in &members {
            list_start.push(lists.n_panels());
            lists.push(dim, descriptors, m, labels);
        }
        list_start.push(lists.n_panels());
        Ok(Self {
            dim,
            n_classes,
            centroids,
            list_of,
            coarse,
            lists,
            list_start,
        })
    }

    pub fn n_lists(&self) -> usize {
        self.centroids.len() / self.dim
    }
    /// Row-major `n_lists × dim`.
    pub fn centroids(&self) -> &[f32] {
        &self.centroids
    }
    /// The list of each descriptor.
    pub fn list_of(&self) -> &[u32] {
        &self.list_of
    }

    /// The `k` nearest classes of every query (row-major `n × dim`) and the (k+1)-th as its
    /// background, among the descriptors of its `probes` nearest lists. A query that saw no
    /// more than `k` classes takes the farthest one it saw as background (or `+inf` when the
    /// library has at most `k` classes, as the exact path does). `class_sums` counts a class a
    /// query did not see at that query's background, skipping queries with none.
    pub fn nearest_top_k(&self, queries: &[f32], k: usize, probes: usize) -> Result<TopK, NnError> {
        if !queries.len().is_multiple_of(self.dim) {
            return Err(NnError::QueryDim {
                got: queries.len(),
                want: self.dim,
            });
        }
        let n = queries.len() / self.dim;
        let k = k.max(1);
        let cap = k + 1;
        let nc = self.n_classes;
        let kernel = TileKernel::detect();
        let empty = ClassMatch {
            class: NO_MATCH,
            dist: f32::INFINITY,
            index: NO_MATCH,
        };
        let mut matches = vec![empty; n * k];
        let mut background = vec![f32::INFINITY; n];
        let sums = matches
            .par_chunks_mut(QUERY_BLOCK * k)
            .zip(background.par_chunks_mut(QUERY_BLOCK))
            .enumerate()
            .map(|(b, (matches, background))| {
                let q0 = b * QUERY_BLOCK;
                let rows = background.len();
                let block = &queries[q0 * self.dim..(q0 + rows) * self.dim];
                let mut found = vec![empty; rows * cap];
                let lens = self.search_block(kernel, block, probes, &mut found);
                let mut sums = vec![0.0f32; nc];
                let mut seen_bg = 0.0f32;
                for r in 0..rows {
                    let kept = &mut found[r * cap..r * cap + lens[r]];
                    kept.sort_unstable_by(|a, b| {
                        a.dist.total_cmp(&b.dist).then(a.class.cmp(&b.class))
                    });
                    let bg = if kept.len() == cap {
                        kept[k].dist
                    } else if nc > k {
                        kept.last().map_or(f32::INFINITY, |m| m.dist)
                    } else {
                        f32::INFINITY
                    };
                    background[r] = bg;
                    for (m, e) in matches[r * k..(r + 1) * k].iter_mut().zip(kept.iter()) {
                        *m = *e;
                    }
                    let base = if bg.is_finite() { bg } else { 0.0 };
                    seen_bg += base;
                    for e in kept.iter().take(k) {
                        sums[e.class as usize] += e.dist - base;
                    }
                }
                for s in &mut sums {
                    *s += seen_bg;
                }
                sums
            })
            .reduce(|| vec![0.0f32; nc], crate::nbnn::add_sums);
        Ok(TopK {
            k,
            matches,
            background,
            class_sums: sums,
        })
    }

    /// Probes and scans for one block of queries; fills `found` (`rows × (k+1)`) and returns
    /// how many entries each row kept.
    fn search_block(
        &self,
        kernel: TileKernel,
        block: &[f32],
        probes: usize,
        found: &mut [ClassMatch],
    ) -> Vec<usize> {
        let dim = self.dim;
        let rows = block.len() / dim;
        let cap = found.len() / rows.max(1);
        let n_lists = self.n_lists();
        let mut packed = Packed::default();
        packed.fill(dim, block.chunks_exact(dim));
        let probe = nearest_centroids(kernel, dim, &self.coarse, n_lists, &packed, probes);
        let m = probe.len() / rows.max(1);
        // Counting sort of (row, list) pairs by list.
        let mut start = vec![0usize; n_lists + 1];
        for &l in &probe {
            start[l as usize + 1] += 1;
        }
        for l in 0..n_lists {
            start[l + 1] += start[l];
        }
        let mut next = start.clone();
        let mut by_list = vec![0u32; probe.len()];
        for (i, &l) in probe.iter().enumerate() {
            by_list[next[l as usize]] = (i / m) as u32;
            next[l as usize] += 1;
        }
        let mut state: Vec<Nearest> = found
            .chunks_exact_mut(cap)
            .map(|entries| Nearest {
                entries,
                len: 0,
                worst: f32::INFINITY,
            })
            .collect();
        for l in 0..n_lists {
            let who = &by_list[start[l]..start[l + 1]];
            let (from, to) = (self.list_start[l], self.list_start[l + 1]);
            if who.is_empty() || from == to {
                continue;
            }
            packed.fill(
                dim,
                who.iter()
                    .map(|&r| &block[r as usize * dim..(r as usize + 1) * dim]),
            );
            scan(kernel, dim, &packed, &self.lists, from, to, |r, s, d| {
                let st = &mut state[who[r] as usize];
                if d <= st.worst && self.lists.index[s] != NO_MATCH {
                    st.offer(self.lists.class[s], d, self.lists.index[s]);
                }
            });
        }
        state.iter().map(|s| s.len).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nbnn::ClassIndex;

    /// Integer-valued data: products and sums are exact in f32, ties are real ties.
    fn int_data(rng: &mut ChaCha8Rng, n: usize, dim: usize, max: u32) -> Vec<f32> {
        (0..n * dim)
            .map(|_| rng.random_range(0..=max) as f32)
            .collect()
    }

    #[test]
    fn probing_every_list_is_exact_local_nbnn() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (dim, n, nc, nq, k) = (24, 900, 13, QUERY_BLOCK + 37, 4);
        let lib = int_data(&mut rng, n, dim, 5);
        let labels: Vec<u32> = (0..n).map(|_| rng.random_range(0..nc as u32)).collect();
        let queries = int_data(&mut rng, nq, dim, 5);
        let exact = ClassIndex::new(dim, &lib, &labels, nc)
            .unwrap()
            .nearest_top_k(&queries, k)
            .unwrap();
        let ivf = Ivf::train(dim, &lib, &labels, nc, 17, 1).unwrap();
        assert_eq!(ivf.n_lists(), 17);
        let all = ivf.nearest_top_k(&queries, k, 17).unwrap();
        for q in 0..nq {
            assert_eq!(all.of_query(q), exact.of_query(q), "query {q}");
            assert_eq!(all.background[q], exact.background[q], "query {q}");
        }
        // Fewer probes scan less: never closer than exact, mostly the same best class.
        let few = ivf.nearest_top_k(&queries, k, 3).unwrap();
        let mut same = 0;
        for q in 0..nq {
            let (a, e) = (few.of_query(q)[0], exact.of_query(q)[0]);
            assert!(a.dist >= e.dist, "query {q}: {a:?} closer than exact {e:?}");
            same += usize::from(a.class == e.class);
        }
        assert!(same > nq / 2, "{same} of {nq}");
        assert!(same < nq, "3 of 17 lists cannot always be exact");
    }

    #[test]
    fn kernel_distances_match_a_scalar_reference() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let dim = 40;
        let data: Vec<f32> = (0..50 * dim).map(|_| rng.random::<f32>()).collect();
        let queries: Vec<f32> = (0..9 * dim).map(|_| rng.random::<f32>()).collect();
        let ids: Vec<u32> = (0..50).collect();
        let mut panels = Panels::default();
        panels.push(dim, &data, &ids, &ids);
        let mut packed = Packed::default();
        packed.fill(dim, queries.chunks_exact(dim));
        let mut seen = vec![f32::NAN; 9 * 50];
        for kernel in [TileKernel::detect(), TileKernel::portable()] {
            scan(
                kernel,
                dim,
                &packed,
                &panels,
                0,
                panels.n_panels(),
                |r, s, d| {
                    let i = panels.index[s];
                    if i == NO_MATCH {
                        assert!(d.is_infinite());
                    } else {
                        seen[r * 50 + i as usize] = d;
                    }
                },
            );
            for (r, q) in queries.chunks_exact(dim).enumerate() {
                for (i, x) in data.chunks_exact(dim).enumerate() {
                    let want: f32 = q.iter().zip(x).map(|(a, b)| (a - b) * (a - b)).sum();
                    let got = seen[r * 50 + i];
                    assert!((got - want).abs() < 1e-4 * want.max(1.0), "{got} vs {want}");
                }
            }
        }
    }

    #[test]
    fn stored_lists_rebuild_the_same_index_and_bad_ones_are_refused() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let (dim, n) = (8, 200);
        let lib = int_data(&mut rng, n, dim, 9);
        let labels: Vec<u32> = (0..n).map(|i| (i % 3) as u32).collect();
        let queries = int_data(&mut rng, 50, dim, 9);
        let a = Ivf::train(dim, &lib, &labels, 3, 6, 2).unwrap();
        let b = Ivf::from_lists(
            dim,
            &lib,
            &labels,
            3,
            a.centroids().to_vec(),
            a.list_of().to_vec(),
        )
        .unwrap();
        assert_eq!(
            a.nearest_top_k(&queries, 2, 2).unwrap(),
            b.nearest_top_k(&queries, 2, 2).unwrap()
        );
        let bad_list = vec![6u32; n];
        assert!(matches!(
            Ivf::from_lists(dim, &lib, &labels, 3, a.centroids().to_vec(), bad_list),
            Err(NnError::Ivf(_))
        ));
        assert!(matches!(
            Ivf::from_lists(
                dim,
                &lib,
                &labels,
                3,
                vec![0.0; dim + 1],
                a.list_of().to_vec()
            ),
            Err(NnError::Ivf(_))
        ));
        assert!(matches!(
            a.nearest_top_k(&[1.0; 3], 2, 2),
            Err(NnError::QueryDim { got: 3, want: 8 })
        ));
    }
}
