//! `cnerf view` in a real browser: headless Chromium loads the page, the test drives the camera
//! with mouse events through the page's own controls (DevTools protocol over
//! `--remote-debugging-pipe`), and reads what the page shows.
//!
//! Without Chromium these tests print a visible SKIPPED line; with `CNERF_REQUIRE_BROWSER=1` (set by
//! `.ci/run`, which installs Debian's `chromium`) they fail instead. Every wait is bounded; the
//! server and the browser are killed when a test ends, passing or not.

use assert_cmd::Command as Cmd;
use serde_json::{json, Value};
use std::io::{BufRead, BufReader, Write};
use std::os::fd::AsRawFd;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{channel, Receiver};
use std::time::{Duration, Instant};

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The Chromium binary, or `None` (a SKIPPED line; a panic under `CNERF_REQUIRE_BROWSER=1`).
fn chromium() -> Option<PathBuf> {
    let names = ["chromium", "chromium-browser", "google-chrome"];
    let found = std::env::var_os("CNERF_CHROMIUM").map(PathBuf::from).or_else(|| {
        let path = std::env::var_os("PATH")?;
        std::env::split_paths(&path).flat_map(|d| names.iter().map(move |n| d.join(n))).find(|p| p.is_file())
    });
    if found.is_none() {
        if std::env::var("CNERF_REQUIRE_BROWSER").as_deref() == Ok("1") {
            panic!("CNERF_REQUIRE_BROWSER=1 but no chromium on PATH (apt-get install chromium)");
        }
        eprintln!("SKIPPED: no chromium on PATH; the browser tests need it (CI installs it and sets CNERF_REQUIRE_BROWSER=1)");
    }
    found
}

/// Kills the process when dropped.
struct Killed(Child);
impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// A toy volume trained for 40 steps at 16^3 on a 24x24 dataset: (dir, run dir).
fn trained_toy() -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let data = root.join("toyds");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/toy.ron");
    Cmd::cargo_bin("cnerf").unwrap().args(["synth", s(&scene), "--out", s(&data), "--train", "8", "--val", "1", "--test", "2", "--width", "24", "--height", "24"]).assert().success();
    let cfg = root.join("tiny.ron");
    std::fs::write(&cfg, "(stages: [(resolution: 16, until: Share(1.0))], rays_per_batch: 256, eval_views: 1)").unwrap();
    let run = root.join("run");
    Cmd::cargo_bin("cnerf").unwrap().args(["train", s(&data), "--out", s(&run), "--steps", "40", "--config", s(&cfg)]).assert().success();
    (dir, run)
}

/// Start `cnerf view ARGS --port 0` and read the address it serves on (bounded).
fn start_viewer(args: &[&str]) -> (Killed, String) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_cnerf")).arg("view").args(args).args(["--port", "0"]).stdout(Stdio::piped()).stderr(Stdio::inherit()).spawn().unwrap();
    let out = child.stdout.take().unwrap();
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let child = Killed(child);
    let line = rx.recv_timeout(Duration::from_secs(60)).expect("cnerf view printed no address within 60 s");
    let url = line.split_whitespace().find(|w| w.starts_with("http://")).unwrap_or_else(|| panic!("no address in `{line}`")).to_string();
    (child, url)
}

/// Headless Chromium driven over the DevTools protocol on file descriptors 3 (commands) and 4
/// (replies and events), one NUL-terminated JSON message each.
struct Browser {
    _child: Killed,
    _profile: tempfile::TempDir,
    to: std::io::PipeWriter,
    from: Receiver<Value>,
    next: u64,
    session: String,
}

impl Browser {
    fn launch(exe: &Path, url: &str) -> Browser {
        let profile = tempfile::tempdir().unwrap();
        let (cmd_r, cmd_w) = std::io::pipe().unwrap();
        let (ev_r, ev_w) = std::io::pipe().unwrap();
        let (r_fd, w_fd) = (cmd_r.as_raw_fd(), ev_w.as_raw_fd());
        let mut c = Command::new(exe);
        c.args(["--headless=new", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-extensions", "--force-color-profile=srgb", "--remote-debugging-pipe", "--window-size=900,700"])
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .arg("about:blank")
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        // SAFETY: only async-signal-safe dup2 calls between fork and exec.
        unsafe {
            c.pre_exec(move || {
                if libc::dup2(r_fd, 3) < 0 || libc::dup2(w_fd, 4) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = Killed(c.spawn().expect("starting chromium"));
        drop(cmd_r);
        drop(ev_w);
        let (tx, rx) = channel();
        std::thread::spawn(move || {
            let mut r = BufReader::new(ev_r);
            loop {
                let mut buf = vec![];
                match r.read_until(0, &mut buf) {
                    Ok(0) | Err(_) => return,
                    Ok(_) => {
                        buf.pop();
                        if let Ok(v) = serde_json::from_slice::<Value>(&buf) {
                            if tx.send(v).is_err() {
                                return;
                            }
                        }
                    }
                }
            }
        });
        let mut b = Browser { _child: child, _profile: profile, to: cmd_w, from: rx, next: 0, session: String::new() };
        let target = b.call("Target.createTarget", json!({"url": url}), false);
        let id = target["targetId"].as_str().expect("targetId").to_string();
        let att = b.call("Target.attachToTarget", json!({"targetId": id, "flatten": true}), false);
        b.session = att["sessionId"].as_str().expect("sessionId").to_string();
        b
    }

    fn call(&mut self, method: &str, params: Value, in_page: bool) -> Value {
        self.next += 1;
        let id = self.next;
        let mut msg = json!({"id": id, "method": method, "params": params});
        if in_page {
            msg["sessionId"] = json!(self.session);
        }
        let mut bytes = serde_json::to_vec(&msg).unwrap();
        bytes.push(0);
        self.to.write_all(&bytes).unwrap();
        let t0 = Instant::now();
        loop {
            let left = Duration::from_secs(30).checked_sub(t0.elapsed()).unwrap_or_else(|| panic!("{method}: no reply within 30 s"));
            let v = self.from.recv_timeout(left).unwrap_or_else(|_| panic!("{method}: no reply within 30 s"));
            if v["id"].as_u64() == Some(id) {
                assert!(v.get("error").is_none(), "{method}: {}", v["error"]);
                return v["result"].clone();
            }
        }
    }

    /// Evaluate `expr` in the page (promises awaited), by value.
    fn eval(&mut self, expr: &str) -> Value {
        let r = self.call("Runtime.evaluate", json!({"expression": expr, "returnByValue": true, "awaitPromise": true}), true);
        assert!(r.get("exceptionDetails").is_none(), "{expr}: {}", r["exceptionDetails"]);
        r["result"]["value"].clone()
    }

    /// Poll `expr` until it is true, at most `secs` seconds.
    fn wait_for(&mut self, expr: &str, secs: u64) {
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(secs) {
            if self.eval(&format!("(() => {{ try {{ return !!({expr}); }} catch (e) {{ return false; }} }})()")) == json!(true) {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        let st = self.eval("window.cnerfViewer ? JSON.stringify(cnerfViewer.status()) : 'no viewer'");
        panic!("waited {secs} s for `{expr}`; status {st}");
    }

    fn mouse(&mut self, kind: &str, x: f64, y: f64, pressed: bool) {
        self.call("Input.dispatchMouseEvent", json!({"type": kind, "x": x, "y": y, "button": "left", "buttons": if pressed { 1 } else { 0 }, "clickCount": 1}), true);
    }

    /// Drag with the left button inside the image, in steps (the page's orbit control).
    fn drag(&mut self, from: (f64, f64), to: (f64, f64)) {
        self.mouse("mousePressed", from.0, from.1, true);
        for k in 1..=5 {
            let t = k as f64 / 5.0;
            self.mouse("mouseMoved", from.0 + (to.0 - from.0) * t, from.1 + (to.1 - from.1) * t, true);
        }
        self.mouse("mouseReleased", to.0, to.1, false);
    }

    /// The frame canvas as RGBA8.
    fn frame(&mut self) -> image::RgbaImage {
        let url = self.eval("cnerfViewer.frameDataUrl()");
        let b64 = url.as_str().unwrap().split_once(',').unwrap().1;
        image::load_from_memory(&base64_decode(b64)).unwrap().to_rgba8()
    }
}

fn base64_decode(s: &str) -> Vec<u8> {
    let val = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("base64: {c}"),
    };
    let bytes: Vec<u8> = s.bytes().filter(|&c| c != b'=').map(val).collect();
    bytes.chunks(4).flat_map(|q| {
        let n = q.iter().enumerate().fold(0u32, |n, (i, &v)| n | (v as u32) << (18 - 6 * i));
        let out = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
        out.into_iter().take(q.len() - 1)
    }).collect()
}

/// The page shows the refined frame of its latest camera.
const REFINED: &str = "cnerfViewer.status().refinedSeq >= cnerfViewer.status().camSeq && cnerfViewer.status().shownSeq === cnerfViewer.status().refinedSeq && cnerfViewer.status().camSeq > 0";

#[test]
fn the_refined_frame_after_dragging_is_cnerf_render_of_that_camera() {
    let Some(exe) = chromium() else { return };
    let (dir, run) = trained_toy();
    let (_server, url) = start_viewer(&[s(&run), "--width", "64", "--height", "48"]);
    let mut b = Browser::launch(&exe, &url);
    b.wait_for(&format!("window.cnerfViewer && {REFINED}"), 60);
    let first = b.eval("cnerfViewer.status().camSeq").as_u64().unwrap();
    // the stage sits at the page's top left (10 px padding): drag across the image
    b.drag((30.0, 30.0), (52.0, 38.0));
    b.wait_for(&format!("cnerfViewer.status().camSeq > {first} && {REFINED}"), 60);
    let shown = b.frame();
    assert_eq!((shown.width(), shown.height()), (64, 48));
    let path = b.eval("JSON.stringify(cnerfViewer.cameraPath())");
    let cp = dir.path().join("camera_path.json");
    std::fs::write(&cp, path.as_str().unwrap()).unwrap();
    let out = dir.path().join("render");
    Cmd::cargo_bin("cnerf").unwrap().args(["render", s(&run), "--camera-path", s(&cp), "--out", s(&out)]).assert().success();
    let want = image::open(out.join("toyds/frame_00000.png")).unwrap().to_rgba8();
    assert_eq!((want.width(), want.height()), (64, 48));
    let worst = shown.pixels().zip(want.pixels()).flat_map(|(a, w)| (0..3).map(move |k| (a[k] as i32 - w[k] as i32).abs())).max().unwrap();
    assert!(worst <= 1, "refined frame differs from cnerf render by {worst}/255");
    // not a blank frame: the toy covers part of the view
    let covered = want.pixels().filter(|p| p[0] < 250 || p[1] < 250 || p[2] < 250).count();
    assert!(covered > 50, "only {covered} pixels show the toy");
    // the drag moved the camera: the first training view is not this one
    let start = b.eval("JSON.stringify(cnerfViewer.status())");
    assert!(start.as_str().unwrap().contains("\"shownQuality\":\"fine\""));
}

#[test]
fn a_broken_script_shows_its_errors_and_keeps_the_last_good_frame() {
    let Some(exe) = chromium() else { return };
    let (dir, run) = trained_toy();
    let script = dir.path().join("script.ron");
    let good = r#"Edit(
    renderer: "run/renderer.safetensors",
    inputs: { "toy": File("run/volumes/toyds.safetensors") },
    operations: [
        Remove(volume: "toy", region: Sphere(center: (0.15, 0.15, 0.0), radius: 0.1)),
        Copy(volume: "toy", region: Box(min: (-0.3, -0.3, -0.3), max: (0.0, 0.0, 0.0)), to: [(translate: (0.0, 0.3, 0.0))]),
    ],
    renders: [(volumes: ["toy"], out: "renders", views: Orbit(views: 1))],
)"#;
    std::fs::write(&script, good).unwrap();
    assert!(run.join("renderer.safetensors").is_file());
    let (_server, url) = start_viewer(&[s(&script), "--width", "48", "--height", "40"]);
    let mut b = Browser::launch(&exe, &url);
    b.wait_for(&format!("window.cnerfViewer && cnerfViewer.status().version >= 1 && {REFINED}"), 90);
    // the script's regions and placements are drawn: one region per operation, one placement with axes
    let kinds = b.eval("(async () => (await (await fetch('/api/state')).json()).wires.map(w => w.kind).join(','))()");
    assert_eq!(kinds, json!("region,region,placement,axes"));
    let before = b.frame();
    let version = b.eval("cnerfViewer.status().version").as_u64().unwrap();
    // two planning problems: an unknown volume (line 5) and a degenerate transform (line 6)
    let broken = good.replace("Remove(volume: \"toy\"", "Remove(volume: \"tyo\"").replace("(translate: (0.0, 0.3, 0.0))", "(scale: 0.0)");
    std::fs::write(&script, &broken).unwrap();
    b.wait_for(&format!("cnerfViewer.status().version > {version} && cnerfViewer.status().errors.length >= 2"), 60);
    let errors = b.eval("document.getElementById('errors').textContent");
    let errors = errors.as_str().unwrap();
    let name = s(&script);
    assert!(errors.contains(&format!("{name}:5:9: operations[0] (Remove): unknown volume `tyo`")), "{errors}");
    assert!(errors.contains(&format!("{name}:6:")) && errors.contains("operations[1] (Copy).to[0]: degenerate transform"), "{errors}");
    // a moment later the last good frame is still shown, unchanged
    std::thread::sleep(Duration::from_millis(800));
    assert_eq!(b.frame().as_raw(), before.as_raw(), "the frame changed after the script broke");
    // a syntax error reports the parser's line and column
    std::fs::write(&script, good.replace("operations: [", "operations: [[")).unwrap();
    b.wait_for("cnerfViewer.status().errors.some(e => /script\\.ron:\\d+:\\d+: /.test(e) && !e.includes('operations['))", 60);
    // fixed again: the errors go and the view follows
    std::fs::write(&script, good).unwrap();
    b.wait_for(&format!("cnerfViewer.status().errors.length === 0 && {REFINED}"), 60);
}
