//! `hil-sim stock`: fills the photographed shelf sides of a planned store with planogram
//! sections of the catalog's departments and product facings, and writes the ground truth
//! (`stock.json`, `docs/catalog-format.md`). A re-stock ([`restock`]) is the same store on a
//! later day: a few departments grown, shrunk, moved or swapped.

pub mod layout;
pub mod restock;

use layout::{fill_section, section_widths, tile};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use robot::plan::shelves::Shelf;
use shared::catalog::{Catalog, Product};
use shared::stock::{SideStock, Span, Stocking, STOCK_FORMAT_VERSION};
use shared::tour::Tour;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

pub use restock::{restock, Change, Restock, RestockParams};

/// How a store is stocked. Lengths in metres.
#[derive(Debug, Clone, PartialEq)]
pub struct StockParams {
    pub seed: u64,
    /// Planogram section widths (a side shorter than the minimum is one section).
    pub section_m: (f64, f64),
    /// Shelf levels per section, fewer when the department's products are tall.
    pub levels: (usize, usize),
    /// Lowest and highest shelf board (products stand on the boards, up to the top).
    pub shelf_m: (f64, f64),
    /// Space kept above the tallest product of a level.
    pub headroom_m: f64,
    /// Gap between neighbouring facings (and at a section's edges, the first value).
    pub gap_m: (f64, f64),
    /// Share of sections behind glass.
    pub glass_fraction: f64,
    /// Chance that the department at a shelf corner continues round onto the next side.
    pub continue_probability: f64,
}

impl Default for StockParams {
    fn default() -> Self {
        Self {
            seed: 0,
            section_m: (0.3, 1.5),
            levels: (3, 5),
            shelf_m: (0.05, 1.6),
            headroom_m: 0.03,
            gap_m: (0.004, 0.012),
            glass_fraction: 0.1,
            continue_probability: 0.5,
        }
    }
}

/// The paper's glass encasement covers at least one section longer than two feet (III-A).
const GLASS_MIN_M: f64 = 0.61;

#[derive(Debug, thiserror::Error)]
pub enum StockError {
    #[error(
        "no shelves found in the map: nothing to stock (check the map and the shelf thresholds)"
    )]
    NoShelves,
    #[error("the tour photographs no shelf side: nothing to stock")]
    NoSides,
    #[error("the tour's segment names shelf {shelf} side {side}, but the map has {shelves} shelves (sides 0–3): was it planned on another map?")]
    UnknownSide {
        shelf: usize,
        side: usize,
        shelves: usize,
    },
    #[error("no department of catalog {0:?} has a product that fits on a shelf")]
    NothingFits(String),
    #[error("the photographed sides hold at most {sections} sections of {min_m} m, fewer than the {departments} departments to place")]
    TooSmall {
        sections: usize,
        min_m: f64,
        departments: usize,
    },
    #[error("department {0:?} found no section of its own between its neighbours: too few sides for this many departments")]
    Uncovered(String),
    #[error("{name}: {msg}")]
    BadParameter { name: &'static str, msg: String },
    #[error("stock.json was made for catalog {stock:?}, not {catalog:?}")]
    CatalogMismatch { stock: String, catalog: String },
    #[error("the stocking to re-stock is unusable: {0}")]
    BadStocking(String),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a stocking: {source}")]
    Json {
        path: PathBuf,
        source: serde_json::Error,
    },
}

impl StockParams {
    fn check(&self) -> Result<(), StockError> {
        let bad = |name, msg: String| Err(StockError::BadParameter { name, msg });
        let (lo, hi) = self.section_m;
        if !(lo > 0.0 && hi >= 2.0 * lo && hi.is_finite()) {
            return bad(
                "section_m",
                format!("{lo}–{hi} m: need 0 < min and max ≥ 2 × min"),
            );
        }
        let (l0, l1) = self.levels;
        if !(1 <= l0 && l0 <= l1) {
            return bad("levels", format!("{l0}–{l1}: need 1 ≤ min ≤ max"));
        }
        let (b, t) = self.shelf_m;
        if !(0.0 <= b && b < t && t.is_finite()) {
            return bad("shelf_m", format!("{b}–{t} m: need 0 ≤ bottom < top"));
        }
        let (g0, g1) = self.gap_m;
        if !(g0 >= 0.0 && g0 <= g1 && g1 < lo / 4.0 && self.headroom_m >= 0.0) {
            return bad(
                "gap_m",
                format!("{g0}–{g1} m: need 0 ≤ min ≤ max, small next to a section"),
            );
        }
        for (name, v) in [
            ("glass_fraction", self.glass_fraction),
            ("continue_probability", self.continue_probability),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(name, format!("{v} is not a probability"));
            }
        }
        Ok(())
    }
}

/// The (shelf, side) pairs the tour has segments for, sorted, each once.
pub fn photographed_sides(
    tour: &Tour,
    shelves: &[Shelf],
) -> Result<Vec<(usize, usize)>, StockError> {
    if shelves.is_empty() {
        return Err(StockError::NoShelves);
    }
    let mut sides = BTreeSet::new();
    for s in &tour.segments {
        if s.shelf >= shelves.len() || s.side >= 4 {
            return Err(StockError::UnknownSide {
                shelf: s.shelf,
                side: s.side,
                shelves: shelves.len(),
            });
        }
        sides.insert((s.shelf, s.side));
    }
    if sides.is_empty() {
        return Err(StockError::NoSides);
    }
    Ok(sides.into_iter().collect())
}

/// The catalog's products by department, keeping only departments with something to stock.
fn products_by_department<'a>(
    catalog: &'a Catalog,
    p: &StockParams,
) -> Vec<(String, Vec<&'a Product>)> {
    let room = p.shelf_m.1 - p.shelf_m.0;
    catalog
        .departments
        .iter()
        .map(|d| {
            let ps: Vec<&Product> = catalog
                .products
                .iter()
                .filter(|q| q.departments.contains(&d.id) && q.height_m + p.headroom_m <= room)
                .collect();
            (d.id.clone(), ps)
        })
        .filter(|(_, ps)| !ps.is_empty())
        .collect()
}

/// Draws departments in shuffled rounds, never the one just placed next to it.
struct Deck {
    all: Vec<String>,
    cards: Vec<String>,
}

impl Deck {
    fn draw(&mut self, not: Option<&str>, rng: &mut impl Rng) -> String {
        for _ in 0..2 {
            if let Some(i) = self.cards.iter().position(|c| Some(c.as_str()) != not) {
                return self.cards.remove(i);
            }
            let mut fresh = self.all.clone();
            fresh.shuffle(rng);
            self.cards.extend(fresh);
        }
        // Only when there is a single department: it must repeat.
        self.all.first().cloned().unwrap_or_default()
    }
}

/// Stocks `sides` (shelf index, side) of `shelves` from `catalog`.
pub fn stock(
    map_name: &str,
    shelves: &[Shelf],
    sides: &[(usize, usize)],
    catalog: &Catalog,
    p: &StockParams,
) -> Result<Stocking, StockError> {
    p.check()?;
    if shelves.is_empty() {
        return Err(StockError::NoShelves);
    }
    if sides.is_empty() {
        return Err(StockError::NoSides);
    }
    let mut sides: Vec<(usize, usize)> = sides.to_vec();
    sides.sort_unstable();
    sides.dedup();
    if let Some(&(shelf, side)) = sides
        .iter()
        .find(|(sh, si)| *sh >= shelves.len() || *si >= 4)
    {
        return Err(StockError::UnknownSide {
            shelf,
            side,
            shelves: shelves.len(),
        });
    }
    let by_dept = products_by_department(catalog, p);
    if by_dept.is_empty() {
        return Err(StockError::NothingFits(catalog.name.clone()));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let geometry: Vec<_> = sides
        .iter()
        .map(|&(shelf, side)| {
            let c = shelves[shelf].corners;
            (shelf, side, c[side], c[(side + 1) % 4])
        })
        .collect();
    // A department may continue round the corner where one photographed side meets the next.
    let mut continues: Vec<bool> = sides
        .iter()
        .map(|&(shelf, side)| {
            side > 0
                && sides.binary_search(&(shelf, side - 1)).is_ok()
                && rng.random_bool(p.continue_probability)
        })
        .collect();
    let lengths: Vec<f64> = geometry.iter().map(|g| g.2.dist(g.3)).collect();
    let capacity: Vec<usize> = lengths
        .iter()
        .map(|l| ((l / p.section_m.0).floor() as usize).max(1))
        .collect();
    let need = by_dept.len();
    let mut widths: Vec<Vec<f64>> = lengths
        .iter()
        .map(|&l| section_widths(l, 1, p, &mut rng))
        .collect();
    let total_capacity: usize = capacity.iter().sum();
    if total_capacity < need {
        return Err(StockError::TooSmall {
            sections: total_capacity,
            min_m: p.section_m.0,
            departments: need,
        });
    }
    let corners = |continues: &[bool]| continues.iter().filter(|c| **c).count();
    if total_capacity - corners(&continues) < need {
        continues.iter_mut().for_each(|c| *c = false);
    }
    // Sections that draw a department (a continued one does not).
    let drawn =
        |widths: &[Vec<f64>]| widths.iter().map(Vec::len).sum::<usize>() - corners(&continues);
    // Too few sections for every department: split the sides with the widest sections.
    while drawn(&widths) < need {
        let Some(i) = (0..widths.len())
            .filter(|&i| widths[i].len() < capacity[i])
            .max_by(|&a, &b| {
                let wa = lengths[a] / widths[a].len() as f64;
                let wb = lengths[b] / widths[b].len() as f64;
                wa.total_cmp(&wb)
            })
        else {
            break;
        };
        let more = widths[i].len() + 1;
        widths[i] = section_widths(lengths[i], more, p, &mut rng);
    }
    let mut deck = Deck {
        all: by_dept.iter().map(|(d, _)| d.clone()).collect(),
        cards: Vec::new(),
    };
    let mut out: Vec<SideStock> = Vec::with_capacity(sides.len());
    for (i, &(shelf, side, start, end)) in geometry.iter().enumerate() {
        let mut depts: Vec<String> = Vec::with_capacity(widths[i].len());
        for k in 0..widths[i].len() {
            let previous_side_last = out
                .last()
                .filter(|_| k == 0 && continues[i])
                .and_then(|s| s.sections.last())
                .map(|s| s.department.clone());
            let d = match previous_side_last {
                Some(d) => d,
                None => deck.draw(depts.last().map(String::as_str), &mut rng),
            };
            depts.push(d);
        }
        out.push(SideStock {
            shelf,
            side,
            start,
            end,
            sections: tile(&depts, &widths[i], lengths[i]),
            facings: Vec::new(),
            glass: Vec::new(),
        });
    }
    if let Some(missing) = cover_every_department(&mut out, &deck.all) {
        return Err(StockError::Uncovered(missing));
    }
    for s in &mut out {
        s.facings = s
            .sections
            .iter()
            .flat_map(|sec| {
                let products = by_dept
                    .iter()
                    .find(|(d, _)| *d == sec.department)
                    .map(|(_, ps)| ps.as_slice())
                    .unwrap_or(&[]);
                fill_section(sec, products, p, &mut rng)
            })
            .collect();
    }
    place_glass(&mut out, p.glass_fraction, &mut rng);
    Ok(Stocking {
        version: STOCK_FORMAT_VERSION,
        map: map_name.to_string(),
        catalog: catalog.name.clone(),
        sides: out,
    })
}

/// Gives a department that the draw left out a section of one that appears more than once,
/// where its neighbours on the side are other departments; returns one it could not place.
fn cover_every_department(sides: &mut [SideStock], departments: &[String]) -> Option<String> {
    let count = |sides: &[SideStock], d: &str| {
        sides
            .iter()
            .flat_map(|s| &s.sections)
            .filter(|s| s.department == d)
            .count()
    };
    for missing in departments {
        if count(sides, missing) > 0 {
            continue;
        }
        let target = sides.iter().enumerate().find_map(|(si, s)| {
            (0..s.sections.len())
                .find(|&k| {
                    let left = k.checked_sub(1).map(|j| &s.sections[j].department);
                    let right = s.sections.get(k + 1).map(|x| &x.department);
                    count(sides, &s.sections[k].department) > 1
                        && left != Some(missing)
                        && right != Some(missing)
                })
                .map(|k| (si, k))
        });
        match target {
            Some((si, k)) => sides[si].sections[k].department = missing.clone(),
            None => return Some(missing.clone()),
        }
    }
    None
}

/// Puts about `fraction` of the sections behind glass, and at least one longer than two feet
/// when a section is that long; neighbouring glass sections make one span.
fn place_glass(sides: &mut [SideStock], fraction: f64, rng: &mut impl Rng) {
    let mut picked: Vec<(usize, usize)> = Vec::new();
    for (si, s) in sides.iter().enumerate() {
        for k in 0..s.sections.len() {
            if rng.random_bool(fraction) {
                picked.push((si, k));
            }
        }
    }
    let long = |&(si, k): &(usize, usize)| {
        let sec = &sides[si].sections[k];
        sec.end_m - sec.start_m >= GLASS_MIN_M
    };
    if fraction > 0.0 && !picked.iter().any(long) {
        let candidates: Vec<(usize, usize)> = sides
            .iter()
            .enumerate()
            .flat_map(|(si, s)| (0..s.sections.len()).map(move |k| (si, k)))
            .filter(long)
            .collect();
        if !candidates.is_empty() {
            picked.push(candidates[rng.random_range(0..candidates.len())]);
        }
    }
    picked.sort_unstable();
    picked.dedup();
    for (si, k) in picked {
        let sec = &sides[si].sections[k];
        let span = Span {
            start_m: sec.start_m,
            end_m: sec.end_m,
        };
        let glass = &mut sides[si].glass;
        match glass.last_mut() {
            Some(last) if (last.end_m - span.start_m).abs() < 1e-12 => last.end_m = span.end_m,
            _ => glass.push(span),
        }
    }
}

/// Reads `stock.json`.
pub fn load_stocking(path: &Path) -> Result<Stocking, StockError> {
    let text = std::fs::read_to_string(path).map_err(|source| StockError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let s: Stocking = serde_json::from_str(&text).map_err(|source| StockError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    if s.version != STOCK_FORMAT_VERSION {
        return Err(StockError::BadStocking(format!(
            "{}: version {} (this build reads {STOCK_FORMAT_VERSION})",
            path.display(),
            s.version
        )));
    }
    Ok(s)
}

/// Writes `stock.json` (pretty, with a final newline), creating its folder.
pub fn save_stocking(s: &Stocking, path: &Path) -> Result<(), StockError> {
    let io = |source| StockError::Io {
        path: path.to_path_buf(),
        source,
    };
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(io)?;
    }
    let text = serde_json::to_string_pretty(s).map_err(|source| StockError::Json {
        path: path.to_path_buf(),
        source,
    })?;
    std::fs::write(path, text + "\n").map_err(io)
}
