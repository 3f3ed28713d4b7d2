//! The product catalog: what the store sells, how big each product is, which departments it may
//! be found in and what it looks like (template images). Written by the catalog generator and by
//! hand, read by the simulated camera, the dock's template-library builder and the segmentation
//! (which needs each product's departments). Format: `docs/catalog-format.md`.

use alloc::collections::BTreeSet;
use alloc::string::String;
use alloc::vec::Vec;
use serde::{Deserialize, Serialize};

/// Bumped whenever a field changes meaning or disappears.
pub const CATALOG_FORMAT_VERSION: u32 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Catalog {
    pub version: u32,
    pub name: String,
    pub departments: Vec<Department>,
    pub products: Vec<Product>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Department {
    /// Short stable key (`"medicine"`), referenced by products and by the stocking.
    pub id: String,
    /// What staff read (`"Medicine"`).
    pub name: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Product {
    /// Unique within the catalog; a UPC-A code for real products.
    pub upc: String,
    pub name: String,
    /// Front face width, height, and depth, metres.
    pub width_m: f64,
    pub height_m: f64,
    pub depth_m: f64,
    /// Department ids the product may be stocked in (at least one).
    pub departments: Vec<String>,
    /// Front-face images, at least one.
    pub templates: Vec<Template>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Template {
    /// Image path relative to the catalog file's directory (PNG or JPEG).
    pub image: String,
    /// Optional mask of the same size (non-zero = product), relative like `image`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask: Option<String>,
}

/// What is wrong with a catalog, for the user who wrote it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CatalogProblem {
    Version(u32),
    NoProducts,
    DuplicateDepartment(String),
    DuplicateUpc(String),
    UnknownDepartment { upc: String, department: String },
    NoDepartment(String),
    NoTemplate(String),
    BadSize(String),
    BadPath { upc: String, path: String },
}

impl core::fmt::Display for CatalogProblem {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Version(v) => write!(
                f,
                "catalog version {v} is not supported (this build reads {CATALOG_FORMAT_VERSION})"
            ),
            Self::NoProducts => write!(f, "the catalog has no products"),
            Self::DuplicateDepartment(d) => write!(f, "department id {d:?} appears twice"),
            Self::DuplicateUpc(u) => write!(f, "UPC {u:?} appears twice"),
            Self::UnknownDepartment { upc, department } => {
                write!(f, "product {upc:?} names unknown department {department:?}")
            }
            Self::NoDepartment(u) => write!(f, "product {u:?} has no department"),
            Self::NoTemplate(u) => write!(f, "product {u:?} has no template image"),
            Self::BadSize(u) => write!(
                f,
                "product {u:?} needs a positive, finite width, height and depth (metres, < 5)"
            ),
            Self::BadPath { upc, path } => write!(
                f,
                "product {upc:?}: template path {path:?} must be relative and stay inside the catalog's folder"
            ),
        }
    }
}

impl Catalog {
    /// Every rule a reader relies on; file existence is the loader's business.
    pub fn validate(&self) -> Result<(), CatalogProblem> {
        if self.version != CATALOG_FORMAT_VERSION {
            return Err(CatalogProblem::Version(self.version));
        }
        if self.products.is_empty() {
            return Err(CatalogProblem::NoProducts);
        }
        let mut depts = BTreeSet::new();
        for d in &self.departments {
            if !depts.insert(d.id.as_str()) {
                return Err(CatalogProblem::DuplicateDepartment(d.id.clone()));
            }
        }
        let mut upcs = BTreeSet::new();
        for p in &self.products {
            if !upcs.insert(p.upc.as_str()) {
                return Err(CatalogProblem::DuplicateUpc(p.upc.clone()));
            }
            let ok = |v: f64| v.is_finite() && v > 0.0 && v < 5.0;
            if !(ok(p.width_m) && ok(p.height_m) && ok(p.depth_m)) {
                return Err(CatalogProblem::BadSize(p.upc.clone()));
            }
            if p.departments.is_empty() {
                return Err(CatalogProblem::NoDepartment(p.upc.clone()));
            }
            if let Some(d) = p.departments.iter().find(|d| !depts.contains(d.as_str())) {
                return Err(CatalogProblem::UnknownDepartment {
                    upc: p.upc.clone(),
                    department: d.clone(),
                });
            }
            if p.templates.is_empty() {
                return Err(CatalogProblem::NoTemplate(p.upc.clone()));
            }
            for t in &p.templates {
                for path in core::iter::once(&t.image).chain(t.mask.as_ref()) {
                    if !is_safe_relative(path) {
                        return Err(CatalogProblem::BadPath {
                            upc: p.upc.clone(),
                            path: path.clone(),
                        });
                    }
                }
            }
        }
        Ok(())
    }

    pub fn product(&self, upc: &str) -> Option<&Product> {
        self.products.iter().find(|p| p.upc == upc)
    }

    pub fn department(&self, id: &str) -> Option<&Department> {
        self.departments.iter().find(|d| d.id == id)
    }
}

/// A relative path with no `..`, no root and no drive: it cannot leave the catalog's folder.
fn is_safe_relative(path: &str) -> bool {
    !path.is_empty()
        && !path.starts_with('/')
        && !path.starts_with('\\')
        && !path.contains(':')
        && path
            .split(['/', '\\'])
            .all(|part| !part.is_empty() && part != "..")
}

#[cfg(feature = "std")]
pub use self::io::{load_catalog, save_catalog, CatalogError};

#[cfg(feature = "std")]
mod io {
    use super::{Catalog, CatalogProblem};
    use std::path::{Path, PathBuf};
    use std::string::String;

    #[derive(Debug, thiserror::Error)]
    pub enum CatalogError {
        #[error("{path}: {source}")]
        Io {
            path: PathBuf,
            source: std::io::Error,
        },
        #[error("{path}: not a catalog: {source}")]
        Json {
            path: PathBuf,
            source: serde_json::Error,
        },
        #[error("{path}: {problem}")]
        Invalid {
            path: PathBuf,
            problem: CatalogProblem,
        },
        #[error("{path}: template {image:?} of product {upc:?} is missing")]
        MissingImage {
            path: PathBuf,
            upc: String,
            image: String,
        },
    }

    impl std::error::Error for CatalogProblem {}

    /// Reads and validates `catalog.json` (or the file itself when given a file), checking that
    /// every template exists. Template paths resolve against the returned directory.
    pub fn load_catalog(path: &Path) -> Result<(Catalog, PathBuf), CatalogError> {
        let file = if path.is_dir() {
            path.join("catalog.json")
        } else {
            path.to_path_buf()
        };
        let text = std::fs::read_to_string(&file).map_err(|source| CatalogError::Io {
            path: file.clone(),
            source,
        })?;
        let catalog: Catalog =
            serde_json::from_str(&text).map_err(|source| CatalogError::Json {
                path: file.clone(),
                source,
            })?;
        catalog
            .validate()
            .map_err(|problem| CatalogError::Invalid {
                path: file.clone(),
                problem,
            })?;
        let dir = file
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."));
        for p in &catalog.products {
            for t in &p.templates {
                for image in std::iter::once(&t.image).chain(t.mask.as_ref()) {
                    if !dir.join(image).is_file() {
                        return Err(CatalogError::MissingImage {
                            path: file.clone(),
                            upc: p.upc.clone(),
                            image: image.clone(),
                        });
                    }
                }
            }
        }
        Ok((catalog, dir))
    }

    /// Writes `dir/catalog.json` (the images are the caller's).
    pub fn save_catalog(catalog: &Catalog, dir: &Path) -> Result<(), CatalogError> {
        let file = dir.join("catalog.json");
        let io = |source| CatalogError::Io {
            path: file.clone(),
            source,
        };
        let text = serde_json::to_string_pretty(catalog).map_err(|source| CatalogError::Json {
            path: file.clone(),
            source,
        })?;
        std::fs::create_dir_all(dir).map_err(io)?;
        std::fs::write(&file, text).map_err(io)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::format;
    use alloc::string::ToString;
    use alloc::vec;

    fn sample() -> Catalog {
        Catalog {
            version: CATALOG_FORMAT_VERSION,
            name: "t".into(),
            departments: vec![
                Department {
                    id: "medicine".into(),
                    name: "Medicine".into(),
                },
                Department {
                    id: "flu".into(),
                    name: "Seasonal Flu".into(),
                },
            ],
            products: vec![Product {
                upc: "012345678905".into(),
                name: "Cough syrup".into(),
                width_m: 0.07,
                height_m: 0.15,
                depth_m: 0.05,
                departments: vec!["medicine".into(), "flu".into()],
                templates: vec![Template {
                    image: "templates/012345678905.png".into(),
                    mask: None,
                }],
            }],
        }
    }

    #[test]
    fn a_good_catalog_validates_and_each_rule_is_enforced() {
        assert_eq!(sample().validate(), Ok(()));
        let mut c = sample();
        c.products[0].departments.push("toys".into());
        assert!(matches!(
            c.validate(),
            Err(CatalogProblem::UnknownDepartment { .. })
        ));
        let mut c = sample();
        c.products.push(c.products[0].clone());
        assert!(matches!(c.validate(), Err(CatalogProblem::DuplicateUpc(_))));
        let mut c = sample();
        c.products[0].width_m = f64::NAN;
        assert!(matches!(c.validate(), Err(CatalogProblem::BadSize(_))));
        for bad in [
            "../x.png",
            "/etc/passwd",
            "a//b.png",
            "c:x.png",
            "a/../../b",
        ] {
            let mut c = sample();
            c.products[0].templates[0].image = bad.to_string();
            assert!(
                matches!(c.validate(), Err(CatalogProblem::BadPath { .. })),
                "{bad}"
            );
        }
        let mut c = sample();
        c.version = 9;
        assert!(format!("{}", c.validate().unwrap_err()).contains("version 9"));
    }

    #[cfg(feature = "std")]
    #[test]
    fn load_reports_missing_images_and_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let c = sample();
        save_catalog(&c, dir.path()).unwrap();
        let err = load_catalog(dir.path()).unwrap_err();
        assert!(matches!(err, CatalogError::MissingImage { .. }), "{err}");
        std::fs::create_dir_all(dir.path().join("templates")).unwrap();
        std::fs::write(dir.path().join("templates/012345678905.png"), b"x").unwrap();
        let (back, base) = load_catalog(dir.path()).unwrap();
        assert_eq!(back, c);
        assert_eq!(base, dir.path());
        std::fs::write(dir.path().join("catalog.json"), b"{\"version\": 1").unwrap();
        assert!(matches!(
            load_catalog(dir.path()),
            Err(CatalogError::Json { .. })
        ));
    }
}
