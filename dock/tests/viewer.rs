//! The web viewer over plain HTTP (no browser): the runs list, a run's map page, frame crops,
//! the store map image and the run-to-run changes, on a processed store built by the dock's
//! own code.

mod common;
mod viewer_fixture;

use std::time::Instant;

use common::*;
use dock::jobs::Registry;
use serde_json::Value;
use viewer_fixture::*;

/// Status, content type and body of a GET.
fn get(url: &str) -> (u16, String, Vec<u8>) {
    let mut resp = agent().get(url).call().unwrap();
    let ct = resp
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default()
        .to_string();
    let body = resp.body_mut().read_to_vec().unwrap();
    (resp.status().as_u16(), ct, body)
}

fn text(url: &str) -> (u16, String) {
    let (status, _, body) = get(url);
    (status, String::from_utf8(body).unwrap())
}

fn error_of(body: &[u8]) -> String {
    let v: Value = serde_json::from_slice(body).unwrap();
    v["error"].as_str().unwrap().to_string()
}

#[test]
fn the_runs_list_shows_each_store_with_its_processed_runs() {
    let fx = build();
    let dock = TestDock::start(config(fx.data()), Registry::new());
    let (status, html) = text(&format!("{}/", dock.url()));
    assert_eq!(status, 200);
    assert!(html.contains(&format!("<h2>{STORE}</h2>")), "{html}");
    for (id, name) in fx.runs.iter().zip(["day-1", "day-2"]) {
        assert!(
            html.contains(&format!("<a href=\"/runs/{id}\">{name}</a>")),
            "{html}"
        );
    }
    assert_eq!(html.matches("<td class=\"status processed\">").count(), 2);
    assert!(html.contains("robot-1"));
    // Newest first.
    let (a, b) = (
        html.find(&format!("/runs/{}\"", fx.runs[1])).unwrap(),
        html.find(&format!("/runs/{}\"", fx.runs[0])).unwrap(),
    );
    assert!(a < b);
}

#[test]
fn a_run_page_has_the_legend_the_bands_the_path_and_the_changes() {
    let fx = build();
    let dock = TestDock::start(config(fx.data()), Registry::new());
    let url = format!("{}/runs/{}", dock.url(), fx.runs[1]);
    let t = Instant::now();
    let (status, html) = text(&url);
    eprintln!("run page: {} bytes in {:?}", html.len(), t.elapsed());
    assert_eq!(status, 200);
    let map = &fx.maps[1];
    for (id, len) in lengths(map) {
        let name = DEPARTMENTS.iter().find(|d| d.0 == id).unwrap().1;
        let item =
            format!("<li data-department=\"{id}\"><span class=\"swatch\" style=\"background:");
        let at = html
            .find(&item)
            .unwrap_or_else(|| panic!("{id} not in legend"));
        let line = &html[at..at + html[at..].find("</li>").unwrap()];
        assert!(line.contains(&esc_amp(name)), "{line}");
        assert!(line.contains(&format!("{len:.2} m")), "{line}");
    }
    assert_eq!(
        html.matches("<line class=\"band\"").count(),
        map.sections.len()
    );
    assert_eq!(
        html.matches("<line class=\"side\"").count(),
        map.sides.len()
    );
    assert!(html.contains(&format!("/api/v1/runs/{}/store_map.png", fx.runs[1])));
    // The path has one point per posed frame.
    let points = html.split("points=\"").nth(1).unwrap();
    let points = &points[..points.find('"').unwrap()];
    assert_eq!(points.split_whitespace().count(), 24);
    assert!(html.contains("id=\"toggle-path\""));
    assert!(html.contains("<section id=\"changes\">"));
    assert!(html.contains("<tr class=\"grew\">"));
    // The panel's data names products from the store's catalog and links crops of the frames.
    let data = html.split("id=\"run-data\">").nth(1).unwrap();
    let data: Value = serde_json::from_str(&data[..data.find("</script>").unwrap()]).unwrap();
    let first = &data[0];
    assert_eq!(first["department"], "soda");
    assert_eq!(first["products"].as_array().unwrap().len(), 8);
    assert_eq!(first["products"][0]["name"], "Soda & Water item 0");
    assert_eq!(
        first["products"][0]["alternatives"][0]["name"],
        "Soda & Water item 1"
    );
    let crop = first["products"][0]["crops"][0].as_str().unwrap();
    assert_eq!(
        crop,
        format!("/api/v1/frames/{}/crop?x=8&y=6&w=30&h=28", fx.frames[1][0])
    );

    // The earlier run has nothing to compare with.
    let (status, html) = text(&format!("{}/runs/{}", dock.url(), fx.runs[0]));
    assert_eq!(status, 200);
    assert!(!html.contains("<section id=\"changes\">"));
    // Assets are served from the dock itself.
    let (status, ct, js) = get(&format!("{}/viewer/viewer.js", dock.url()));
    assert_eq!(
        (status, ct.as_str()),
        (200, "text/javascript; charset=utf-8")
    );
    assert!(String::from_utf8(js).unwrap().contains("run-data"));
    assert_eq!(get(&format!("{}/viewer/viewer.css", dock.url())).0, 200);
}

fn esc_amp(s: &str) -> String {
    s.replace('&', "&amp;")
}

#[test]
fn unknown_and_unprocessed_runs_are_clear_errors() {
    let fx = build();
    unprocess(fx.data(), fx.runs[0]);
    let dock = TestDock::start(config(fx.data()), Registry::new());
    for (path, code, err) in [
        (format!("/runs/{}", fx.runs[0]), 404, "not_found"),
        ("/runs/999".to_string(), 404, "not_found"),
        ("/runs/abc".to_string(), 400, "bad_request"),
        (
            format!("/api/v1/runs/{}/changes", fx.runs[0]),
            404,
            "not_found",
        ),
        // Without the first run's map the second has nothing to compare with.
        (
            format!("/api/v1/runs/{}/changes", fx.runs[1]),
            404,
            "not_found",
        ),
        (
            format!("/api/v1/runs/{}/changes.csv", fx.runs[1]),
            404,
            "not_found",
        ),
        ("/api/v1/runs/0/changes".to_string(), 400, "bad_request"),
    ] {
        let (status, _, body) = get(&format!("{}{path}", dock.url()));
        assert_eq!(status, code, "{path}");
        assert_eq!(error_of(&body), err, "{path}");
    }
    let (status, html) = text(&format!("{}/runs/{}", dock.url(), fx.runs[1]));
    assert_eq!(status, 200);
    assert!(!html.contains("<section id=\"changes\">"));
    let (_, html) = text(&format!("{}/", dock.url()));
    assert_eq!(html.matches("<td class=\"status processed\">").count(), 1);
}

#[test]
fn crops_are_jpegs_clamped_to_the_frame_and_bad_params_are_400() {
    let fx = build();
    let dock = TestDock::start(config(fx.data()), Registry::new());
    let frame = fx.frames[0][3];
    let base = format!("{}/api/v1/frames/{frame}/crop", dock.url());
    let (status, ct, body) = get(&format!("{base}?x=8&y=6&w=30&h=28"));
    assert_eq!((status, ct.as_str()), (200, "image/jpeg"));
    let img = image::load_from_memory(&body).unwrap();
    assert_eq!((img.width(), img.height()), (30, 28));
    let (status, _, body) = get(&format!("{base}?x=50.5&y=-10&w=100&h=20"));
    assert_eq!(status, 200);
    let img = image::load_from_memory(&body).unwrap();
    assert_eq!((img.width(), img.height()), (FRAME_W - 50, 10));
    for q in [
        "",
        "?x=1&y=1&w=5",
        "?x=1&y=1&w=5&h=zero",
        "?x=1&y=1&w=0&h=5",
        "?x=1&y=1&w=5&h=-2",
        "?x=64&y=0&w=5&h=5",
        "?x=inf&y=0&w=5&h=5",
    ] {
        let (status, ct, body) = get(&format!("{base}{q}"));
        assert_eq!(status, 400, "{q}");
        assert_eq!(ct, "application/json", "{q}");
        assert_eq!(error_of(&body), "bad_request", "{q}");
    }
    let (status, _, body) = get(&format!(
        "{}/api/v1/frames/99999/crop?x=0&y=0&w=5&h=5",
        dock.url()
    ));
    assert_eq!((status, error_of(&body).as_str()), (404, "not_found"));
    let (status, _, _) = get(&format!(
        "{}/api/v1/frames/x/crop?x=0&y=0&w=5&h=5",
        dock.url()
    ));
    assert_eq!(status, 400);
}

#[test]
fn the_store_map_is_served_as_a_png_of_the_grid() {
    let fx = build();
    let dock = TestDock::start(config(fx.data()), Registry::new());
    let (status, ct, body) = get(&format!(
        "{}/api/v1/runs/{}/store_map.png",
        dock.url(),
        fx.runs[0]
    ));
    assert_eq!((status, ct.as_str()), (200, "image/png"));
    let img = image::load_from_memory(&body).unwrap().to_luma8();
    assert_eq!(img.dimensions(), (200, 140));
    // Shelf 0 spans y 2.0–2.6 m: image rows from the top are 140 - y/0.05.
    assert!(img.get_pixel(100, 140 - 46).0[0] < 100);
    assert!(img.get_pixel(100, 140 - 30).0[0] > 200);
    std::fs::remove_file(fx.data().join("stores").join(STORE).join("map.yaml")).unwrap();
    let (status, _, _) = get(&format!(
        "{}/api/v1/runs/{}/store_map.png",
        dock.url(),
        fx.runs[0]
    ));
    assert_eq!(status, 404);
    // Without the map the page still draws the sides.
    let (status, html) = text(&format!("{}/runs/{}", dock.url(), fx.runs[0]));
    assert_eq!(status, 200);
    assert!(!html.contains("store_map.png"));
    assert!(html.contains("no store map"));
}

#[test]
fn changes_against_the_previous_run_as_json_and_csv() {
    let fx = build();
    let dock = TestDock::start(config(fx.data()), Registry::new());
    let (status, _, body) = get(&format!(
        "{}/api/v1/runs/{}/changes",
        dock.url(),
        fx.runs[1]
    ));
    assert_eq!(status, 200);
    let v: Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(v["run_id"], fx.runs[1]);
    assert_eq!(v["previous_run_id"], fx.runs[0]);
    assert_eq!(v["store"], STORE);
    assert_eq!(
        (v["before_run"].as_str(), v["after_run"].as_str()),
        (Some("day-1"), Some("day-2"))
    );
    let changes = v["changes"].as_array().unwrap();
    let find = |shelf: Option<u64>, side: Option<u64>, dept: &str| {
        changes
            .iter()
            .find(|c| {
                c["shelf"].as_u64() == shelf
                    && c["side"].as_u64() == side
                    && c["department"] == dept
            })
            .map(|c| c["kind"].as_str().unwrap().to_string())
    };
    assert_eq!(find(Some(0), Some(0), "soda").as_deref(), Some("grew"));
    assert_eq!(find(Some(0), Some(0), "snacks").as_deref(), Some("shrank"));
    assert_eq!(find(Some(0), Some(2), "medicine").as_deref(), Some("moved"));
    assert_eq!(
        find(Some(1), Some(0), "cleaning").as_deref(),
        Some("disappeared")
    );
    assert_eq!(
        find(Some(1), Some(2), "cleaning").as_deref(),
        Some("appeared")
    );
    assert_eq!(find(None, None, "soda").as_deref(), Some("grew"));
    // Cleaning kept its 4 m but changed sides.
    assert_eq!(find(None, None, "cleaning").as_deref(), Some("moved"));

    let (status, ct, body) = get(&format!(
        "{}/api/v1/runs/{}/changes.csv",
        dock.url(),
        fx.runs[1]
    ));
    assert_eq!((status, ct.as_str()), (200, "text/csv; charset=utf-8"));
    let csv = String::from_utf8(body).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert!(lines[0].starts_with("store,before_run,after_run,shelf,side,department,kind"));
    assert_eq!(lines.len(), changes.len() + 1);
    assert!(lines.contains(&"corner-shop,day-1,day-2,0,0,soda,grew,3.000,4.000,1.000,0.500"));
}
