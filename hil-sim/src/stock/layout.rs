//! Laying out one shelf side: planogram sections that tile it, shelf levels per section, and
//! product facings side by side on each level.

use super::StockParams;
use rand::Rng;
use shared::catalog::Product;
use shared::stock::{Facing, Section};

/// Section widths that tile `length` within `p.section_m` (one section if the side is shorter
/// than the minimum), drawn around a typical width; `at_least` asks for that many if they fit.
pub fn section_widths(
    length: f64,
    at_least: usize,
    p: &StockParams,
    rng: &mut impl Rng,
) -> Vec<f64> {
    let (lo, hi) = p.section_m;
    if length < lo {
        return vec![length];
    }
    let k_min = (length / hi).ceil().max(1.0) as usize;
    let k_max = ((length / lo).floor() as usize).max(k_min);
    let target = rng.random_range(0.5..1.1);
    let k = ((length / target).round() as usize)
        .max(at_least)
        .clamp(k_min, k_max);
    // Everyone gets the minimum; the rest is shared out at random, none above the maximum.
    let mut extra = vec![0.0; k];
    let mut rest = length - k as f64 * lo;
    let weights: Vec<f64> = (0..k).map(|_| rng.random_range(0.2..1.0)).collect();
    for _ in 0..k {
        let open: Vec<usize> = (0..k).filter(|&i| extra[i] < hi - lo).collect();
        let sum: f64 = open.iter().map(|&i| weights[i]).sum();
        if rest <= 1e-12 || sum <= 0.0 {
            break;
        }
        let mut given = 0.0;
        for &i in &open {
            let add = (rest * weights[i] / sum).min(hi - lo - extra[i]);
            extra[i] += add;
            given += add;
        }
        rest -= given;
    }
    extra.iter().map(|e| lo + e).collect()
}

/// Sections from widths, end to end from 0; the last one ends exactly at `length`.
pub fn tile(departments: &[String], widths: &[f64], length: f64) -> Vec<Section> {
    let mut at = 0.0;
    let n = widths.len();
    departments
        .iter()
        .zip(widths)
        .enumerate()
        .map(|(i, (d, w))| {
            let start = at;
            at = if i + 1 == n { length } else { at + w };
            Section {
                department: d.clone(),
                start_m: start,
                end_m: at,
            }
        })
        .collect()
}

/// Facings for one section: 3–5 levels spaced for the department's tallest product, each
/// filled from the section's start with runs of 1–3 facings of one product, small gaps between.
pub fn fill_section(
    section: &Section,
    products: &[&Product],
    p: &StockParams,
    rng: &mut impl Rng,
) -> Vec<Facing> {
    let (bottom, top) = p.shelf_m;
    let room = top - bottom;
    let fits: Vec<&Product> = products
        .iter()
        .copied()
        .filter(|q| q.height_m + p.headroom_m <= room)
        .collect();
    let Some(tallest) = fits.iter().map(|q| q.height_m).reduce(f64::max) else {
        return Vec::new();
    };
    let n_max = ((room / (tallest + p.headroom_m)).floor() as usize).clamp(1, p.levels.1);
    let n = rng.random_range(p.levels.0.min(n_max)..=n_max);
    let spacing = room / n as f64;
    let narrowest = fits.iter().map(|q| q.width_m).fold(f64::INFINITY, f64::min);
    let mut out = Vec::new();
    let end = section.end_m - p.gap_m.0;
    for level in 0..n {
        let level_bottom = bottom + level as f64 * spacing;
        let level_fits: Vec<&Product> = fits
            .iter()
            .copied()
            .filter(|q| q.height_m + p.headroom_m <= spacing)
            .collect();
        if level_fits.is_empty() {
            continue;
        }
        let mut x = section.start_m + p.gap_m.0;
        loop {
            let mut q = level_fits[rng.random_range(0..level_fits.len())];
            if x + q.width_m > end {
                match level_fits.iter().find(|c| x + c.width_m <= end) {
                    Some(c) => q = c,
                    None => break,
                }
            }
            let run = rng.random_range(1..=3);
            for _ in 0..run {
                if x + q.width_m > end {
                    break;
                }
                out.push(Facing {
                    upc: q.upc.clone(),
                    along_m: x,
                    bottom_m: level_bottom,
                    width_m: q.width_m,
                    height_m: q.height_m,
                });
                x += q.width_m + rng.random_range(p.gap_m.0..=p.gap_m.1);
            }
            if x + narrowest > end {
                break;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn widths_tile_any_length_within_bounds() {
        let p = StockParams::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for i in 0..400 {
            let length = 0.3 + i as f64 * 0.037;
            let w = section_widths(length, 1, &p, &mut rng);
            let sum: f64 = w.iter().sum();
            assert!((sum - length).abs() < 1e-9, "{length}: {w:?}");
            assert!(
                w.iter().all(|&x| (0.3 - 1e-9..=1.5 + 1e-9).contains(&x)),
                "{length}: {w:?}"
            );
        }
        assert_eq!(section_widths(0.2, 1, &p, &mut rng), vec![0.2]);
        // Asking for more sections narrows them, down to the minimum.
        assert_eq!(section_widths(1.2, 9, &p, &mut rng).len(), 4);
    }
}
