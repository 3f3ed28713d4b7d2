//! Front-face artwork of a synthetic product: a brand's design (colours, background pattern,
//! logo, fine print texture) shared by its whole family, and a variant's accent colour and text.
//! Fine texture matters: dense SIFT samples every few pixels and needs gradients everywhere.

use super::departments::Package;
use super::font::draw_fitted;
use image::{Rgb, RgbImage};
use rand::Rng;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Pattern {
    /// Bands across the face at an angle; lengths are fractions of the face's short side.
    Stripes {
        cos: f32,
        sin: f32,
        period: f32,
        duty: f32,
    },
    /// Top colour to bottom colour.
    Gradient,
    /// A grid of discs.
    Dots {
        period: f32,
        radius: f32,
    },
    /// Horizontal bands with a sine edge.
    Waves {
        period: f32,
        amp: f32,
    },
    Checks {
        period: f32,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Logo {
    Disc,
    Ring,
    Diamond,
    Triangle,
    Square,
    Cross,
    Star,
}

/// A brand family's look; everything but the variant's accent and text.
#[derive(Debug, Clone, PartialEq)]
pub struct Design {
    base: [f32; 3],
    second: [f32; 3],
    logo_colour: [f32; 3],
    pattern: Pattern,
    logo: Logo,
    /// Seed of the per-pixel print texture.
    texture: u32,
    /// Where the variant band sits (fraction of the height, its top edge).
    band_top: f32,
}

/// What is printed on one face.
#[derive(Debug, Clone)]
pub struct Artwork<'a> {
    pub design: &'a Design,
    pub package: Package,
    pub brand: &'a str,
    pub kind: &'a str,
    pub variant: &'a str,
    /// The variant's accent colour (RGB, 0–255): the band behind the variant text.
    pub accent: [f32; 3],
    pub net: &'a str,
}

/// HSV (h in degrees, s and v in 0..1) to RGB in 0..255.
fn hsv(h: f32, s: f32, v: f32) -> [f32; 3] {
    let h = h.rem_euclid(360.0) / 60.0;
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    [(r + m) * 255.0, (g + m) * 255.0, (b + m) * 255.0]
}

fn luminance(c: [f32; 3]) -> f32 {
    0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2]
}

/// A random colour scheme and layout for one brand family.
pub fn random_design(rng: &mut impl Rng) -> Design {
    let hue = rng.random_range(0.0..360.0f32);
    let base = hsv(
        hue,
        rng.random_range(0.45..0.95),
        rng.random_range(0.55..0.95),
    );
    let second = hsv(
        hue + rng.random_range(40.0..180.0f32),
        rng.random_range(0.3..0.9),
        rng.random_range(0.35..0.95),
    );
    let logo_colour = hsv(
        hue + 180.0,
        rng.random_range(0.6..1.0),
        rng.random_range(0.7..1.0),
    );
    let angle = rng.random_range(0.0..std::f32::consts::PI);
    let pattern = match rng.random_range(0..5u32) {
        0 => Pattern::Stripes {
            cos: angle.cos(),
            sin: angle.sin(),
            period: rng.random_range(0.08..0.3),
            duty: rng.random_range(0.3..0.7),
        },
        1 => Pattern::Gradient,
        2 => Pattern::Dots {
            period: rng.random_range(0.1..0.25),
            radius: rng.random_range(0.2..0.45),
        },
        3 => Pattern::Waves {
            period: rng.random_range(0.2..0.6),
            amp: rng.random_range(0.03..0.1),
        },
        _ => Pattern::Checks {
            period: rng.random_range(0.1..0.3),
        },
    };
    let logo = match rng.random_range(0..7u32) {
        0 => Logo::Disc,
        1 => Logo::Ring,
        2 => Logo::Diamond,
        3 => Logo::Triangle,
        4 => Logo::Square,
        5 => Logo::Cross,
        _ => Logo::Star,
    };
    Design {
        base,
        second,
        logo_colour,
        pattern,
        logo,
        texture: rng.random(),
        band_top: rng.random_range(0.5..0.62),
    }
}

/// A variant's accent: the brand's base hue turned by `turn` degrees, full strength.
pub fn accent(design: &Design, turn: f32) -> [f32; 3] {
    let [r, g, b] = design.base;
    let (max, min) = (r.max(g).max(b), r.min(g).min(b));
    let d = (max - min).max(1e-3);
    let h = if max == r {
        60.0 * ((g - b) / d)
    } else if max == g {
        60.0 * ((b - r) / d + 2.0)
    } else {
        60.0 * ((r - g) / d + 4.0)
    };
    hsv(h + turn, 0.85, 0.9)
}

/// Integer hash of a pixel, for print grain that is fixed per brand.
fn grain(x: u32, y: u32, seed: u32) -> u32 {
    let mut h = x.wrapping_mul(0x27d4_eb2d) ^ y.wrapping_mul(0x1656_67b1) ^ seed;
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h
}

fn to_rgb(c: [f32; 3]) -> Rgb<u8> {
    Rgb(c.map(|v| v.clamp(0.0, 255.0) as u8))
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [0, 1, 2].map(|i| a[i] + (b[i] - a[i]) * t)
}

/// The background pattern's weight of the second colour at (u, v), both scaled by the short side.
fn pattern_at(p: Pattern, u: f32, v: f32, v_frac: f32) -> f32 {
    match p {
        Pattern::Stripes {
            cos,
            sin,
            period,
            duty,
        } => {
            let t = ((u * cos + v * sin) / period).rem_euclid(1.0);
            if t < duty {
                1.0
            } else {
                0.0
            }
        }
        Pattern::Gradient => v_frac,
        Pattern::Dots { period, radius } => {
            let (fx, fy) = (
                (u / period).rem_euclid(1.0) - 0.5,
                (v / period).rem_euclid(1.0) - 0.5,
            );
            if fx * fx + fy * fy < radius * radius {
                1.0
            } else {
                0.0
            }
        }
        Pattern::Waves { period, amp } => {
            let edge = v + amp * (u * std::f32::consts::TAU / period).sin();
            if (edge / period).rem_euclid(1.0) < 0.5 {
                1.0
            } else {
                0.0
            }
        }
        Pattern::Checks { period } => {
            let (a, b) = ((u / period).floor() as i32, (v / period).floor() as i32);
            if (a + b).rem_euclid(2) == 0 {
                0.8
            } else {
                0.0
            }
        }
    }
}

/// Is (u, v) in -1..1 inside the logo shape?
fn in_logo(logo: Logo, u: f32, v: f32) -> bool {
    let r2 = u * u + v * v;
    match logo {
        Logo::Disc => r2 <= 1.0,
        Logo::Ring => (0.45..=1.0).contains(&r2),
        Logo::Diamond => u.abs() + v.abs() <= 1.0,
        Logo::Triangle => v <= 0.8 && v >= -0.9 + 1.9 * u.abs() - 0.1,
        Logo::Square => u.abs() <= 0.8 && v.abs() <= 0.8,
        Logo::Cross => (u.abs() <= 0.3 && v.abs() <= 0.9) || (v.abs() <= 0.3 && u.abs() <= 0.9),
        Logo::Star => {
            let a = v.atan2(u) * 5.0;
            r2.sqrt() <= 0.55 + 0.4 * a.cos().abs()
        }
    }
}

/// Paints the face at `w × h` pixels.
pub fn render(art: &Artwork, w: u32, h: u32) -> RgbImage {
    let d = art.design;
    let short = w.min(h).max(1) as f32;
    let band = (
        (d.band_top * h as f32) as u32,
        ((d.band_top + 0.17) * h as f32) as u32,
    );
    let round = matches!(art.package, Package::Bottle | Package::Can | Package::Jar);
    let cap = match art.package {
        Package::Bottle => h / 10,
        Package::Jar => h / 14,
        Package::Can => h / 24,
        _ => 0,
    };
    let mut img = RgbImage::from_fn(w, h, |x, y| {
        let (u, v) = (x as f32 / short, y as f32 / short);
        let v_frac = y as f32 / h.max(1) as f32;
        let c = if y < cap {
            [70.0, 72.0, 78.0]
        } else if (band.0..band.1).contains(&y) {
            art.accent
        } else {
            mix(d.base, d.second, pattern_at(d.pattern, u, v, v_frac))
        };
        to_rgb(c)
    });
    let ink_on = |bg: [f32; 3]| {
        if luminance(bg) > 140.0 {
            Rgb([20, 20, 28])
        } else {
            Rgb([250, 250, 245])
        }
    };
    // Logo in the upper part, centred.
    let top = cap + h / 40;
    let ly0 = top + h / 7 + h / 60;
    // The logo leaves at least two fifths of the space above the band for the kind's text.
    let logo_size = ((short * 0.38) as u32).min(band.0.saturating_sub(ly0) * 3 / 5);
    let lx0 = (w.saturating_sub(logo_size)) / 2;
    let logo_col = to_rgb(d.logo_colour);
    for y in ly0..(ly0 + logo_size).min(h) {
        for x in lx0..(lx0 + logo_size).min(w) {
            let u = 2.0 * (x - lx0) as f32 / logo_size.max(1) as f32 - 1.0;
            let v = 2.0 * (y - ly0) as f32 / logo_size.max(1) as f32 - 1.0;
            if in_logo(d.logo, u, v) {
                img.put_pixel(x, y, logo_col);
            }
        }
    }
    let margin = w / 16;
    let inner_w = w.saturating_sub(2 * margin);
    // Brand name on a plate at the top.
    let plate_h = h / 7;
    for y in top..(top + plate_h).min(h) {
        for x in margin..w - margin {
            img.put_pixel(
                x,
                y,
                to_rgb(mix(d.base, [255.0; 3], 0.15).map(|c| c * 0.55)),
            );
        }
    }
    draw_fitted(
        &mut img,
        art.brand,
        margin,
        top,
        inner_w,
        plate_h,
        Rgb([250, 250, 245]),
    );
    // Kind between the logo and the band, variant in the band, net contents near the bottom.
    let kind_top = ly0 + logo_size;
    draw_fitted(
        &mut img,
        art.kind,
        margin,
        kind_top,
        inner_w,
        band.0.saturating_sub(kind_top),
        ink_on(d.base),
    );
    draw_fitted(
        &mut img,
        art.variant,
        margin,
        band.0,
        inner_w,
        band.1 - band.0,
        ink_on(art.accent),
    );
    let net_h = h / 9;
    draw_fitted(
        &mut img,
        art.net,
        margin,
        h.saturating_sub(net_h + h / 30),
        inner_w,
        net_h,
        ink_on(d.base),
    );
    // A dark outline: the edge of the package.
    let edge = Rgb([35, 35, 40]);
    for x in 0..w {
        img.put_pixel(x, 0, edge);
        img.put_pixel(x, h - 1, edge);
    }
    for y in 0..h {
        img.put_pixel(0, y, edge);
        img.put_pixel(w - 1, y, edge);
    }
    finish(&mut img, d.texture, round);
    img
}

/// Print grain over everything (a fine hatch of period 4 px and per-pixel speckle, both fixed
/// per brand), then cylinder shading for round packages.
fn finish(img: &mut RgbImage, texture: u32, round: bool) {
    let w = img.width().max(1) as f32;
    for (x, y, p) in img.enumerate_pixels_mut() {
        let g = grain(x, y, texture);
        let hatch = if (x + y + (texture & 3)) % 4 < 2 {
            9.0
        } else {
            -9.0
        };
        let t = hatch + ((g & 0x1f) as f32 - 15.5) * 0.8;
        // Lit from the front: darker toward both edges.
        let shade = if round {
            0.62 + 0.38 * (std::f32::consts::PI * (x as f32 + 0.5) / w).sin()
        } else {
            1.0
        };
        *p = to_rgb(p.0.map(|c| (f32::from(c) + t) * shade));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn faces_have_texture_everywhere_and_variants_change_only_part_of_the_face() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let d = random_design(&mut rng);
        let art = |variant, turn| Artwork {
            design: &d,
            package: Package::Box,
            brand: "ZENTRA",
            kind: "PAIN RELIEF",
            variant,
            accent: accent(&d, turn),
            net: "24 CT",
        };
        let a = render(&art("ORIGINAL", 30.0), 160, 240);
        let b = render(&art("NIGHT", 150.0), 160, 240);
        assert_eq!((a.width(), a.height()), (160, 240));
        // Every 8 × 8 block has contrast (the dense-SIFT grid finds gradients anywhere).
        for by in 0..30 {
            for bx in 0..20 {
                let vals: Vec<u8> = (0..8)
                    .flat_map(|y| (0..8).map(move |x| (bx * 8 + x, by * 8 + y)))
                    .map(|(x, y)| a.get_pixel(x, y).0[1])
                    .collect();
                let (lo, hi) = (vals.iter().min().unwrap(), vals.iter().max().unwrap());
                assert!(hi - lo >= 8, "flat block at {bx},{by}");
            }
        }
        let differ = a.pixels().zip(b.pixels()).filter(|(p, q)| p != q).count();
        let total = (160 * 240) as usize;
        assert!(
            differ > total / 20 && differ < total / 2,
            "{differ} of {total}"
        );
    }
}
