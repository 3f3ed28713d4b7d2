//! Headless Chromium over the DevTools protocol on `--remote-debugging-pipe`: NUL-terminated
//! JSON messages on the browser's descriptors 3 (commands in) and 4 (answers and events out),
//! so no WebSocket is needed.

use super::{base64_decode, drag_path, find_browser, Driver, VIEWPORT, WAIT};
use serde_json::{json, Value};
use std::io::{Read, Write};
use std::os::fd::{AsRawFd, OwnedFd};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{self, Receiver};
use std::time::Instant;

/// A headless Chromium with one page attached.
pub struct Chromium {
    child: Child,
    to_browser: std::fs::File,
    messages: Receiver<Value>,
    next_id: u64,
    session: String,
    _profile: tempfile::TempDir,
}

impl Chromium {
    /// Starts the browser with a fresh profile and opens a blank page of [`VIEWPORT`].
    pub fn launch() -> Chromium {
        let exe = find_browser(
            "CHROMIUM",
            &["chromium", "chromium-browser"],
            "Debian's chromium",
        );
        let profile = tempfile::tempdir().unwrap_or_else(|e| panic!("profile: {e}"));
        let pipe = || std::io::pipe().unwrap_or_else(|e| panic!("pipe: {e}"));
        let (cmd_read, cmd_write) = pipe();
        let (out_read, out_write) = pipe();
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
        ])
        .arg(format!("--window-size={},{}", VIEWPORT.0, VIEWPORT.1))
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
        let mut c = Chromium {
            child,
            to_browser: std::fs::File::from(OwnedFd::from(cmd_write)),
            messages,
            next_id: 1,
            session: String::new(),
            _profile: profile,
        };
        let target = c.call(None, "Target.createTarget", json!({"url": "about:blank"}));
        let attached = c.call(
            None,
            "Target.attachToTarget",
            json!({"targetId": target["targetId"], "flatten": true}),
        );
        c.session = attached["sessionId"]
            .as_str()
            .unwrap_or_default()
            .to_string();
        c.page("Page.enable", json!({}));
        c.page("Runtime.enable", json!({}));
        c.page(
            "Emulation.setDeviceMetricsOverride",
            json!({"width": VIEWPORT.0, "height": VIEWPORT.1, "deviceScaleFactor": 1, "mobile": false}),
        );
        c
    }

    /// Sends a command (to a page session when given) and waits for its answer.
    fn call(&mut self, session: Option<&str>, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let mut msg = json!({"id": id, "method": method, "params": params});
        if let Some(s) = session {
            msg["sessionId"] = json!(s);
        }
        let mut bytes = msg.to_string().into_bytes();
        bytes.push(0);
        self.to_browser
            .write_all(&bytes)
            .unwrap_or_else(|e| panic!("{method}: {e}"));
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

    /// A command to the page.
    pub fn page(&mut self, method: &str, params: Value) -> Value {
        let s = self.session.clone();
        self.call(Some(&s), method, params)
    }

    fn mouse(&mut self, kind: &str, (x, y): (f64, f64), buttons: u32) {
        self.page(
            "Input.dispatchMouseEvent",
            json!({"type": kind, "x": x, "y": y, "button": "left", "buttons": buttons, "clickCount": 1}),
        );
    }
}

impl Drop for Chromium {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Driver for Chromium {
    fn navigate(&mut self, url: &str) {
        self.page("Page.navigate", json!({"url": url}));
    }

    fn eval(&mut self, expr: &str) -> Value {
        let r = self.page(
            "Runtime.evaluate",
            json!({"expression": expr, "returnByValue": true, "awaitPromise": true}),
        );
        if let Some(e) = r.get("exceptionDetails") {
            panic!("{expr}: {e}");
        }
        r["result"]["value"].clone()
    }

    fn click_at(&mut self, x: f64, y: f64) {
        self.page(
            "Input.dispatchMouseEvent",
            json!({"type": "mouseMoved", "x": x, "y": y}),
        );
        self.mouse("mousePressed", (x, y), 1);
        self.mouse("mouseReleased", (x, y), 0);
    }

    fn wheel_at(&mut self, x: f64, y: f64, delta_y: f64) {
        self.page(
            "Input.dispatchMouseEvent",
            json!({"type": "mouseWheel", "x": x, "y": y, "deltaX": 0, "deltaY": delta_y}),
        );
    }

    fn drag(&mut self, from: (f64, f64), to: (f64, f64)) {
        self.mouse("mousePressed", from, 1);
        for p in drag_path(from, to) {
            self.mouse("mouseMoved", p, 1);
        }
        self.mouse("mouseReleased", to, 0);
    }

    fn screenshot_png(&mut self) -> Vec<u8> {
        let shot = self.page("Page.captureScreenshot", json!({"format": "png"}));
        base64_decode(shot["data"].as_str().unwrap_or_default())
    }
}
