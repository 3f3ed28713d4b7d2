//! The template library (paper IV-C-1): dense SIFT of every template image at two scales,
//! the same number of descriptors per product (seeded random selection), each descriptor with
//! its template position and scale, plus what the map needs of each product (UPC, name,
//! physical size, departments).
//!
//! File format (little-endian), read with one `read` and checked for magic, version and exact
//! length:
//! ```text
//! magic "VISNLIB\0" | version u32 | dim u32 | products u32 | templates u32 | descriptors u32
//! products:  upc str | name str | has_size u8 | width,height,depth f32 | n u32 | n × department str
//! templates: product u32 | width u32 | height u32
//! colours:   per template: has u8 | (r, g, cover) f32 × 3·CELLS when has = 1
//! calibration: reference f32 | per product: has u8 | null response f32 | vote weight f32
//! arrays:    template u32 × d | x f32 × d | y f32 × d | scale f32 × d | descriptor f32 × d·dim
//! ivf:       lists u32 | centroid f32 × lists·dim | list u32 × d
//! (str = byte length u32 + UTF-8)
//! ```
//! Version 2 added the inverted file (its k-means is too slow to redo at every load), version 3
//! each template's colour layout ([`crate::colour`]), version 4 the per-product calibration
//! ([`crate::calibrate`]); older files are refused with a request to rebuild.

use crate::calibrate::{calibrate, Calibration, CalibrationError, CalibrationParams, SceneReading};
use crate::colour::{ColourLayout, CELLS};
use crate::dsift::{dense_sift, luma_to_f32, DsiftError, DsiftParams, ImageView};
use crate::ivf::Ivf;
use crate::nbnn::{ClassIndex, NnError};
use image::{DynamicImage, GrayImage, RgbImage};
use rand::seq::index::sample;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"VISNLIB\0";
/// Bumped whenever the layout changes.
pub const LIBRARY_VERSION: u32 = 4;

#[derive(Debug, thiserror::Error)]
pub enum LibraryError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Image {
        path: PathBuf,
        source: image::ImageError,
    },
    #[error(transparent)]
    Catalog(#[from] shared::catalog::CatalogError),
    #[error("{path}: mask is {mask_w}x{mask_h}, image is {w}x{h}")]
    MaskSize {
        path: PathBuf,
        w: u32,
        h: u32,
        mask_w: u32,
        mask_h: u32,
    },
    #[error("not a template library (bad magic)")]
    Magic,
    #[error(
        "template library version {0} is not supported (this build reads {LIBRARY_VERSION}): \
         rebuild it with `dock library build`"
    )]
    Version(u32),
    #[error("template library is truncated or corrupt: {0}")]
    Corrupt(&'static str),
    #[error("{0}: no product folders with images (expected DIR/<department>/<product>/<images>)")]
    EmptyTree(PathBuf),
    #[error("product {0:?} appears twice")]
    DuplicateProduct(String),
    #[error("the library has no products")]
    NoProducts,
    #[error("product {0:?} yields no descriptors (images too small or featureless)")]
    NoDescriptors(String),
    #[error(transparent)]
    Sift(#[from] DsiftError),
    #[error(transparent)]
    Index(#[from] NnError),
    #[error("calibrating the library: {0}")]
    Calibration(#[from] CalibrationError),
}

/// What recognition and the map need to know of a product.
#[derive(Debug, Clone, PartialEq)]
pub struct LibraryProduct {
    pub upc: String,
    pub name: String,
    /// Width, height, depth in metres, when known (folder-tree libraries have none).
    pub size_m: Option<[f32; 3]>,
    /// Department ids, the first being the usual one.
    pub departments: Vec<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LibraryTemplate {
    pub product: u32,
    pub width: u32,
    pub height: u32,
}

/// One template image to describe, with its optional mask (non-zero = product).
pub struct TemplateImage {
    pub image: GrayImage,
    pub mask: Option<GrayImage>,
    /// The same image in colour, for its colour layout; `None` for grey templates.
    pub colour: Option<RgbImage>,
}

impl TemplateImage {
    /// A template from a decoded image: its luminance to describe, its colours to lay out.
    pub fn from_image(image: &DynamicImage, mask: Option<GrayImage>) -> Self {
        Self {
            image: image.to_luma8(),
            mask,
            colour: Some(image.to_rgb8()),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct BuildParams {
    pub step: usize,
    /// Bin sizes of the scales extracted (the paper: two scales).
    pub bin_sizes: Vec<usize>,
    /// Upper bound on descriptors per product; every product gets
    /// min(this, the poorest product's count).
    pub max_per_product: usize,
    pub seed: u64,
    /// Lists of the inverted file for approximate matching; 0 = [`auto_lists`].
    pub ivf_lists: usize,
    /// The per-product calibration's scenes ([`crate::calibrate`]); `scenes: 0` skips it.
    pub calibration: CalibrationParams,
}

impl Default for BuildParams {
    fn default() -> Self {
        Self {
            step: 5,
            bin_sizes: vec![4, 8],
            max_per_product: 300,
            seed: 1,
            ivf_lists: 0,
            calibration: CalibrationParams::default(),
        }
    }
}

/// A loaded library, with its descriptors packed for matching.
#[derive(Debug, Clone)]
pub struct Library {
    pub products: Vec<LibraryProduct>,
    pub templates: Vec<LibraryTemplate>,
    pub dim: usize,
    /// `n × dim`, row-major.
    pub descriptors: Vec<f32>,
    /// Per descriptor: its template, centre (template pixels) and bin size.
    pub template_of: Vec<u32>,
    pub x: Vec<f32>,
    pub y: Vec<f32>,
    pub scale: Vec<f32>,
    /// Per template: its colour layout, when it was built from a colour image.
    pub colour: Vec<Option<ColourLayout>>,
    /// Per product: how it responds where it is absent, and the weight of its votes.
    pub calibration: Calibration,
    index: ClassIndex,
    ivf: Ivf,
}

/// IVF lists for `n` descriptors: about √n, so the coarse and the fine scans cost about the
/// same per query.
pub fn auto_lists(n: usize) -> usize {
    ((n as f64).sqrt().round() as usize).max(1)
}

/// Where a library's inverted file comes from.
enum IvfSource {
    Train {
        lists: usize,
        seed: u64,
    },
    Stored {
        centroids: Vec<f32>,
        list_of: Vec<u32>,
    },
}

impl PartialEq for Library {
    fn eq(&self, o: &Self) -> bool {
        self.products == o.products
            && self.templates == o.templates
            && self.dim == o.dim
            && self.descriptors == o.descriptors
            && self.template_of == o.template_of
            && self.x == o.x
            && self.y == o.y
            && self.scale == o.scale
            && self.colour == o.colour
            && self.calibration == o.calibration
            && self.ivf.centroids() == o.ivf.centroids()
            && self.ivf.list_of() == o.ivf.list_of()
    }
}

/// A library's contents before packing: what [`Library::from_parts`] checks and indexes.
pub struct Parts {
    pub products: Vec<LibraryProduct>,
    pub templates: Vec<LibraryTemplate>,
    pub dim: usize,
    pub descriptors: Vec<f32>,
    pub template_of: Vec<u32>,
    pub x: Vec<f32>,
    pub y: Vec<f32>,
    pub scale: Vec<f32>,
    /// One per template (or empty: no colour for any).
    pub colour: Vec<Option<ColourLayout>>,
}

impl Library {
    /// Checks that the arrays agree and indexes the descriptors (also for synthetic libraries),
    /// training the inverted file with [`auto_lists`] lists.
    pub fn from_parts(p: Parts) -> Result<Self, LibraryError> {
        Self::assemble(p, IvfSource::Train { lists: 0, seed: 1 })
    }

    fn assemble(p: Parts, ivf: IvfSource) -> Result<Self, LibraryError> {
        if p.products.is_empty() {
            return Err(LibraryError::NoProducts);
        }
        let n = p.template_of.len();
        if [p.x.len(), p.y.len(), p.scale.len()] != [n; 3]
            || Some(p.descriptors.len()) != n.checked_mul(p.dim)
        {
            return Err(LibraryError::Corrupt("descriptor arrays differ in length"));
        }
        if !p.colour.is_empty() && p.colour.len() != p.templates.len() {
            return Err(LibraryError::Corrupt(
                "colour layouts and templates differ in number",
            ));
        }
        if p.templates
            .iter()
            .any(|t| t.product as usize >= p.products.len())
        {
            return Err(LibraryError::Corrupt("template of an unknown product"));
        }
        if p.template_of
            .iter()
            .any(|&t| t as usize >= p.templates.len())
        {
            return Err(LibraryError::Corrupt("descriptor of an unknown template"));
        }
        let labels: Vec<u32> = p
            .template_of
            .iter()
            .map(|&t| p.templates[t as usize].product)
            .collect();
        let index = ClassIndex::new(p.dim, &p.descriptors, &labels, p.products.len())?;
        let nc = p.products.len();
        let colour = if p.colour.is_empty() {
            vec![None; p.templates.len()]
        } else {
            p.colour
        };
        let calibration = Calibration::neutral(nc);
        let ivf = match ivf {
            IvfSource::Train { lists, seed } => {
                let lists = if lists == 0 { auto_lists(n) } else { lists };
                Ivf::train(p.dim, &p.descriptors, &labels, nc, lists, seed)?
            }
            IvfSource::Stored { centroids, list_of } => {
                Ivf::from_lists(p.dim, &p.descriptors, &labels, nc, centroids, list_of)?
            }
        };
        Ok(Self {
            products: p.products,
            templates: p.templates,
            dim: p.dim,
            descriptors: p.descriptors,
            template_of: p.template_of,
            x: p.x,
            y: p.y,
            scale: p.scale,
            colour,
            calibration,
            index,
            ivf,
        })
    }

    /// The matcher over this library's descriptors, one class per product.
    pub fn index(&self) -> &ClassIndex {
        &self.index
    }

    /// The approximate matcher: one inverted file over all descriptors.
    pub fn ivf(&self) -> &Ivf {
        &self.ivf
    }

    pub fn len(&self) -> usize {
        self.template_of.len()
    }

    pub fn is_empty(&self) -> bool {
        self.template_of.is_empty()
    }

    /// Product (class) of descriptor `i`.
    pub fn product_of(&self, i: usize) -> u32 {
        self.templates[self.template_of[i] as usize].product
    }

    /// Mean template size of each product, pixels.
    pub fn mean_template_size(&self) -> Vec<(f32, f32)> {
        let mut acc = vec![(0.0f32, 0.0f32, 0u32); self.products.len()];
        for t in &self.templates {
            let a = &mut acc[t.product as usize];
            a.0 += t.width as f32;
            a.1 += t.height as f32;
            a.2 += 1;
        }
        acc.into_iter()
            .map(|(w, h, n)| {
                let n = n.max(1) as f32;
                (w / n, h / n)
            })
            .collect()
    }

    /// Describes every product's templates and normalises the descriptor count per product.
    pub fn from_images(
        products: Vec<(LibraryProduct, Vec<TemplateImage>)>,
        params: &BuildParams,
    ) -> Result<Self, LibraryError> {
        let mut seen = std::collections::BTreeSet::new();
        for (p, _) in &products {
            if !seen.insert(p.upc.clone()) {
                return Err(LibraryError::DuplicateProduct(p.upc.clone()));
            }
        }
        // Per product: (template slot, x, y, scale, descriptor) before selection.
        struct Raw {
            template: u32,
            x: f32,
            y: f32,
            scale: f32,
            data: Vec<f32>,
        }
        let mut templates = Vec::new();
        let mut colour = Vec::new();
        let mut greys = Vec::new();
        let mut raw: Vec<Vec<Raw>> = Vec::new();
        let mut infos = Vec::new();
        for (pi, (product, images)) in products.into_iter().enumerate() {
            let mut list = Vec::new();
            for t in images {
                let ti = templates.len() as u32;
                templates.push(LibraryTemplate {
                    product: pi as u32,
                    width: t.image.width(),
                    height: t.image.height(),
                });
                colour.push(t.colour.as_ref().map(|c| {
                    ColourLayout::of(
                        c,
                        [0.0, 0.0, c.width() as f32, c.height() as f32],
                        t.mask.as_ref(),
                    )
                }));
                let pixels = luma_to_f32(&t.image);
                let view =
                    ImageView::new(t.image.width() as usize, t.image.height() as usize, &pixels)?;
                for &bin in &params.bin_sizes {
                    let p = DsiftParams {
                        step: params.step,
                        ..DsiftParams::for_bin_size(bin)
                    };
                    let d = dense_sift(view, &p)?;
                    for (k, kp) in d.keypoints.iter().enumerate() {
                        let inside = t.mask.as_ref().is_none_or(|m| {
                            m.get_pixel_checked(kp.x.round() as u32, kp.y.round() as u32)
                                .is_some_and(|v| v.0[0] != 0)
                        });
                        if kp.low_contrast || !inside {
                            continue;
                        }
                        if let Some(v) = d.get(k) {
                            list.push(Raw {
                                template: ti,
                                x: kp.x,
                                y: kp.y,
                                scale: kp.scale,
                                data: v.to_vec(),
                            });
                        }
                    }
                }
                greys.push(t.image);
            }
            if list.is_empty() {
                return Err(LibraryError::NoDescriptors(product.upc));
            }
            raw.push(list);
            infos.push(product);
        }
        let per_product = raw
            .iter()
            .map(Vec::len)
            .min()
            .unwrap_or(0)
            .min(params.max_per_product.max(1));
        let dim = crate::dsift::DESCRIPTOR_DIM;
        let mut parts = Parts {
            products: infos,
            templates,
            dim,
            descriptors: Vec::new(),
            template_of: Vec::new(),
            x: Vec::new(),
            y: Vec::new(),
            scale: Vec::new(),
            colour,
        };
        for (pi, list) in raw.iter().enumerate() {
            let mut rng = ChaCha8Rng::seed_from_u64(
                params.seed ^ (pi as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            let mut chosen = sample(&mut rng, list.len(), per_product).into_vec();
            chosen.sort_unstable();
            for i in chosen {
                let r = &list[i];
                parts.descriptors.extend_from_slice(&r.data);
                parts.template_of.push(r.template);
                parts.x.push(r.x);
                parts.y.push(r.y);
                parts.scale.push(r.scale);
            }
        }
        let mut lib = Self::assemble(
            parts,
            IvfSource::Train {
                lists: params.ivf_lists,
                seed: params.seed,
            },
        )?;
        let frame = crate::recognize::Params::default();
        let reading = SceneReading {
            step: frame.step,
            bin_sizes: &frame.bin_sizes,
            top_k: frame.top_k,
            vote: &frame.vote,
        };
        lib.calibration = calibrate(&lib, &greys, &reading, &params.calibration)?;
        Ok(lib)
    }

    /// Builds from a catalog (`catalog.json` or its folder), resolving images against it.
    pub fn from_catalog(path: &Path, params: &BuildParams) -> Result<Self, LibraryError> {
        let (catalog, dir) = shared::catalog::load_catalog(path)?;
        let mut products = Vec::new();
        for p in &catalog.products {
            let mut images = Vec::new();
            for t in &p.templates {
                let image = load_image(&dir.join(&t.image))?;
                let mask = match &t.mask {
                    Some(m) => {
                        let mp = dir.join(m);
                        let mask = load_gray(&mp)?;
                        if mask.dimensions() != (image.width(), image.height()) {
                            return Err(LibraryError::MaskSize {
                                path: mp,
                                w: image.width(),
                                h: image.height(),
                                mask_w: mask.width(),
                                mask_h: mask.height(),
                            });
                        }
                        Some(mask)
                    }
                    None => None,
                };
                images.push(TemplateImage::from_image(&image, mask));
            }
            products.push((
                LibraryProduct {
                    upc: p.upc.clone(),
                    name: p.name.clone(),
                    size_m: Some([p.width_m as f32, p.height_m as f32, p.depth_m as f32]),
                    departments: p.departments.clone(),
                },
                images,
            ));
        }
        Self::from_images(products, params)
    }

    /// Builds from `DIR/<department>/<product>/<image files>`: the product folder's name is its
    /// UPC and name, the department folder its department; other files are ignored.
    pub fn from_folders(dir: &Path, params: &BuildParams) -> Result<Self, LibraryError> {
        let mut products = Vec::new();
        for dept in sorted_dirs(dir)? {
            let dept_name = file_name(&dept);
            for prod in sorted_dirs(&dept)? {
                let mut images = Vec::new();
                for f in sorted_entries(&prod)? {
                    if f.is_file() && is_image(&f) {
                        images.push(TemplateImage::from_image(&load_image(&f)?, None));
                    }
                }
                if images.is_empty() {
                    continue;
                }
                let name = file_name(&prod);
                products.push((
                    LibraryProduct {
                        upc: name.clone(),
                        name,
                        size_m: None,
                        departments: vec![dept_name.clone()],
                    },
                    images,
                ));
            }
        }
        if products.is_empty() {
            return Err(LibraryError::EmptyTree(dir.to_path_buf()));
        }
        Self::from_images(products, params)
    }

    /// A catalog file/folder (has `catalog.json` or ends in `.json`) or else a folder tree.
    pub fn build(source: &Path, params: &BuildParams) -> Result<Self, LibraryError> {
        let is_catalog = source.is_file() || source.join("catalog.json").is_file();
        if is_catalog {
            Self::from_catalog(source, params)
        } else {
            Self::from_folders(source, params)
        }
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let n = self.template_of.len();
        let mut out = Vec::with_capacity(64 + n * (16 + 4 * self.dim));
        out.extend_from_slice(MAGIC);
        for v in [
            LIBRARY_VERSION,
            self.dim as u32,
            self.products.len() as u32,
            self.templates.len() as u32,
            n as u32,
        ] {
            out.extend_from_slice(&v.to_le_bytes());
        }
        let put_str = |out: &mut Vec<u8>, s: &str| {
            out.extend_from_slice(&(s.len() as u32).to_le_bytes());
            out.extend_from_slice(s.as_bytes());
        };
        for p in &self.products {
            put_str(&mut out, &p.upc);
            put_str(&mut out, &p.name);
            out.push(u8::from(p.size_m.is_some()));
            for v in p.size_m.unwrap_or([0.0; 3]) {
                out.extend_from_slice(&v.to_le_bytes());
            }
            out.extend_from_slice(&(p.departments.len() as u32).to_le_bytes());
            for d in &p.departments {
                put_str(&mut out, d);
            }
        }
        for t in &self.templates {
            for v in [t.product, t.width, t.height] {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        for c in &self.colour {
            out.push(u8::from(c.is_some()));
            if let Some(c) = c {
                for v in c.to_f32s() {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
        }
        out.extend_from_slice(&self.calibration.reference.to_le_bytes());
        for (null, weight) in self
            .calibration
            .null_response
            .iter()
            .zip(&self.calibration.vote_weight)
        {
            out.push(u8::from(null.is_some()));
            for v in [null.unwrap_or(0.0), *weight] {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        for v in &self.template_of {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for arr in [&self.x, &self.y, &self.scale, &self.descriptors] {
            for v in arr.iter() {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        out.extend_from_slice(&(self.ivf.n_lists() as u32).to_le_bytes());
        for v in self.ivf.centroids() {
            out.extend_from_slice(&v.to_le_bytes());
        }
        for v in self.ivf.list_of() {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Self, LibraryError> {
        let mut r = Reader { bytes, pos: 0 };
        if r.take(8).map_err(|_| LibraryError::Magic)? != MAGIC {
            return Err(LibraryError::Magic);
        }
        let version = r.u32()?;
        if version != LIBRARY_VERSION {
            return Err(LibraryError::Version(version));
        }
        let dim = r.u32()? as usize;
        let np = r.u32()? as usize;
        let nt = r.u32()? as usize;
        let nd = r.u32()? as usize;
        if dim == 0 {
            return Err(LibraryError::Corrupt("zero descriptor dimension"));
        }
        // Every count is bounded by the bytes it needs, so a corrupt header cannot make us
        // allocate more than the file's size.
        let mut products = Vec::with_capacity(np.min(bytes.len() / 13));
        for _ in 0..np {
            let upc = r.string()?;
            let name = r.string()?;
            let has_size = r.take(1)?[0];
            let size = [r.f32()?, r.f32()?, r.f32()?];
            let n = r.u32()? as usize;
            let mut departments = Vec::with_capacity(n.min(r.remaining() / 4));
            for _ in 0..n {
                departments.push(r.string()?);
            }
            products.push(LibraryProduct {
                upc,
                name,
                size_m: match has_size {
                    0 => None,
                    1 => Some(size),
                    _ => return Err(LibraryError::Corrupt("bad size flag")),
                },
                departments,
            });
        }
        let mut templates = Vec::with_capacity(nt.min(r.remaining() / 12));
        for _ in 0..nt {
            let t = LibraryTemplate {
                product: r.u32()?,
                width: r.u32()?,
                height: r.u32()?,
            };
            if t.product as usize >= np {
                return Err(LibraryError::Corrupt("template of an unknown product"));
            }
            templates.push(t);
        }
        let mut colour = Vec::with_capacity(templates.len());
        for _ in 0..nt {
            colour.push(match r.take(1)?[0] {
                0 => None,
                1 => Some(
                    ColourLayout::from_f32s(&r.f32s(3 * CELLS)?)
                        .ok_or(LibraryError::Corrupt("colour layout out of range"))?,
                ),
                _ => return Err(LibraryError::Corrupt("bad colour flag")),
            });
        }
        let reference = r.f32()?;
        let mut null_response = Vec::with_capacity(np.min(r.remaining() / 9));
        let mut vote_weight = Vec::with_capacity(np.min(r.remaining() / 9));
        for _ in 0..np {
            let has = r.take(1)?[0];
            let (null, weight) = (r.f32()?, r.f32()?);
            if !(weight.is_finite() && weight > 0.0 && weight <= 1.0) {
                return Err(LibraryError::Corrupt("vote weight outside (0, 1]"));
            }
            null_response.push(match has {
                0 => None,
                1 => Some(null),
                _ => return Err(LibraryError::Corrupt("bad calibration flag")),
            });
            vote_weight.push(weight);
        }
        let calibration = Calibration {
            null_response,
            reference,
            vote_weight,
        };
        // The arrays, the list count and the list of each descriptor; the centroids follow.
        let want = nd
            .checked_mul(20 + 4 * dim)
            .and_then(|v| v.checked_add(4))
            .ok_or(LibraryError::Corrupt("descriptor count overflows"))?;
        if r.remaining() < want {
            return Err(LibraryError::Corrupt("descriptor arrays are truncated"));
        }
        let template_of = r.u32s(nd)?;
        if template_of.iter().any(|&t| t as usize >= nt) {
            return Err(LibraryError::Corrupt("descriptor of an unknown template"));
        }
        let x = r.f32s(nd)?;
        let y = r.f32s(nd)?;
        let scale = r.f32s(nd)?;
        let descriptors = r.f32s(nd * dim)?;
        let lists = r.u32()? as usize;
        let ivf_bytes = lists
            .checked_mul(dim * 4)
            .and_then(|v| v.checked_add(nd * 4))
            .ok_or(LibraryError::Corrupt("list count overflows"))?;
        if r.remaining() != ivf_bytes {
            return Err(LibraryError::Corrupt(if r.remaining() < ivf_bytes {
                "inverted file is truncated"
            } else {
                "trailing bytes after the inverted file"
            }));
        }
        let centroids = r.f32s(lists * dim)?;
        let list_of = r.u32s(nd)?;
        let parts = Parts {
            products,
            templates,
            dim,
            descriptors,
            template_of,
            x,
            y,
            scale,
            colour,
        };
        let mut lib = Self::assemble(parts, IvfSource::Stored { centroids, list_of })?;
        lib.calibration = calibration;
        Ok(lib)
    }

    pub fn save(&self, path: &Path) -> Result<(), LibraryError> {
        std::fs::write(path, self.to_bytes()).map_err(|source| LibraryError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    pub fn load(path: &Path) -> Result<Self, LibraryError> {
        let bytes = std::fs::read(path).map_err(|source| LibraryError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_bytes(&bytes)
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn remaining(&self) -> usize {
        self.bytes.len() - self.pos
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], LibraryError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.bytes.len())
            .ok_or(LibraryError::Corrupt("file ends early"))?;
        let s = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u32(&mut self) -> Result<u32, LibraryError> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn f32(&mut self) -> Result<f32, LibraryError> {
        Ok(f32::from_bits(self.u32()?))
    }
    fn string(&mut self) -> Result<String, LibraryError> {
        let n = self.u32()? as usize;
        let b = self.take(n)?;
        String::from_utf8(b.to_vec()).map_err(|_| LibraryError::Corrupt("a name is not UTF-8"))
    }
    fn u32s(&mut self, n: usize) -> Result<Vec<u32>, LibraryError> {
        let b = self.take(
            n.checked_mul(4)
                .ok_or(LibraryError::Corrupt("array too long"))?,
        )?;
        let (chunks, _) = b.as_chunks::<4>();
        Ok(chunks.iter().map(|c| u32::from_le_bytes(*c)).collect())
    }
    fn f32s(&mut self, n: usize) -> Result<Vec<f32>, LibraryError> {
        let b = self.take(
            n.checked_mul(4)
                .ok_or(LibraryError::Corrupt("array too long"))?,
        )?;
        let (chunks, _) = b.as_chunks::<4>();
        Ok(chunks.iter().map(|c| f32::from_le_bytes(*c)).collect())
    }
}

fn load_gray(path: &Path) -> Result<GrayImage, LibraryError> {
    load_image(path).map(|i| i.to_luma8())
}

fn load_image(path: &Path) -> Result<DynamicImage, LibraryError> {
    image::open(path).map_err(|source| LibraryError::Image {
        path: path.to_path_buf(),
        source,
    })
}

fn is_image(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase())
        .is_some_and(|e| matches!(e.as_str(), "png" | "jpg" | "jpeg" | "pgm" | "ppm"))
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn sorted_entries(dir: &Path) -> Result<Vec<PathBuf>, LibraryError> {
    let io = |source| LibraryError::Io {
        path: dir.to_path_buf(),
        source,
    };
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).map_err(io)? {
        out.push(e.map_err(io)?.path());
    }
    out.sort();
    Ok(out)
}

fn sorted_dirs(dir: &Path) -> Result<Vec<PathBuf>, LibraryError> {
    Ok(sorted_entries(dir)?
        .into_iter()
        .filter(|p| p.is_dir())
        .collect())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::Rng;

    /// A textured test image: random rectangles of random grey on a mid-grey field.
    pub(crate) fn texture(w: u32, h: u32, seed: u64) -> GrayImage {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut img = GrayImage::from_pixel(w, h, image::Luma([128]));
        for _ in 0..(w * h / 60) {
            let (x0, y0) = (rng.random_range(0..w), rng.random_range(0..h));
            let (rw, rh) = (rng.random_range(2..10), rng.random_range(2..10));
            let v = rng.random_range(0..=255u8);
            for y in y0..(y0 + rh).min(h) {
                for x in x0..(x0 + rw).min(w) {
                    img.put_pixel(x, y, image::Luma([v]));
                }
            }
        }
        img
    }

    /// `n` textures of 60 × 80 pixels, one per product.
    pub(crate) fn texture_set(n: usize) -> Vec<GrayImage> {
        (0..n).map(|i| texture(60, 80, 40 + i as u64)).collect()
    }

    /// A library of [`texture_set`]`(n)`, one product each, uncalibrated.
    pub(crate) fn library_of_textures(n: usize) -> Library {
        let products = texture_set(n)
            .into_iter()
            .enumerate()
            .map(|(i, image)| {
                (
                    product(i, "d"),
                    vec![TemplateImage {
                        image,
                        mask: None,
                        colour: None,
                    }],
                )
            })
            .collect();
        let params = BuildParams {
            calibration: CalibrationParams {
                scenes: 0,
                ..CalibrationParams::default()
            },
            ..BuildParams::default()
        };
        Library::from_images(products, &params).unwrap()
    }

    pub(crate) fn product(i: usize, dept: &str) -> LibraryProduct {
        LibraryProduct {
            upc: format!("{:012}", 100 + i),
            name: format!("Product {i}"),
            size_m: Some([0.1, 0.2, 0.05]),
            departments: vec![dept.to_string()],
        }
    }

    #[test]
    fn build_normalises_counts_and_round_trips() {
        let products = vec![
            (
                product(0, "a"),
                vec![TemplateImage {
                    image: texture(60, 80, 1),
                    mask: None,
                    colour: None,
                }],
            ),
            (
                product(1, "b"),
                vec![TemplateImage {
                    image: texture(90, 70, 2),
                    mask: None,
                    colour: None,
                }],
            ),
        ];
        let lib = Library::from_images(products, &BuildParams::default()).unwrap();
        let counts: Vec<usize> = (0..2)
            .map(|p| (0..lib.len()).filter(|&i| lib.product_of(i) == p).count())
            .collect();
        assert!(counts[0] > 50, "{counts:?}");
        assert_eq!(counts[0], counts[1]);
        assert!(lib.scale.contains(&4.0) && lib.scale.contains(&8.0));
        let back = Library::from_bytes(&lib.to_bytes()).unwrap();
        assert_eq!(back, lib);
        assert_eq!(back.index().n_descriptors(), lib.len());
    }

    #[test]
    fn mask_limits_descriptors() {
        let img = texture(80, 80, 3);
        let mut mask = GrayImage::new(80, 80);
        for y in 0..80 {
            for x in 0..40 {
                mask.put_pixel(x, y, image::Luma([255]));
            }
        }
        let p = BuildParams {
            max_per_product: usize::MAX,
            ..BuildParams::default()
        };
        let lib = Library::from_images(
            vec![(
                product(0, "a"),
                vec![TemplateImage {
                    image: img,
                    mask: Some(mask),
                    colour: None,
                }],
            )],
            &p,
        )
        .unwrap();
        assert!(!lib.is_empty());
        assert!(lib.x.iter().all(|&x| x < 40.0));
    }

    #[test]
    fn corrupt_files_are_clear_errors() {
        let products = vec![(
            product(0, "a"),
            vec![TemplateImage {
                image: texture(50, 50, 4),
                mask: None,
                colour: None,
            }],
        )];
        let bytes = Library::from_images(products, &BuildParams::default())
            .unwrap()
            .to_bytes();
        assert!(matches!(
            Library::from_bytes(b"PNG\x89 not a library"),
            Err(LibraryError::Magic)
        ));
        assert!(matches!(Library::from_bytes(&[]), Err(LibraryError::Magic)));
        // A version-1 file (no inverted file) asks for a rebuild.
        let mut v1 = bytes.clone();
        v1[8] = 1;
        let err = Library::from_bytes(&v1).unwrap_err();
        assert!(matches!(err, LibraryError::Version(1)), "{err}");
        assert!(err.to_string().contains("rebuild"), "{err}");
        for cut in [12, 30, 60, bytes.len() - 1] {
            assert!(
                matches!(
                    Library::from_bytes(&bytes[..cut]),
                    Err(LibraryError::Corrupt(_))
                ),
                "cut {cut}"
            );
        }
        let mut long = bytes.clone();
        long.push(0);
        assert!(matches!(
            Library::from_bytes(&long),
            Err(LibraryError::Corrupt(_))
        ));
        // A huge descriptor count in the header.
        let mut huge = bytes.clone();
        huge[24..28].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(matches!(
            Library::from_bytes(&huge),
            Err(LibraryError::Corrupt(_))
        ));
    }

    #[test]
    fn from_parts_checks_array_lengths_and_references() {
        let parts = |template_of: Vec<u32>, x: Vec<f32>| Parts {
            products: vec![product(0, "a")],
            templates: vec![LibraryTemplate {
                product: 0,
                width: 10,
                height: 10,
            }],
            dim: 2,
            descriptors: vec![0.5; 2 * template_of.len()],
            y: x.clone(),
            scale: x.clone(),
            template_of,
            x,
            colour: Vec::new(),
        };
        assert!(Library::from_parts(parts(vec![0, 0], vec![1.0, 2.0])).is_ok());
        assert!(matches!(
            Library::from_parts(parts(vec![0, 0], vec![1.0])),
            Err(LibraryError::Corrupt(_))
        ));
        assert!(matches!(
            Library::from_parts(parts(vec![0, 1], vec![1.0, 2.0])),
            Err(LibraryError::Corrupt(_))
        ));
    }

    #[test]
    fn folder_tree_build() {
        let dir = tempfile::tempdir().unwrap();
        for (d, p, seed) in [
            ("dairy", "milk", 5),
            ("dairy", "cream", 6),
            ("juice", "apple", 7),
        ] {
            let f = dir.path().join(d).join(p);
            std::fs::create_dir_all(&f).unwrap();
            texture(60, 60, seed).save(f.join("front.png")).unwrap();
            std::fs::write(f.join("notes.txt"), "not an image").unwrap();
        }
        std::fs::create_dir_all(dir.path().join("juice/empty")).unwrap();
        let lib = Library::build(dir.path(), &BuildParams::default()).unwrap();
        let names: Vec<(&str, &str)> = lib
            .products
            .iter()
            .map(|p| (p.name.as_str(), p.departments[0].as_str()))
            .collect();
        assert_eq!(
            names,
            vec![("cream", "dairy"), ("milk", "dairy"), ("apple", "juice")]
        );
        assert!(lib.products.iter().all(|p| p.size_m.is_none()));
        let file = dir.path().join("lib.bin");
        lib.save(&file).unwrap();
        assert_eq!(Library::load(&file).unwrap(), lib);
        let empty = tempfile::tempdir().unwrap();
        assert!(matches!(
            Library::build(empty.path(), &BuildParams::default()),
            Err(LibraryError::EmptyTree(_))
        ));
    }
}
