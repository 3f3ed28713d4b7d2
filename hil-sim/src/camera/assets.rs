//! What the simulated camera renders from, prepared once: the stocked shelf faces (facings
//! sorted along each side, level boards, glass spans) and the product templates resampled to a
//! few resolutions, so a frame never filters a full-size template.

use image::imageops::{self, FilterType};
use image::RgbImage;
use shared::catalog::{Catalog, CatalogError};
use shared::geometry::Point2;
use shared::stock::{Facing, Span, Stocking};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::world::store::WallMap;

/// Finest texture resolution kept: above what a 1280-pixel camera resolves on a shelf 0.45 m
/// away (about 2200 px/m at 65° HFOV), so the finest level is never magnified much.
pub const TEXELS_PER_M: f64 = 2500.0;
/// Halvings kept below the finest level (enough down to a shelf 8 m away).
const MIP_LEVELS: usize = 6;
/// Above the tallest facing, the shelf unit's face goes on this far (its top board).
const FACE_MARGIN_M: f64 = 0.12;
/// The shelf unit is at least this tall even if only low shelves are stocked.
const MIN_FACE_TOP_M: f64 = 1.4;

#[derive(Debug, thiserror::Error)]
pub enum AssetError {
    #[error("shelf {shelf} side {side}: facing of {upc:?} is not in the catalog")]
    UnknownProduct {
        shelf: usize,
        side: usize,
        upc: String,
    },
    #[error(
        "shelf {shelf} side {side}: a facing of {upc:?} has no positive finite size or position"
    )]
    BadFacing {
        shelf: usize,
        side: usize,
        upc: String,
    },
    #[error("shelf {shelf} side {side}: the side has no length")]
    BadSide { shelf: usize, side: usize },
    #[error("{path}: cannot read template image: {source}")]
    Image {
        path: PathBuf,
        source: image::ImageError,
    },
    #[error("product {upc:?}: template {index} is missing or empty")]
    NoTemplate { upc: String, index: usize },
    #[error(transparent)]
    Catalog(#[from] CatalogError),
}

/// One resolution of a template: row-major RGB.
#[derive(Debug, Clone)]
pub(crate) struct Level {
    pub w: usize,
    pub h: usize,
    pub rgb: Vec<[u8; 3]>,
}

/// A template as a chain of halvings, finest first.
#[derive(Debug, Clone)]
pub(crate) struct Texture {
    pub levels: Vec<Level>,
}

impl Texture {
    fn new(img: &RgbImage, width_m: f64, height_m: f64) -> Self {
        let cap = |px: u32, m: f64| ((m * TEXELS_PER_M).round() as u32).clamp(1, px.max(1));
        let (w0, h0) = (cap(img.width(), width_m), cap(img.height(), height_m));
        let mut cur = if (w0, h0) == img.dimensions() {
            img.clone()
        } else {
            imageops::resize(img, w0, h0, FilterType::Triangle)
        };
        let mut levels = vec![level(&cur)];
        for _ in 0..MIP_LEVELS {
            let (w, h) = cur.dimensions();
            if w <= 1 && h <= 1 {
                break;
            }
            cur = imageops::resize(&cur, (w / 2).max(1), (h / 2).max(1), FilterType::Triangle);
            levels.push(level(&cur));
        }
        Self { levels }
    }

    /// The texel at `(fu, fv)` ∈ [0, 1]² (left to right, top to bottom) from the level whose
    /// width best matches `px_across` image pixels.
    #[inline]
    pub fn sample(&self, fu: f64, fv: f64, px_across: f64) -> [u8; 3] {
        let mut k = 0;
        while k + 1 < self.levels.len() && (self.levels[k + 1].w as f64) >= px_across {
            k += 1;
        }
        let l = &self.levels[k];
        let x = ((fu * l.w as f64) as usize).min(l.w - 1);
        let y = ((fv * l.h as f64) as usize).min(l.h - 1);
        l.rgb[y * l.w + x]
    }
}

fn level(img: &RgbImage) -> Level {
    Level {
        w: img.width() as usize,
        h: img.height() as usize,
        rgb: img.pixels().map(|p| p.0).collect(),
    }
}

/// A facing ready to draw: its box on the face and its texture.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Placed {
    pub along0: f64,
    pub along1: f64,
    pub bottom: f64,
    pub top: f64,
    pub texture: usize,
}

/// A shelf side ready to intersect and shade.
#[derive(Debug, Clone)]
pub(crate) struct Face {
    pub start: Point2,
    pub dir: Point2,
    pub normal: Point2,
    pub length: f64,
    pub top: f64,
    /// Heights of the level boards' top surfaces (a facing stands on each), ascending.
    pub boards: Vec<f64>,
    /// Sorted by `along0`.
    pub facings: Vec<Placed>,
    /// Widest facing: how far back from `along` a covering facing can start.
    pub max_width: f64,
    pub glass: Vec<Span>,
}

impl Face {
    /// Indices of the facings covering `along`.
    pub fn covering(&self, along: f64, out: &mut Vec<u32>) {
        let end = self.facings.partition_point(|f| f.along0 <= along);
        let mut i = end;
        while i > 0 {
            i -= 1;
            let f = &self.facings[i];
            if f.along0 < along - self.max_width {
                break;
            }
            if along < f.along1 {
                out.push(i as u32);
            }
        }
    }

    pub fn in_glass(&self, along: f64) -> Option<Span> {
        self.glass
            .iter()
            .copied()
            .find(|s| s.start_m <= along && along < s.end_m)
    }
}

/// Everything static the camera sees.
pub struct SceneAssets {
    pub(crate) walls: Arc<WallMap>,
    pub(crate) faces: Vec<Face>,
    pub(crate) textures: Vec<Texture>,
}

impl SceneAssets {
    /// Reads every template the stocking uses from the catalog's folder (`load_catalog`'s
    /// directory).
    pub fn load(
        walls: Arc<WallMap>,
        stocking: &Stocking,
        catalog: &Catalog,
        catalog_dir: &Path,
    ) -> Result<Self, AssetError> {
        let mut images: HashMap<String, Vec<RgbImage>> = HashMap::new();
        for side in &stocking.sides {
            for f in &side.facings {
                if images.contains_key(&f.upc) {
                    continue;
                }
                let p = catalog
                    .product(&f.upc)
                    .ok_or_else(|| AssetError::UnknownProduct {
                        shelf: side.shelf,
                        side: side.side,
                        upc: f.upc.clone(),
                    })?;
                let mut imgs = Vec::new();
                for t in &p.templates {
                    let path = catalog_dir.join(&t.image);
                    let img =
                        image::open(&path).map_err(|source| AssetError::Image { path, source })?;
                    imgs.push(img.to_rgb8());
                }
                images.insert(f.upc.clone(), imgs);
            }
        }
        Self::from_images(walls, stocking, catalog, &images)
    }

    /// As [`SceneAssets::load`] with the templates given (UPC → images in template order).
    pub fn from_images(
        walls: Arc<WallMap>,
        stocking: &Stocking,
        catalog: &Catalog,
        images: &HashMap<String, Vec<RgbImage>>,
    ) -> Result<Self, AssetError> {
        let mut textures = Vec::new();
        let mut index: HashMap<(&str, usize), usize> = HashMap::new();
        let mut faces = Vec::new();
        for side in &stocking.sides {
            let length = side.length_m();
            if !(length.is_finite() && length > 1e-6) {
                return Err(AssetError::BadSide {
                    shelf: side.shelf,
                    side: side.side,
                });
            }
            let mut facings = Vec::with_capacity(side.facings.len());
            for (k, f) in side.facings.iter().enumerate() {
                check_facing(side.shelf, side.side, f)?;
                let product =
                    catalog
                        .product(&f.upc)
                        .ok_or_else(|| AssetError::UnknownProduct {
                            shelf: side.shelf,
                            side: side.side,
                            upc: f.upc.clone(),
                        })?;
                let imgs = images.get(&f.upc).map(Vec::as_slice).unwrap_or(&[]);
                if imgs.is_empty() {
                    return Err(AssetError::NoTemplate {
                        upc: f.upc.clone(),
                        index: 0,
                    });
                }
                // Facings of one product alternate between its templates, as packs turned
                // differently on a real shelf.
                let t = k % imgs.len();
                let img = &imgs[t];
                if img.width() == 0 || img.height() == 0 {
                    return Err(AssetError::NoTemplate {
                        upc: f.upc.clone(),
                        index: t,
                    });
                }
                let tex = *index.entry((f.upc.as_str(), t)).or_insert_with(|| {
                    textures.push(Texture::new(img, product.width_m, product.height_m));
                    textures.len() - 1
                });
                facings.push(Placed {
                    along0: f.along_m,
                    along1: f.along_m + f.width_m,
                    bottom: f.bottom_m,
                    top: f.bottom_m + f.height_m,
                    texture: tex,
                });
            }
            facings.sort_by(|a, b| a.along0.total_cmp(&b.along0));
            let mut boards: Vec<f64> = facings.iter().map(|f| f.bottom).collect();
            boards.sort_by(f64::total_cmp);
            boards.dedup_by(|a, b| (*a - *b).abs() < 0.01);
            let top = facings
                .iter()
                .map(|f| f.top + FACE_MARGIN_M)
                .fold(MIN_FACE_TOP_M, f64::max);
            let max_width = facings
                .iter()
                .map(|f| f.along1 - f.along0)
                .fold(0.0, f64::max);
            faces.push(Face {
                start: side.start,
                dir: side.direction(),
                normal: side.outward_normal(),
                length,
                top,
                boards,
                facings,
                max_width,
                glass: side.glass.clone(),
            });
        }
        Ok(Self {
            walls,
            faces,
            textures,
        })
    }
}

fn check_facing(shelf: usize, side: usize, f: &Facing) -> Result<(), AssetError> {
    let pos = |v: f64| v.is_finite() && v > 0.0 && v < 5.0;
    let ok = pos(f.width_m)
        && pos(f.height_m)
        && f.along_m.is_finite()
        && f.bottom_m.is_finite()
        && f.bottom_m >= 0.0;
    if ok {
        Ok(())
    } else {
        Err(AssetError::BadFacing {
            shelf,
            side,
            upc: f.upc.clone(),
        })
    }
}
