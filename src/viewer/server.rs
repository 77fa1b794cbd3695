//! The viewer's HTTP server: the page and its script (embedded in the binary), the state, frames
//! and picks. One thread per request; renders share the rayon pool.
//!
//! Routes (all `GET`):
//! - `/`, `/viewer.js`: the page.
//! - `/api/state`: JSON: `version`, `title`, `errors` (`file:line:col: message`), `box`
//!   (`[[min], [max]]`), `range` (the training cameras', or null), `start` (`{"m": row-major
//!   camera_to_world, "fov": vertical degrees}` or null), `wires`, `width`, `height`, `spp`,
//!   `coarse` (divisor), `backend`, `before` (whether a before view exists).
//! - `/api/frame?seq=N&q=coarse|fine&view=after|before&m=16 numbers&fov=DEG`: a PNG of that
//!   camera (`m`: row-major camera-to-world, nerfstudio's `camera_to_world`; `fov`: vertical
//!   field of view in degrees), `width × height` at `--spp` for `fine`, a `coarse`-th of each side
//!   at one ray per pixel for `coarse`. Headers `X-Seq`, `X-Quality`, `X-Render-Ms`,
//!   `X-Version`. A request whose `seq` is below the newest seen is answered `204` without
//!   rendering, and a render a newer request overtakes stops at its next band and answers `204`.
//! - `/api/pick?view=..&m=..&fov=..&x=I&y=J`: the world point under full-resolution pixel
//!   `(I, J)`: `{"hit": true, "point": [x, y, z], "opacity": a}` or `{"hit": false}`.

use super::frame::{pick, png_on_white, Cancel, FrameError};
use super::source::{Loaded, ViewState};
use crate::camera::Camera;
use crate::render::camera_path::intrinsics_from_fov_y;
use crate::render::RenderOptions;
use glam::Mat4;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, RwLock};
use std::time::Instant;

const PAGE: &str = include_str!("page.html");
const SCRIPT: &str = include_str!("viewer.js");

/// Frame settings fixed for a session.
#[derive(Clone, Debug)]
pub struct FrameConfig {
    pub width: usize,
    pub height: usize,
    /// Rays per pixel of a refined frame.
    pub spp: usize,
    /// A coarse frame is `width / coarse × height / coarse` at one ray per pixel.
    pub coarse: usize,
    /// Marching step of every frame, in voxels of the volume.
    pub step_per_voxel: f32,
    pub backend: String,
}

pub struct App {
    pub state: Arc<RwLock<ViewState>>,
    pub frames: FrameConfig,
    /// The newest frame sequence number seen.
    pub latest: AtomicU64,
}

fn query(url: &str) -> HashMap<String, String> {
    url.split_once('?')
        .map(|(_, q)| q.split('&').filter_map(|kv| kv.split_once('=')).map(|(k, v)| (k.to_string(), v.replace("%2C", ",").replace("%2c", ","))).collect())
        .unwrap_or_default()
}

/// The camera of a query: `m` (16 numbers, row-major camera-to-world) and `fov` (vertical,
/// degrees) at `width × height`.
pub fn camera_of(q: &HashMap<String, String>, width: usize, height: usize) -> Result<Camera, String> {
    let m: Vec<f32> = q.get("m").ok_or("missing m")?.split(',').map(|v| v.trim().parse::<f32>().map_err(|e| format!("m: {e}"))).collect::<Result<_, _>>()?;
    if m.len() != 16 || m.iter().any(|v| !v.is_finite()) {
        return Err(format!("m: expected 16 finite numbers, got {}", m.len()));
    }
    let fov: f32 = q.get("fov").ok_or("missing fov")?.parse().map_err(|e| format!("fov: {e}"))?;
    if !(fov > 0.0 && fov < 180.0) {
        return Err(format!("fov {fov} must be in (0, 180) degrees"));
    }
    let arr: [f32; 16] = std::array::from_fn(|k| m[k]);
    // the same reading as camera_path.json: row-major, glam is column-major
    Ok(Camera { intrinsics: intrinsics_from_fov_y(width, height, fov.to_radians()), world_from_camera: Mat4::from_cols_array(&arr).transpose() })
}

fn respond(req: tiny_http::Request, code: u16, ctype: &str, body: Vec<u8>, extra: &[(&str, String)]) {
    let mut r = tiny_http::Response::from_data(body).with_status_code(code);
    for (k, v) in std::iter::once(&("Content-Type", ctype.to_string())).chain(extra.iter()).chain(std::iter::once(&("Cache-Control", "no-store".to_string()))) {
        if let Ok(h) = tiny_http::Header::from_bytes(k.as_bytes(), v.as_bytes()) {
            r.add_header(h);
        }
    }
    let _ = req.respond(r);
}

fn json(req: tiny_http::Request, v: &serde_json::Value) {
    respond(req, 200, "application/json", serde_json::to_vec(v).expect("json"), &[]);
}

fn row_major(m: Mat4) -> Vec<f32> {
    m.transpose().to_cols_array().to_vec()
}

impl App {
    fn state_json(&self) -> serde_json::Value {
        let s = self.state.read().expect("state lock");
        let good = s.good.as_deref();
        let f = &self.frames;
        serde_json::json!({
            "version": s.version,
            "errors": s.errors,
            "title": good.map(|g| g.title.clone()),
            "box": good.map(|g| { let b = g.after.world_box(); [b.min.to_array(), b.max.to_array()] }),
            "range": good.and_then(|g| g.range),
            "start": good.and_then(|g| g.start).map(|c| serde_json::json!({"m": row_major(c.world_from_camera), "fov": (2.0 * (0.5 * c.intrinsics.height as f32 / c.intrinsics.fy).atan()).to_degrees()})),
            "wires": good.map(|g| g.wires.clone()).unwrap_or_default(),
            "width": f.width, "height": f.height, "spp": f.spp, "coarse": f.coarse, "backend": f.backend,
            "before": good.is_some_and(|g| g.before.is_some()),
        })
    }

    fn good(&self) -> Option<(Arc<Loaded>, u64)> {
        let s = self.state.read().expect("state lock");
        s.good.clone().map(|g| (g, s.version))
    }

    fn frame(&self, req: tiny_http::Request, q: &HashMap<String, String>) {
        let seq: u64 = q.get("seq").and_then(|s| s.parse().ok()).unwrap_or(0);
        let prev = self.latest.fetch_max(seq, Ordering::SeqCst);
        if prev > seq {
            return respond(req, 204, "text/plain", vec![], &[("X-Seq", seq.to_string())]);
        }
        let coarse = q.get("q").map(String::as_str) == Some("coarse");
        let f = &self.frames;
        let (w, h, spp) = if coarse { ((f.width / f.coarse).max(1), (f.height / f.coarse).max(1), 1) } else { (f.width, f.height, f.spp) };
        let cam = match camera_of(q, w, h) {
            Ok(c) => c,
            Err(e) => return respond(req, 400, "text/plain", e.into_bytes(), &[]),
        };
        let Some((good, version)) = self.good() else { return respond(req, 503, "text/plain", b"no scene loaded yet".to_vec(), &[]) };
        let scene = match (q.get("view").map(String::as_str), &good.before) {
            (Some("before"), Some(b)) => b,
            _ => &good.after,
        };
        let t0 = Instant::now();
        let opts = RenderOptions { spp, step_per_voxel: f.step_per_voxel, ..RenderOptions::default() };
        match scene.render_cancellable(&cam, &good.weights, &opts, &Cancel { latest: &self.latest, seq }) {
            Ok(out) => {
                let ms = t0.elapsed().as_secs_f64() * 1e3;
                let png = png_on_white(&out);
                respond(
                    req,
                    200,
                    "image/png",
                    png,
                    &[("X-Seq", seq.to_string()), ("X-Quality", if coarse { "coarse" } else { "fine" }.into()), ("X-Render-Ms", format!("{ms:.1}")), ("X-Version", version.to_string())],
                )
            }
            Err(FrameError::Cancelled) => respond(req, 204, "text/plain", vec![], &[("X-Seq", seq.to_string())]),
            Err(FrameError::Backend(e)) => respond(req, 500, "text/plain", e.into_bytes(), &[]),
        }
    }

    fn pick(&self, req: tiny_http::Request, q: &HashMap<String, String>) {
        let f = &self.frames;
        let cam = match camera_of(q, f.width, f.height) {
            Ok(c) => c,
            Err(e) => return respond(req, 400, "text/plain", e.into_bytes(), &[]),
        };
        let px = |k: &str, n: usize| q.get(k).and_then(|v| v.parse::<usize>().ok()).filter(|&v| v < n);
        let (Some(i), Some(j)) = (px("x", f.width), px("y", f.height)) else { return respond(req, 400, "text/plain", b"x, y: pixel outside the image".to_vec(), &[]) };
        let Some((good, _)) = self.good() else { return respond(req, 503, "text/plain", b"no scene loaded yet".to_vec(), &[]) };
        let scene = match (q.get("view").map(String::as_str), &good.before) {
            (Some("before"), Some(b)) => b,
            _ => &good.after,
        };
        match pick(scene, &cam, i, j, &good.weights, f.step_per_voxel) {
            Ok(Some((p, a))) => json(req, &serde_json::json!({"hit": true, "point": p.to_array(), "opacity": a})),
            Ok(None) => json(req, &serde_json::json!({"hit": false})),
            Err(e) => respond(req, 500, "text/plain", format!("{e:?}").into_bytes(), &[]),
        }
    }

    /// Answer one request.
    pub fn handle(&self, req: tiny_http::Request) {
        let url = req.url().to_string();
        let path = url.split('?').next().unwrap_or("/");
        match path {
            "/" | "/index.html" => respond(req, 200, "text/html; charset=utf-8", PAGE.as_bytes().to_vec(), &[]),
            "/viewer.js" => respond(req, 200, "text/javascript; charset=utf-8", SCRIPT.as_bytes().to_vec(), &[]),
            "/api/state" => {
                let v = self.state_json();
                json(req, &v)
            }
            "/api/frame" => self.frame(req, &query(&url)),
            "/api/pick" => self.pick(req, &query(&url)),
            _ => respond(req, 404, "text/plain", format!("no such page: {path}").into_bytes(), &[]),
        }
    }
}

/// Serve `app` on `addr` until the process ends.
pub fn serve(addr: &str, app: Arc<App>, ready: impl FnOnce(&str)) -> Result<(), String> {
    let server = tiny_http::Server::http(addr).map_err(|e| format!("cannot listen on {addr}: {e}"))?;
    let bound = server.server_addr().to_ip().map(|a| a.to_string()).unwrap_or_else(|| addr.to_string());
    ready(&bound);
    for req in server.incoming_requests() {
        let app = app.clone();
        std::thread::spawn(move || app.handle(req));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cameras_read_like_camera_path_files() {
        let q: HashMap<String, String> = [("m", "1,0,0,0.5,0,0,-1,-4,0,1,0,0.25,0,0,0,1"), ("fov", "50")].iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        let c = camera_of(&q, 60, 40).unwrap();
        assert_eq!(c.centre(), glam::Vec3::new(0.5, -4.0, 0.25));
        assert!((c.intrinsics.fy - 20.0 / 25f32.to_radians().tan()).abs() < 1e-3);
        assert_eq!(row_major(c.world_from_camera)[3], 0.5);
        let bad: HashMap<String, String> = [("m", "1,2,3"), ("fov", "50")].iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        assert!(camera_of(&bad, 4, 4).unwrap_err().contains("16"));
        assert_eq!(query("/api/frame?seq=3&m=1%2C2")["m"], "1,2");
    }
}
