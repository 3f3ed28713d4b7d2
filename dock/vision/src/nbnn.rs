//! Exact nearest neighbour of every query descriptor within each class (Boiman et al. 2008,
//! "In defense of nearest-neighbor based image classification"), as blocked matrix products:
//! ‖q − d‖² = ‖q‖² + ‖d‖² − 2 q·d, with the per-class minimum and argmin taken while each tile of
//! dot products is still in registers, so the full query × library distance matrix never exists.
//!
//! Library descriptors are packed class by class into panels of [`LANES`] descriptors stored
//! dimension-major, padded with slots of infinite norm: a panel belongs to one class, and the
//! micro-kernel streams one panel against a few queries with fused multiply-adds.

use rayon::prelude::*;

/// Descriptors per packed panel: one AVX-512 register, two AVX2 registers.
pub const LANES: usize = 16;

/// `index` of a class that has no descriptors (its `dist` is `+inf`).
pub const NO_MATCH: u32 = u32::MAX;

/// Queries handled by one task: their rows (≤ 64 KiB at 128-D) stay in L2 while every panel
/// streams past them once.
const QUERY_BLOCK: usize = 120;

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum NnError {
    #[error("descriptor dimension must be positive")]
    ZeroDim,
    #[error("{len} floats is not a whole number of {dim}-D descriptors")]
    Ragged { len: usize, dim: usize },
    #[error("{descriptors} descriptors but {labels} class labels")]
    LabelCount { descriptors: usize, labels: usize },
    #[error("class label {label} is out of range (the index has {classes} classes)")]
    BadClass { label: u32, classes: usize },
    #[error("descriptor {0} is not finite")]
    NotFinite(usize),
    #[error("queries are {got}-D, the index is {want}-D")]
    QueryDim { got: usize, want: usize },
    #[error("more than 2^32 - 2 descriptors")]
    TooMany,
    #[error("inverted file: {0}")]
    Ivf(&'static str),
}

/// Library descriptors grouped by class, packed for the kernel.
#[derive(Debug, Clone)]
pub struct ClassIndex {
    dim: usize,
    n_classes: usize,
    n_descriptors: usize,
    /// Panel p occupies `dim * LANES` floats, element (k, j) at `k * LANES + j`.
    panels: Vec<f32>,
    /// ‖d‖² per slot; padding slots are `+inf` so they never win.
    norms: Vec<f32>,
    panel_class: Vec<u32>,
    /// Caller's descriptor index per slot (`NO_MATCH` for padding).
    slot_index: Vec<u32>,
}

/// Per-query, per-class nearest neighbours: row-major `n_queries × n_classes`.
#[derive(Debug, Clone, PartialEq)]
pub struct Nearest {
    pub n_queries: usize,
    pub n_classes: usize,
    /// Squared Euclidean distance (clamped at 0 against rounding).
    pub dist: Vec<f32>,
    /// The caller's index of the nearest descriptor, or [`NO_MATCH`].
    pub index: Vec<u32>,
}

impl Nearest {
    pub fn dist(&self, query: usize, class: usize) -> f32 {
        self.dist[query * self.n_classes + class]
    }
    pub fn index(&self, query: usize, class: usize) -> u32 {
        self.index[query * self.n_classes + class]
    }

    /// NBNN image classification: the class with the least summed per-class distance.
    /// `None` when there are no queries or every class is empty.
    pub fn nbnn_class(&self) -> Option<(usize, f32)> {
        if self.n_queries == 0 {
            return None;
        }
        argmin(&self.class_sums())
    }

    /// Σ over queries of the distance to each class (Boiman's image-to-class distance).
    pub fn class_sums(&self) -> Vec<f32> {
        let mut sums = vec![0.0f32; self.n_classes];
        for row in self.dist.chunks_exact(self.n_classes.max(1)) {
            for (s, d) in sums.iter_mut().zip(row) {
                *s += d;
            }
        }
        sums
    }
}

fn argmin(v: &[f32]) -> Option<(usize, f32)> {
    v.iter()
        .copied()
        .enumerate()
        .filter(|(_, d)| d.is_finite())
        .fold(None, |best, (i, d)| match best {
            Some((_, b)) if b <= d => best,
            _ => Some((i, d)),
        })
}

/// One class's match for a query, as kept by [`ClassIndex::nearest_top_k`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClassMatch {
    pub class: u32,
    pub dist: f32,
    pub index: u32,
}

/// The best `k` classes per query plus the (k+1)-th distance as background (McCann & Lowe 2012,
/// "Local Naive Bayes Nearest Neighbor"), and the all-class distance sums for plain NBNN: what
/// recognition needs, in memory linear in the queries even for thousands of classes.
#[derive(Debug, Clone, PartialEq)]
pub struct TopK {
    pub k: usize,
    /// `k` matches per query, nearest first; rows of queries with fewer non-empty classes are
    /// padded with `NO_MATCH` / `+inf`.
    pub matches: Vec<ClassMatch>,
    /// Per query: distance to the nearest class outside its top k (`+inf` if none).
    pub background: Vec<f32>,
    pub class_sums: Vec<f32>,
}

/// Adds one block's per-class distance sums into another (the parallel reduction of both indexes).
pub(crate) fn add_sums(mut a: Vec<f32>, b: Vec<f32>) -> Vec<f32> {
    for (x, y) in a.iter_mut().zip(b) {
        *x += y;
    }
    a
}

/// The checks every index makes of its training data; the number of descriptors.
pub(crate) fn check_input(
    dim: usize,
    descriptors: &[f32],
    labels: &[u32],
    n_classes: usize,
) -> Result<usize, NnError> {
    if dim == 0 {
        return Err(NnError::ZeroDim);
    }
    if !descriptors.len().is_multiple_of(dim) {
        return Err(NnError::Ragged {
            len: descriptors.len(),
            dim,
        });
    }
    let n = descriptors.len() / dim;
    if labels.len() != n {
        return Err(NnError::LabelCount {
            descriptors: n,
            labels: labels.len(),
        });
    }
    if n >= NO_MATCH as usize {
        return Err(NnError::TooMany);
    }
    if let Some(&label) = labels.iter().find(|&&c| c as usize >= n_classes) {
        return Err(NnError::BadClass {
            label,
            classes: n_classes,
        });
    }
    Ok(n)
}

impl TopK {
    pub fn of_query(&self, q: usize) -> &[ClassMatch] {
        &self.matches[q * self.k..(q + 1) * self.k]
    }
}

impl ClassIndex {
    /// `descriptors`: row-major `n × dim`; `labels[i]`: class of descriptor `i` in
    /// `0..n_classes`. Classes may be empty.
    pub fn new(
        dim: usize,
        descriptors: &[f32],
        labels: &[u32],
        n_classes: usize,
    ) -> Result<Self, NnError> {
        let n = check_input(dim, descriptors, labels, n_classes)?;
        let mut members: Vec<Vec<u32>> = vec![Vec::new(); n_classes];
        for (i, &c) in labels.iter().enumerate() {
            // In range: checked above.
            if let Some(list) = members.get_mut(c as usize) {
                list.push(i as u32);
            }
        }
        if let Some(i) = descriptors
            .chunks_exact(dim)
            .position(|d| d.iter().any(|v| !v.is_finite()))
        {
            return Err(NnError::NotFinite(i));
        }
        let n_panels: usize = members.iter().map(|m| m.len().div_ceil(LANES)).sum();
        let mut panels = vec![0.0f32; n_panels * dim * LANES];
        let mut norms = vec![f32::INFINITY; n_panels * LANES];
        let mut slot_index = vec![NO_MATCH; n_panels * LANES];
        let mut panel_class = Vec::with_capacity(n_panels);
        let mut p = 0;
        for (c, list) in members.iter().enumerate() {
            for chunk in list.chunks(LANES) {
                let panel = &mut panels[p * dim * LANES..(p + 1) * dim * LANES];
                for (j, &i) in chunk.iter().enumerate() {
                    let d = &descriptors[i as usize * dim..(i as usize + 1) * dim];
                    for (k, &v) in d.iter().enumerate() {
                        panel[k * LANES + j] = v;
                    }
                    norms[p * LANES + j] = d.iter().map(|v| v * v).sum();
                    slot_index[p * LANES + j] = i;
                }
                panel_class.push(c as u32);
                p += 1;
            }
        }
        Ok(Self {
            dim,
            n_classes,
            n_descriptors: n,
            panels,
            norms,
            panel_class,
            slot_index,
        })
    }

    pub fn dim(&self) -> usize {
        self.dim
    }
    pub fn n_classes(&self) -> usize {
        self.n_classes
    }
    pub fn n_descriptors(&self) -> usize {
        self.n_descriptors
    }

    fn check_queries(&self, queries: &[f32]) -> Result<usize, NnError> {
        if !queries.len().is_multiple_of(self.dim) {
            return Err(NnError::QueryDim {
                got: queries.len(),
                want: self.dim,
            });
        }
        Ok(queries.len() / self.dim)
    }

    /// Exact per-class nearest neighbours of every query (row-major `n × dim`), on rayon's pool.
    pub fn nearest_per_class(&self, queries: &[f32]) -> Result<Nearest, NnError> {
        let n = self.check_queries(queries)?;
        let nc = self.n_classes;
        let mut dist = vec![f32::INFINITY; n * nc];
        let mut index = vec![NO_MATCH; n * nc];
        dist.par_chunks_mut(QUERY_BLOCK * nc.max(1))
            .zip(index.par_chunks_mut(QUERY_BLOCK * nc.max(1)))
            .enumerate()
            .for_each(|(b, (dist, index))| {
                let q0 = b * QUERY_BLOCK;
                let rows = dist.len() / nc.max(1);
                self.block(&queries[q0 * self.dim..(q0 + rows) * self.dim], dist, index);
            });
        Ok(Nearest {
            n_queries: n,
            n_classes: nc,
            dist,
            index,
        })
    }

    /// The `k` nearest classes of each query, the background distance and the class sums.
    pub fn nearest_top_k(&self, queries: &[f32], k: usize) -> Result<TopK, NnError> {
        let n = self.check_queries(queries)?;
        let nc = self.n_classes;
        let k = k.max(1);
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
                let mut dist = vec![f32::INFINITY; rows * nc];
                let mut index = vec![NO_MATCH; rows * nc];
                self.block(
                    &queries[q0 * self.dim..(q0 + rows) * self.dim],
                    &mut dist,
                    &mut index,
                );
                let mut sums = vec![0.0f32; nc];
                let mut order: Vec<u32> = Vec::with_capacity(nc);
                for r in 0..rows {
                    let d = &dist[r * nc..(r + 1) * nc];
                    for (s, v) in sums.iter_mut().zip(d) {
                        *s += v;
                    }
                    order.clear();
                    order.extend((0..nc as u32).filter(|&c| d[c as usize].is_finite()));
                    let by_dist =
                        |a: &u32, b: &u32| d[*a as usize].total_cmp(&d[*b as usize]).then(a.cmp(b));
                    if order.len() > k {
                        order.select_nth_unstable_by(k, by_dist);
                        background[r] = d[order[k] as usize];
                        order.truncate(k);
                    }
                    order.sort_unstable_by(by_dist);
                    for (m, &c) in matches[r * k..].iter_mut().zip(&order) {
                        *m = ClassMatch {
                            class: c,
                            dist: d[c as usize],
                            index: index[r * nc + c as usize],
                        };
                    }
                }
                sums
            })
            .reduce(|| vec![0.0f32; nc], add_sums);
        Ok(TopK {
            k,
            matches,
            background,
            class_sums: sums,
        })
    }

    /// Fills `dist`/`index` (`rows × n_classes`, pre-set to +inf / NO_MATCH) for one block of
    /// queries, on the AVX2 + FMA kernel when the CPU has it.
    fn block(&self, queries: &[f32], dist: &mut [f32], index: &mut [u32]) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                // SAFETY: the CPU was just checked for the features the function is compiled with.
                unsafe { self.block_avx2(queries, dist, index) };
                return;
            }
        }
        self.block_with::<4, _>(queries, dist, index, portable_kernel::<4>);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn block_avx2(&self, queries: &[f32], dist: &mut [f32], index: &mut [u32]) {
        self.block_with::<6, _>(queries, dist, index, |q, p, acc| avx2_kernel(q, p, acc));
    }

    /// `MR` queries × one panel per `kernel` call.
    #[inline(always)]
    fn block_with<const MR: usize, K>(
        &self,
        queries: &[f32],
        dist: &mut [f32],
        index: &mut [u32],
        kernel: K,
    ) where
        K: Fn(&[f32], &[f32], &mut [[f32; LANES]; MR]),
    {
        let dim = self.dim;
        let nc = self.n_classes;
        let rows = queries.len() / dim;
        // Micro-rows of MR queries packed dimension-major (element (k, i) at `k * MR + i`),
        // zero-padded to whole micro-rows so the kernel has no ragged edge.
        let micro_rows = rows.div_ceil(MR);
        let mut q = vec![0.0f32; micro_rows * MR * dim];
        for (r, row) in queries.chunks_exact(dim).enumerate() {
            let packed = &mut q[(r / MR) * MR * dim..];
            for (k, &v) in row.iter().enumerate() {
                packed[k * MR + r % MR] = v;
            }
        }
        let qnorm: Vec<f32> = queries
            .chunks_exact(dim)
            .map(|r| r.iter().map(|v| v * v).sum())
            .collect();
        let mut acc = [[0.0f32; LANES]; MR];
        for (p, panel) in self.panels.chunks_exact(dim * LANES).enumerate() {
            let class = self.panel_class[p] as usize;
            let norms = &self.norms[p * LANES..(p + 1) * LANES];
            let slots = &self.slot_index[p * LANES..(p + 1) * LANES];
            for (m, qrows) in q.chunks_exact(MR * dim).enumerate() {
                kernel(qrows, panel, &mut acc);
                for (i, a) in acc.iter().enumerate() {
                    let r = m * MR + i;
                    if r >= rows {
                        break;
                    }
                    // Strict `<` scanning slots in ascending caller order: ties go to the
                    // lowest index.
                    let mut best = f32::INFINITY;
                    let mut best_j = LANES;
                    for j in 0..LANES {
                        let v = norms[j] - 2.0 * a[j];
                        if v < best {
                            best = v;
                            best_j = j;
                        }
                    }
                    if best_j == LANES {
                        continue;
                    }
                    let o = r * nc + class;
                    let d = (best + qnorm[r]).max(0.0);
                    if d < dist[o] {
                        dist[o] = d;
                        index[o] = slots[best_j];
                    }
                }
            }
        }
    }
}

/// Queries per micro-row of [`dot_tile`]: the AVX2 kernel's register blocking.
pub(crate) const TILE_ROWS: usize = 6;

/// Which dot-product kernel this CPU runs, detected once per search.
#[derive(Debug, Clone, Copy)]
pub(crate) struct TileKernel {
    avx2: bool,
}

impl TileKernel {
    pub(crate) fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            Self {
                avx2: std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma"),
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            Self { avx2: false }
        }
    }

    /// The kernel for CPUs without AVX2 (also what tests compare the detected one with).
    #[cfg(test)]
    pub(crate) fn portable() -> Self {
        Self { avx2: false }
    }

    /// `acc[i][j] = q_i · d_j` for one micro-row of [`TILE_ROWS`] queries packed
    /// dimension-major and one panel.
    #[inline]
    pub(crate) fn dots(self, q: &[f32], panel: &[f32], acc: &mut [[f32; LANES]; TILE_ROWS]) {
        #[cfg(target_arch = "x86_64")]
        {
            if self.avx2 {
                // SAFETY: `avx2` is only set after the CPU was checked for AVX2 and FMA.
                unsafe { avx2_kernel(q, panel, acc) };
                return;
            }
        }
        portable_kernel::<TILE_ROWS>(q, panel, acc);
    }
}

/// `acc[i][j] = q_i · d_j` for one packed micro-row of queries and one panel, for CPUs
/// without AVX2.
fn portable_kernel<const MR: usize>(q: &[f32], panel: &[f32], acc: &mut [[f32; LANES]; MR]) {
    let mut a = [[0.0f32; LANES]; MR];
    let (cols, _) = panel.as_chunks::<LANES>();
    let (qcols, _) = q.as_chunks::<MR>();
    for (col, qcol) in cols.iter().zip(qcols) {
        for (ai, &qv) in a.iter_mut().zip(qcol) {
            for (x, &d) in ai.iter_mut().zip(col) {
                *x += qv * d;
            }
        }
    }
    *acc = a;
}

/// The same for 6 queries, with the 6 × 2 accumulators held in ymm registers (12 of 16) and
/// two loads + six broadcasts per twelve FMAs.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn avx2_kernel(q: &[f32], panel: &[f32], acc: &mut [[f32; LANES]; 6]) {
    use std::arch::x86_64::{
        __m256, _mm256_fmadd_ps, _mm256_loadu_ps, _mm256_set1_ps, _mm256_setzero_ps,
        _mm256_storeu_ps,
    };
    let (cols, _) = panel.as_chunks::<LANES>();
    let (qcols, _) = q.as_chunks::<6>();
    let mut a: [[__m256; 2]; 6] = [[_mm256_setzero_ps(); 2]; 6];
    for (col, qcol) in cols.iter().zip(qcols) {
        // SAFETY: `col` holds 16 floats; the loads read [0, 8) and [8, 16).
        let (d0, d1) = unsafe {
            (
                _mm256_loadu_ps(col.as_ptr()),
                _mm256_loadu_ps(col.as_ptr().add(8)),
            )
        };
        for (ai, &qv) in a.iter_mut().zip(qcol) {
            let b = _mm256_set1_ps(qv);
            ai[0] = _mm256_fmadd_ps(b, d0, ai[0]);
            ai[1] = _mm256_fmadd_ps(b, d1, ai[1]);
        }
    }
    for (out, ai) in acc.iter_mut().zip(&a) {
        // SAFETY: `out` holds 16 floats; the stores write [0, 8) and [8, 16).
        unsafe {
            _mm256_storeu_ps(out.as_mut_ptr(), ai[0]);
            _mm256_storeu_ps(out.as_mut_ptr().add(8), ai[1]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Integer-valued data: every product and sum is exact in f32, so the blocked kernel and
    /// the brute force agree to the bit and ties are real ties.
    fn int_data(rng: &mut ChaCha8Rng, n: usize, dim: usize, max: u32) -> Vec<f32> {
        (0..n * dim)
            .map(|_| rng.random_range(0..=max) as f32)
            .collect()
    }

    fn brute(
        dim: usize,
        lib: &[f32],
        labels: &[u32],
        nc: usize,
        queries: &[f32],
    ) -> (Vec<f32>, Vec<u32>) {
        let nq = queries.len() / dim;
        let mut dist = vec![f32::INFINITY; nq * nc];
        let mut index = vec![NO_MATCH; nq * nc];
        for (qi, q) in queries.chunks_exact(dim).enumerate() {
            for (di, d) in lib.chunks_exact(dim).enumerate() {
                let v: f32 = q.iter().zip(d).map(|(a, b)| (a - b) * (a - b)).sum();
                let o = qi * nc + labels[di] as usize;
                if v < dist[o] {
                    dist[o] = v;
                    index[o] = di as u32;
                }
            }
        }
        (dist, index)
    }

    fn check(dim: usize, n_lib: usize, nc: usize, nq: usize, max: u32, seed: u64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let lib = int_data(&mut rng, n_lib, dim, max);
        let labels: Vec<u32> = (0..n_lib).map(|_| rng.random_range(0..nc as u32)).collect();
        let queries = int_data(&mut rng, nq, dim, max);
        let index = ClassIndex::new(dim, &lib, &labels, nc).unwrap();
        let got = index.nearest_per_class(&queries).unwrap();
        let (dist, idx) = brute(dim, &lib, &labels, nc, &queries);
        assert_eq!(
            got.dist, dist,
            "dim {dim} lib {n_lib} classes {nc} queries {nq}"
        );
        assert_eq!(
            got.index, idx,
            "dim {dim} lib {n_lib} classes {nc} queries {nq}"
        );
    }

    #[test]
    fn matches_brute_force_with_ties_and_ragged_sizes() {
        // Tiny value range: many exact ties, which must go to the lowest index.
        check(8, 100, 3, 37, 1, 1);
        // Sizes that are not multiples of the panel, the micro-row or the query block.
        check(128, 1000, 7, 250, 9, 2);
        check(5, 17, 1, 1, 3, 3);
        check(3, 33, 4, QUERY_BLOCK + 13, 2, 4);
    }

    #[test]
    fn portable_kernel_matches_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (dim, nc) = (20, 3);
        let lib = int_data(&mut rng, 70, dim, 4);
        let labels: Vec<u32> = (0..70).map(|_| rng.random_range(0..nc as u32)).collect();
        let queries = int_data(&mut rng, 23, dim, 4);
        let index = ClassIndex::new(dim, &lib, &labels, nc).unwrap();
        let mut dist = vec![f32::INFINITY; 23 * nc];
        let mut idx = vec![NO_MATCH; 23 * nc];
        index.block_with::<4, _>(&queries, &mut dist, &mut idx, portable_kernel::<4>);
        assert_eq!((dist, idx), brute(dim, &lib, &labels, nc, &queries));
    }

    #[test]
    fn float_data_close_to_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let dim = 128;
        let lib: Vec<f32> = (0..700 * dim).map(|_| rng.random::<f32>()).collect();
        let labels: Vec<u32> = (0..700).map(|i| (i % 5) as u32).collect();
        let queries: Vec<f32> = (0..90 * dim).map(|_| rng.random::<f32>()).collect();
        let got = ClassIndex::new(dim, &lib, &labels, 5)
            .unwrap()
            .nearest_per_class(&queries)
            .unwrap();
        let (dist, _) = brute(dim, &lib, &labels, 5, &queries);
        for (q, d) in got.dist.iter().zip(&dist) {
            assert!((q - d).abs() <= 1e-3 * d.max(1.0), "{q} vs {d}");
        }
        // The chosen descriptor is (numerically) a nearest one.
        for qi in 0..90 {
            for c in 0..5 {
                let i = got.index(qi, c) as usize;
                let q = &queries[qi * dim..(qi + 1) * dim];
                let d = &lib[i * dim..(i + 1) * dim];
                let v: f32 = q.iter().zip(d).map(|(a, b)| (a - b) * (a - b)).sum();
                assert_eq!(labels[i] as usize, c);
                assert!((v - dist[qi * 5 + c]).abs() <= 1e-3 * v.max(1.0));
            }
        }
    }

    #[test]
    fn empty_class_has_no_match() {
        let lib = vec![0.0, 0.0, 1.0, 1.0, 5.0, 5.0];
        let labels = vec![0, 0, 2];
        let index = ClassIndex::new(2, &lib, &labels, 3).unwrap();
        let got = index.nearest_per_class(&[1.0, 2.0]).unwrap();
        assert_eq!(got.index, vec![1, NO_MATCH, 2]);
        assert_eq!(got.dist[0], 1.0);
        assert!(got.dist[1].is_infinite());
        assert_eq!(got.dist[2], 25.0);
        assert_eq!(got.nbnn_class(), Some((0, 1.0)));
    }

    #[test]
    fn no_queries_and_bad_input() {
        let index = ClassIndex::new(2, &[1.0, 2.0], &[0], 1).unwrap();
        let got = index.nearest_per_class(&[]).unwrap();
        assert_eq!(got.n_queries, 0);
        assert_eq!(got.nbnn_class(), None);
        assert_eq!(
            index.nearest_per_class(&[1.0, 2.0, 3.0]),
            Err(NnError::QueryDim { got: 3, want: 2 })
        );
        assert_eq!(
            ClassIndex::new(2, &[1.0, 2.0, 3.0], &[0], 1).unwrap_err(),
            NnError::Ragged { len: 3, dim: 2 }
        );
        assert_eq!(
            ClassIndex::new(2, &[1.0, 2.0], &[1], 1).unwrap_err(),
            NnError::BadClass {
                label: 1,
                classes: 1
            }
        );
        assert_eq!(
            ClassIndex::new(1, &[f32::NAN], &[0], 1).unwrap_err(),
            NnError::NotFinite(0)
        );
        assert_eq!(
            ClassIndex::new(0, &[], &[], 1).unwrap_err(),
            NnError::ZeroDim
        );
    }

    #[test]
    fn top_k_agrees_with_full_result() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let dim = 16;
        let lib = int_data(&mut rng, 400, dim, 6);
        let labels: Vec<u32> = (0..400).map(|_| rng.random_range(0..9)).collect();
        let queries = int_data(&mut rng, 150, dim, 6);
        let index = ClassIndex::new(dim, &lib, &labels, 9).unwrap();
        let full = index.nearest_per_class(&queries).unwrap();
        let top = index.nearest_top_k(&queries, 3).unwrap();
        assert_eq!(top.class_sums, full.class_sums());
        for q in 0..150 {
            let mut order: Vec<usize> = (0..9).collect();
            order.sort_by(|&a, &b| full.dist(q, a).total_cmp(&full.dist(q, b)).then(a.cmp(&b)));
            for (m, &c) in top.of_query(q).iter().zip(&order) {
                assert_eq!(m.class as usize, c);
                assert_eq!(m.dist, full.dist(q, c));
                assert_eq!(m.index, full.index(q, c));
            }
            assert_eq!(top.background[q], full.dist(q, order[3]));
        }
    }
}
