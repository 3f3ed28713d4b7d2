//! Per-product calibration at library build: how strongly each product's template claims a
//! product where that product is absent, and the vote weight that brings every product to the
//! same footing.
//!
//! Local NBNN votes measure how much nearer a descriptor is to a product than to the background
//! classes. A package printed with a generic pattern (a two-tone checkerboard, stripes, one big
//! logo on a flat colour) is near every edge and corner of every other package, so its heatmap
//! rises wherever there are products, and its peaks win on shelves where it is not stocked. The
//! library cannot know which frames hold a product, but it can show the matcher shelves it
//! knows the content of: scenes of other products' templates standing on shelf boards with
//! price rails, in front of a back panel, at the frame scales the tour sees. A product's heatmap
//! maxima where other products stand and along the boards, in units of the scene's mean vote
//! weight (the unit the frame's ε is in), give its null response (a high quantile of them). Products whose null response is above
//! the library's median have their votes weighted by median ÷ theirs, so that a peak of the
//! same height means the same evidence whatever the package's pattern.

use crate::dsift::Keypoint;
use crate::library::Library;
use crate::nbnn::NnError;
use crate::recognize::{describe, match_descriptors, votes, Matcher, DEFAULT_PROBES};
use crate::vote::{region_maxima, VoteError, VoteParams};
use image::{imageops, GrayImage, Luma};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How the null scenes are made and read.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationParams {
    /// Scenes rendered; 0 turns calibration off (every product keeps weight 1).
    pub scenes: usize,
    /// Scene size, pixels: the frame size the tour's camera takes.
    pub width: u32,
    pub height: u32,
    /// Template pixels per scene pixel, drawn uniformly per scene: the catalogue's templates
    /// and the tour's frames both resolve about 1150 px per metre of face at the tour's 0.47 m,
    /// and the robot's distance to the face varies by about a fifth either way.
    pub scale: (f32, f32),
    /// Which of a product's null responses (sorted ascending, as a fraction) is its level: high,
    /// so that a pattern firing on a quarter of the shelf counts, yet below the few regions
    /// where one of its look-alike siblings stands (their likeness is colour's to settle).
    pub quantile: f32,
    /// Scenes hold at most this fraction of the library's products, so that each product is
    /// absent from most of them.
    pub max_share: f32,
    pub seed: u64,
}

impl Default for CalibrationParams {
    fn default() -> Self {
        Self {
            scenes: 32,
            width: 640,
            height: 480,
            scale: (0.8, 1.2),
            quantile: 0.75,
            max_share: 0.5,
            seed: 7,
        }
    }
}

/// What calibration found: per product, its null response and the weight its votes get.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// Per product: the `quantile` of its heatmap maxima over the regions of other products and
    /// of the boards, in mean vote weights; `None` when too few regions were read to say.
    pub null_response: Vec<Option<f32>>,
    /// The median of the known null responses: the level every product is brought down to.
    pub reference: f32,
    /// Per product, in 0..=1: the factor on its votes.
    pub vote_weight: Vec<f32>,
}

impl Calibration {
    /// Every product at weight 1 (calibration off, or a library built before it existed).
    pub fn neutral(products: usize) -> Self {
        Self {
            null_response: vec![None; products],
            reference: 0.0,
            vote_weight: vec![1.0; products],
        }
    }

    /// Products discounted, most first: (product, weight).
    pub fn discounted(&self) -> Vec<(usize, f32)> {
        let mut d: Vec<(usize, f32)> = self
            .vote_weight
            .iter()
            .copied()
            .enumerate()
            .filter(|&(_, w)| w < 1.0)
            .collect();
        d.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
        d
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error("calibration needs one grey template image per library template ({want}), got {got}")]
    Templates { want: usize, got: usize },
    #[error("calibration scene size {0}x{1} is empty")]
    EmptyScene(u32, u32),
    #[error("calibration scale range {0:?} must be positive and ascending")]
    Scale((f32, f32)),
    #[error("calibration quantile {0} must be in 0..=1")]
    Quantile(f32),
    #[error("calibration share {0} must be in (0, 1]")]
    Share(f32),
    #[error(transparent)]
    Sift(#[from] crate::dsift::DsiftError),
    #[error(transparent)]
    Match(#[from] NnError),
    #[error(transparent)]
    Vote(#[from] VoteError),
}

/// The frame-recognition settings the scenes are read with: the dock's defaults (scales,
/// neighbours, heatmap), so the null responses are in the units recognition thresholds.
pub struct SceneReading<'a> {
    pub step: usize,
    pub bin_sizes: &'a [usize],
    pub top_k: usize,
    pub vote: &'a VoteParams,
}

/// Measures every product's null response on `params.scenes` scenes built from `templates`
/// (the library's templates' grey images, in its template order) and derives the vote weights.
pub fn calibrate(
    lib: &Library,
    templates: &[GrayImage],
    reading: &SceneReading<'_>,
    params: &CalibrationParams,
) -> Result<Calibration, CalibrationError> {
    let n = lib.products.len();
    if params.scenes == 0 {
        return Ok(Calibration::neutral(n));
    }
    check(lib, templates, params)?;
    let mut rng = ChaCha8Rng::seed_from_u64(params.seed);
    let mut responses: Vec<Vec<f32>> = vec![Vec::new(); n];
    for _ in 0..params.scenes {
        let (scene, regions) = scene(lib, templates, params, &mut rng);
        let (data, kps) = describe(&scene, reading.step, reading.bin_sizes)?;
        let rects: Vec<[f32; 4]> = regions.iter().map(|r| r.rect).collect();
        let size = (scene.width(), scene.height());
        let mut of = vec![vec![0.0f32; regions.len()]; n];
        for (c, m) in scene_maxima(lib, &data, &kps, size, reading, &rects)? {
            of[c as usize] = m;
        }
        for (c, r) in responses.iter_mut().enumerate() {
            r.extend(
                regions
                    .iter()
                    .zip(&of[c])
                    .filter(|(region, _)| !region.holds.contains(&c))
                    .map(|(_, &v)| v),
            );
        }
    }
    Ok(from_responses(responses, params))
}

fn check(
    lib: &Library,
    templates: &[GrayImage],
    params: &CalibrationParams,
) -> Result<(), CalibrationError> {
    if templates.len() != lib.templates.len() {
        return Err(CalibrationError::Templates {
            want: lib.templates.len(),
            got: templates.len(),
        });
    }
    if params.width == 0 || params.height == 0 {
        return Err(CalibrationError::EmptyScene(params.width, params.height));
    }
    let (lo, hi) = params.scale;
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
        return Err(CalibrationError::Scale(params.scale));
    }
    if !(0.0..=1.0).contains(&params.quantile) {
        return Err(CalibrationError::Quantile(params.quantile));
    }
    if !(params.max_share > 0.0 && params.max_share <= 1.0) {
        return Err(CalibrationError::Share(params.max_share));
    }
    Ok(())
}

/// Each voted class's heatmap maximum over each region of one scene, in units of the scene's
/// mean vote weight.
fn scene_maxima(
    lib: &Library,
    data: &[f32],
    kps: &[Keypoint],
    size: (u32, u32),
    reading: &SceneReading<'_>,
    regions: &[[f32; 4]],
) -> Result<Vec<(u32, Vec<f32>)>, CalibrationError> {
    let matcher = Matcher::Ivf {
        probes: DEFAULT_PROBES,
    };
    let top = match_descriptors(lib, data, reading.top_k, matcher)?;
    // The null response is the pattern's own, uncalibrated.
    let v = votes(lib, &top, kps, false);
    let mean = v.iter().map(|v| f64::from(v.weight)).sum::<f64>() / v.len().max(1) as f64;
    if !mean.is_finite() || mean <= 0.0 {
        return Ok(Vec::new());
    }
    let unit = mean as f32;
    Ok(region_maxima(&v, size, reading.vote, regions)?
        .into_iter()
        .map(|(c, m)| (c, m.into_iter().map(|v| v / unit).collect()))
        .collect())
}

/// Fewer regions than this say nothing of a product.
const MIN_REGIONS: usize = 4;

/// The weights from each product's null responses.
fn from_responses(mut responses: Vec<Vec<f32>>, params: &CalibrationParams) -> Calibration {
    let null_response: Vec<Option<f32>> = responses
        .iter_mut()
        .map(|r| {
            if r.len() < MIN_REGIONS {
                return None;
            }
            r.sort_by(f32::total_cmp);
            let i = ((r.len() - 1) as f32 * params.quantile).round() as usize;
            Some(r[i])
        })
        .collect();
    let mut known: Vec<f32> = null_response.iter().flatten().copied().collect();
    known.sort_by(f32::total_cmp);
    let reference = match known.len() {
        0 => 0.0,
        k if k % 2 == 1 => known[k / 2],
        k => 0.5 * (known[k / 2 - 1] + known[k / 2]),
    };
    let vote_weight = null_response
        .iter()
        .map(|r| match r {
            Some(r) if *r > reference && reference > 0.0 => reference / r,
            _ => 1.0,
        })
        .collect();
    Calibration {
        null_response,
        reference,
        vote_weight,
    }
}

/// A facing in a scene: its product and its box (x, y, width, height), clipped to the frame.
type Placed = (usize, [f32; 4]);

/// One scene: three shelf boards with price rails, a back panel, and rows of facings of a few
/// products standing on the boards (the frame cuts the top row and the bottom one); the
/// regions whose responses calibration reads: the middle of each facing, and tiles along each
/// board.
fn scene(
    lib: &Library,
    templates: &[GrayImage],
    params: &CalibrationParams,
    rng: &mut ChaCha8Rng,
) -> (GrayImage, Vec<Region>) {
    let (w, h) = (params.width, params.height);
    let n = lib.products.len();
    let panel = rng.random_range(30..=200u8);
    let mut img = GrayImage::from_fn(w, h, |_, y| {
        Luma([(f32::from(panel) + 12.0 * (y as f32 / h as f32 - 0.5)).clamp(0.0, 255.0) as u8])
    });
    let mut placed = Vec::new();
    // Products a scene may hold: a random subset of at most `max_share` of the library.
    let cap = ((n as f32 * params.max_share).floor() as usize).max(1);
    let mut allowed: Vec<usize> = (0..n).collect();
    for i in 0..n {
        let j = rng.random_range(i..n);
        allowed.swap(i, j);
    }
    allowed.truncate(cap.min(n));
    let scale = rng.random_range(params.scale.0..=params.scale.1);
    // The boards' tops, pixels from the frame's top: one in the upper part, one lower down.
    let boards = [
        rng.random_range(0.0..h as f32 * 0.3),
        rng.random_range(h as f32 * 0.55..h as f32 * 0.85),
        rng.random_range(h as f32 * 1.05..h as f32 * 1.4),
    ];
    for &top in &boards {
        stand_row(
            &mut img,
            lib,
            templates,
            &allowed,
            &mut placed,
            top,
            scale,
            rng,
        );
    }
    for &top in &boards {
        board(&mut img, top, scale, rng);
    }
    for p in img.pixels_mut() {
        let noise: f32 = rng.random_range(-3.0..3.0);
        p.0[0] = (f32::from(p.0[0]) + noise).clamp(0.0, 255.0) as u8;
    }
    let mut regions: Vec<Region> = placed
        .iter()
        .map(|&(p, [x, y, w, h])| Region {
            rect: [x + w / 4.0, y + h / 4.0, w / 2.0, h / 2.0],
            holds: vec![p],
        })
        .collect();
    // Along each board: the lip, the price rail and the tops of the products below it, where
    // a product the frame cuts would have its centre.
    for &top in &boards {
        let mut x = 0.0;
        while x < w as f32 {
            let rect = [x, top - 30.0, STRUCTURE_TILE_PX, 160.0];
            let holds = placed
                .iter()
                .filter(|(_, [px, py, pw, ph])| {
                    let (cx, cy) = (px + pw / 2.0, py + ph / 2.0);
                    (rect[0]..rect[0] + rect[2]).contains(&cx)
                        && (rect[1]..rect[1] + rect[3]).contains(&cy)
                })
                .map(|p| p.0)
                .collect();
            regions.push(Region { rect, holds });
            x += STRUCTURE_TILE_PX;
        }
    }
    (imageops::blur(&img, 0.7), regions)
}

/// Width of the tiles along a board whose responses count as the shelf structure's.
const STRUCTURE_TILE_PX: f32 = 120.0;

/// A part of a scene whose response counts for every product but those whose centres it holds.
struct Region {
    /// x, y, width, height, frame pixels.
    rect: [f32; 4],
    holds: Vec<usize>,
}

/// Facings standing on the board whose top is at `base`, left to right from a random start,
/// in blocks of one product (a shelf shows a product's facings side by side).
#[allow(clippy::too_many_arguments)]
fn stand_row(
    img: &mut GrayImage,
    lib: &Library,
    templates: &[GrayImage],
    allowed: &[usize],
    placed: &mut Vec<Placed>,
    base: f32,
    scale: f32,
    rng: &mut ChaCha8Rng,
) {
    let w = img.width() as f32;
    let mut x = -rng.random_range(0.0..120.0f32);
    while x < w && !allowed.is_empty() {
        let product = allowed[rng.random_range(0..allowed.len())];
        let choices: Vec<usize> = lib
            .templates
            .iter()
            .enumerate()
            .filter(|(_, t)| t.product as usize == product)
            .map(|(i, _)| i)
            .collect();
        let Some(&t) = choices.get(rng.random_range(0..choices.len().max(1))) else {
            continue;
        };
        let tpl = &templates[t];
        let tw = ((tpl.width() as f32 * scale).round() as u32).max(1);
        let th = ((tpl.height() as f32 * scale).round() as u32).max(1);
        let resized = imageops::resize(tpl, tw, th, imageops::FilterType::Triangle);
        let facings = rng.random_range(1..=3);
        for _ in 0..facings {
            if x >= w {
                break;
            }
            let top = base - th as f32;
            if let Some(r) = paste(img, &resized, x.round() as i64, top.round() as i64) {
                placed.push((product, r));
            }
            x += tw as f32 + rng.random_range(0.0..6.0f32);
        }
        x += rng.random_range(0.0..25.0f32);
    }
}

/// Pastes `src` with its top-left corner at (x0, y0); the part of its box in the frame, if a
/// quarter of it or more landed there (a product cut further is barely recognisable).
fn paste(img: &mut GrayImage, src: &GrayImage, x0: i64, y0: i64) -> Option<[f32; 4]> {
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    for (sx, sy, p) in src.enumerate_pixels() {
        let (x, y) = (x0 + i64::from(sx), y0 + i64::from(sy));
        if (0..w).contains(&x) && (0..h).contains(&y) {
            img.put_pixel(x as u32, y as u32, *p);
        }
    }
    let (sw, sh) = (i64::from(src.width()), i64::from(src.height()));
    let (cx0, cy0) = (x0.max(0), y0.max(0));
    let (cx1, cy1) = ((x0 + sw).min(w), (y0 + sh).min(h));
    let inside = (cx1 - cx0).max(0) * (cy1 - cy0).max(0);
    (4 * inside >= sw * sh).then(|| {
        [
            cx0 as f32,
            cy0 as f32,
            (cx1 - cx0) as f32,
            (cy1 - cy0) as f32,
        ]
    })
}

/// A shelf board whose top is at `top`: its light top face, a darker lip 2–4 cm high, and on
/// half the boards a price rail of labels with bar-like print.
fn board(img: &mut GrayImage, top: f32, scale: f32, rng: &mut ChaCha8Rng) {
    let (w, h) = (img.width(), img.height() as i64);
    let face = rng.random_range(150..=230u8);
    let lip = face.saturating_sub(rng.random_range(40..=90u8));
    let thick = (rng.random_range(25.0..45.0) * scale) as i64;
    let t0 = top.round() as i64;
    let mut fill = |y0: i64, y1: i64, x0: u32, x1: u32, v: u8| {
        for y in y0.max(0)..y1.min(h) {
            for x in x0..x1.min(w) {
                img.put_pixel(x, y as u32, Luma([v]));
            }
        }
    };
    fill(t0, t0 + thick / 3, 0, w, face);
    fill(t0 + thick / 3, t0 + thick, 0, w, lip);
    // Price labels, on half the boards (the rest show a bare lip's long edges): white cards
    // with dark bars, a few per frame width.
    let mut x = if rng.random_bool(0.5) {
        rng.random_range(0..80u32)
    } else {
        w
    };
    while x < w {
        let lw = (rng.random_range(40.0..60.0) * scale) as u32;
        let (ly0, ly1) = (t0 + thick / 3 + 2, t0 + thick - 2);
        fill(ly0, ly1, x, x + lw, 235);
        let mut bx = x + 4;
        while bx + 2 < x + lw {
            let bw = rng.random_range(1..=3u32);
            if rng.random_bool(0.5) {
                fill(ly0 + (ly1 - ly0) / 2, ly1 - 1, bx, bx + bw, 30);
            }
            bx += bw + 1;
        }
        x += lw + (rng.random_range(80.0..200.0) * scale) as u32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> CalibrationParams {
        CalibrationParams {
            quantile: 0.5,
            ..CalibrationParams::default()
        }
    }

    #[test]
    fn a_product_that_responds_above_the_median_is_discounted_to_it() {
        let r = vec![
            vec![10.0, 20.0, 30.0, 40.0, 50.0],
            vec![5.0, 10.0, 15.0, 20.0, 25.0],
            vec![100.0, 120.0, 140.0, 160.0, 180.0],
            vec![1.0, 2.0],
        ];
        let c = from_responses(r, &params());
        assert_eq!(
            c.null_response,
            vec![Some(30.0), Some(15.0), Some(140.0), None]
        );
        assert_eq!(c.reference, 30.0);
        assert_eq!(c.vote_weight[0], 1.0);
        assert_eq!(c.vote_weight[1], 1.0);
        assert!((c.vote_weight[2] - 30.0 / 140.0).abs() < 1e-6);
        assert_eq!(c.vote_weight[3], 1.0, "too few regions: left alone");
        assert_eq!(c.discounted(), vec![(2, 30.0 / 140.0)]);
    }

    /// A package made of pieces of the others' prints: its descriptors are near every other
    /// package's, so it claims products where there are others; calibration finds it.
    #[test]
    fn a_package_like_every_other_is_the_one_discounted() {
        use crate::library::tests::{product, texture};
        use crate::library::{BuildParams, Library, TemplateImage};
        let mut images: Vec<GrayImage> = (0..9).map(|i| texture(120, 160, 300 + i)).collect();
        let collage = GrayImage::from_fn(120, 160, |x, y| {
            let piece = ((x / 40) + 3 * (y / 54)) as usize % 9;
            *images[piece].get_pixel(x, y)
        });
        images.push(collage);
        let products = images
            .iter()
            .enumerate()
            .map(|(i, image)| {
                (
                    product(i, "d"),
                    vec![TemplateImage {
                        image: image.clone(),
                        mask: None,
                        colour: None,
                    }],
                )
            })
            .collect();
        let off = CalibrationParams {
            scenes: 0,
            ..CalibrationParams::default()
        };
        let build = BuildParams {
            calibration: off,
            ..BuildParams::default()
        };
        let lib = Library::from_images(products, &build).unwrap();
        // Three neighbours of ten products, so that a vote is weighed against a background.
        let reading = SceneReading {
            step: 5,
            bin_sizes: &[4, 6, 8],
            top_k: 3,
            vote: &VoteParams::default(),
        };
        let scenes = CalibrationParams {
            scenes: 12,
            ..CalibrationParams::default()
        };
        let c = &calibrate(&lib, &images, &reading, &scenes).unwrap();
        assert!(c.null_response.iter().all(Option::is_some), "{c:?}");
        let d = c.discounted();
        assert_eq!(d.first().map(|d| d.0), Some(9), "{c:?}");
        assert!(d[0].1 < 0.7, "{c:?}");
    }

    #[test]
    fn bad_settings_are_refused_and_zero_scenes_is_neutral() {
        let lib = crate::library::tests::library_of_textures(3);
        let reading = SceneReading {
            step: 5,
            bin_sizes: &[4, 8],
            top_k: 2,
            vote: &VoteParams::default(),
        };
        let off = CalibrationParams {
            scenes: 0,
            ..params()
        };
        assert_eq!(
            calibrate(&lib, &[], &reading, &off).unwrap(),
            Calibration::neutral(3)
        );
        let err = calibrate(&lib, &[], &reading, &params()).unwrap_err();
        assert!(matches!(
            err,
            CalibrationError::Templates { want: 3, got: 0 }
        ));
        let tpl = crate::library::tests::texture_set(3);
        for bad in [
            CalibrationParams {
                scale: (0.0, 1.0),
                ..params()
            },
            CalibrationParams {
                quantile: 1.5,
                ..params()
            },
            CalibrationParams {
                max_share: 0.0,
                ..params()
            },
            CalibrationParams {
                width: 0,
                ..params()
            },
        ] {
            assert!(calibrate(&lib, &tpl, &reading, &bad).is_err(), "{bad:?}");
        }
    }
}
