//! The viewer in Firefox: headless Firefox (Debian's `firefox-esr`, installed by `.ci/test-deps`)
//! driven over WebDriver BiDi runs the same scenario as the Chromium test (`viewer_scenario`)
//! and saves `target/artifacts/viewer-firefox.png`.
//!
//! BiDi is Firefox's built-in remote protocol: `--remote-debugging-port=0` makes it print the
//! WebSocket it listens on, and commands are JSON messages `{id, method, params}` answered by
//! `{type: "success" | "error", id, …}`. No geckodriver is needed.

mod common;
mod viewer_fixture;
mod viewer_scenario;

use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Instant;

use common::*;
use dock::jobs::Registry;
use serde_json::{json, Value};
use tungstenite::{Message, WebSocket};
use viewer_fixture::*;
use viewer_scenario::*;

fn find_firefox() -> PathBuf {
    find_browser(
        "FIREFOX",
        &["firefox-esr", "firefox"],
        "Debian's firefox-esr",
    )
}

/// A headless Firefox, its BiDi session and one browsing context (tab).
struct Firefox {
    child: Child,
    socket: WebSocket<TcpStream>,
    next_id: u64,
    context: String,
    _profile: tempfile::TempDir,
}

impl Firefox {
    fn launch() -> Firefox {
        let exe = find_firefox();
        let profile = tempfile::tempdir().unwrap();
        let mut child = Command::new(&exe)
            .args(["--headless", "--no-remote", "--remote-debugging-port=0"])
            .arg("--profile")
            .arg(profile.path())
            .arg("about:blank")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("starting {}: {e}", exe.display()));
        // Firefox announces its WebSocket on stderr; the rest of stderr is drained (and kept
        // for a failure message) so the browser never blocks on a full pipe.
        let stderr = child.stderr.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { return };
                if let Some(at) = line.find("ws://") {
                    let _ = tx.send(Ok(line[at..].trim().to_string()));
                } else {
                    let _ = tx.send(Err(line));
                }
            }
        });
        let end = Instant::now() + WAIT;
        let mut said = Vec::new();
        let url = loop {
            let left = end.saturating_duration_since(Instant::now());
            match rx.recv_timeout(left) {
                Ok(Ok(url)) => break url,
                Ok(Err(line)) => said.push(line),
                Err(_) => panic!("firefox did not open WebDriver BiDi; it said: {said:#?}"),
            }
        };
        let addr = url
            .trim_start_matches("ws://")
            .split('/')
            .next()
            .unwrap()
            .to_string();
        let stream = TcpStream::connect(&addr).unwrap();
        stream.set_read_timeout(Some(WAIT)).unwrap();
        let (socket, _) = tungstenite::client(format!("ws://{addr}/session"), stream)
            .unwrap_or_else(|e| panic!("BiDi handshake with {addr}: {e}"));
        let mut ff = Firefox {
            child,
            socket,
            next_id: 1,
            context: String::new(),
            _profile: profile,
        };
        ff.call("session.new", json!({"capabilities": {}}));
        let tree = ff.call("browsingContext.getTree", json!({}));
        ff.context = tree["contexts"][0]["context"].as_str().unwrap().to_string();
        ff
    }

    /// Sends a command and waits for its answer (events in between are skipped).
    fn call(&mut self, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let msg = json!({"id": id, "method": method, "params": params});
        self.socket
            .send(Message::Text(msg.to_string().into()))
            .unwrap_or_else(|e| panic!("{method}: {e}"));
        let end = Instant::now() + WAIT;
        loop {
            assert!(Instant::now() < end, "no answer to {method} from firefox");
            let text = match self.socket.read() {
                Ok(Message::Text(t)) => t,
                Ok(_) => continue,
                Err(e) => panic!("{method}: {e}"),
            };
            let v: Value = serde_json::from_str(text.as_str()).unwrap();
            if v["id"] != json!(id) {
                continue;
            }
            if v["type"] == "error" {
                panic!("{method}: {} {}", v["error"], v["message"]);
            }
            return v["result"].clone();
        }
    }

    fn pointer(&mut self, actions: Value) {
        let context = self.context.clone();
        self.call(
            "input.performActions",
            json!({"context": context, "actions": [{
                "type": "pointer", "id": "mouse",
                "parameters": {"pointerType": "mouse"},
                "actions": actions,
            }]}),
        );
    }
}

impl Drop for Firefox {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Viewport coordinates as WebDriver takes them: whole CSS pixels.
fn px(v: f64) -> i64 {
    v.round() as i64
}

impl Driver for Firefox {
    fn navigate(&mut self, url: &str) {
        let context = self.context.clone();
        self.call(
            "browsingContext.navigate",
            json!({"context": context, "url": url, "wait": "complete"}),
        );
    }

    fn eval(&mut self, expr: &str) -> Value {
        // BiDi returns typed "remote values"; JSON text carries the plain value instead.
        let wrapped = format!(
            "Promise.resolve({expr}).then(v => JSON.stringify(v === undefined ? null : v))"
        );
        let context = self.context.clone();
        let r = self.call(
            "script.evaluate",
            json!({"expression": wrapped, "target": {"context": context}, "awaitPromise": true}),
        );
        if r["type"] != "success" {
            panic!("{expr}: {}", r["exceptionDetails"]);
        }
        serde_json::from_str(r["result"]["value"].as_str().unwrap()).unwrap()
    }

    fn click_at(&mut self, x: f64, y: f64) {
        self.pointer(json!([
            {"type": "pointerMove", "x": px(x), "y": px(y)},
            {"type": "pointerDown", "button": 0},
            {"type": "pointerUp", "button": 0},
        ]));
    }

    fn wheel_at(&mut self, x: f64, y: f64, delta_y: f64) {
        let context = self.context.clone();
        self.call(
            "input.performActions",
            json!({"context": context, "actions": [{
                "type": "wheel", "id": "wheel",
                "actions": [{"type": "scroll", "x": px(x), "y": px(y),
                             "deltaX": 0, "deltaY": px(delta_y)}],
            }]}),
        );
    }

    fn drag(&mut self, from: (f64, f64), to: (f64, f64)) {
        let mut actions = vec![
            json!({"type": "pointerMove", "x": px(from.0), "y": px(from.1)}),
            json!({"type": "pointerDown", "button": 0}),
        ];
        for k in 1..=5 {
            let t = f64::from(k) / 5.0;
            actions.push(json!({"type": "pointerMove",
                "x": px(from.0 + (to.0 - from.0) * t), "y": px(from.1 + (to.1 - from.1) * t)}));
        }
        actions.push(json!({"type": "pointerUp", "button": 0}));
        self.pointer(Value::Array(actions));
    }

    fn screenshot_png(&mut self) -> Vec<u8> {
        let context = self.context.clone();
        let shot = self.call(
            "browsingContext.captureScreenshot",
            json!({"context": context}),
        );
        base64_decode(shot["data"].as_str().unwrap())
    }
}

#[test]
fn the_viewer_works_in_headless_firefox() {
    let started = Instant::now();
    let fx = build();
    let dock = TestDock::start(config(fx.data()), Registry::new());
    let mut ff = Firefox::launch();
    let context = ff.context.clone();
    ff.call(
        "browsingContext.setViewport",
        json!({"context": context,
               "viewport": {"width": VIEWPORT.0, "height": VIEWPORT.1},
               "devicePixelRatio": 1}),
    );
    exercise(&mut ff, &fx, &dock.url(), "viewer-firefox.png");
    eprintln!("test took {:?}", started.elapsed());
}
