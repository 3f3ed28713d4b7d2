//! The viewer in headless Firefox (Debian's `firefox-esr`, installed by `.ci/test-deps`),
//! driven over WebDriver BiDi: the same scenario as the Chromium test (`viewer_scenario`); the
//! screenshot is `target/artifacts/viewer-firefox.png`.

mod common;
mod viewer_fixture;
mod viewer_scenario;

use std::time::Instant;

use browser_driver::Firefox;
use common::*;
use dock::jobs::Registry;
use viewer_fixture::*;
use viewer_scenario::*;

#[test]
fn the_viewer_works_in_headless_firefox() {
    let started = Instant::now();
    let fx = build();
    let dock = TestDock::start(config(fx.data()), Registry::new());
    let mut page = Firefox::launch();
    exercise(&mut page, &fx, &dock.url(), "viewer-firefox.png");
    eprintln!("test took {:?}", started.elapsed());
}
