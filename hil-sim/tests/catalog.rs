//! `hil-sim catalog`: seeded synthetic catalogs that validate, load, and look like a drugstore's
//! shelves (look-alike families, shared products).

use hil_sim::catalog::{generate, template_size, write, CatalogParams, Generated, Preset};
use image::imageops::{resize, FilterType};
use image::RgbImage;
use shared::catalog::load_catalog;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    out.insert(
        "catalog.json".into(),
        std::fs::read(dir.join("catalog.json")).unwrap(),
    );
    for e in std::fs::read_dir(dir.join("templates")).unwrap() {
        let e = e.unwrap();
        out.insert(
            format!("templates/{}", e.file_name().to_string_lossy()),
            std::fs::read(e.path()).unwrap(),
        );
    }
    out
}

#[test]
fn the_same_seed_writes_identical_bytes_and_another_seed_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let p = Preset::Model.params(4);
    for sub in ["a", "b"] {
        write(&generate(&p).unwrap(), &dir.path().join(sub)).unwrap();
    }
    write(
        &generate(&Preset::Model.params(5)).unwrap(),
        &dir.path().join("c"),
    )
    .unwrap();
    let (a, b, c) = (
        files(&dir.path().join("a")),
        files(&dir.path().join("b")),
        files(&dir.path().join("c")),
    );
    assert_eq!(a.len(), 65, "catalog.json and 64 templates");
    assert!(a == b, "same seed, different files");
    assert_ne!(a["catalog.json"], c["catalog.json"]);
}

#[test]
fn the_model_preset_loads_with_sizes_and_templates_that_match() {
    let dir = tempfile::tempdir().unwrap();
    let g = generate(&Preset::Model.params(2)).unwrap();
    write(&g, dir.path()).unwrap();
    let (c, base) = load_catalog(dir.path()).unwrap();
    assert_eq!(c, g.catalog);
    assert!(c.products.len() >= 60);
    assert_eq!(c.departments.len(), 6);
    for id in ["medicine", "flu", "skin_care"] {
        assert!(c.department(id).is_some(), "{id}");
    }
    for p in &c.products {
        assert!(
            (0.05..=0.35).contains(&p.width_m),
            "{}: {}",
            p.name,
            p.width_m
        );
        assert!(
            (0.08..=0.35).contains(&p.height_m),
            "{}: {}",
            p.name,
            p.height_m
        );
        assert_eq!(p.upc.len(), 12);
        let img = image::open(base.join(&p.templates[0].image))
            .unwrap()
            .to_rgb8();
        let (w, h) = (img.width(), img.height());
        assert_eq!((w, h), template_size(p.width_m, p.height_m));
        assert!((200..=400).contains(&w.max(h)), "{}: {w}×{h}", p.name);
        let aspect = f64::from(w) / f64::from(h);
        assert!(
            (aspect / (p.width_m / p.height_m) - 1.0).abs() < 0.05,
            "{}",
            p.name
        );
    }
    // Every department stocks products of its own.
    for d in &c.departments {
        assert!(
            c.products.iter().any(|p| p.departments[0] == d.id),
            "{}",
            d.id
        );
    }
}

fn mean_abs_diff(a: &RgbImage, b: &RgbImage) -> f64 {
    let (w, h) = (64, 96);
    let (a, b) = (
        resize(a, w, h, FilterType::Triangle),
        resize(b, w, h, FilterType::Triangle),
    );
    let sum: u64 = a
        .as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(x, y)| u64::from(x.abs_diff(*y)))
        .sum();
    sum as f64 / a.as_raw().len() as f64
}

fn image_of<'a>(g: &'a Generated, upc: &str) -> &'a RgbImage {
    &g.images
        .iter()
        .find(|(path, _)| path.contains(upc))
        .unwrap()
        .1
}

#[test]
fn look_alike_families_are_alike_but_not_identical_and_brands_differ() {
    let g = generate(&Preset::Aisle.params(3)).unwrap();
    let mut within = Vec::new();
    for f in g.families.iter().filter(|f| f.upcs.len() >= 2) {
        let first = g.catalog.product(&f.upcs[0]).unwrap();
        for u in &f.upcs[1..] {
            let p = g.catalog.product(u).unwrap();
            assert_eq!((p.width_m, p.height_m), (first.width_m, first.height_m));
            assert_ne!(p.name, first.name);
            within.push(mean_abs_diff(image_of(&g, &f.upcs[0]), image_of(&g, u)));
        }
    }
    let mut across = Vec::new();
    for pair in g.families.windows(2) {
        across.push(mean_abs_diff(
            image_of(&g, &pair[0].upcs[0]),
            image_of(&g, &pair[1].upcs[0]),
        ));
    }
    assert!(within.len() > 50 && across.len() > 100);
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let (w, a) = (mean(&within), mean(&across));
    eprintln!(
        "mean absolute difference: within families {w:.1} (max {:.1}), across brands {a:.1} (min {:.1})",
        within.iter().cloned().fold(0.0, f64::max),
        across.iter().cloned().fold(f64::INFINITY, f64::min)
    );
    assert!(within.iter().all(|&d| d > 1.0), "identical family members");
    assert!(w < 0.5 * a, "within {w} vs across {a}");
    let far = within.iter().filter(|&&d| d > a).count();
    assert!(
        far * 20 < within.len(),
        "{far} family pairs differ more than brands do"
    );
}

#[test]
fn shared_products_exist_when_asked_for_and_not_otherwise() {
    let g = generate(&Preset::Model.params(6)).unwrap();
    let in_both = |from: &str, into: &str| {
        g.catalog
            .products
            .iter()
            .filter(|p| p.departments == [from.to_string(), into.to_string()])
            .count()
    };
    // The paper's model store: Seasonal Flu shares with Medicine and Skin Care.
    assert_eq!(in_both("medicine", "flu"), 3);
    assert_eq!(in_both("skin_care", "flu"), 3);
    assert!(g.shared.contains(&("medicine".into(), "flu".into(), 3)));
    let none = generate(&CatalogParams {
        shared: 0,
        ..Preset::Model.params(6)
    })
    .unwrap();
    assert!(none
        .catalog
        .products
        .iter()
        .all(|p| p.departments.len() == 1));
    assert!(none.shared.is_empty());
}

#[test]
fn a_500_product_catalog_is_made_in_seconds() {
    let dir = tempfile::tempdir().unwrap();
    let t = Instant::now();
    let g = generate(&Preset::Aisle.params(1)).unwrap();
    let painted = t.elapsed().as_secs_f64();
    write(&g, dir.path()).unwrap();
    let total = t.elapsed().as_secs_f64();
    eprintln!(
        "{} products: painted in {painted:.2} s, written in {:.2} s",
        g.catalog.products.len(),
        total - painted
    );
    assert!(g.catalog.products.len() >= 500);
    assert_eq!(g.catalog.departments.len(), 8);
    assert!(total < 15.0, "{total} s");
    assert!(load_catalog(dir.path()).is_ok());
}

#[test]
fn the_command_line_writes_a_catalog_and_refuses_bad_sizes() {
    let dir = tempfile::tempdir().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hil-sim"))
        .args([
            "catalog",
            "--products",
            "30",
            "--departments",
            "4",
            "--seed",
            "9",
            "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (c, _) = load_catalog(dir.path()).unwrap();
    assert_eq!((c.products.len(), c.departments.len()), (30, 4));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hil-sim"))
        .args(["catalog", "--products", "3", "--departments", "5", "--out"])
        .arg(dir.path().join("bad"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("products") && err.contains("5 departments"),
        "{err}"
    );
}
