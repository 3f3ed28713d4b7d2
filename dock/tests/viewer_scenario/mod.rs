//! What the real-browser tests do with the viewer, whatever the browser: load a processed run's
//! page, check the legend against the run's semantic map, click a section and wait for its
//! products and a crop image, toggle the driven path, zoom with the button and the wheel, pan
//! by dragging, check the changes table, and save a screenshot under `target/artifacts/`.
//! Each browser test runs it through its browser's [`Driver`].

use std::time::Instant;

use browser_driver::{artifacts_dir, Driver, VIEWPORT};
use serde_json::json;

use crate::viewer_fixture::{lengths, Fixture, DEPARTMENTS};

fn changes_of(fx: &Fixture) -> usize {
    semantic::changes::compare(
        &fx.maps[0],
        &fx.maps[1],
        &semantic::changes::ChangeTolerances::default(),
    )
    .unwrap()
    .changes
    .len()
}

/// Runs the scenario on the fixture's second run at `dock_url`; the screenshot goes to
/// `target/artifacts/<shot>`.
pub fn exercise(page: &mut impl Driver, fx: &Fixture, dock_url: &str, shot: &str) {
    let url = format!("{dock_url}/runs/{}", fx.runs[1]);
    let t = Instant::now();
    page.navigate(&url);
    page.wait_for(
        "the page to load",
        "document.readyState === 'complete' && document.querySelector('#map') !== null",
    );
    let nav_ms = page.eval(
        "(() => { const n = performance.getEntriesByType('navigation')[0]; \
         return n ? n.loadEventEnd - n.startTime : null; })()",
    );
    eprintln!(
        "page load: {:?} to readyState complete; navigation timing {nav_ms} ms",
        t.elapsed()
    );

    // Every department of the run is in the legend with its total length.
    let legend = page.eval(
        "[...document.querySelectorAll('#legend li')].map(li => \
         [li.dataset.department, li.querySelector('.name').textContent, \
          li.querySelector('.length').textContent])",
    );
    let legend = legend.as_array().unwrap();
    let expected = lengths(&fx.maps[1]);
    assert_eq!(legend.len(), expected.len(), "{legend:?}");
    for (id, len) in &expected {
        let name = DEPARTMENTS.iter().find(|d| d.0 == id).unwrap().1;
        let row = legend
            .iter()
            .find(|r| r[0] == json!(id))
            .unwrap_or_else(|| panic!("{id} missing from the legend"));
        assert_eq!(row[1], json!(name));
        assert_eq!(row[2], json!(format!("{len:.2} m")));
    }
    assert_eq!(
        page.eval("document.querySelectorAll('.band').length"),
        json!(fx.maps[1].sections.len())
    );
    // The store map image under the overlay loaded.
    page.wait_for(
        "the store map",
        "(() => { const i = new Image(); i.src = document.querySelector('.store-map').getAttribute('href'); \
         return i.decode().then(() => i.naturalWidth === 200, () => false); })()",
    );

    // Click the medicine section of shelf 0 side 2 (the fourth section) for its products.
    let k = fx.maps[1]
        .sections
        .iter()
        .position(|s| s.department == "medicine")
        .unwrap();
    let products = fx.maps[1]
        .objects
        .iter()
        .filter(|o| o.department == "medicine" && o.shelf == 0 && o.side == 2)
        .count();
    assert!(products > 0);
    page.click(&format!(".band[data-section=\"{k}\"]"));
    page.wait_for(
        "the section panel",
        &format!("document.querySelectorAll('#products .product').length === {products}"),
    );
    let title = page.eval("document.querySelector('#panel .title').textContent");
    assert_eq!(title, json!("Medicine"));
    let extent = page.eval("document.querySelector('#panel .extent').textContent");
    assert!(
        extent.as_str().unwrap().contains("length 4.00 m"),
        "{extent}"
    );
    let first = page.eval("document.querySelector('#products .product .name').textContent");
    assert!(
        first.as_str().unwrap().starts_with("Medicine item"),
        "{first}"
    );
    page.wait_for(
        "a crop image",
        "[...document.querySelectorAll('#panel img.crop')].some(i => i.complete && i.naturalWidth > 0)",
    );

    // The driven path is hidden until toggled, and hidden again.
    let shown = "getComputedStyle(document.getElementById('path')).display !== 'none'";
    assert_eq!(page.eval(shown), json!(false));
    page.click("#toggle-path");
    page.wait_for("the path to show", shown);
    page.click("#toggle-path");
    page.wait_for("the path to hide", &format!("!({shown})"));
    page.click("#toggle-path");
    page.wait_for("the path to show again", shown);

    // Zoom in with the button: the viewBox narrows.
    let width = "document.getElementById('map').viewBox.baseVal.width";
    let before = page.eval(width).as_f64().unwrap();
    page.click("#zoom-in");
    page.wait_for("zoom", &format!("{width} < {before} * 0.9"));
    page.click("#zoom-reset");
    page.wait_for("reset", &format!("Math.abs({width} - {before}) < 1e-6"));
    // The wheel zooms about the pointer; a drag pans without selecting anything.
    page.wheel_at(500.0, 450.0, -120.0);
    page.wait_for("wheel zoom", &format!("{width} < {before} * 0.9"));
    page.click("#zoom-reset");
    let x = "document.getElementById('map').viewBox.baseVal.x";
    let x0 = page.eval(x).as_f64().unwrap();
    page.drag((500.0, 450.0), (650.0, 450.0));
    page.wait_for("pan", &format!("{x} < {x0} - 0.5"));
    assert_eq!(
        page.eval("document.querySelector('#panel').dataset.section"),
        json!(k.to_string()),
        "a drag must not change the selected section"
    );

    // The changes since the first run are listed.
    assert_eq!(
        page.eval("document.querySelectorAll('#changes tbody tr').length"),
        json!(changes_of(fx))
    );

    let png = page.screenshot_png();
    let img = image::load_from_memory(&png).unwrap();
    assert_eq!((img.width(), img.height()), VIEWPORT);
    let dir = artifacts_dir();
    std::fs::write(dir.join(shot), &png).unwrap();
    eprintln!(
        "screenshot {} ({} bytes)",
        dir.join(shot).display(),
        png.len()
    );
}
