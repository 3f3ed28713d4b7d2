//! Real photographs (../shared/data/shelves/grocerystore, SOURCE.md): a library from the 31
//! Packages iconic images, every twentieth Packages photo (16, from 16 products) classified by its highest heatmap peak.
//! Measured on this subset with these (cheap) settings: 7/16 fine top-1, 9/16 coarse (chance:
//! 3 % fine); the full set with the default settings is in benches/grocery.rs. Deterministic
//! (seeded selection), so the floors below only move if the pipeline does.

use std::path::Path;
use vision::library::{BuildParams, Library};
use vision::recognize::{classify_image, Params};

#[test]
fn grocery_photos_top1_accuracy_floor() {
    let data = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../../shared/data/shelves/grocerystore/dataset");
    let build = BuildParams {
        max_per_product: 100,
        ..BuildParams::default()
    };
    let lib = Library::from_folders(
        &data.join("iconic-images-and-descriptions/Packages"),
        &build,
    )
    .unwrap();
    assert_eq!(lib.products.len(), 31);
    let params = Params {
        bin_sizes: vec![4, 8],
        ..Params::default()
    };
    let list = std::fs::read_to_string(data.join("train_subset.txt")).unwrap();
    let (mut n, mut fine, mut coarse) = (0, 0, 0);
    for line in list
        .lines()
        .filter(|l| l.starts_with("train/Packages/"))
        .step_by(20)
    {
        let rel = line.split(',').next().unwrap();
        let parts: Vec<&str> = rel.split('/').collect();
        let img = image::open(data.join(rel)).unwrap().to_luma8();
        let (class, _) = classify_image(&lib, &img, &params).unwrap().unwrap();
        let p = &lib.products[class as usize];
        n += 1;
        fine += usize::from(p.name == parts[3]);
        coarse += usize::from(p.departments[0] == parts[2]);
    }
    assert_eq!(n, 16);
    let (fine, coarse) = (fine as f64 / n as f64, coarse as f64 / n as f64);
    eprintln!("grocery subset: {n} photos, top-1 fine {fine:.3}, coarse {coarse:.3}");
    assert!(fine >= 0.30, "fine top-1 {fine:.2}");
    assert!(coarse >= 0.40, "coarse top-1 {coarse:.2}");
}
