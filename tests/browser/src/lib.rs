//! Real browsers for the viewer's tests: headless Chromium over the DevTools protocol and
//! headless Firefox over WebDriver BiDi, each behind the same [`Driver`] so one scenario runs in
//! both. Test support only: failures panic with what the browser said.
//!
//! The browsers are Debian's `chromium` and `firefox-esr`, which `.ci/test-deps` installs;
//! `CHROMIUM=path` and `FIREFOX=path` pick other binaries.

mod chromium;
mod firefox;

pub use chromium::Chromium;
pub use firefox::Firefox;

use serde_json::{json, Value};
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// How long a browser may take to answer, or a page to get where a test waits for it.
pub const WAIT: Duration = Duration::from_secs(20);
/// The viewport both browsers open with, CSS pixels at a device pixel ratio of 1.
pub const VIEWPORT: (u32, u32) = (1400, 900);

/// One browser page, driven with real input events.
pub trait Driver {
    /// Loads `url` and returns once the document has loaded.
    fn navigate(&mut self, url: &str);
    /// The JSON value of a JavaScript expression (promises awaited).
    fn eval(&mut self, expr: &str) -> Value;
    /// A left click at a viewport point.
    fn click_at(&mut self, x: f64, y: f64);
    /// A mouse wheel turn at a viewport point (negative `delta_y` scrolls up).
    fn wheel_at(&mut self, x: f64, y: f64, delta_y: f64);
    /// Presses the left button at `from`, moves in steps to `to` and releases there.
    fn drag(&mut self, from: (f64, f64), to: (f64, f64));
    /// The viewport as PNG bytes.
    fn screenshot_png(&mut self) -> Vec<u8>;

    /// Polls `expr` until it is true.
    fn wait_for(&mut self, what: &str, expr: &str) {
        let end = Instant::now() + WAIT;
        while self.eval(expr) != json!(true) {
            assert!(Instant::now() < end, "timed out waiting for {what}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// A click at the centre of the element `selector` finds.
    fn click(&mut self, selector: &str) {
        let at = self.eval(&format!(
            "(() => {{ const e = document.querySelector({sel}); if (!e) return null; \
             const r = e.getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; }})()",
            sel = serde_json::to_string(selector).unwrap_or_default()
        ));
        let x = at[0]
            .as_f64()
            .unwrap_or_else(|| panic!("no element {selector}"));
        let y = at[1].as_f64().unwrap_or_default();
        self.click_at(x, y);
    }
}

/// Steps of a drag from `from` to `to`, the end included.
fn drag_path(from: (f64, f64), to: (f64, f64)) -> impl Iterator<Item = (f64, f64)> {
    (1..=5).map(move |k| {
        let t = f64::from(k) / 5.0;
        (from.0 + (to.0 - from.0) * t, from.1 + (to.1 - from.1) * t)
    })
}

/// Where a test's screenshots go: `target/artifacts/` of the workspace.
pub fn artifacts_dir() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../target/artifacts");
    if let Err(e) = std::fs::create_dir_all(&dir) {
        panic!("cannot create {}: {e}", dir.display());
    }
    dir
}

/// Standard base64 (how both protocols carry screenshots).
pub fn base64_decode(s: &str) -> Vec<u8> {
    let value = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let mut out = Vec::with_capacity(s.len() * 3 / 4);
    let (mut acc, mut bits) = (0u32, 0);
    for c in s.bytes().filter(|c| *c != b'=') {
        acc = (acc << 6) | u32::from(value(c));
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
        }
    }
    out
}

/// The first of `names` on PATH, or `$var`'s binary.
fn find_browser(var: &str, names: &[&str], install: &str) -> PathBuf {
    if let Some(p) = std::env::var_os(var) {
        let p = PathBuf::from(p);
        assert!(
            p.is_file(),
            "{var}={} is not a file: run .ci/test-deps to install {install}",
            p.display()
        );
        return p;
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    for dir in std::env::split_paths(&path) {
        for name in names {
            let p = dir.join(name);
            if p.is_file() {
                return p;
            }
        }
    }
    panic!(
        "{} is not installed: run .ci/test-deps (it installs {install}) or set {var} to the \
         browser's path",
        names[0]
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_decodes() {
        assert_eq!(base64_decode("aGVsbG8gd29ybGQ="), b"hello world");
        assert_eq!(base64_decode("YWJj"), b"abc");
    }

    #[test]
    fn a_drag_ends_where_it_was_told() {
        let p: Vec<_> = drag_path((0.0, 0.0), (10.0, 5.0)).collect();
        assert_eq!(p.len(), 5);
        assert_eq!(p[0], (2.0, 1.0));
        assert_eq!(p[4], (10.0, 5.0));
    }
}
