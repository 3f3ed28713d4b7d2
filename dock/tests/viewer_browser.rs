//! The viewer in headless Chromium (Debian's `chromium`, installed by `.ci/test-deps`), driven
//! over the DevTools protocol: the scenario of `viewer_scenario` on a processed run's page from
//! an in-process dock; the screenshot is `target/artifacts/viewer.png`.

mod common;
mod viewer_fixture;
mod viewer_scenario;

use std::time::Instant;

use browser_driver::Chromium;
use common::*;
use dock::jobs::Registry;
use viewer_fixture::*;
use viewer_scenario::*;

#[test]
fn the_viewer_works_in_headless_chromium() {
    let started = Instant::now();
    let fx = build();
    let dock = TestDock::start(config(fx.data()), Registry::new());
    let mut page = Chromium::launch();
    exercise(&mut page, &fx, &dock.url(), "viewer.png");
    eprintln!("test took {:?}", started.elapsed());
}
