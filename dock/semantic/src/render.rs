//! `semantic_map.png`: the store map with every shelf side coloured by department, strokes set
//! into the aisle so the shelf outline stays visible, and a legend with each department's total
//! linear length — the paper's output picture (Figs. 17c, 18b).

use crate::font::{draw_text, text_width, GLYPH_H};
use crate::result::SemanticMap;
use image::{Rgb, RgbImage};
use shared::geometry::Point2;
use shared::map::{Cell, OccupancyGrid};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The map is scaled up to about this many pixels on its longer side (whole pixels per cell).
const TARGET_PX: f64 = 900.0;
const FONT_SCALE: u32 = 2;
const PAD: u32 = 12;

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("the map has no cells")]
    EmptyMap,
    #[error("{path}: {source}")]
    Write {
        path: PathBuf,
        source: image::ImageError,
    },
}

/// A department's colour: hues a golden angle apart, so neighbours in the list never look alike
/// and any number of departments gets a colour.
pub fn department_color(index: usize) -> Rgb<u8> {
    let hue = (index as f64 * 137.507_764) % 360.0;
    // Alternate two saturation/value levels so hues that come round again still differ.
    let (sat, val) = if (index / 8).is_multiple_of(2) {
        (0.85, 0.85)
    } else {
        (0.6, 0.65)
    };
    let c = val * sat;
    let h = hue / 60.0;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = val - c;
    let to = |v: f64| (255.0 * (v + m)).round().clamp(0.0, 255.0) as u8;
    Rgb([to(r), to(g), to(b)])
}

/// Colour index per department id: its place in the map's department list, then the order the
/// sections name unknown ones.
pub fn color_indices(map: &SemanticMap) -> BTreeMap<String, usize> {
    let mut out: BTreeMap<String, usize> = map
        .departments
        .iter()
        .enumerate()
        .map(|(i, d)| (d.id.clone(), i))
        .collect();
    for s in &map.sections {
        let n = out.len();
        out.entry(s.department.clone()).or_insert(n);
    }
    out
}

pub fn render_semantic_map(
    grid: &OccupancyGrid,
    map: &SemanticMap,
    path: Option<&[Point2]>,
) -> Result<RgbImage, RenderError> {
    let (w, h) = (grid.width(), grid.height());
    if w == 0 || h == 0 {
        return Err(RenderError::EmptyMap);
    }
    let scale = (TARGET_PX / w.max(h) as f64).ceil().clamp(1.0, 8.0) as u32;
    let (map_w, map_h) = (w as u32 * scale, h as u32 * scale);

    // Legend: one line per department on the map, with its total length.
    let colors = color_indices(map);
    let mut lengths: BTreeMap<&str, f64> = BTreeMap::new();
    for s in &map.sections {
        *lengths.entry(s.department.as_str()).or_default() += s.length_m().max(0.0);
    }
    let lines: Vec<(String, Rgb<u8>)> = lengths
        .iter()
        .map(|(id, len)| {
            let name = map.department_name(id);
            let color = department_color(colors.get(*id).copied().unwrap_or(0));
            (format!("{name} {len:.2} m"), color)
        })
        .collect();
    let line_h = GLYPH_H * FONT_SCALE + 8;
    let swatch = GLYPH_H * FONT_SCALE;
    let title = format!("{} {}", map.store, map.run);
    let text_w = lines
        .iter()
        .map(|(t, _)| swatch + 6 + text_width(t, FONT_SCALE))
        .chain([text_width(&title, FONT_SCALE)])
        .max()
        .unwrap_or(0);
    let legend_w = text_w + 2 * PAD;
    let legend_h = PAD * 2 + line_h * (lines.len() as u32 + 1);
    let mut img = RgbImage::from_pixel(map_w + legend_w, map_h.max(legend_h), Rgb([255; 3]));

    for cy in 0..h {
        for cx in 0..w {
            let color = match grid.get(cx as i64, cy as i64) {
                Cell::Free => Rgb([255, 255, 255]),
                Cell::Occupied => Rgb([70, 70, 70]),
                Cell::Unknown => Rgb([200, 200, 200]),
            };
            let top = (h - 1 - cy) as u32 * scale;
            for dy in 0..scale {
                for dx in 0..scale {
                    img.put_pixel(cx as u32 * scale + dx, top + dy, color);
                }
            }
        }
    }
    let to_px = |p: Point2| {
        let g = grid.world_to_grid(p);
        Point2::new(g.x * f64::from(scale), (h as f64 - g.y) * f64::from(scale))
    };

    if let Some(path) = path {
        for seg in path.windows(2) {
            stroke(
                &mut img,
                to_px(seg[0]),
                to_px(seg[1]),
                1.0,
                Rgb([220, 40, 40]),
                map_w,
            );
        }
    }
    // Strokes about 8 cm wide (at least 4 px), their inner edge a pixel off the shelf face.
    let width_px = (0.08 / grid.resolution() * f64::from(scale)).max(4.0);
    let offset_m = (width_px / 2.0 + 1.0) * grid.resolution() / f64::from(scale);
    for s in &map.sections {
        let Some(side) = map
            .sides
            .iter()
            .find(|x| x.shelf == s.shelf && x.side == s.side)
        else {
            continue;
        };
        let n = side.outward_normal() * offset_m;
        let a = to_px(side.point_at(s.start_m) + n);
        let b = to_px(side.point_at(s.end_m) + n);
        let color = department_color(colors.get(&s.department).copied().unwrap_or(0));
        stroke(&mut img, a, b, width_px / 2.0, color, map_w);
    }

    let x0 = map_w + PAD;
    let black = Rgb([0, 0, 0]);
    draw_text(
        &mut img,
        i64::from(x0),
        i64::from(PAD),
        &title,
        FONT_SCALE,
        black,
    );
    for (k, (text, color)) in lines.iter().enumerate() {
        let y = PAD + line_h * (k as u32 + 1);
        for dy in 0..swatch {
            for dx in 0..swatch {
                img.put_pixel(x0 + dx, y + dy, *color);
            }
        }
        draw_text(
            &mut img,
            i64::from(x0 + swatch + 6),
            i64::from(y),
            text,
            FONT_SCALE,
            black,
        );
    }
    Ok(img)
}

/// Renders and writes `dir/semantic_map.png`.
pub fn write_semantic_map(
    grid: &OccupancyGrid,
    map: &SemanticMap,
    path: Option<&[Point2]>,
    dir: &Path,
) -> Result<PathBuf, RenderError> {
    let img = render_semantic_map(grid, map, path)?;
    let file = dir.join("semantic_map.png");
    img.save(&file).map_err(|source| RenderError::Write {
        path: file.clone(),
        source,
    })?;
    Ok(file)
}

/// A segment of half-width `r` pixels, kept left of column `max_x` (the map part).
fn stroke(img: &mut RgbImage, a: Point2, b: Point2, r: f64, color: Rgb<u8>, max_x: u32) {
    let lo_x = (a.x.min(b.x) - r).floor().max(0.0) as u32;
    let hi_x = ((a.x.max(b.x) + r).ceil().max(0.0) as u32).min(max_x);
    let lo_y = (a.y.min(b.y) - r).floor().max(0.0) as u32;
    let hi_y = ((a.y.max(b.y) + r).ceil().max(0.0) as u32).min(img.height());
    let ab = b - a;
    let len2 = ab.dot(ab);
    for y in lo_y..hi_y {
        for x in lo_x..hi_x {
            let p = Point2::new(f64::from(x) + 0.5, f64::from(y) + 0.5);
            let t = if len2 > 0.0 {
                ((p - a).dot(ab) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            if p.dist(a + ab * t) <= r {
                img.put_pixel(x, y, color);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::result::{DepartmentSection, RESULT_FORMAT_VERSION};
    use crate::side::ShelfSide;
    use shared::catalog::Department;
    use shared::geometry::Pose2;

    #[test]
    fn sides_are_coloured_by_department_in_the_aisle_with_a_legend() {
        // 10 m × 5 m at 5 cm; a shelf face along y = 2 from x = 2 to 8, aisle below.
        let mut grid = OccupancyGrid::new(200, 100, 0.05, Pose2::default(), Cell::Free);
        for cx in 40..160 {
            for cy in 40..60 {
                grid.set(cx, cy, Cell::Occupied);
            }
        }
        let side = ShelfSide {
            shelf: 0,
            side: 0,
            start: Point2::new(2.0, 2.0),
            end: Point2::new(8.0, 2.0),
        };
        let sec = |d: &str, a: f64, b: f64| DepartmentSection {
            shelf: 0,
            side: 0,
            department: d.into(),
            start_m: a,
            end_m: b,
        };
        let map = SemanticMap {
            version: RESULT_FORMAT_VERSION,
            store: "store".into(),
            run: "run".into(),
            departments: vec![
                Department {
                    id: "soda".into(),
                    name: "Soda".into(),
                },
                Department {
                    id: "flu".into(),
                    name: "Flu".into(),
                },
            ],
            sides: vec![side],
            sections: vec![sec("soda", 0.0, 2.0), sec("flu", 2.0, 6.0)],
            objects: vec![],
        };
        let drive = [Point2::new(1.0, 1.0), Point2::new(9.0, 1.0)];
        let img = render_semantic_map(&grid, &map, Some(&drive)).unwrap();
        // 200 cells at 5 px each, plus the legend.
        assert!(
            img.width() > 1000 && img.height() == 500,
            "{:?}",
            img.dimensions()
        );
        let soda = department_color(0);
        let flu = department_color(1);
        assert_ne!(soda, flu);
        // Just into the aisle (below y = 2 m) at x = 3 m and 6 m.
        let at = |x: f64, y: f64| {
            *img.get_pixel((x / 0.05 * 5.0) as u32, ((5.0 - y) / 0.05 * 5.0) as u32)
        };
        assert_eq!(at(3.0, 1.96), soda);
        assert_eq!(at(6.0, 1.96), flu);
        // The shelf itself stays dark, the path is drawn, and the legend has both swatches.
        assert_eq!(at(5.0, 2.5), Rgb([70, 70, 70]));
        assert_eq!(at(5.0, 1.0), Rgb([220, 40, 40]));
        let legend: Vec<Rgb<u8>> = (1000..img.width())
            .flat_map(|x| (0..img.height()).map(move |y| (x, y)))
            .map(|(x, y)| *img.get_pixel(x, y))
            .collect();
        assert!(legend.contains(&soda) && legend.contains(&flu));
        assert!(legend.contains(&Rgb([0, 0, 0])), "legend text");
        let dir = tempfile::tempdir().unwrap();
        let file = write_semantic_map(&grid, &map, None, dir.path()).unwrap();
        assert!(file.ends_with("semantic_map.png") && file.is_file());
    }

    #[test]
    fn colours_stay_distinct_and_empty_maps_are_errors() {
        let c: Vec<Rgb<u8>> = (0..16).map(department_color).collect();
        for i in 0..c.len() {
            for j in 0..i {
                let d: i32 = (0..3)
                    .map(|k| (i32::from(c[i].0[k]) - i32::from(c[j].0[k])).abs())
                    .sum();
                assert!(d > 40, "{i} {j}: {:?} {:?}", c[i], c[j]);
            }
        }
        let grid = OccupancyGrid::new(0, 0, 0.05, Pose2::default(), Cell::Free);
        let map = SemanticMap {
            version: RESULT_FORMAT_VERSION,
            store: String::new(),
            run: String::new(),
            departments: vec![],
            sides: vec![],
            sections: vec![],
            objects: vec![],
        };
        assert!(matches!(
            render_semantic_map(&grid, &map, None),
            Err(RenderError::EmptyMap)
        ));
    }
}
