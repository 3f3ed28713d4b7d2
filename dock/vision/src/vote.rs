//! Hough voting for product centres (paper IV-C-2, eqs. 2–3): each matched descriptor votes
//! toward its template's centre in that product's heatmap. The Gaussian stamp of eq. 3 is
//! applied as impulses plus one separable Gaussian blur per heatmap — the same sum by linearity,
//! at a cost independent of the number of votes. Peaks above ε become candidates with soft
//! labels (eq. 6).

use rayon::prelude::*;

/// One descriptor's vote for a product centre, in frame pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vote {
    pub class: u32,
    pub x: f32,
    pub y: f32,
    pub weight: f32,
    /// Frame scale ÷ template scale of the match: how much larger the product appears than its
    /// template.
    pub scale: f32,
}

#[derive(Debug, Clone, PartialEq)]
pub struct VoteParams {
    /// Heatmap cell size, frame pixels (the descriptor grid step is a good choice).
    pub cell: f32,
    /// σ of the Gaussian stamp, frame pixels (σx = σy).
    pub sigma: f32,
    /// Peaks at or below this heatmap value are ignored (ε).
    pub epsilon: f32,
    /// Soft labels kept per candidate.
    pub top_labels: usize,
    /// Local maxima kept per class before suppression across classes.
    pub peaks_per_class: usize,
    /// Suppression radius as a fraction of the product's apparent size (the smaller side).
    pub nms_fraction: f32,
    /// A weaker peak of the same product closer than this fraction of its apparent width
    /// across and of its height up and down is the same facing (two facings of one product
    /// cannot overlap), so it is dropped rather than becoming a candidate of its own.
    pub same_product_fraction: f32,
    /// A weaker peak, of any product, whose box lies at least this fraction inside a stronger
    /// candidate's box is dropped: products on a shelf do not overlap, so it is a part of the
    /// stronger one's package matching some template. On the 500-product store every peak at
    /// least 0.3 inside was wrong or unplaced: 20 on a drive with the level camera, 31 with it
    /// tilted down, none right.
    /// 1 or more keeps them all.
    pub covered_fraction: f32,
    /// How far the heatmaps reach past the frame's edges, as a fraction of its width
    /// (horizontally) and height (vertically). A product the frame cuts, like a tall box on
    /// the bottom shelf, votes for a centre outside the frame; without the margin the
    /// products the camera always sees cut are never found.
    pub margin: f32,
}

impl Default for VoteParams {
    fn default() -> Self {
        Self {
            cell: 5.0,
            sigma: 10.0,
            epsilon: 0.0,
            top_labels: 5,
            peaks_per_class: 16,
            nms_fraction: 0.5,
            same_product_fraction: 0.75,
            covered_fraction: 0.3,
            margin: 0.25,
        }
    }
}

/// A detected product: where, how big, and what it probably is.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Centre, frame pixels; outside the frame (within the heatmap margin) when the frame
    /// cuts the product.
    pub x: f32,
    pub y: f32,
    /// Apparent size, frame pixels (template size × mean vote scale).
    pub width: f32,
    pub height: f32,
    /// Heatmap value of the winning class's peak (p(S) = max H_S before normalisation).
    pub score: f32,
    /// (class, probability), most likely first, probabilities summing to 1 (eq. 6).
    pub labels: Vec<(u32, f32)>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum VoteError {
    #[error("heatmap cell {0} px must be positive and finite")]
    Cell(f32),
    #[error("Gaussian sigma {0} px must be positive and finite")]
    Sigma(f32),
    #[error("the frame is empty ({0} x {1} px)")]
    EmptyFrame(u32, u32),
    #[error("heatmap margin {0} must be a finite fraction of the frame in 0..=1")]
    Margin(f32),
    #[error("covered fraction {0} must be positive (1 or more keeps every peak)")]
    Covered(f32),
}

/// A per-class grid of vote mass.
#[derive(Debug, Clone, PartialEq)]
pub struct Heatmap {
    pub width: usize,
    pub height: usize,
    pub cells: Vec<f32>,
}

impl Heatmap {
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            cells: vec![0.0; width * height],
        }
    }

    fn at(&self, x: usize, y: usize) -> f32 {
        self.cells[y * self.width + x]
    }

    /// Adds `w` at the cell holding (cx, cy) (cell units); off-grid impulses are dropped.
    pub fn impulse(&mut self, cx: f32, cy: f32, w: f32) {
        let (x, y) = (cx.floor(), cy.floor());
        if x >= 0.0 && y >= 0.0 && (x as usize) < self.width && (y as usize) < self.height {
            self.cells[y as usize * self.width + x as usize] += w;
        }
    }

    /// In-place separable blur with a truncated, unnormalised Gaussian (peak 1, like eq. 3),
    /// zero outside the grid. Each pass adds one shifted, scaled copy of whole rows per kernel
    /// tap, so the inner loops run over contiguous cells and vectorise.
    pub fn blur(&mut self, sigma_cells: f32) {
        let kernel = gaussian_kernel(sigma_cells);
        let r = kernel.len() / 2;
        let (w, h) = (self.width, self.height);
        let mut tmp = vec![0.0f32; w * h];
        for (row, out) in self.cells.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
            for (t, &k) in kernel.iter().enumerate() {
                // out[x] += k · row[x + t − r] where the source is on the grid.
                let (o0, s0) = if t < r { (r - t, 0) } else { (0, t - r) };
                if o0 >= w || s0 >= w {
                    continue;
                }
                let n = (w - o0).min(w - s0);
                for (o, &v) in out[o0..o0 + n].iter_mut().zip(&row[s0..s0 + n]) {
                    *o += k * v;
                }
            }
        }
        self.cells.fill(0.0);
        for y in 0..h {
            let lo = y.saturating_sub(r);
            let hi = (y + r + 1).min(h);
            let out = &mut self.cells[y * w..(y + 1) * w];
            for i in lo..hi {
                let k = kernel[i + r - y];
                for (o, &v) in out.iter_mut().zip(&tmp[i * w..(i + 1) * w]) {
                    *o += k * v;
                }
            }
        }
    }

    /// Strict local maxima (3 × 3, ties broken toward the first in raster order) above `eps`,
    /// highest first, at most `n`.
    pub fn peaks(&self, eps: f32, n: usize) -> Vec<(usize, usize, f32)> {
        let (w, h) = (self.width, self.height);
        let mut out = Vec::new();
        for y in 0..h {
            for x in 0..w {
                let v = self.at(x, y);
                if v <= eps {
                    continue;
                }
                let mut is_max = true;
                'n: for ny in y.saturating_sub(1)..(y + 2).min(h) {
                    for nx in x.saturating_sub(1)..(x + 2).min(w) {
                        let u = self.at(nx, ny);
                        let earlier = (ny, nx) < (y, x);
                        if u > v || (earlier && u == v) {
                            is_max = false;
                            break 'n;
                        }
                    }
                }
                if is_max {
                    out.push((x, y, v));
                }
            }
        }
        out.sort_by(|a, b| b.2.total_cmp(&a.2));
        out.truncate(n);
        out
    }
}

/// Samples of exp(−i²/2σ²) for |i| ≤ ⌈3σ⌉.
pub fn gaussian_kernel(sigma: f32) -> Vec<f32> {
    let r = (3.0 * sigma).ceil().max(1.0) as i32;
    (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect()
}

/// The heatmaps' grid for one frame: the margin's worth of cells before the frame's corner.
struct Grid {
    /// Grid origin in frame pixels, negated.
    mx: f32,
    my: f32,
    width: usize,
    height: usize,
}

impl Grid {
    /// Checks `params` and lays out the grid over `frame` (width, height) plus its margins.
    fn new(frame: (u32, u32), params: &VoteParams) -> Result<Self, VoteError> {
        if !(params.cell.is_finite() && params.cell > 0.0) {
            return Err(VoteError::Cell(params.cell));
        }
        if !(params.sigma.is_finite() && params.sigma > 0.0) {
            return Err(VoteError::Sigma(params.sigma));
        }
        if frame.0 == 0 || frame.1 == 0 {
            return Err(VoteError::EmptyFrame(frame.0, frame.1));
        }
        if !(params.margin.is_finite() && (0.0..=1.0).contains(&params.margin)) {
            return Err(VoteError::Margin(params.margin));
        }
        if params.covered_fraction.is_nan() || params.covered_fraction <= 0.0 {
            return Err(VoteError::Covered(params.covered_fraction));
        }
        let mx = (frame.0 as f32 * params.margin / params.cell).ceil() * params.cell;
        let my = (frame.1 as f32 * params.margin / params.cell).ceil() * params.cell;
        Ok(Self {
            mx,
            my,
            width: ((frame.0 as f32 + 2.0 * mx) / params.cell).ceil() as usize,
            height: ((frame.1 as f32 + 2.0 * my) / params.cell).ceil() as usize,
        })
    }

    /// The cells a frame rectangle (x, y, width, height) covers, clipped to the grid: x0, y0,
    /// x1, y1 with the ends exclusive.
    fn cells_of(&self, r: &[f32; 4], params: &VoteParams) -> [usize; 4] {
        let to = |v: f32, m: f32, n: usize, up: bool| {
            let c = (v + m) / params.cell;
            (if up { c.ceil() } else { c.floor() }).clamp(0.0, n as f32) as usize
        };
        [
            to(r[0], self.mx, self.width, false),
            to(r[1], self.my, self.height, false),
            to(r[0] + r[2], self.mx, self.width, true),
            to(r[1] + r[3], self.my, self.height, true),
        ]
    }

    /// One class's votes stamped and blurred.
    fn heatmap(&self, group: &[Vote], params: &VoteParams) -> Heatmap {
        let mut map = Heatmap::new(self.width, self.height);
        for v in group {
            map.impulse(
                (v.x + self.mx) / params.cell,
                (v.y + self.my) / params.cell,
                v.weight,
            );
        }
        map.blur(params.sigma / params.cell);
        map
    }
}

/// The usable votes (positive, finite weight) sorted by class, so that `chunk_by` on the class
/// gives each class's votes, classes ascending.
fn by_class(votes: &[Vote]) -> Vec<Vote> {
    let mut sorted: Vec<Vote> = votes
        .iter()
        .copied()
        .filter(|v| v.weight > 0.0 && v.weight.is_finite())
        .collect();
    sorted.sort_by_key(|v| v.class);
    sorted
}

/// Each class's votes in `sorted` (from [`by_class`]).
fn groups(sorted: &[Vote]) -> Vec<&[Vote]> {
    sorted.chunk_by(|a, b| a.class == b.class).collect()
}

/// Each voted class's highest heatmap value inside each of `regions` (x, y, width, height in
/// frame pixels; 0 for a region off the heatmaps), classes ascending: how strongly a class
/// would claim a product centred there, whatever the other classes claim.
pub fn region_maxima(
    votes: &[Vote],
    frame: (u32, u32),
    params: &VoteParams,
    regions: &[[f32; 4]],
) -> Result<Vec<(u32, Vec<f32>)>, VoteError> {
    let grid = Grid::new(frame, params)?;
    let cells: Vec<[usize; 4]> = regions.iter().map(|r| grid.cells_of(r, params)).collect();
    let sorted = by_class(votes);
    Ok(groups(&sorted)
        .par_iter()
        .map(|group| {
            let map = grid.heatmap(group, params);
            let maxima = cells
                .iter()
                .map(|&[x0, y0, x1, y1]| {
                    (y0..y1)
                        .flat_map(|y| map.cells[y * map.width + x0..y * map.width + x1].iter())
                        .copied()
                        .fold(0.0, f32::max)
                })
                .collect();
            (group[0].class, maxima)
        })
        .collect())
}

struct Peak {
    class: u32,
    x: f32,
    y: f32,
    value: f32,
    scale: f32,
}

/// Builds every voted class's heatmap, finds its peaks and turns them into candidates:
/// strongest first, each suppressing weaker peaks within `nms_fraction` of its apparent size;
/// a candidate's soft labels are the strongest peak of each class within that radius.
/// `template_size(class)` is the class's template size in pixels (width, height).
pub fn candidates<F>(
    votes: &[Vote],
    frame: (u32, u32),
    params: &VoteParams,
    template_size: F,
) -> Result<Vec<Candidate>, VoteError>
where
    F: Fn(u32) -> (f32, f32) + Sync,
{
    let grid = Grid::new(frame, params)?;
    let sorted = by_class(votes);
    let groups = groups(&sorted);
    let same = params.same_product_fraction;
    let (mx, my) = (grid.mx, grid.my);
    let mut peaks: Vec<Peak> = groups
        .par_iter()
        .flat_map_iter(|group| {
            let map = grid.heatmap(group, params);
            let class = group[0].class;
            let (tw, th) = template_size(class);
            let found = map.peaks(params.epsilon, params.peaks_per_class.max(1));
            let mut kept: Vec<Peak> = Vec::with_capacity(found.len());
            for p in found.into_iter().map(|(cx, cy, value)| {
                let x = (cx as f32 + 0.5) * params.cell - mx;
                let y = (cy as f32 + 0.5) * params.cell - my;
                // The stamp's weight at each vote, as in the heatmap, averages its scale.
                let (mut sw, mut ss) = (0.0f32, 0.0f32);
                for v in group.iter() {
                    let d2 = (v.x - x).powi(2) + (v.y - y).powi(2);
                    let g = v.weight * (-d2 / (2.0 * params.sigma * params.sigma)).exp();
                    sw += g;
                    ss += g * v.scale;
                }
                let scale = if sw > 0.0 { ss / sw } else { 1.0 };
                Peak {
                    class,
                    x,
                    y,
                    value,
                    scale,
                }
            }) {
                // Peaks come strongest first: a kept one is the facing a weaker one repeats.
                let repeats = kept.iter().any(|k| {
                    (k.x - p.x).abs() < same * tw * k.scale
                        && (k.y - p.y).abs() < same * th * k.scale
                });
                if !repeats {
                    kept.push(p);
                }
            }
            kept
        })
        .collect();
    peaks.sort_by(|a, b| b.value.total_cmp(&a.value).then(a.class.cmp(&b.class)));
    let mut out: Vec<Candidate> = Vec::new();
    let mut used = vec![false; peaks.len()];
    for i in 0..peaks.len() {
        if used[i] {
            continue;
        }
        let p = &peaks[i];
        let (tw, th) = template_size(p.class);
        let (width, height) = (tw * p.scale, th * p.scale);
        if out
            .iter()
            .any(|c| covered(c, p.x, p.y, width, height) >= params.covered_fraction)
        {
            used[i] = true;
            continue;
        }
        let radius = params.nms_fraction * width.min(height);
        let mut labels: Vec<(u32, f32)> = Vec::new();
        for (j, q) in peaks.iter().enumerate().skip(i) {
            if used[j] || (q.x - p.x).hypot(q.y - p.y) > radius {
                continue;
            }
            used[j] = true;
            // Peaks are in decreasing order: the first seen per class is its strongest.
            if !labels.iter().any(|(c, _)| *c == q.class) {
                labels.push((q.class, q.value));
            }
        }
        labels.truncate(params.top_labels.max(1));
        let total: f32 = labels.iter().map(|(_, v)| v).sum();
        for l in &mut labels {
            l.1 /= total;
        }
        out.push(Candidate {
            x: p.x,
            y: p.y,
            width,
            height,
            score: p.value,
            labels,
        });
    }
    Ok(out)
}

/// The fraction of the box centred at (x, y) that lies inside candidate `c`'s box.
fn covered(c: &Candidate, x: f32, y: f32, width: f32, height: f32) -> f32 {
    let span = |a: f32, wa: f32, b: f32, wb: f32| {
        ((a + wa / 2.0).min(b + wb / 2.0) - (a - wa / 2.0).max(b - wb / 2.0)).max(0.0)
    };
    let area = width * height;
    if area > 0.0 {
        span(x, width, c.x, c.width) * span(y, height, c.y, c.height) / area
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blurred_impulses_equal_stamped_gaussians() {
        let (w, h) = (23, 17);
        let sigma = 1.7;
        let impulses = [
            (3.2, 4.9, 1.0),
            (20.5, 1.1, 0.5),
            (11.0, 8.0, 2.0),
            (11.4, 8.7, 0.3),
        ];
        let mut map = Heatmap::new(w, h);
        for &(x, y, wt) in &impulses {
            map.impulse(x, y, wt);
        }
        map.blur(sigma);
        let r = (3.0f32 * sigma).ceil() as i32;
        let mut stamped = Heatmap::new(w, h);
        for &(x, y, wt) in &impulses {
            let (cx, cy) = (x.floor() as i32, y.floor() as i32);
            for dy in -r..=r {
                for dx in -r..=r {
                    let (px, py) = (cx + dx, cy + dy);
                    if px < 0 || py < 0 || px >= w as i32 || py >= h as i32 {
                        continue;
                    }
                    let g = (-((dx * dx + dy * dy) as f32) / (2.0 * sigma * sigma)).exp();
                    stamped.cells[py as usize * w + px as usize] += wt * g;
                }
            }
        }
        let max = stamped.cells.iter().cloned().fold(0.0, f32::max);
        assert!(max > 1.0);
        for (a, b) in map.cells.iter().zip(&stamped.cells) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    #[test]
    fn peaks_are_local_maxima_above_epsilon() {
        let mut map = Heatmap::new(10, 10);
        map.impulse(2.0, 2.0, 3.0);
        map.impulse(7.0, 7.0, 1.0);
        map.blur(1.0);
        let p = map.peaks(0.0, 10);
        assert_eq!(p.len(), 2);
        assert_eq!((p[0].0, p[0].1), (2, 2));
        assert_eq!((p[1].0, p[1].1), (7, 7));
        assert!(map.peaks(1.5, 10).len() == 1);
    }

    #[test]
    fn candidates_at_vote_clusters_with_soft_labels() {
        let mut votes = Vec::new();
        // Class 3 strongly at (100, 60); class 1 weakly at the same place; class 2 at (300, 200).
        for i in 0..40 {
            let j = (i % 5) as f32 - 2.0;
            votes.push(Vote {
                class: 3,
                x: 100.0 + j,
                y: 60.0 - j,
                weight: 1.0,
                scale: 0.5,
            });
            if i % 4 == 0 {
                votes.push(Vote {
                    class: 1,
                    x: 102.0,
                    y: 61.0,
                    weight: 1.0,
                    scale: 0.5,
                });
            }
            votes.push(Vote {
                class: 2,
                x: 300.0 + j,
                y: 200.0,
                weight: 0.7,
                scale: 1.0,
            });
        }
        let params = VoteParams::default();
        let c = candidates(&votes, (400, 300), &params, |_| (80.0, 120.0)).unwrap();
        assert_eq!(c.len(), 2, "{c:?}");
        assert_eq!(c[0].labels[0].0, 3);
        assert_eq!(c[0].labels[1].0, 1);
        assert!((c[0].x - 100.0).abs() <= 5.0 && (c[0].y - 60.0).abs() <= 5.0);
        assert!((c[0].width - 40.0).abs() < 1e-3 && (c[0].height - 60.0).abs() < 1e-3);
        let total: f32 = c[0].labels.iter().map(|l| l.1).sum();
        assert!((total - 1.0).abs() < 1e-5);
        assert!(c[0].labels[0].1 > 0.7);
        assert_eq!(c[1].labels, vec![(2, 1.0)]);
        assert!((c[1].x - 300.0).abs() <= 5.0 && (c[1].y - 200.0).abs() <= 5.0);
    }

    #[test]
    fn a_weaker_peak_on_the_same_facing_is_dropped_and_the_next_facing_kept() {
        // Class 0 (80 × 120 px at scale 1): a strong cluster at x = 100, a weak one 40 px
        // away (the same facing), and one 80 px away (the next facing along the shelf).
        let cluster = |x: f32, n: usize| {
            (0..n).map(move |i| Vote {
                class: 0,
                x: x + (i % 3) as f32 - 1.0,
                y: 150.0 + (i % 2) as f32,
                weight: 1.0,
                scale: 1.0,
            })
        };
        let votes: Vec<Vote> = cluster(100.0, 40)
            .chain(cluster(140.0, 12))
            .chain(cluster(180.0, 30))
            .collect();
        let params = VoteParams {
            nms_fraction: 0.1,
            ..VoteParams::default()
        };
        let c = candidates(&votes, (400, 300), &params, |_| (80.0, 120.0)).unwrap();
        let mut xs: Vec<f32> = c.iter().map(|c| c.x).collect();
        xs.sort_by(f32::total_cmp);
        assert_eq!(xs.len(), 2, "{c:?}");
        assert!(
            (xs[0] - 100.0).abs() <= 5.0 && (xs[1] - 180.0).abs() <= 5.0,
            "{xs:?}"
        );
    }

    #[test]
    fn a_weaker_product_inside_a_stronger_ones_box_is_dropped() {
        // Class 0 (200 × 240 px) strongly at (200, 150); class 1 (80 × 120 px) weakly at
        // (240, 190), its box two thirds inside class 0's but its centre beyond class 0's
        // suppression radius; class 2 weakly beside class 0's box, overlapping it a little.
        let cluster = |class: u32, x: f32, y: f32, n: usize| {
            (0..n).map(move |i| Vote {
                class,
                x: x + (i % 3) as f32 - 1.0,
                y: y + (i % 2) as f32,
                weight: 1.0,
                scale: 1.0,
            })
        };
        let votes: Vec<Vote> = cluster(0, 200.0, 150.0, 60)
            .chain(cluster(1, 280.0, 230.0, 15))
            .chain(cluster(2, 330.0, 150.0, 15))
            .collect();
        let size = |c: u32| {
            if c == 0 {
                (200.0, 240.0)
            } else {
                (80.0, 120.0)
            }
        };
        let params = VoteParams {
            nms_fraction: 0.2,
            ..VoteParams::default()
        };
        let found = |p: &VoteParams| {
            let mut c: Vec<u32> = candidates(&votes, (400, 300), p, size)
                .unwrap()
                .iter()
                .map(|c| c.labels[0].0)
                .collect();
            c.sort_unstable();
            c
        };
        assert_eq!(found(&params), vec![0, 2]);
        let keep_all = VoteParams {
            covered_fraction: 1.01,
            ..params.clone()
        };
        assert_eq!(found(&keep_all), vec![0, 1, 2]);
        let bad = VoteParams {
            covered_fraction: f32::NAN,
            ..params
        };
        assert!(matches!(
            candidates(&votes, (400, 300), &bad, size),
            Err(VoteError::Covered(f)) if f.is_nan()
        ));
    }

    #[test]
    fn a_product_the_frame_cuts_peaks_outside_it() {
        // Votes of a box whose lower half is below a 400 × 300 frame agree on (200, 330).
        let votes: Vec<Vote> = (0..60)
            .map(|i| Vote {
                class: 0,
                x: 200.0 + (i % 7) as f32 - 3.0,
                y: 330.0 + (i % 5) as f32 - 2.0,
                weight: 1.0,
                scale: 1.0,
            })
            .collect();
        let c = candidates(&votes, (400, 300), &VoteParams::default(), |_| {
            (80.0, 120.0)
        })
        .unwrap();
        assert_eq!(c.len(), 1, "{c:?}");
        assert!(
            (c[0].x - 200.0).abs() <= 5.0 && (c[0].y - 330.0).abs() <= 5.0,
            "{c:?}"
        );
        let inside_only = VoteParams {
            margin: 0.0,
            ..VoteParams::default()
        };
        let c = candidates(&votes, (400, 300), &inside_only, |_| (80.0, 120.0)).unwrap();
        assert!(c.is_empty(), "{c:?}");
    }

    #[test]
    fn bad_parameters_are_errors() {
        let p = VoteParams {
            sigma: 0.0,
            ..VoteParams::default()
        };
        assert_eq!(
            candidates(&[], (10, 10), &p, |_| (1.0, 1.0)),
            Err(VoteError::Sigma(0.0))
        );
        let p = VoteParams {
            cell: f32::NAN,
            ..VoteParams::default()
        };
        assert!(matches!(
            candidates(&[], (10, 10), &p, |_| (1.0, 1.0)),
            Err(VoteError::Cell(_))
        ));
        let p = VoteParams {
            margin: -0.1,
            ..VoteParams::default()
        };
        assert_eq!(
            candidates(&[], (10, 10), &p, |_| (1.0, 1.0)),
            Err(VoteError::Margin(-0.1))
        );
        let p = VoteParams::default();
        assert_eq!(
            candidates(&[], (0, 10), &p, |_| (1.0, 1.0)),
            Err(VoteError::EmptyFrame(0, 10))
        );
        assert_eq!(candidates(&[], (10, 10), &p, |_| (1.0, 1.0)), Ok(vec![]));
    }
}
