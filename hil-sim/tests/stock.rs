//! `hil-sim stock`: planogram sections and facings on the photographed sides of a planned store,
//! the re-stocked second day, and clear errors for inputs it cannot use.

use hil_sim::catalog::{generate, write, Preset};
use hil_sim::stock::{photographed_sides, restock, stock, RestockParams, StockError, StockParams};
use robot::plan::planner::PlanParams;
use robot::plan::shelves::{extract_shelves, Shelf};
use robot::synth::{generate as synth, SynthParams};
use shared::catalog::Catalog;
use shared::map::{Cell, OccupancyGrid};
use shared::stock::{SideStock, Stocking};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::Command;

const EPS: f64 = 1e-9;

struct Store {
    map: PathBuf,
    shelves: Vec<Shelf>,
    sides: Vec<(usize, usize)>,
}

/// A 14 m × 10 m shop with two aisles, saved as a ROS map, and its planned tour's sides.
fn small_store(dir: &Path) -> Store {
    let s = synth(&SynthParams::corner_shop()).unwrap();
    let map = shared::map_io::save_ros_map(&s.grid, dir, "store").unwrap();
    let shelves = extract_shelves(&s.grid, &PlanParams::default().shelves);
    let tour = hil_sim::run::plan(&s.grid, &map).unwrap();
    let sides = photographed_sides(&tour, &shelves).unwrap();
    Store {
        map,
        shelves,
        sides,
    }
}

fn model_catalog() -> Catalog {
    generate(&Preset::Model.params(11)).unwrap().catalog
}

/// Every rule a stocking keeps, whatever the seed.
fn check_stocking(s: &Stocking, catalog: &Catalog) {
    for side in &s.sides {
        check_side(side, catalog);
    }
}

fn check_side(side: &SideStock, catalog: &Catalog) {
    let len = side.length_m();
    let at = format!("shelf {} side {}", side.shelf, side.side);
    let secs = &side.sections;
    assert!(!secs.is_empty(), "{at}");
    assert!(secs[0].start_m.abs() < EPS, "{at}");
    assert!((secs.last().unwrap().end_m - len).abs() < 1e-6, "{at}");
    for w in secs.windows(2) {
        assert!(
            (w[0].end_m - w[1].start_m).abs() < EPS,
            "{at}: gap or overlap"
        );
        assert_ne!(w[0].department, w[1].department, "{at}");
    }
    for sec in secs {
        let w = sec.end_m - sec.start_m;
        if len >= 0.3 {
            assert!((0.3 - EPS..=1.5 + EPS).contains(&w), "{at}: section {w} m");
        }
        assert!(catalog.department(&sec.department).is_some(), "{at}");
    }
    for f in &side.facings {
        let sec = secs
            .iter()
            .find(|s| f.along_m >= s.start_m - EPS && f.along_m + f.width_m <= s.end_m + EPS)
            .unwrap_or_else(|| panic!("{at}: facing {f:?} is in no single section"));
        assert!(
            f.along_m >= 0.0 && f.along_m + f.width_m <= len + EPS,
            "{at}"
        );
        assert!(
            f.bottom_m >= 0.05 - EPS && f.bottom_m + f.height_m <= 1.6 + EPS,
            "{at}: {f:?}"
        );
        let p = catalog.product(&f.upc).unwrap();
        assert_eq!((p.width_m, p.height_m), (f.width_m, f.height_m));
        assert!(
            p.departments.contains(&sec.department),
            "{at}: {} in {}",
            p.name,
            sec.department
        );
    }
    for (i, a) in side.facings.iter().enumerate() {
        for b in &side.facings[i + 1..] {
            let apart = a.along_m + a.width_m <= b.along_m + EPS
                || b.along_m + b.width_m <= a.along_m + EPS
                || a.bottom_m + a.height_m <= b.bottom_m + EPS
                || b.bottom_m + b.height_m <= a.bottom_m + EPS;
            assert!(apart, "{at}: {a:?} overlaps {b:?}");
        }
    }
    for g in &side.glass {
        assert!(
            g.start_m >= -EPS && g.end_m <= len + EPS && g.start_m < g.end_m,
            "{at}"
        );
    }
}

#[test]
fn a_planned_store_is_stocked_by_the_rules_and_repeatably() {
    let dir = tempfile::tempdir().unwrap();
    let store = small_store(dir.path());
    let catalog = model_catalog();
    let p = StockParams::default();
    let s = stock("store.yaml", &store.shelves, &store.sides, &catalog, &p).unwrap();
    check_stocking(&s, &catalog);
    assert_eq!(s.sides.len(), store.sides.len());
    let depts: BTreeSet<&str> = s
        .sides
        .iter()
        .flat_map(|x| &x.sections)
        .map(|x| x.department.as_str())
        .collect();
    assert_eq!(depts.len(), catalog.departments.len(), "{depts:?}");
    let sections: usize = s.sides.iter().map(|x| x.sections.len()).sum();
    let facings: usize = s.sides.iter().map(|x| x.facings.len()).sum();
    assert!(
        sections > s.sides.len() && facings > 10 * sections,
        "{sections} sections, {facings} facings"
    );
    // Several sections on the long sides, and shelves full of facings (over ten a section).
    assert!(s.sides.iter().any(|x| x.sections.len() >= 3));
    let glass: Vec<f64> = s
        .sides
        .iter()
        .flat_map(|x| &x.glass)
        .map(|g| g.end_m - g.start_m)
        .collect();
    assert!(glass.iter().any(|&g| g >= 0.61), "{glass:?}");
    // Shared products stand in Seasonal Flu as well as in their own department.
    let flu_has_shared = s.sides.iter().any(|x| {
        x.facings.iter().any(|f| {
            x.department_at(f.along_m + f.width_m / 2.0) == Some("flu")
                && catalog.product(&f.upc).unwrap().departments[0] != "flu"
        })
    });
    assert!(flu_has_shared);
    let again = stock("store.yaml", &store.shelves, &store.sides, &catalog, &p).unwrap();
    assert_eq!(
        serde_json::to_string(&s).unwrap(),
        serde_json::to_string(&again).unwrap()
    );
    let other = stock(
        "store.yaml",
        &store.shelves,
        &store.sides,
        &catalog,
        &StockParams { seed: 1, ..p },
    )
    .unwrap();
    check_stocking(&other, &catalog);
    assert_ne!(s, other);
    eprintln!(
        "{} sides, {sections} sections, {facings} facings, glass {glass:?}",
        s.sides.len()
    );
}

#[test]
fn departments_continue_round_shelf_corners() {
    let dir = tempfile::tempdir().unwrap();
    let store = small_store(dir.path());
    let catalog = model_catalog();
    let s = stock(
        "store.yaml",
        &store.shelves,
        &store.sides,
        &catalog,
        &StockParams {
            continue_probability: 1.0,
            ..StockParams::default()
        },
    )
    .unwrap();
    check_stocking(&s, &catalog);
    let corners = s
        .sides
        .windows(2)
        .filter(|w| w[0].shelf == w[1].shelf && w[0].side + 1 == w[1].side)
        .collect::<Vec<_>>();
    assert!(
        !corners.is_empty(),
        "no shelf with two neighbouring photographed sides"
    );
    for w in corners {
        assert_eq!(w[0].end, w[1].start);
        assert_eq!(
            w[0].sections.last().unwrap().department,
            w[1].sections[0].department
        );
    }
}

/// Length of shelf whose department differs between two stockings of the same sides.
fn department_change_m(a: &Stocking, b: &Stocking) -> f64 {
    let step = 0.001;
    a.sides
        .iter()
        .zip(&b.sides)
        .map(|(x, y)| {
            let n = (x.length_m() / step).floor() as usize;
            (0..n)
                .filter(|i| {
                    let at = (*i as f64 + 0.5) * step;
                    x.department_at(at) != y.department_at(at)
                })
                .count() as f64
                * step
        })
        .sum()
}

#[test]
fn a_restock_changes_a_few_departments_by_what_it_reports() {
    let dir = tempfile::tempdir().unwrap();
    let store = small_store(dir.path());
    let catalog = model_catalog();
    let day1 = stock(
        "store.yaml",
        &store.shelves,
        &store.sides,
        &catalog,
        &StockParams::default(),
    )
    .unwrap();
    for seed in 0..4 {
        let r = restock(
            &day1,
            &catalog,
            &RestockParams {
                seed,
                changes: 4,
                ..RestockParams::default()
            },
        )
        .unwrap();
        check_stocking(&r.stocking, &catalog);
        assert_eq!(r.changes.len(), 4);
        let measured = department_change_m(&day1, &r.stocking);
        eprintln!(
            "seed {seed}: reported {:.3} m, measured {measured:.3} m: {:?}",
            r.changed_m(),
            r.changes
        );
        assert!(measured > 0.05);
        assert!(
            (measured - r.changed_m()).abs() < 0.01,
            "{measured} vs {}",
            r.changed_m()
        );
        assert!(measured <= 4.0 * 2.0 * 1.5);
        assert_eq!(r.stocking.glass_spans(), day1.glass_spans());
        // Sides no change touched keep their facings.
        let same = day1
            .sides
            .iter()
            .zip(&r.stocking.sides)
            .filter(|(a, b)| a.sections == b.sections)
            .all(|(a, b)| a.facings == b.facings);
        assert!(same);
    }
    let mut other = catalog.clone();
    other.name = "another".into();
    let err = restock(&day1, &other, &RestockParams::default()).unwrap_err();
    assert!(matches!(err, StockError::CatalogMismatch { .. }), "{err}");
    let mut bare = day1.clone();
    bare.sides.clear();
    let err = restock(&bare, &catalog, &RestockParams::default()).unwrap_err();
    assert!(err.to_string().contains("no sides"), "{err}");
    let mut odd = day1.clone();
    let first = odd.sides[0].sections[0].clone();
    odd.sides[0].sections.insert(0, first);
    let err = restock(&odd, &catalog, &RestockParams::default()).unwrap_err();
    assert!(matches!(err, StockError::BadStocking(_)), "{err}");
}

trait GlassSpans {
    fn glass_spans(&self) -> Vec<(f64, f64)>;
}

impl GlassSpans for Stocking {
    fn glass_spans(&self) -> Vec<(f64, f64)> {
        self.sides
            .iter()
            .flat_map(|s| &s.glass)
            .map(|g| (g.start_m, g.end_m))
            .collect()
    }
}

#[test]
fn inputs_it_cannot_use_get_clear_errors() {
    let catalog = model_catalog();
    let p = StockParams::default();
    // An empty room: no shelves.
    let mut grid = OccupancyGrid::new(80, 60, 0.05, shared::geometry::Pose2::default(), Cell::Free);
    for x in 0..80 {
        grid.set(x, 0, Cell::Occupied);
        grid.set(x, 59, Cell::Occupied);
    }
    let shelves = extract_shelves(&grid, &PlanParams::default().shelves);
    assert!(shelves.is_empty());
    let err = stock("room.yaml", &shelves, &[(0, 0)], &catalog, &p).unwrap_err();
    assert!(err.to_string().contains("no shelves"), "{err}");

    let dir = tempfile::tempdir().unwrap();
    let store = small_store(dir.path());
    let err = stock(
        "s.yaml",
        &store.shelves,
        &[(store.shelves.len(), 0)],
        &catalog,
        &p,
    )
    .unwrap_err();
    assert!(matches!(err, StockError::UnknownSide { .. }), "{err}");
    let err = stock("s.yaml", &store.shelves, &[], &catalog, &p).unwrap_err();
    assert!(matches!(err, StockError::NoSides), "{err}");
    // Twelve departments on one short end cap.
    let big = generate(&hil_sim::catalog::CatalogParams {
        products: 24,
        departments: 12,
        seed: 0,
        shared: 0,
    })
    .unwrap()
    .catalog;
    let err = stock("s.yaml", &store.shelves, &[(0, 1)], &big, &p).unwrap_err();
    assert!(matches!(err, StockError::TooSmall { .. }), "{err}");
    let mut tall = catalog.clone();
    tall.products.iter_mut().for_each(|q| q.height_m = 2.5);
    let err = stock("s.yaml", &store.shelves, &store.sides, &tall, &p).unwrap_err();
    assert!(matches!(err, StockError::NothingFits(_)), "{err}");
    let err = stock(
        "s.yaml",
        &store.shelves,
        &store.sides,
        &catalog,
        &StockParams {
            section_m: (0.5, 0.6),
            ..StockParams::default()
        },
    )
    .unwrap_err();
    assert!(err.to_string().contains("section_m"), "{err}");
}

#[test]
fn the_command_line_stocks_restocks_and_refuses_bad_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let store = small_store(dir.path());
    let cat = dir.path().join("cat");
    write(&generate(&Preset::Model.params(2)).unwrap(), &cat).unwrap();
    let bin = env!("CARGO_BIN_EXE_hil-sim");
    let out1 = dir.path().join("stock.json");
    let o = Command::new(bin)
        .args(["stock", "--seed", "5", "--map"])
        .arg(&store.map)
        .arg("--catalog")
        .arg(&cat)
        .arg("--out")
        .arg(&out1)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let day1: Stocking = serde_json::from_str(&std::fs::read_to_string(&out1).unwrap()).unwrap();
    let (catalog, _) = shared::catalog::load_catalog(&cat).unwrap();
    check_stocking(&day1, &catalog);
    assert_eq!(day1.map, "store.yaml");
    let out2 = dir.path().join("day2.json");
    let o = Command::new(bin)
        .args(["stock", "--seed", "5", "--map"])
        .arg(&store.map)
        .arg("--catalog")
        .arg(&cat)
        .arg("--restock-of")
        .arg(&out1)
        .arg("--out")
        .arg(&out2)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let day2: Stocking = serde_json::from_str(&std::fs::read_to_string(&out2).unwrap()).unwrap();
    check_stocking(&day2, &catalog);
    let changes: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("day2.changes.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(changes.as_array().unwrap().len(), 3);
    assert!(department_change_m(&day1, &day2) > 0.0);

    // A broken catalog and a map without shelves.
    std::fs::write(cat.join("catalog.json"), "{\"version\": 1,").unwrap();
    let o = Command::new(bin)
        .args(["stock", "--map"])
        .arg(&store.map)
        .arg("--catalog")
        .arg(&cat)
        .arg("--out")
        .arg(dir.path().join("x.json"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a catalog"));
    let good = dir.path().join("good");
    write(&generate(&Preset::Model.params(2)).unwrap(), &good).unwrap();
    let mut grid = OccupancyGrid::new(80, 60, 0.05, shared::geometry::Pose2::default(), Cell::Free);
    grid.set(1, 1, Cell::Occupied);
    let empty = shared::map_io::save_ros_map(&grid, dir.path(), "empty").unwrap();
    let o = Command::new(bin)
        .args(["stock", "--map"])
        .arg(&empty)
        .arg("--catalog")
        .arg(&good)
        .arg("--out")
        .arg(dir.path().join("y.json"))
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no shelves"), "{err}");
}
