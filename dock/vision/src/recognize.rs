//! Per-frame recognition (paper IV-C-2): dense SIFT over the frame at a few scales, each
//! descriptor's nearest neighbour in every product (NBNN), the k best products of each
//! descriptor voting toward their matched templates' centres (local NBNN weights), and the
//! heatmap peaks as candidates with soft labels.

use crate::colour::ColourLayout;
use crate::dsift::{dense_sift, luma_to_f32, DsiftError, DsiftParams, ImageView, Keypoint};
use crate::library::Library;
use crate::nbnn::{NnError, TopK, NO_MATCH};
use crate::vote::{candidates, Candidate, Vote, VoteError, VoteParams};
use image::{GrayImage, RgbImage};
use std::str::FromStr;

/// How frame descriptors find their nearest classes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Matcher {
    /// Every descriptor of every product (the reference).
    Exact,
    /// Local NBNN over the library's inverted file, scanning the lists of the `probes`
    /// nearest centroids.
    Ivf { probes: usize },
}

/// Probes of the default approximate matcher.
pub const DEFAULT_PROBES: usize = 8;

impl Default for Matcher {
    fn default() -> Self {
        Matcher::Ivf {
            probes: DEFAULT_PROBES,
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("matcher {0:?}: expected `exact` or `ivf` / `ivf:PROBES` (PROBES ≥ 1)")]
pub struct BadMatcher(String);

impl FromStr for Matcher {
    type Err = BadMatcher;
    /// `exact`, `ivf` (default probes) or `ivf:PROBES`.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || BadMatcher(s.to_string());
        match s.split_once(':') {
            None if s == "exact" => Ok(Matcher::Exact),
            None if s == "ivf" => Ok(Matcher::default()),
            Some(("ivf", p)) => match p.parse::<usize>() {
                Ok(probes) if probes >= 1 => Ok(Matcher::Ivf { probes }),
                _ => Err(bad()),
            },
            _ => Err(bad()),
        }
    }
}

impl std::fmt::Display for Matcher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Matcher::Exact => write!(f, "exact"),
            Matcher::Ivf { probes } => write!(f, "ivf:{probes}"),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    /// Descriptor grid step over the frame, pixels.
    pub step: usize,
    /// Bin sizes the frame is described at; matches against template scales give the scale
    /// ratios a product can appear at.
    pub bin_sizes: Vec<usize>,
    /// Products each descriptor votes for (local NBNN's k); the (k+1)-th distance is the
    /// background its votes are weighted against.
    pub top_k: usize,
    pub vote: VoteParams,
    /// The frame's ε as a multiple of its mean vote weight ([`FRAME_MIN_PEAK_RATIO`]); it raises
    /// `vote.epsilon` where that is lower. 0 keeps every peak.
    pub min_peak_ratio: f32,
    pub matcher: Matcher,
    /// How far (chromaticity RMS over the face's grid) a frame's colours may be from a class's
    /// template before that class loses most of its probability (weight exp(−d²/2σ²));
    /// 0 turns colour off. [`DEFAULT_COLOUR_SIGMA`].
    pub colour_sigma: f32,
    /// Weigh each product's votes by the library's calibration ([`crate::calibrate`]): it
    /// evens out how products' peaks rise where they are absent, which is what a frame's ε
    /// decides on. Image-level classification ([`image_level`]) has no ε, only the strongest
    /// class of a photo known to hold one product, and leaves it off: on the Grocery Store
    /// photos it cost 1–2 points of top-1 (`cargo bench -p vision --bench grocery`).
    pub calibrated: bool,
}

/// Measured on the model store's frames (docs/recognition-accuracy.md): where a variant's
/// colour band is in view, the frame's face is 0.013–0.05 (mean squared chromaticity) from its
/// siblings' templates and 0.0008–0.003 from its own (blur, JPEG's halved chroma, a box a few
/// pixels off); σ = 0.05 leaves the right one 0.7–0.9 of its weight and a sibling under 0.07.
/// The model store's labelling error and the 500-product store's misclassified products were
/// the same at σ = 0.03 and 0.05 and at 0.05 and 0.1.
pub const DEFAULT_COLOUR_SIGMA: f32 = 0.05;

/// ε of a frame, in units of the frame's mean vote weight: a heatmap peak below this many mean
/// votes is not taken for a product. Measured on the model store (docs/recognition-accuracy.md):
/// the peaks of bare shelf and back panel end, and real products' begin, near 14 against 64
/// products and 7 against 500, where the frame's mean vote weight (a local-NBNN margin, smaller
/// the more products crowd descriptor space) was 0.075 and 0.038: 190 mean votes in both.
/// Libraries barely larger than `top_k` need more (45 against 12 products, 250 mean votes).
pub const FRAME_MIN_PEAK_RATIO: f32 = 190.0;

/// The frame width [`FRAME_MIN_PEAK_RATIO`] was measured at. A wider frame of the same view
/// raises the bare shelf's peaks more than the products' (at 1280×1024 they reached 25 mean
/// votes' worth of the 640×480 ε, and 64 % of the detections scoring 10–15 were of the wrong
/// department), so ε grows with the square root of the width: on a 1280×1024 model-store drive
/// 1.41 × gave a 2.88 % labelling error where 1 × gave 7.15 % (docs/recognition-accuracy.md).
pub const EPSILON_REFERENCE_WIDTH_PX: f32 = 640.0;

/// ε of a frame `width` pixels wide whose votes weigh `mean_weight` on average.
pub fn frame_epsilon(params: &Params, mean_weight: f32, width: u32) -> f32 {
    let widen = (width as f32 / EPSILON_REFERENCE_WIDTH_PX).sqrt();
    params
        .vote
        .epsilon
        .max(params.min_peak_ratio * widen * mean_weight)
}

impl Default for Params {
    fn default() -> Self {
        Self {
            step: 5,
            bin_sizes: vec![4, 6, 8],
            top_k: 10,
            vote: VoteParams::default(),
            min_peak_ratio: FRAME_MIN_PEAK_RATIO,
            matcher: Matcher::default(),
            colour_sigma: DEFAULT_COLOUR_SIGMA,
            calibrated: true,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RecognizeError {
    #[error(transparent)]
    Sift(#[from] DsiftError),
    #[error(transparent)]
    Match(#[from] NnError),
    #[error(transparent)]
    Vote(#[from] VoteError),
}

/// The frame's descriptors (low-contrast ones dropped: they are all zeros and match nothing in
/// particular) with their keypoints.
pub fn describe(
    img: &GrayImage,
    step: usize,
    bin_sizes: &[usize],
) -> Result<(Vec<f32>, Vec<Keypoint>), DsiftError> {
    let pixels = luma_to_f32(img);
    let view = ImageView::new(img.width() as usize, img.height() as usize, &pixels)?;
    let mut data = Vec::new();
    let mut kps = Vec::new();
    for &bin in bin_sizes {
        let d = dense_sift(
            view,
            &DsiftParams {
                step,
                ..DsiftParams::for_bin_size(bin)
            },
        )?;
        for (i, kp) in d.keypoints.iter().enumerate() {
            if let (false, Some(v)) = (kp.low_contrast, d.get(i)) {
                data.extend_from_slice(v);
                kps.push(*kp);
            }
        }
    }
    Ok((data, kps))
}

/// Hough votes of frame descriptors from their matches (`top`, one row per keypoint), each
/// weighed by its product's calibrated weight when `calibrated`.
pub fn votes(lib: &Library, top: &TopK, keypoints: &[Keypoint], calibrated: bool) -> Vec<Vote> {
    let mut out = Vec::with_capacity(keypoints.len() * top.k);
    for (q, kp) in keypoints.iter().enumerate() {
        let bg = top.background[q];
        for m in top.of_query(q) {
            if m.index == NO_MATCH {
                break;
            }
            let i = m.index as usize;
            let t = &lib.templates[lib.template_of[i] as usize];
            let factor = if calibrated {
                lib.calibration.vote_weight[m.class as usize]
            } else {
                1.0
            };
            let ratio = kp.scale / lib.scale[i];
            let dx = (t.width as f32 / 2.0 - lib.x[i]) * ratio;
            let dy = (t.height as f32 / 2.0 - lib.y[i]) * ratio;
            // With fewer than k + 1 products there is no background: vote by closeness alone.
            let weight = factor
                * if bg.is_finite() {
                    bg - m.dist
                } else {
                    1.0 / (1.0 + m.dist)
                };
            out.push(Vote {
                class: m.class,
                x: kp.x + dx,
                y: kp.y + dy,
                weight,
                scale: ratio,
            });
        }
    }
    out
}

/// The `top_k` nearest products of each descriptor (row-major `n × lib.dim`) with the matcher
/// `matcher` selects.
pub fn match_descriptors(
    lib: &Library,
    descriptors: &[f32],
    top_k: usize,
    matcher: Matcher,
) -> Result<TopK, NnError> {
    match matcher {
        Matcher::Exact => lib.index().nearest_top_k(descriptors, top_k),
        Matcher::Ivf { probes } => lib.ivf().nearest_top_k(descriptors, top_k, probes),
    }
}

/// Product candidates in one frame, strongest first.
pub fn recognize_frame(
    lib: &Library,
    img: &GrayImage,
    params: &Params,
) -> Result<Vec<Candidate>, RecognizeError> {
    let (data, kps) = describe(img, params.step, &params.bin_sizes)?;
    let top = match_descriptors(lib, &data, params.top_k, params.matcher)?;
    let v = votes(lib, &top, &kps, params.calibrated);
    let sizes = lib.mean_template_size();
    let mean_weight = v.iter().map(|v| f64::from(v.weight)).sum::<f64>() / v.len().max(1) as f64;
    let vote = VoteParams {
        epsilon: frame_epsilon(params, mean_weight as f32, img.width()),
        ..params.vote.clone()
    };
    Ok(candidates(&v, (img.width(), img.height()), &vote, |c| {
        sizes.get(c as usize).copied().unwrap_or((1.0, 1.0))
    })?)
}

/// Product candidates in a colour frame: [`recognize_frame`] on its luminance, then each
/// candidate's soft label weighed by how well each class's template colours match the frame
/// inside the candidate's box ([`Params::colour_sigma`]).
pub fn recognize_colour_frame(
    lib: &Library,
    img: &RgbImage,
    params: &Params,
) -> Result<Vec<Candidate>, RecognizeError> {
    let grey = image::imageops::grayscale(img);
    let mut found = recognize_frame(lib, &grey, params)?;
    weigh_by_colour(lib, img, &mut found, params.colour_sigma);
    Ok(found)
}

/// Weighs each candidate's soft label by colour ([`Params::colour_sigma`]; 0 leaves them).
pub fn weigh_by_colour(lib: &Library, img: &RgbImage, found: &mut [Candidate], sigma: f32) {
    if sigma > 0.0 {
        let two_var = 2.0 * sigma * sigma;
        for c in found {
            weigh_one(lib, img, c, two_var);
        }
    }
}

/// Multiplies each label's probability by exp(−d/2σ²), d the nearest of its class's template
/// layouts to the frame's inside the box, and renormalises. A class without a layout, or a box
/// that shares too little of the frame, keeps its probability.
fn weigh_one(lib: &Library, img: &RgbImage, c: &mut Candidate, two_var: f32) {
    let rect = [c.x - c.width / 2.0, c.y - c.height / 2.0, c.width, c.height];
    let seen = ColourLayout::of(img, rect, None);
    let weighed: Vec<f32> = c
        .labels
        .iter()
        .map(|&(class, prob)| {
            lib.templates
                .iter()
                .zip(&lib.colour)
                .filter(|(t, _)| t.product == class)
                .filter_map(|(_, l)| l.as_ref().and_then(|l| seen.distance(l)))
                .min_by(f32::total_cmp)
                .map_or(prob, |d| prob * (-d / two_var).exp())
        })
        .collect();
    let total: f32 = weighed.iter().sum();
    if !(total > 0.0 && total.is_finite()) {
        return;
    }
    for (l, w) in c.labels.iter_mut().zip(weighed) {
        l.1 = w / total;
    }
    c.labels.sort_by(|a, b| b.1.total_cmp(&a.1));
}

/// Parameters for a photo of one product: its peak wins however weak, so no threshold, and
/// the product is in the photo, so no peak outside it.
pub fn image_level(params: &Params) -> Params {
    Params {
        min_peak_ratio: 0.0,
        calibrated: false,
        vote: VoteParams {
            margin: 0.0,
            ..params.vote.clone()
        },
        ..params.clone()
    }
}

/// Image-level classification: the product whose heatmap peaks highest, with that peak.
pub fn classify_image(
    lib: &Library,
    img: &GrayImage,
    params: &Params,
) -> Result<Option<(u32, f32)>, RecognizeError> {
    let params = image_level(params);
    let c = recognize_frame(lib, img, &params)?;
    Ok(c.first()
        .and_then(|c| c.labels.first().map(|l| (l.0, c.score))))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::library::tests::{product, texture};
    use crate::library::{BuildParams, TemplateImage};

    /// One product per template, all in department "d".
    fn library_of(templates: &[GrayImage]) -> Library {
        Library::from_images(
            templates
                .iter()
                .enumerate()
                .map(|(i, t)| {
                    (
                        product(i, "d"),
                        vec![TemplateImage {
                            image: t.clone(),
                            mask: None,
                            colour: None,
                        }],
                    )
                })
                .collect(),
            &BuildParams::default(),
        )
        .unwrap()
    }

    #[test]
    fn approximate_and_exact_agree_on_pasted_products() {
        let templates: Vec<GrayImage> = (0..12).map(|i| texture(60, 80, 40 + i)).collect();
        let lib = library_of(&templates);
        assert!(
            lib.ivf().n_lists() > DEFAULT_PROBES,
            "the default must not probe all"
        );
        let mut frame = texture(240, 200, 98);
        for (x, y, v) in templates[7].enumerate_pixels() {
            frame.put_pixel(20 + x, 30 + y, *v);
        }
        for (x, y, v) in templates[3].enumerate_pixels() {
            frame.put_pixel(150 + x, 100 + y, *v);
        }
        let exact = Params {
            bin_sizes: vec![4, 8],
            matcher: Matcher::Exact,
            ..Params::default()
        };
        let approx = Params {
            matcher: Matcher::default(),
            ..exact.clone()
        };
        let top2 = |p: &Params| {
            let c = recognize_frame(&lib, &frame, p).unwrap();
            let mut labels: Vec<u32> = c[..2].iter().map(|c| c.labels[0].0).collect();
            labels.sort_unstable();
            labels
        };
        assert_eq!(top2(&exact), vec![3, 7]);
        assert_eq!(top2(&approx), vec![3, 7]);
        assert_eq!(
            classify_image(&lib, &frame, &exact).unwrap().map(|c| c.0),
            classify_image(&lib, &frame, &approx).unwrap().map(|c| c.0)
        );
    }

    /// Two variants alike in luminance, apart only in a band's colour: grey recognition cannot
    /// choose, colour does.
    #[test]
    fn colour_tells_apart_variants_grey_cannot() {
        let grey = texture(60, 90, 51);
        let tint = |g: &GrayImage, band: [i16; 3]| {
            RgbImage::from_fn(g.width(), g.height(), |x, y| {
                let v = i16::from(g.get_pixel(x, y).0[0]);
                let in_band = (50..65).contains(&y);
                image::Rgb([0, 1, 2].map(|c| {
                    let d = if in_band { band[c] } else { 0 };
                    (v / 4 + 70 + d).clamp(0, 255) as u8
                }))
            })
        };
        // Red and blue bands of nearly equal luminance (±5 of 255).
        let variants = [tint(&grey, [120, -30, -30]), tint(&grey, [-30, -10, 120])];
        let lib = Library::from_images(
            variants
                .iter()
                .enumerate()
                .map(|(i, c)| {
                    (
                        product(i, "d"),
                        vec![TemplateImage {
                            image: image::imageops::grayscale(c),
                            mask: None,
                            colour: Some(c.clone()),
                        }],
                    )
                })
                .collect(),
            &BuildParams::default(),
        )
        .unwrap();
        let mut frame = RgbImage::from_fn(200, 160, |x, y| {
            let v = texture(200, 160, 77).get_pixel(x, y).0[0];
            image::Rgb([v, v, v])
        });
        for (x, y, p) in variants[1].enumerate_pixels() {
            frame.put_pixel(70 + x, 35 + y, *p);
        }
        let params = Params {
            bin_sizes: vec![4, 8],
            matcher: Matcher::Exact,
            ..Params::default()
        };
        let at_paste = |c: &[Candidate]| {
            c.iter()
                .find(|c| (c.x - 100.0).hypot(c.y - 80.0) < 12.0)
                .cloned()
                .unwrap_or_else(|| panic!("nothing at the paste: {c:?}"))
        };
        let plain = at_paste(
            &recognize_colour_frame(
                &lib,
                &frame,
                &Params {
                    colour_sigma: 0.0,
                    ..params.clone()
                },
            )
            .unwrap(),
        );
        let p1 = |c: &Candidate| c.labels.iter().find(|l| l.0 == 1).map_or(0.0, |l| l.1);
        assert!(p1(&plain) < 0.7, "grey alone is unsure: {plain:?}");
        let coloured = at_paste(&recognize_colour_frame(&lib, &frame, &params).unwrap());
        assert_eq!(coloured.labels[0].0, 1, "{coloured:?}");
        assert!(p1(&coloured) > 0.9, "{coloured:?}");
        assert!((coloured.labels.iter().map(|l| l.1).sum::<f32>() - 1.0).abs() < 1e-5);
    }

    #[test]
    fn epsilon_grows_with_the_square_root_of_the_frame_width() {
        let p = Params::default();
        let at = |w| frame_epsilon(&p, 0.05, w);
        assert!((at(640) - FRAME_MIN_PEAK_RATIO * 0.05).abs() < 1e-4);
        assert!((at(1280) / at(640) - 2f32.sqrt()).abs() < 1e-5);
        // An absolute ε above the frame's still wins.
        let floor = Params {
            vote: VoteParams {
                epsilon: 100.0,
                ..VoteParams::default()
            },
            ..Params::default()
        };
        assert_eq!(frame_epsilon(&floor, 0.05, 1280), 100.0);
    }

    #[test]
    fn matcher_names_parse_and_print() {
        assert_eq!("exact".parse(), Ok(Matcher::Exact));
        assert_eq!("ivf".parse(), Ok(Matcher::default()));
        assert_eq!("ivf:3".parse(), Ok(Matcher::Ivf { probes: 3 }));
        for bad in ["ivf:0", "ivf:x", "hnsw", "", "exact:2"] {
            assert!(bad.parse::<Matcher>().is_err(), "{bad}");
        }
        let m = Matcher::Ivf { probes: 5 };
        assert_eq!(m.to_string().parse(), Ok(m));
    }

    #[test]
    fn pasted_templates_are_found_where_they_were_pasted() {
        let templates: Vec<GrayImage> = (0..4).map(|i| texture(70, 90, 20 + i)).collect();
        let lib = library_of(&templates);
        // Products 2 and 0 pasted at known places on a different texture.
        let mut frame = texture(320, 240, 99);
        let placed = [(2usize, 30u32, 40u32), (0, 200, 120)];
        for &(p, x0, y0) in &placed {
            for (x, y, v) in templates[p].enumerate_pixels() {
                frame.put_pixel(x0 + x, y0 + y, *v);
            }
        }
        let params = Params {
            bin_sizes: vec![4, 8],
            top_k: 2,
            ..Params::default()
        };
        let c = recognize_frame(&lib, &frame, &params).unwrap();
        assert!(c.len() >= 2, "{c:?}");
        for &(p, x0, y0) in &placed {
            let (cx, cy) = (x0 as f32 + 35.0, y0 as f32 + 45.0);
            let hit = c[..2]
                .iter()
                .find(|c| (c.x - cx).hypot(c.y - cy) < 10.0)
                .unwrap_or_else(|| panic!("nothing at ({cx}, {cy}): {:?}", &c[..2]));
            assert_eq!(hit.labels[0].0 as usize, p, "{hit:?}");
            assert!((hit.width - 70.0).abs() < 15.0, "{hit:?}");
        }
        let top = classify_image(&lib, &frame, &params)
            .unwrap()
            .map(|c| c.0 as usize);
        assert!(top == Some(2) || top == Some(0), "{top:?}");

        // ε follows the frame's mean vote: far above it nothing is a product, while image-level
        // classification still names the strongest peak.
        let strict = Params {
            min_peak_ratio: 1e6,
            ..params
        };
        assert!(recognize_frame(&lib, &frame, &strict).unwrap().is_empty());
        assert_eq!(
            classify_image(&lib, &frame, &strict)
                .unwrap()
                .map(|c| c.0 as usize),
            top
        );
    }
}
