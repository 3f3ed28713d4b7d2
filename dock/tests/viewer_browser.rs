//! The viewer in a real browser: headless Chromium (Debian's `chromium`, installed by
//! `.ci/test-deps`) driven over the DevTools protocol loads a processed run's page from an
//! in-process dock, and the test checks the legend, clicks a section, waits for its products and
//! a crop image, toggles the driven path, zooms, and saves a screenshot to
//! `target/artifacts/viewer.png`.
//!
//! The protocol runs over `--remote-debugging-pipe`: NUL-terminated JSON messages on the
//! browser's file descriptors 3 (commands in) and 4 (answers and events out), so no WebSocket
//! client is needed.

mod common;
mod viewer_fixture;

use std::io::{Read, Write};
use std::os::fd::{AsRawFd, OwnedFd};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::time::{Duration, Instant};

use common::*;
use dock::jobs::Registry;
use serde_json::{json, Value};
use viewer_fixture::*;

const WAIT: Duration = Duration::from_secs(20);

fn find_chromium() -> PathBuf {
    if let Some(p) = std::env::var_os("CHROMIUM") {
        let p = PathBuf::from(p);
        assert!(
            p.is_file(),
            "CHROMIUM={} is not a file: run .ci/test-deps to install Debian's chromium",
            p.display()
        );
        return p;
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    for dir in std::env::split_paths(&path) {
        for name in ["chromium", "chromium-browser"] {
            let p = dir.join(name);
            if p.is_file() {
                return p;
            }
        }
    }
    panic!(
        "chromium is not installed: run .ci/test-deps (it installs Debian's chromium) \
         or set CHROMIUM to the browser's path"
    );
}

/// A headless Chromium and its DevTools pipe.
struct Browser {
    child: Child,
    to_browser: std::fs::File,
    messages: Receiver<Value>,
    next_id: u64,
    _profile: tempfile::TempDir,
}

impl Browser {
    fn launch() -> Browser {
        let exe = find_chromium();
        let profile = tempfile::tempdir().unwrap();
        let (cmd_read, cmd_write) = std::io::pipe().unwrap();
        let (out_read, out_write) = std::io::pipe().unwrap();
        let (cmd_read, out_write): (OwnedFd, OwnedFd) = (cmd_read.into(), out_write.into());
        let (r, w) = (cmd_read.as_raw_fd(), out_write.as_raw_fd());
        let mut cmd = Command::new(&exe);
        cmd.args([
            "--headless",
            "--remote-debugging-pipe",
            // Root in a container has no user namespace for the sandbox.
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--no-default-browser-check",
            "--hide-scrollbars",
            "--window-size=1400,900",
        ])
        .arg(format!("--user-data-dir={}", profile.path().display()))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null());
        // SAFETY: between fork and exec only dup2, which is async-signal-safe, runs; it gives
        // the browser the pipe ends as the descriptors --remote-debugging-pipe expects.
        unsafe {
            cmd.pre_exec(move || {
                if libc::dup2(r, 3) < 0 || libc::dup2(w, 4) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = cmd
            .spawn()
            .unwrap_or_else(|e| panic!("starting {}: {e}", exe.display()));
        drop(cmd_read);
        drop(out_write);
        let (tx, messages) = mpsc::channel();
        let mut out_read = out_read;
        std::thread::spawn(move || {
            let mut buf = Vec::new();
            let mut chunk = [0u8; 64 * 1024];
            loop {
                let n = match out_read.read(&mut chunk) {
                    Ok(0) | Err(_) => return,
                    Ok(n) => n,
                };
                buf.extend_from_slice(&chunk[..n]);
                while let Some(end) = buf.iter().position(|&b| b == 0) {
                    let msg: Vec<u8> = buf.drain(..=end).collect();
                    if let Ok(v) = serde_json::from_slice::<Value>(&msg[..msg.len() - 1]) {
                        if tx.send(v).is_err() {
                            return;
                        }
                    }
                }
            }
        });
        Browser {
            child,
            to_browser: std::fs::File::from(OwnedFd::from(cmd_write)),
            messages,
            next_id: 1,
            _profile: profile,
        }
    }

    /// Sends a command (to a page session when given) and waits for its answer.
    fn call(&mut self, session: Option<&str>, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let mut msg = json!({"id": id, "method": method, "params": params});
        if let Some(s) = session {
            msg["sessionId"] = json!(s);
        }
        let mut bytes = serde_json::to_vec(&msg).unwrap();
        bytes.push(0);
        self.to_browser.write_all(&bytes).unwrap();
        let end = Instant::now() + WAIT;
        loop {
            let left = end.saturating_duration_since(Instant::now());
            let v = self
                .messages
                .recv_timeout(left)
                .unwrap_or_else(|_| panic!("no answer to {method} from chromium"));
            if v["id"] == json!(id) {
                if let Some(e) = v.get("error") {
                    panic!("{method}: {e}");
                }
                return v["result"].clone();
            }
        }
    }
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A page of the browser.
struct Page<'a> {
    browser: &'a mut Browser,
    session: String,
}

impl Page<'_> {
    fn call(&mut self, method: &str, params: Value) -> Value {
        let s = self.session.clone();
        self.browser.call(Some(&s), method, params)
    }

    /// Evaluates a JavaScript expression and returns its JSON value.
    fn eval(&mut self, expr: &str) -> Value {
        let r = self.call(
            "Runtime.evaluate",
            json!({"expression": expr, "returnByValue": true, "awaitPromise": true}),
        );
        if let Some(e) = r.get("exceptionDetails") {
            panic!("{expr}: {e}");
        }
        r["result"]["value"].clone()
    }

    /// Polls `expr` until it is true.
    fn wait_for(&mut self, what: &str, expr: &str) {
        let end = Instant::now() + WAIT;
        while self.eval(expr) != json!(true) {
            assert!(Instant::now() < end, "timed out waiting for {what}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// A real mouse click at the centre of the element `selector` finds.
    fn click(&mut self, selector: &str) {
        let at = self.eval(&format!(
            "(() => {{ const e = document.querySelector({sel}); if (!e) return null; \
             const r = e.getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; }})()",
            sel = serde_json::to_string(selector).unwrap()
        ));
        let (x, y) = (
            at[0]
                .as_f64()
                .unwrap_or_else(|| panic!("no element {selector}")),
            at[1].as_f64().unwrap(),
        );
        self.call(
            "Input.dispatchMouseEvent",
            json!({"type": "mouseMoved", "x": x, "y": y}),
        );
        for kind in ["mousePressed", "mouseReleased"] {
            self.call(
                "Input.dispatchMouseEvent",
                json!({"type": kind, "x": x, "y": y, "button": "left", "clickCount": 1}),
            );
        }
    }
}

impl Page<'_> {
    /// Presses the left button at `from`, moves in steps to `to` and releases there.
    fn drag(&mut self, from: (f64, f64), to: (f64, f64)) {
        let ev = |kind: &str, (x, y): (f64, f64)| json!({"type": kind, "x": x, "y": y, "button": "left", "buttons": 1, "clickCount": 1});
        self.call("Input.dispatchMouseEvent", ev("mousePressed", from));
        for k in 1..=5 {
            let t = f64::from(k) / 5.0;
            let p = (from.0 + (to.0 - from.0) * t, from.1 + (to.1 - from.1) * t);
            self.call("Input.dispatchMouseEvent", ev("mouseMoved", p));
        }
        self.call("Input.dispatchMouseEvent", ev("mouseReleased", to));
    }
}

/// Standard base64 (the screenshot's encoding).
fn base64_decode(s: &str) -> Vec<u8> {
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

#[test]
fn base64_decodes() {
    assert_eq!(base64_decode("aGVsbG8gd29ybGQ="), b"hello world");
    assert_eq!(base64_decode("YWJj"), b"abc");
}

#[test]
fn the_viewer_works_in_headless_chromium() {
    let started = Instant::now();
    let fx = build();
    let dock = TestDock::start(config(fx.data()), Registry::new());
    let mut browser = Browser::launch();
    let target = browser.call(None, "Target.createTarget", json!({"url": "about:blank"}));
    let attached = browser.call(
        None,
        "Target.attachToTarget",
        json!({"targetId": target["targetId"], "flatten": true}),
    );
    let session = attached["sessionId"].as_str().unwrap().to_string();
    let mut page = Page {
        browser: &mut browser,
        session,
    };
    page.call("Page.enable", json!({}));
    page.call("Runtime.enable", json!({}));
    page.call(
        "Emulation.setDeviceMetricsOverride",
        json!({"width": 1400, "height": 900, "deviceScaleFactor": 1, "mobile": false}),
    );
    let url = format!("{}/runs/{}", dock.url(), fx.runs[1]);
    let t = Instant::now();
    page.call("Page.navigate", json!({"url": url}));
    page.wait_for(
        "the page to load",
        "document.readyState === 'complete' && document.querySelector('#map') !== null",
    );
    let loaded = t.elapsed();
    let nav_ms = page.eval(
        "(() => { const n = performance.getEntriesByType('navigation')[0]; \
         return n ? n.loadEventEnd - n.startTime : null; })()",
    );
    eprintln!("page load: {loaded:?} to readyState complete; navigation timing {nav_ms} ms");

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
    page.call(
        "Input.dispatchMouseEvent",
        json!({"type": "mouseWheel", "x": 500, "y": 450, "deltaX": 0, "deltaY": -120}),
    );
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
        json!(fx_changes(&fx))
    );

    let shot = page.call("Page.captureScreenshot", json!({"format": "png"}));
    let png = base64_decode(shot["data"].as_str().unwrap());
    let img = image::load_from_memory(&png).unwrap();
    assert_eq!((img.width(), img.height()), (1400, 900));
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/artifacts");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("viewer.png"), &png).unwrap();
    eprintln!(
        "screenshot {} ({} bytes); test took {:?}",
        dir.join("viewer.png").display(),
        png.len(),
        started.elapsed()
    );
}

fn fx_changes(fx: &Fixture) -> usize {
    semantic::changes::compare(
        &fx.maps[0],
        &fx.maps[1],
        &semantic::changes::ChangeTolerances::default(),
    )
    .unwrap()
    .changes
    .len()
}
