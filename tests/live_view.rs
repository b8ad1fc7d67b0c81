//! `rpf view` in a real browser: Debian's chromium, headless, driven over the
//! DevTools protocol, loads the page while `rpf demo` runs and must show the
//! camera's frames, the tracks, the target's state, the trainer and every
//! service alive. The page's own counters (`window.rpfView.summary()`) say what
//! arrived; a screenshot is kept as the test's artifact.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::*;
use base64::Engine;

fn chromium() -> PathBuf {
    let p = std::env::var_os("RPF_CHROMIUM").map(PathBuf::from).unwrap_or_else(|| "/usr/bin/chromium".into());
    assert!(p.is_file(), "{} not found: scripts/test.sh installs Debian's chromium (or set RPF_CHROMIUM)", p.display());
    p
}

/// A GET over plain HTTP/1.1 on loopback; the body (by its Content-Length: the
/// DevTools server keeps the connection open).
fn http_get(addr: &str, path: &str) -> String {
    let mut s = BufReader::new(TcpStream::connect(addr).unwrap());
    write!(s.get_mut(), "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").unwrap();
    let mut length = None;
    loop {
        let mut line = String::new();
        if s.read_line(&mut line).unwrap() == 0 || line == "\r\n" {
            break;
        }
        if let Some((name, value)) = line.split_once(':') {
            if name.eq_ignore_ascii_case("content-length") {
                length = value.trim().parse::<usize>().ok();
            }
        }
    }
    let mut body = Vec::new();
    match length {
        Some(n) => {
            body.resize(n, 0);
            s.read_exact(&mut body).unwrap();
        }
        None => {
            s.read_to_end(&mut body).unwrap();
        }
    }
    String::from_utf8_lossy(&body).into_owned()
}

/// Headless chromium with one page, and a DevTools connection to that page.
struct Browser {
    _child: Guard,
    _profile: TestDir,
    ws: tungstenite::WebSocket<TcpStream>,
    next_id: u64,
}

impl Browser {
    fn open(url: &str) -> Browser {
        let profile = TestDir::new("rpf-chromium");
        // The flags the machine's notes give for a closed network: without the
        // background-networking ones chromium keeps trying to reach Google.
        let mut child = Guard::spawn(
            Command::new(chromium())
                .args(["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking"])
                .args(["--disable-component-update", "--disable-sync", "--window-size=1200,820", "--remote-debugging-port=0"])
                .arg(format!("--user-data-dir={}", profile.display()))
                .arg(url)
                .stdout(Stdio::null())
                .stderr(Stdio::piped()),
        );
        let mut stderr = BufReader::new(child.0.stderr.take().unwrap());
        let mut line = String::new();
        let devtools = loop {
            line.clear();
            assert!(stderr.read_line(&mut line).unwrap() > 0, "chromium ended before its DevTools endpoint was up");
            if let Some(rest) = line.trim().strip_prefix("DevTools listening on ws://") {
                break rest.split('/').next().unwrap().to_string();
            }
        };
        std::thread::spawn(move || std::io::copy(&mut stderr, &mut std::io::sink()));
        // The page target (opened with the URL on the command line).
        let page_ws = (0..50)
            .find_map(|_| {
                let list: serde_json::Value = serde_json::from_str(&http_get(&devtools, "/json/list")).unwrap_or_default();
                let found = list.as_array().and_then(|l| l.iter().find(|t| t["type"] == "page")).and_then(|t| t["webSocketDebuggerUrl"].as_str());
                if found.is_none() {
                    std::thread::sleep(Duration::from_millis(100));
                }
                found.map(String::from)
            })
            .expect("a page target");
        let stream = TcpStream::connect(&devtools).unwrap();
        let (ws, _) = tungstenite::client(page_ws.as_str(), stream).unwrap();
        Browser { _child: child, _profile: profile, ws, next_id: 1 }
    }

    /// A DevTools method call; its result (events in between are skipped).
    fn call(&mut self, method: &str, params: serde_json::Value) -> serde_json::Value {
        let id = self.next_id;
        self.next_id += 1;
        self.ws.send(tungstenite::Message::text(serde_json::json!({ "id": id, "method": method, "params": params }).to_string())).unwrap();
        loop {
            let msg = self.ws.read().unwrap();
            let Ok(text) = msg.to_text() else { continue };
            let v: serde_json::Value = serde_json::from_str(text).unwrap();
            if v["id"] == id {
                assert!(v.get("error").is_none(), "{method}: {v}");
                return v["result"].clone();
            }
        }
    }

    /// A JavaScript expression's value in the page.
    fn eval(&mut self, expression: &str) -> serde_json::Value {
        let r = self.call("Runtime.evaluate", serde_json::json!({ "expression": expression, "returnByValue": true }));
        r["result"]["value"].clone()
    }

    fn screenshot(&mut self, path: &Path) {
        let r = self.call("Page.captureScreenshot", serde_json::json!({ "format": "png" }));
        let png = base64::engine::general_purpose::STANDARD.decode(r["data"].as_str().unwrap()).unwrap();
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, png).unwrap();
    }
}

#[test]
fn the_live_view_shows_the_demo_in_a_real_browser() {
    let ep = free_endpoint();
    let robot = robot("view");
    let out = TestDir::new("rpf-view-demo");
    let video = shared().join("data/demo/zed_following.mp4");
    let mut demo = Guard::spawn_group(
        Command::new(bin("rpf"))
            .args(["--log", "warn", "demo", "--video", video.to_str().unwrap(), "--router", &ep, "--robot", &robot])
            .args(["--max-frames", "200", "--interval", "100", "--no-video", "--out", out.to_str().unwrap()])
            .current_dir(repo())
            .stdout(Stdio::null())
            .stderr(Stdio::null()),
    );
    wait_for_tcp(&ep, Duration::from_secs(60));
    let bind = free_endpoint().trim_start_matches("tcp/").to_string();
    let _view = spawn_announced(
        Command::new(bin("rpf"))
            .args(["--log", "warn", "view", "--robot", &robot, "--mode", "client", "--connect", &ep, "--bind", &bind])
            .stdout(Stdio::null()),
        "view: robot",
    );
    assert!(http_get(&bind, "/").contains("<title>rpf view</title>"));

    let mut browser = Browser::open(&format!("http://{bind}/"));
    let started = Instant::now();
    let summary = loop {
        let s: serde_json::Value =
            serde_json::from_str(browser.eval("JSON.stringify(window.rpfView ? window.rpfView.summary() : null)").as_str().unwrap_or("null")).unwrap();
        let alive = s["alive"].as_array().map_or(0, |a| rpf_proto::topics::SERVICES.iter().filter(|svc| a.iter().any(|x| x == **svc)).count());
        let tracking = s["states"]["tracking"].as_u64().unwrap_or(0);
        if s["frames"].as_u64().unwrap_or(0) >= 40 && tracking >= 10 && s["trainer"].as_u64().unwrap_or(0) >= 1 && alive == 6 {
            break s;
        }
        assert!(started.elapsed() < Duration::from_secs(150), "the page did not get frames, a tracked target, the trainer and six live services: {s}");
        std::thread::sleep(Duration::from_millis(500));
    };
    // What the page shows, as a person sees it.
    assert!(browser.eval("document.getElementById('state').textContent").as_str().unwrap().contains("track"), "{summary}");
    let shot = Path::new(env!("CARGO_TARGET_TMPDIR")).join("artifacts/live_view.png");
    browser.screenshot(&shot);
    let img = image::open(&shot).unwrap().to_rgb8();
    // The camera canvas (top left) holds a picture, not a blank.
    let mut colours = std::collections::HashSet::new();
    for y in (60..380).step_by(4) {
        for x in (20..640).step_by(4) {
            colours.insert(img.get_pixel(x, y).0);
        }
    }
    assert!(colours.len() > 500, "the camera canvas looks blank ({} colours): {}", colours.len(), shot.display());
    eprintln!(
        "live view: {} frames shown, capture → shown p50 {} ms, p90 {} ms, max {} ms; {} target states {}; screenshot {}",
        summary["frames"],
        summary["latency_ms_p50"],
        summary["latency_ms_p90"],
        summary["latency_ms_max"],
        summary["targets"],
        summary["states"],
        shot.display()
    );
    assert!(summary["latency_ms_p50"].as_f64().is_some());
    drop(browser);
    let status = demo.wait_timeout(Duration::from_secs(120)).expect("the demo ends after its 200 frames");
    assert!(status.success());
    std::fs::remove_dir_all(&out).ok();
}
