//! Headless Firefox over WebDriver BiDi, its built-in remote protocol:
//! `--remote-debugging-port=0` makes it print the WebSocket it listens on, and commands are JSON
//! messages `{id, method, params}` answered by `{type: "success" | "error", id, …}`. No
//! geckodriver is needed.

use super::{base64_decode, drag_path, find_browser, Driver, VIEWPORT, WAIT};
use serde_json::{json, Value};
use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::process::{Child, Command, Stdio};
use std::time::Instant;
use tungstenite::{Message, WebSocket};

/// A headless Firefox, its BiDi session and one browsing context (tab).
pub struct Firefox {
    child: Child,
    socket: WebSocket<TcpStream>,
    next_id: u64,
    context: String,
    _profile: tempfile::TempDir,
}

impl Firefox {
    /// Starts the browser with a fresh profile; its first tab gets a [`VIEWPORT`].
    pub fn launch() -> Firefox {
        let exe = find_browser(
            "FIREFOX",
            &["firefox-esr", "firefox"],
            "Debian's firefox-esr",
        );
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
        ff.context = tree["contexts"][0]["context"]
            .as_str()
            .unwrap_or_default()
            .to_string();
        let context = ff.context.clone();
        ff.call(
            "browsingContext.setViewport",
            json!({"context": context,
                   "viewport": {"width": VIEWPORT.0, "height": VIEWPORT.1},
                   "devicePixelRatio": 1}),
        );
        ff
    }

    /// Sends a command and waits for its answer (events in between are skipped).
    pub fn call(&mut self, method: &str, params: Value) -> Value {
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
        for (x, y) in drag_path(from, to) {
            actions.push(json!({"type": "pointerMove", "x": px(x), "y": px(y)}));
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
