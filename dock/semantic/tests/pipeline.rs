//! The semantic map end to end on a synthetic stocked shelf: sightings with consistent look-alike
//! confusions → virtual map → segmentation → evaluation against the stocking, and the result file
//! and exports round-trip.

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use semantic::export::sections_csv;
use semantic::{
    build_semantic_map, evaluate, ProjectedDetection, SegmentConfig, SemanticMap, ShelfSide,
    SoftLabel, VirtualMap, VirtualMapConfig,
};
use shared::catalog::{Catalog, Department, Product, Template, CATALOG_FORMAT_VERSION};
use shared::geometry::Point2;
use shared::stock::{Facing, Section, SideStock, Stocking, STOCK_FORMAT_VERSION};

const WIDTH: f64 = 0.1;

/// Six departments of four products; product 0 of each department is also allowed in the next.
fn catalog() -> Catalog {
    let departments: Vec<Department> = (0..6)
        .map(|d| Department {
            id: format!("d{d}"),
            name: format!("Dept {d}"),
        })
        .collect();
    let products = (0..6)
        .flat_map(|d| {
            (0..4).map(move |k| {
                let mut ds = vec![format!("d{d}")];
                if k == 0 {
                    ds.push(format!("d{}", (d + 1) % 6));
                }
                Product {
                    upc: format!("p{d}{k}"),
                    name: format!("product {d}{k}"),
                    width_m: WIDTH,
                    height_m: 0.2,
                    depth_m: 0.1,
                    departments: ds,
                    templates: vec![Template {
                        image: format!("p{d}{k}.png"),
                        mask: None,
                    }],
                }
            })
        })
        .collect();
    Catalog {
        version: CATALOG_FORMAT_VERSION,
        name: "synthetic".into(),
        departments,
        products,
    }
}

/// A 4 m long side and its 1 m end cap (continuing around the corner), stocked with departments
/// of `(department, facings)` in order; department 2 turns the corner.
fn stocking(rng: &mut SmallRng) -> Stocking {
    let corners = [
        Point2::new(0.0, 0.0),
        Point2::new(4.0, 0.0),
        Point2::new(4.0, 1.0),
    ];
    let plan: [&[(usize, usize)]; 2] = [&[(0, 12), (4, 9), (1, 7), (2, 12)], &[(2, 4), (5, 6)]];
    let sides = plan
        .iter()
        .enumerate()
        .map(|(s, depts)| {
            let mut sections = Vec::new();
            let mut facings = Vec::new();
            let mut at = 0.0;
            for &(d, n) in depts.iter() {
                sections.push(Section {
                    department: format!("d{d}"),
                    start_m: at,
                    end_m: at + n as f64 * WIDTH,
                });
                for _ in 0..n {
                    facings.push(Facing {
                        upc: format!("p{d}{}", rng.random_range(0..4)),
                        along_m: at,
                        bottom_m: 0.4,
                        width_m: WIDTH,
                        height_m: 0.2,
                    });
                    at += WIDTH;
                }
            }
            SideStock {
                shelf: 0,
                side: s,
                start: corners[s],
                end: corners[s + 1],
                sections,
                facings,
                glass: vec![],
            }
        })
        .collect();
    Stocking {
        version: STOCK_FORMAT_VERSION,
        map: "synthetic.yaml".into(),
        catalog: "synthetic".into(),
        sides,
    }
}

fn label(upc: String, prob: f64) -> SoftLabel {
    SoftLabel { upc, prob }
}

#[test]
fn segmentation_repairs_look_alike_confusions_and_the_figures_show_it() {
    let mut rng = SmallRng::seed_from_u64(2026);
    let cat = catalog();
    let truth = stocking(&mut rng);
    let sides: Vec<ShelfSide> = truth.sides.iter().map(ShelfSide::from_stock).collect();
    let mut map = VirtualMap::new(sides, VirtualMapConfig::default());
    for (si, side) in truth.sides.iter().enumerate() {
        for f in &side.facings {
            // One facing in five is consistently mistaken for a product of another department
            // (a look-alike); the true class keeps some mass.
            let d: usize = f.upc[1..2].parse().unwrap();
            let wrong = rng.random::<f64>() < 0.2;
            let other = format!(
                "p{}{}",
                (d + rng.random_range(1..6)) % 6,
                rng.random_range(0..4)
            );
            for _ in 0..3 {
                let labels = if wrong {
                    vec![label(other.clone(), 0.55), label(f.upc.clone(), 0.3)]
                } else {
                    vec![label(f.upc.clone(), 0.6), label(other.clone(), 0.25)]
                };
                let det = ProjectedDetection {
                    point: [0.0; 3],
                    side: si,
                    along_m: f.along_m + WIDTH / 2.0 + rng.random_range(-0.01..0.01),
                    height_m: 0.5 + rng.random_range(-0.01..0.01),
                    labels,
                    score: rng.random_range(0.5..2.0),
                    evidence: None,
                };
                map.add(&det, &cat).unwrap();
            }
        }
    }
    let facings: usize = truth.sides.iter().map(|s| s.facings.len()).sum();
    assert_eq!(
        map.len(),
        facings,
        "three sightings of each facing merge into one object"
    );

    let result =
        build_semantic_map("synthetic", "run-1", &map, &cat, &SegmentConfig::default()).unwrap();
    let e = evaluate(&result, &truth).unwrap();
    eprintln!("{}", e.table());
    assert!(
        e.overall_department_error < 0.03,
        "{}",
        e.overall_department_error
    );
    assert!(e.mean_department_length_error_m < 0.05);
    assert!(
        e.misclassified_before >= 5,
        "the test must have errors to repair"
    );
    assert!(
        e.misclassified_after * 3 <= e.misclassified_before,
        "{} → {}",
        e.misclassified_before,
        e.misclassified_after
    );
    assert_eq!((e.precision, e.recall), (1.0, 1.0));
    // Department 2 turns the corner: it ends side 0 and starts side 1.
    let on = |s: usize| -> Vec<&str> {
        result
            .sections
            .iter()
            .filter(|x| x.side == s)
            .map(|x| x.department.as_str())
            .collect()
    };
    assert_eq!(on(0), ["d0", "d4", "d1", "d2"]);
    assert_eq!(on(1), ["d2", "d5"]);

    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("result.json");
    result.save(&file).unwrap();
    // serde_json's default float parsing may differ in the last bit.
    let back = SemanticMap::load(&file).unwrap();
    assert_eq!(back.sections.len(), result.sections.len());
    assert_eq!(back.objects.len(), result.objects.len());
    for (a, b) in back.sections.iter().zip(&result.sections) {
        assert_eq!(a.department, b.department);
        assert!((a.start_m - b.start_m).abs() < 1e-12 && (a.end_m - b.end_m).abs() < 1e-12);
    }
    for (a, b) in back.objects.iter().zip(&result.objects) {
        assert_eq!((&a.initial_upc, &a.upc), (&b.initial_upc, &b.upc));
    }
    let csv = sections_csv(&result);
    assert_eq!(csv.lines().count(), 1 + result.sections.len());
    assert!(csv.contains("synthetic,run-1,0,1,d5,"));
}
