//! A second day in the same store: a few departments grow into a neighbour (which shrinks),
//! move along their side past a neighbour, or swap places with another department elsewhere.
//! Glass stays where it is (it is part of the fixture); changed sections are refilled, the rest
//! keep their facings. Every change reports the shelf length whose department it changed.

use super::layout::fill_section;
use super::{products_by_department, StockError, StockParams};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use shared::catalog::Catalog;
use shared::stock::{Facing, Section, SideStock, Stocking};

#[derive(Debug, Clone, PartialEq)]
pub struct RestockParams {
    pub seed: u64,
    /// How many changes to make.
    pub changes: usize,
    /// How far a boundary moves when a department grows, metres.
    pub shift_m: (f64, f64),
    /// Section bounds and shelf levels for the refilled sections.
    pub stock: StockParams,
}

impl Default for RestockParams {
    fn default() -> Self {
        Self {
            seed: 1,
            changes: 3,
            shift_m: (0.1, 0.4),
            stock: StockParams::default(),
        }
    }
}

/// One change, with the shelf length (metres) whose department it changed.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Change {
    /// `grown` took `by_m` of its neighbour `shrunk` on one side.
    Resize {
        shelf: usize,
        side: usize,
        grown: String,
        shrunk: String,
        by_m: f64,
        changed_m: f64,
    },
    /// `department` moved along its side past its neighbour `past`.
    Move {
        shelf: usize,
        side: usize,
        department: String,
        past: String,
        changed_m: f64,
    },
    /// Two sections elsewhere in the store exchanged departments.
    Swap {
        a: (usize, usize, String),
        b: (usize, usize, String),
        changed_m: f64,
    },
}

impl Change {
    pub fn changed_m(&self) -> f64 {
        match self {
            Self::Resize { changed_m, .. }
            | Self::Move { changed_m, .. }
            | Self::Swap { changed_m, .. } => *changed_m,
        }
    }
}

#[derive(Debug, Clone)]
pub struct Restock {
    pub stocking: Stocking,
    pub changes: Vec<Change>,
}

impl Restock {
    /// Shelf length whose department changed, metres (the changes never overlap).
    pub fn changed_m(&self) -> f64 {
        self.changes.iter().map(Change::changed_m).sum()
    }
}

fn width(s: &Section) -> f64 {
    s.end_m - s.start_m
}

/// The departments of `side`'s sections stay different from their neighbours'.
fn neighbours_differ(secs: &[Section]) -> bool {
    secs.windows(2).all(|w| w[0].department != w[1].department)
}

/// Applies `p.changes` changes to `prev`, each touching sections no other change touched.
pub fn restock(
    prev: &Stocking,
    catalog: &Catalog,
    p: &RestockParams,
) -> Result<Restock, StockError> {
    p.stock.check()?;
    if prev.catalog != catalog.name {
        return Err(StockError::CatalogMismatch {
            stock: prev.catalog.clone(),
            catalog: catalog.name.clone(),
        });
    }
    let (lo, hi) = p.shift_m;
    if !(lo > 0.0 && lo <= hi && hi.is_finite()) {
        return Err(StockError::BadParameter {
            name: "shift_m",
            msg: format!("{lo}–{hi} m: need 0 < min ≤ max"),
        });
    }
    if prev.sides.is_empty() {
        return Err(StockError::BadStocking("it has no sides".into()));
    }
    for s in &prev.sides {
        if s.sections.is_empty() || !neighbours_differ(&s.sections) {
            return Err(StockError::BadStocking(format!(
                "shelf {} side {}: no sections, or two neighbours of one department",
                s.shelf, s.side
            )));
        }
        if s.sections
            .iter()
            .any(|x| catalog.department(&x.department).is_none())
        {
            return Err(StockError::BadStocking(format!(
                "shelf {} side {} names a department catalog {:?} lacks",
                s.shelf, s.side, catalog.name
            )));
        }
    }
    let by_dept = products_by_department(catalog, &p.stock);
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let mut sides = prev.sides.clone();
    let mut touched: Vec<Vec<bool>> = sides
        .iter()
        .map(|s| vec![false; s.sections.len()])
        .collect();
    let mut changes = Vec::new();
    let (smin, smax) = p.stock.section_m;
    // Each attempt proposes one change at random; a few hundred attempts find `changes` of
    // them in any store that has room, and a store that has none ends with fewer (reported).
    for _ in 0..(200 * p.changes.max(1)) {
        if changes.len() >= p.changes {
            break;
        }
        let si = rng.random_range(0..sides.len());
        let n = sides[si].sections.len();
        let (shelf, side) = (sides[si].shelf, sides[si].side);
        match rng.random_range(0..3u32) {
            0 if n >= 2 => {
                let k = rng.random_range(0..n - 1);
                if touched[si][k] || touched[si][k + 1] {
                    continue;
                }
                let (a, b) = (&sides[si].sections[k], &sides[si].sections[k + 1]);
                // Positive: the left one (`k`) grows.
                let grow_left = rng.random_bool(0.5);
                let (g, s) = if grow_left { (a, b) } else { (b, a) };
                let room = (smax - width(g)).min(width(s) - smin);
                if room < lo {
                    continue;
                }
                let by = rng.random_range(lo..=hi.min(room));
                let change = Change::Resize {
                    shelf,
                    side,
                    grown: g.department.clone(),
                    shrunk: s.department.clone(),
                    by_m: by,
                    changed_m: by,
                };
                let secs = &mut sides[si].sections;
                let m = secs[k].end_m + if grow_left { by } else { -by };
                secs[k].end_m = m;
                secs[k + 1].start_m = m;
                touched[si][k] = true;
                touched[si][k + 1] = true;
                changes.push(change);
            }
            1 if n >= 2 => {
                let k = rng.random_range(0..n - 1);
                if touched[si][k] || touched[si][k + 1] {
                    continue;
                }
                let mut secs = sides[si].sections.clone();
                let (wa, wb) = (width(&secs[k]), width(&secs[k + 1]));
                let (s0, e1) = (secs[k].start_m, secs[k + 1].end_m);
                secs.swap(k, k + 1);
                secs[k].start_m = s0;
                secs[k].end_m = s0 + wb;
                secs[k + 1].start_m = s0 + wb;
                secs[k + 1].end_m = e1;
                if !neighbours_differ(&secs) {
                    continue;
                }
                changes.push(Change::Move {
                    shelf,
                    side,
                    department: secs[k + 1].department.clone(),
                    past: secs[k].department.clone(),
                    changed_m: 2.0 * wa.min(wb),
                });
                sides[si].sections = secs;
                touched[si][k] = true;
                touched[si][k + 1] = true;
            }
            2 => {
                let sj = rng.random_range(0..sides.len());
                let (k, l) = (
                    rng.random_range(0..n),
                    rng.random_range(0..sides[sj].sections.len()),
                );
                let (da, db) = (
                    sides[si].sections[k].department.clone(),
                    sides[sj].sections[l].department.clone(),
                );
                if touched[si][k] || touched[sj][l] || da == db {
                    continue;
                }
                let mut a = sides[si].sections.clone();
                a[k].department = db.clone();
                let mut b = if si == sj {
                    a.clone()
                } else {
                    sides[sj].sections.clone()
                };
                b[l].department = da.clone();
                let ok = if si == sj {
                    neighbours_differ(&b)
                } else {
                    neighbours_differ(&a) && neighbours_differ(&b)
                };
                if !ok {
                    continue;
                }
                changes.push(Change::Swap {
                    a: (shelf, side, da),
                    b: (sides[sj].shelf, sides[sj].side, db),
                    changed_m: width(&a[k]) + width(&b[l]),
                });
                if si == sj {
                    sides[si].sections = b;
                } else {
                    sides[si].sections = a;
                    sides[sj].sections = b;
                }
                touched[si][k] = true;
                touched[sj][l] = true;
            }
            _ => {}
        }
    }
    for (si, s) in sides.iter_mut().enumerate() {
        refill(s, &touched[si], &by_dept, &p.stock, &mut rng);
    }
    Ok(Restock {
        stocking: Stocking {
            sides,
            ..prev.clone()
        },
        changes,
    })
}

/// Keeps the facings of untouched sections and fills the touched ones anew.
fn refill(
    s: &mut SideStock,
    touched: &[bool],
    by_dept: &[(String, Vec<&shared::catalog::Product>)],
    p: &StockParams,
    rng: &mut impl Rng,
) {
    let inside = |f: &Facing, sec: &Section| {
        f.along_m >= sec.start_m - 1e-9 && f.along_m + f.width_m <= sec.end_m + 1e-9
    };
    let old = std::mem::take(&mut s.facings);
    for (k, sec) in s.sections.iter().enumerate() {
        if touched[k] {
            let products = by_dept
                .iter()
                .find(|(d, _)| *d == sec.department)
                .map(|(_, ps)| ps.as_slice())
                .unwrap_or(&[]);
            s.facings.extend(fill_section(sec, products, p, rng));
        } else {
            s.facings
                .extend(old.iter().filter(|f| inside(f, sec)).cloned());
        }
    }
}
