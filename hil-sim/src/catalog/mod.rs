//! `hil-sim catalog`: seeded synthetic product catalogs (`docs/catalog-format.md`). Products come
//! in brand families of look-alikes (one design, different variant text and accent colour), sized
//! like their department's packages, with some products shared between related departments (the
//! paper's model store: Seasonal Flu shares with Medicine and Skin Care, III-A).

pub mod departments;
pub mod font;
pub mod packaging;

use departments::{DepartmentKind, Package, DEPARTMENTS, SYLLABLES, VARIANTS};
use image::RgbImage;
use packaging::{accent, random_design, render, Artwork};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared::catalog::{
    save_catalog, Catalog, CatalogError, CatalogProblem, Department, Product, Template,
    CATALOG_FORMAT_VERSION,
};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct CatalogParams {
    pub products: usize,
    /// Taken in the order of [`DEPARTMENTS`].
    pub departments: usize,
    pub seed: u64,
    /// Products each related department pair shares (e.g. 3 medicines also stocked in Seasonal
    /// Flu); 0 for none.
    pub shared: usize,
}

/// Catalogs named for the paper's two test sites (VI): the model store and the real aisle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Preset {
    /// Over 60 products in six departments; Seasonal Flu shares with Medicine and Skin Care.
    Model,
    /// Over 500 products in eight departments.
    Aisle,
}

impl Preset {
    pub fn params(self, seed: u64) -> CatalogParams {
        match self {
            Self::Model => CatalogParams {
                products: 64,
                departments: 6,
                seed,
                shared: 3,
            },
            Self::Aisle => CatalogParams {
                products: 520,
                departments: 8,
                seed,
                shared: 8,
            },
        }
    }
}

/// Long side of a template in pixels per metre of the product's long side, clamped to
/// [`TEMPLATE_PX`] (a 0.35 m cereal box gets 400 px, an 8 cm box 200 px).
const PX_PER_M: f64 = 1150.0;
const TEMPLATE_PX: (u32, u32) = (200, 400);
/// A standard 12 fl oz can: 66 mm across, 122 mm tall.
const CAN_M: (f64, f64, f64) = (0.066, 0.122, 0.066);
const MAX_FAMILY: usize = 4;

/// Products that share one brand design.
#[derive(Debug, Clone, PartialEq)]
pub struct Family {
    pub brand: String,
    pub department: String,
    pub upcs: Vec<String>,
}

/// A catalog with its images, before it is written.
#[derive(Debug, Clone)]
pub struct Generated {
    pub catalog: Catalog,
    /// Template path (relative, as in the catalog) and image, one per product.
    pub images: Vec<(String, RgbImage)>,
    pub families: Vec<Family>,
    /// (from, into, count): products of department `from` also stocked in `into`.
    pub shared: Vec<(String, String, usize)>,
}

#[derive(Debug, thiserror::Error)]
pub enum CatalogGenError {
    #[error("{name}: {msg}")]
    BadParameter { name: &'static str, msg: String },
    #[error("the generated catalog is invalid: {0}")]
    Invalid(CatalogProblem),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: cannot encode the template: {source}")]
    Image {
        path: PathBuf,
        source: image::ImageError,
    },
    #[error(transparent)]
    Save(#[from] CatalogError),
}

fn check(p: &CatalogParams) -> Result<(), CatalogGenError> {
    let max = DEPARTMENTS.len();
    if p.departments == 0 || p.departments > max {
        return Err(CatalogGenError::BadParameter {
            name: "departments",
            msg: format!("{} is outside 1–{max}", p.departments),
        });
    }
    if p.products < p.departments {
        return Err(CatalogGenError::BadParameter {
            name: "products",
            msg: format!(
                "{} products cannot fill {} departments (at least one each)",
                p.products, p.departments
            ),
        });
    }
    if p.products > 99_999 {
        return Err(CatalogGenError::BadParameter {
            name: "products",
            msg: format!("{} is more than a UPC item field holds (99999)", p.products),
        });
    }
    Ok(())
}

/// A UPC-A code: number system 0, manufacturer, item, check digit (GS1: odd positions × 3).
fn upc(manufacturer: u32, item: u32) -> String {
    let body = format!("0{:05}{:05}", manufacturer % 100_000, item % 100_000);
    let sum: u32 = body
        .bytes()
        .enumerate()
        .map(|(i, b)| u32::from(b - b'0') * if i % 2 == 0 { 3 } else { 1 })
        .sum();
    format!("{body}{}", (10 - sum % 10) % 10)
}

fn title_case(s: &str) -> String {
    s.split(' ')
        .map(|w| {
            let mut cs = w.chars();
            match cs.next() {
                Some(f) => f.to_string() + &cs.as_str().to_lowercase(),
                None => String::new(),
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn brand_name(rng: &mut impl Rng, used: &mut BTreeSet<String>) -> String {
    loop {
        let n = rng.random_range(2..=3);
        let name: String = (0..n)
            .map(|_| SYLLABLES[rng.random_range(0..SYLLABLES.len())])
            .collect();
        // Past a few hundred brands, numbered names keep them unique.
        let name = if used.len() > 400 {
            format!("{name}{}", used.len())
        } else {
            name
        };
        if used.insert(name.clone()) {
            return name;
        }
    }
}

fn mm(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// Template pixels for a face `w × h` metres: the long side per [`PX_PER_M`], aspect kept.
pub fn template_size(w: f64, h: f64) -> (u32, u32) {
    let long = w.max(h);
    let px = ((PX_PER_M * long).round() as u32).clamp(TEMPLATE_PX.0, TEMPLATE_PX.1);
    let scale = f64::from(px) / long;
    let side = |m: f64| ((m * scale).round() as u32).clamp(8, TEMPLATE_PX.1);
    (side(w), side(h))
}

fn net_contents(package: Package, w: f64, h: f64, d: f64) -> String {
    let ml = w * h * d * 1e6 * 0.6;
    match package {
        Package::Box => format!("{} CT", ((ml / 8.0).round() as u32).clamp(6, 200)),
        // 12 US fl oz.
        Package::Can => "355 ML".to_string(),
        Package::Bottle => format!("{} ML", (ml / 5.0).round() as u32 * 5),
        Package::Tube | Package::Jar | Package::Bag => {
            format!("{} G", (ml / 5.0).round() as u32 * 5)
        }
    }
}

/// Builds the catalog and paints its templates; the same parameters give the same result.
pub fn generate(p: &CatalogParams) -> Result<Generated, CatalogGenError> {
    check(p)?;
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let kinds: &[DepartmentKind] = &DEPARTMENTS[..p.departments];
    let mut products = Vec::with_capacity(p.products);
    let mut images = Vec::with_capacity(p.products);
    let mut families = Vec::new();
    let mut brands = BTreeSet::new();
    for (k, dept) in kinds.iter().enumerate() {
        let count = p.products / p.departments + usize::from(k < p.products % p.departments);
        let mut made = 0;
        while made < count {
            let size = rng.random_range(1..=MAX_FAMILY).min(count - made);
            let brand = brand_name(&mut rng, &mut brands);
            let manufacturer = 10_000 + families.len() as u32;
            let kind = dept.kinds[rng.random_range(0..dept.kinds.len())];
            let package = dept.packages[rng.random_range(0..dept.packages.len())];
            let (w, h, d) = if package == Package::Can {
                CAN_M
            } else {
                (
                    mm(rng.random_range(dept.width_m.0..=dept.width_m.1)),
                    mm(rng.random_range(dept.height_m.0..=dept.height_m.1)),
                    mm(rng.random_range(dept.depth_m.0..=dept.depth_m.1)),
                )
            };
            let design = random_design(&mut rng);
            let mut variants: Vec<&str> = VARIANTS.to_vec();
            variants.shuffle(&mut rng);
            let turn0 = rng.random_range(20.0..60.0f32);
            let (pw, ph) = template_size(w, h);
            let net = net_contents(package, w, h, d);
            let mut upcs = Vec::with_capacity(size);
            for (i, variant) in variants.iter().take(size).enumerate() {
                let code = upc(manufacturer, i as u32 + 1);
                let image = format!("templates/{code}.png");
                let art = Artwork {
                    design: &design,
                    package,
                    brand: &brand,
                    kind,
                    variant,
                    accent: accent(&design, turn0 + i as f32 * 300.0 / MAX_FAMILY as f32),
                    net: &net,
                };
                images.push((image.clone(), render(&art, pw, ph)));
                products.push(Product {
                    upc: code.clone(),
                    name: title_case(&format!("{brand} {kind} {variant}")),
                    width_m: w,
                    height_m: h,
                    depth_m: d,
                    departments: vec![dept.id.to_string()],
                    templates: vec![Template { image, mask: None }],
                });
                upcs.push(code);
            }
            made += size;
            families.push(Family {
                brand,
                department: dept.id.to_string(),
                upcs,
            });
        }
    }
    let shared = share(&mut products, kinds, p.shared, &mut rng);
    let catalog = Catalog {
        version: CATALOG_FORMAT_VERSION,
        name: format!(
            "synthetic-{}p-{}d-seed{}",
            p.products, p.departments, p.seed
        ),
        departments: kinds
            .iter()
            .map(|d| Department {
                id: d.id.to_string(),
                name: d.name.to_string(),
            })
            .collect(),
        products,
    };
    catalog.validate().map_err(CatalogGenError::Invalid)?;
    Ok(Generated {
        catalog,
        images,
        families,
        shared,
    })
}

/// Adds the second department to `count` products of each related pair present.
fn share(
    products: &mut [Product],
    kinds: &[DepartmentKind],
    count: usize,
    rng: &mut impl Rng,
) -> Vec<(String, String, usize)> {
    let mut out = Vec::new();
    if count == 0 {
        return out;
    }
    for from in kinds {
        for into in from.shared_into {
            if !kinds.iter().any(|k| k.id == *into) {
                continue;
            }
            let mut candidates: Vec<usize> = (0..products.len())
                .filter(|&i| products[i].departments == [from.id])
                .collect();
            candidates.shuffle(rng);
            let n = count.min(candidates.len());
            for &i in &candidates[..n] {
                products[i].departments.push((*into).to_string());
            }
            out.push((from.id.to_string(), (*into).to_string(), n));
        }
    }
    out
}

/// Writes `dir/catalog.json` and `dir/templates/*.png`.
pub fn write(g: &Generated, dir: &Path) -> Result<(), CatalogGenError> {
    let templates = dir.join("templates");
    std::fs::create_dir_all(&templates).map_err(|source| CatalogGenError::Io {
        path: templates.clone(),
        source,
    })?;
    for (rel, img) in &g.images {
        let path = dir.join(rel);
        let mut bytes = Vec::new();
        let encoder = image::codecs::png::PngEncoder::new_with_quality(
            &mut bytes,
            image::codecs::png::CompressionType::Fast,
            image::codecs::png::FilterType::Sub,
        );
        img.write_with_encoder(encoder)
            .map_err(|source| CatalogGenError::Image {
                path: path.clone(),
                source,
            })?;
        std::fs::write(&path, bytes).map_err(|source| CatalogGenError::Io { path, source })?;
    }
    save_catalog(&g.catalog, dir)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn upc_check_digits_follow_gs1() {
        // 03600029145 → check 2 (the GS1 worked example).
        let body = "03600029145";
        let sum: u32 = body
            .bytes()
            .enumerate()
            .map(|(i, b)| u32::from(b - b'0') * if i % 2 == 0 { 3 } else { 1 })
            .sum();
        assert_eq!((10 - sum % 10) % 10, 2);
        assert_eq!(upc(36000, 29145), "036000291452");
        assert_eq!(upc(10_000, 1).len(), 12);
    }

    #[test]
    fn templates_keep_the_face_s_aspect_within_the_pixel_bounds() {
        let (w, h) = template_size(0.30, 0.35);
        assert_eq!(h, 400);
        assert!((f64::from(w) / f64::from(h) - 0.30 / 0.35).abs() < 0.01);
        let (w, h) = template_size(0.05, 0.08);
        assert_eq!(h, 200);
        assert_eq!(w, 125);
    }

    #[test]
    fn bad_parameters_are_refused_with_their_name() {
        let p = |products, departments| CatalogParams {
            products,
            departments,
            seed: 0,
            shared: 0,
        };
        for (bad, name) in [
            (p(10, 0), "departments"),
            (p(10, 99), "departments"),
            (p(3, 6), "products"),
        ] {
            match generate(&bad) {
                Err(CatalogGenError::BadParameter { name: n, .. }) => assert_eq!(n, name),
                other => panic!("{bad:?}: {other:?}"),
            }
        }
    }
}
