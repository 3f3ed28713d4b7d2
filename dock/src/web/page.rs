//! Server-rendered HTML of the viewer: the runs list and a run's map page (SVG overlay, legend,
//! changes table, and the JSON the script shows in the section panel).

use std::collections::{BTreeMap, HashMap};
use std::fmt::Write as _;

use semantic::changes::Changes;
use semantic::render::{color_indices, department_color};
use semantic::SemanticMap;
use serde::Serialize;
use serde_json::Value;
use shared::geometry::Point2;
use shared::map_io::RosMap;

use super::results::RunRow;

/// HTML-escapes text and attribute values.
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// `YYYY-MM-DD HH:MM UTC` of a Unix time in milliseconds.
pub fn utc_time(ms: i64) -> String {
    let secs = ms.div_euclid(1000);
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01, counting in 400-year eras of 146 097 days
    // (the proleptic Gregorian calendar, as in Hinnant's "chrono-compatible date algorithms").
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02} UTC",
        rem / 3600,
        rem % 3600 / 60
    )
}

fn hex(c: image::Rgb<u8>) -> String {
    format!("#{:02x}{:02x}{:02x}", c.0[0], c.0[1], c.0[2])
}

fn head(title: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\
         <title>{}</title><link rel=\"stylesheet\" href=\"/viewer/viewer.css\"></head><body>",
        esc(title)
    )
}

/// One line of the runs list: the runs view's item and whether a semantic map exists.
pub struct ListedRun {
    pub item: Value,
    pub semantic_store: Option<String>,
}

fn text_of(v: &Value) -> String {
    match v {
        Value::String(s) => s.clone(),
        Value::Null => String::new(),
        other => other.to_string(),
    }
}

/// Job progress as "kind done/total" per kind, from a `{kind: {pending, running, done, dead}}`
/// object; a bar for the share done.
fn jobs_cell(jobs: &Value) -> String {
    let Some(kinds) = jobs.as_object() else {
        return String::new();
    };
    let mut out = String::new();
    for (kind, counts) in kinds {
        let n = |k: &str| counts.get(k).and_then(Value::as_i64).unwrap_or(0);
        let total = n("pending") + n("running") + n("done") + n("dead");
        let _ = write!(
            out,
            "<div class=\"job\">{} <progress max=\"{total}\" value=\"{}\"></progress> {}/{total}{}</div>",
            esc(kind),
            n("done"),
            n("done"),
            if n("dead") > 0 {
                format!(" <span class=\"dead\">{} failed</span>", n("dead"))
            } else {
                String::new()
            }
        );
    }
    out
}

/// `GET /`: the runs of each store, newest first.
pub fn index_page(runs: &[ListedRun]) -> String {
    let mut stores: BTreeMap<String, Vec<&ListedRun>> = BTreeMap::new();
    for r in runs {
        let store = match r.item.get("store") {
            Some(Value::String(s)) => Some(s.clone()),
            _ => r.semantic_store.clone(),
        };
        stores
            .entry(store.unwrap_or_else(|| "(no store yet)".into()))
            .or_default()
            .push(r);
    }
    let mut html = head("Dock — stores and runs");
    html.push_str("<header><h1>Stores and runs</h1></header><main>");
    if stores.is_empty() {
        html.push_str("<p class=\"empty\">No runs uploaded yet.</p>");
    }
    for (store, mut list) in stores {
        list.sort_by_key(|r| {
            std::cmp::Reverse(
                r.item
                    .get("created_ms")
                    .and_then(Value::as_i64)
                    .unwrap_or(0),
            )
        });
        let _ = write!(
            html,
            "<section class=\"store\"><h2>{}</h2><table class=\"runs\"><thead><tr>\
             <th>Run</th><th>Date</th><th>Robot</th><th>Status</th><th>Jobs</th></tr></thead><tbody>",
            esc(&store)
        );
        for r in list {
            let id = r.item.get("id").and_then(Value::as_i64).unwrap_or(0);
            let name = r.item.get("name").map(text_of).unwrap_or_default();
            let created = r
                .item
                .get("created_ms")
                .and_then(Value::as_i64)
                .map(utc_time)
                .unwrap_or_default();
            let robot = r.item.get("robot").map(text_of).unwrap_or_default();
            let status = match r.item.get("status") {
                Some(Value::String(s)) => s.clone(),
                _ if r.semantic_store.is_some() => "processed".into(),
                _ => String::new(),
            };
            let jobs = r.item.get("jobs").map(jobs_cell).unwrap_or_default();
            let _ = write!(
                html,
                "<tr data-run=\"{id}\"><td><a href=\"/runs/{id}\">{}</a></td><td>{}</td><td>{}</td>\
                 <td class=\"status {}\">{}</td><td>{jobs}</td></tr>",
                esc(&name),
                esc(&created),
                esc(&robot),
                esc(&status),
                esc(&status),
            );
        }
        html.push_str("</tbody></table></section>");
    }
    html.push_str("</main></body></html>");
    html
}

/// What the section panel shows of a product.
#[derive(Debug, Serialize)]
struct ProductView {
    upc: Option<String>,
    name: String,
    confidence: f64,
    along_m: f64,
    alternatives: Vec<AlternativeView>,
    crops: Vec<String>,
}

#[derive(Debug, Serialize)]
struct AlternativeView {
    upc: String,
    name: String,
    prob: f64,
}

#[derive(Debug, Serialize)]
struct SectionView {
    shelf: usize,
    side: usize,
    department: String,
    department_name: String,
    color: String,
    start_m: f64,
    end_m: f64,
    length_m: f64,
    products: Vec<ProductView>,
}

/// How many soft-label classes the panel lists besides the final label.
const ALTERNATIVES: usize = 4;

fn section_views(map: &SemanticMap, products: &HashMap<String, String>) -> Vec<SectionView> {
    let colors = color_indices(map);
    let name_of = |upc: &str| {
        products
            .get(upc)
            .cloned()
            .unwrap_or_else(|| upc.to_string())
    };
    map.sections
        .iter()
        .map(|s| {
            // Half-open, except that the side's last section keeps objects on its end.
            let last = !map.sections.iter().any(|o| {
                o.shelf == s.shelf
                    && o.side == s.side
                    && o.start_m >= s.end_m
                    && o.end_m > o.start_m
            });
            let items = map
                .objects
                .iter()
                .filter(|o| {
                    o.shelf == s.shelf
                        && o.side == s.side
                        && o.along_m >= s.start_m
                        && (o.along_m < s.end_m || (last && o.along_m <= s.end_m))
                })
                .map(|o| ProductView {
                    upc: o.upc.clone(),
                    name: o.upc.as_deref().map_or_else(
                        || format!("unlabelled (looked like {})", name_of(&o.initial_upc)),
                        name_of,
                    ),
                    confidence: o.confidence,
                    along_m: o.along_m,
                    alternatives: o
                        .labels
                        .iter()
                        .filter(|l| Some(&l.upc) != o.upc.as_ref())
                        .take(ALTERNATIVES)
                        .map(|l| AlternativeView {
                            upc: l.upc.clone(),
                            name: name_of(&l.upc),
                            prob: l.prob,
                        })
                        .collect(),
                    crops: o
                        .evidence
                        .iter()
                        .map(|e| {
                            let [x, y, w, h] = e.bbox_px;
                            format!(
                                "/api/v1/frames/{}/crop?x={}&y={}&w={}&h={}",
                                e.frame_id,
                                x.floor(),
                                y.floor(),
                                w.ceil(),
                                h.ceil()
                            )
                        })
                        .collect(),
                })
                .collect();
            SectionView {
                shelf: s.shelf,
                side: s.side,
                department: s.department.clone(),
                department_name: map.department_name(&s.department).to_string(),
                color: hex(department_color(
                    colors.get(&s.department).copied().unwrap_or(0),
                )),
                start_m: s.start_m,
                end_m: s.end_m,
                length_m: s.length_m(),
                products: items,
            }
        })
        .collect()
}

/// Total linear length per department on the map, in the map's department order.
pub fn department_lengths(map: &SemanticMap) -> Vec<(String, f64)> {
    let colors = color_indices(map);
    let mut totals: BTreeMap<&str, f64> = BTreeMap::new();
    for s in &map.sections {
        *totals.entry(s.department.as_str()).or_default() += s.length_m().max(0.0);
    }
    let mut out: Vec<(String, f64)> = totals
        .into_iter()
        .map(|(id, len)| (id.to_string(), len))
        .collect();
    out.sort_by_key(|(id, _)| colors.get(id).copied().unwrap_or(usize::MAX));
    out
}

/// Map point to SVG user units: metres, y pointing down.
fn svg_pt(p: Point2) -> (f64, f64) {
    (p.x, -p.y)
}

/// The run page's inputs.
pub struct RunPage<'a> {
    pub run: &'a RunRow,
    pub map: &'a SemanticMap,
    pub store_map: Option<&'a RosMap>,
    pub path: &'a [(f64, f64)],
    pub products: &'a HashMap<String, String>,
    /// The previous processed run of the store and the changes since.
    pub changes: Option<(&'a RunRow, &'a Changes)>,
}

/// Width of a section band and its offset into the aisle, metres.
const BAND_M: f64 = 0.16;
const BAND_OFFSET_M: f64 = 0.12;

fn svg(page: &RunPage<'_>, sections: &[SectionView]) -> String {
    let map = page.map;
    // Extent: the occupancy map when there is one, else the sides (and the path).
    let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    let mut grow = |x: f64, y: f64| {
        x0 = x0.min(x);
        y0 = y0.min(y);
        x1 = x1.max(x);
        y1 = y1.max(y);
    };
    let mut image = String::new();
    if let Some(ros) = page.store_map {
        let g = &ros.grid;
        let o = g.origin();
        let (w, h) = (
            g.width() as f64 * g.resolution(),
            g.height() as f64 * g.resolution(),
        );
        grow(o.x, -(o.y + h));
        grow(o.x + w, -o.y);
        image = format!(
            "<image class=\"store-map\" href=\"/api/v1/runs/{}/store_map.png\" x=\"{:.3}\" y=\"{:.3}\" \
             width=\"{w:.3}\" height=\"{h:.3}\" preserveAspectRatio=\"none\"/>",
            page.run.id,
            o.x,
            -(o.y + h)
        );
    }
    for s in &map.sides {
        for p in [s.start, s.end] {
            let (x, y) = svg_pt(p);
            grow(x, y);
        }
    }
    for &(x, y) in page.path {
        grow(x, -y);
    }
    if x0 > x1 {
        (x0, y0, x1, y1) = (0.0, 0.0, 1.0, 1.0);
    }
    let margin = 0.5;
    let mut out = format!(
        "<svg id=\"map\" xmlns=\"http://www.w3.org/2000/svg\" viewBox=\"{:.3} {:.3} {:.3} {:.3}\" \
         preserveAspectRatio=\"xMidYMid meet\">{image}<g class=\"sides\">",
        x0 - margin,
        y0 - margin,
        x1 - x0 + 2.0 * margin,
        y1 - y0 + 2.0 * margin
    );
    for s in &map.sides {
        let (ax, ay) = svg_pt(s.start);
        let (bx, by) = svg_pt(s.end);
        let _ = write!(
            out,
            "<line class=\"side\" x1=\"{ax:.3}\" y1=\"{ay:.3}\" x2=\"{bx:.3}\" y2=\"{by:.3}\"/>"
        );
    }
    out.push_str("</g><polyline id=\"path\" class=\"path hidden\" points=\"");
    for &(x, y) in page.path {
        let _ = write!(out, "{x:.3},{:.3} ", -y);
    }
    out.push_str("\"/><g class=\"bands\">");
    for (i, (s, v)) in map.sections.iter().zip(sections).enumerate() {
        let Some(side) = map
            .sides
            .iter()
            .find(|x| x.shelf == s.shelf && x.side == s.side)
        else {
            continue;
        };
        let n = side.outward_normal() * BAND_OFFSET_M;
        let (ax, ay) = svg_pt(side.point_at(s.start_m) + n);
        let (bx, by) = svg_pt(side.point_at(s.end_m) + n);
        let _ = write!(
            out,
            "<line class=\"band\" data-section=\"{i}\" data-department=\"{}\" x1=\"{ax:.3}\" y1=\"{ay:.3}\" \
             x2=\"{bx:.3}\" y2=\"{by:.3}\" stroke=\"{}\" stroke-width=\"{BAND_M}\">\
             <title>{} — shelf {} side {}: {:.2} m</title></line>",
            esc(&s.department),
            v.color,
            esc(&v.department_name),
            s.shelf,
            s.side,
            s.length_m()
        );
    }
    out.push_str("</g></svg>");
    out
}

fn changes_table(run: &RunRow, prev: &RunRow, c: &Changes, map: &SemanticMap) -> String {
    let colors = color_indices(map);
    let mut out = format!(
        "<section id=\"changes\"><h2>Changes since run {} ({})</h2>\
         <p><a href=\"/api/v1/runs/{}/changes.csv\">CSV</a> · <a href=\"/api/v1/runs/{}/changes\">JSON</a></p>",
        esc(&prev.name),
        esc(&utc_time(prev.created_ms)),
        run.id,
        run.id
    );
    if c.changes.is_empty() {
        out.push_str(
            "<p class=\"empty\">No department changed beyond the tolerances.</p></section>",
        );
        return out;
    }
    out.push_str(
        "<table class=\"changes\"><thead><tr><th>Where</th><th>Department</th><th>Change</th>\
         <th>Before (m)</th><th>After (m)</th><th>Δ (m)</th><th>Shift (m)</th></tr></thead><tbody>",
    );
    for ch in &c.changes {
        let place = match (ch.shelf, ch.side) {
            (Some(shelf), Some(side)) => format!("shelf {shelf} side {side}"),
            _ => "whole store".to_string(),
        };
        let color = hex(department_color(
            colors.get(&ch.department).copied().unwrap_or(0),
        ));
        let _ = write!(
            out,
            "<tr class=\"{}\"><td>{}</td><td><span class=\"swatch\" style=\"background:{color}\"></span>{}</td>\
             <td>{}</td><td>{:.2}</td><td>{:.2}</td><td>{:+.2}</td><td>{}</td></tr>",
            ch.kind.as_str(),
            esc(&place),
            esc(&ch.department_name),
            ch.kind.as_str(),
            ch.before_m,
            ch.after_m,
            ch.delta_m(),
            ch.shift_m.map(|s| format!("{s:+.2}")).unwrap_or_default()
        );
    }
    out.push_str("</tbody></table></section>");
    out
}

/// `GET /runs/{id}`.
pub fn run_page(page: &RunPage<'_>) -> Result<String, serde_json::Error> {
    let map = page.map;
    let sections = section_views(map, page.products);
    let colors = color_indices(map);
    let mut html = head(&format!("{} — run {}", map.store, page.run.name));
    let _ = write!(
        html,
        "<header><a href=\"/\">← stores and runs</a><h1>{} · run {}</h1>\
         <p class=\"meta\">{} · robot {} · {} sections on {} shelf sides</p></header>",
        esc(&map.store),
        esc(&page.run.name),
        esc(&utc_time(page.run.created_ms)),
        esc(&page.run.robot),
        map.sections.len(),
        map.sides.len()
    );
    html.push_str(
        "<main class=\"run\"><div class=\"mapbox\"><div class=\"toolbar\">\
         <button id=\"zoom-in\" title=\"Zoom in\">+</button>\
         <button id=\"zoom-out\" title=\"Zoom out\">−</button>\
         <button id=\"zoom-reset\" title=\"Whole store\">⤢</button>",
    );
    if page.path.is_empty() {
        html.push_str("<span class=\"note\">no driven path recorded</span>");
    } else {
        html.push_str("<label><input type=\"checkbox\" id=\"toggle-path\"> driven path</label>");
    }
    if page.store_map.is_none() {
        html.push_str("<span class=\"note\">no store map: shelf sides only</span>");
    }
    html.push_str("</div>");
    html.push_str(&svg(page, &sections));
    html.push_str("</div><aside><section id=\"legend\"><h2>Departments</h2><ul>");
    for (id, len) in department_lengths(map) {
        let color = hex(department_color(colors.get(&id).copied().unwrap_or(0)));
        let _ = write!(
            html,
            "<li data-department=\"{}\"><span class=\"swatch\" style=\"background:{color}\"></span>\
             <span class=\"name\">{}</span> <span class=\"length\">{len:.2} m</span></li>",
            esc(&id),
            esc(map.department_name(&id))
        );
    }
    html.push_str(
        "</ul></section><section id=\"panel\" class=\"hidden\"></section>\
         <p id=\"hint\">Click a coloured section for its products. Wheel or buttons zoom, drag pans.</p>\
         </aside></main>",
    );
    if let Some((prev, changes)) = page.changes {
        html.push_str(&changes_table(page.run, prev, changes, map));
    }
    // `<` escaped so no string in the data can close the script element.
    let data = serde_json::to_string(&sections)?.replace('<', "\\u003c");
    let _ = write!(
        html,
        "<script type=\"application/json\" id=\"run-data\">{data}</script>\
         <script src=\"/viewer/viewer.js\"></script></body></html>"
    );
    Ok(html)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn text_is_escaped() {
        assert_eq!(
            esc("<a href=\"x\">&'</a>"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;&lt;/a&gt;"
        );
    }

    #[test]
    fn dates_are_civil_utc() {
        assert_eq!(utc_time(0), "1970-01-01 00:00 UTC");
        // 2024-02-29 12:34:56 UTC, a leap day.
        assert_eq!(utc_time(1_709_210_096_000), "2024-02-29 12:34 UTC");
        assert_eq!(utc_time(-1000), "1969-12-31 23:59 UTC");
    }

    #[test]
    fn job_progress_counts_done_of_all() {
        let v: Value =
            serde_json::json!({"recognize": {"pending": 2, "running": 1, "done": 7, "dead": 1}});
        let cell = jobs_cell(&v);
        assert!(cell.contains("recognize"), "{cell}");
        assert!(cell.contains("7/11"), "{cell}");
        assert!(cell.contains("1 failed"), "{cell}");
        assert!(jobs_cell(&Value::Null).is_empty());
    }
}
