//! Camera sequences to render: nerfstudio `camera_path.json` files and orbits around a scene box.
//!
//! nerfstudio's camera path (written by its viewer's render panel):
//! `{"camera_type": "perspective", "render_height": H, "render_width": W, "fps": .., "seconds": ..,
//!   "camera_path": [{"camera_to_world": [16 numbers, row-major] | [[4] x 4], "fov": degrees, "aspect": ..}]}`.
//! `camera_to_world` is OpenGL-convention camera-to-world (looking down −Z, +Y up), the same as cnerf's
//! `world_from_camera`; `fov` is the **vertical** field of view in degrees. Other keys nerfstudio writes
//! (`keyframes`, `smoothness_value`, `is_cycle`, `crop`, `default_fov`, `default_transition_sec`, ...)
//! are accepted and ignored; keys nobody knows are reported in [`CameraPath::unknown_keys`].

use crate::camera::{Camera, Intrinsics};
use crate::dataset::Aabb;
use glam::{Mat4, Vec3};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum CameraPathError {
    #[error("{path}: cannot read: {err}")]
    Read { path: String, err: std::io::Error },
    #[error("{path}: not a valid nerfstudio camera path: {err}")]
    Parse { path: String, err: serde_json::Error },
    #[error("{path}: {what}")]
    Content { path: String, what: String },
}

/// Keys of nerfstudio's camera path files that carry nothing cnerf renders from.
const KNOWN_IGNORED: &[&str] = &["keyframes", "smoothness_value", "is_cycle", "crop", "default_fov", "default_transition_sec", "version", "render_time"];

#[derive(Deserialize)]
struct PathFile {
    #[serde(default)]
    camera_type: Option<String>,
    render_height: usize,
    render_width: usize,
    #[serde(default)]
    fps: Option<f64>,
    #[serde(default)]
    seconds: Option<f64>,
    camera_path: Vec<PathCamera>,
    #[serde(flatten)]
    other: BTreeMap<String, serde_json::Value>,
}

#[derive(Deserialize)]
struct PathCamera {
    camera_to_world: Matrix,
    fov: f32,
    #[serde(default)]
    #[allow(dead_code)]
    aspect: Option<f32>,
    #[serde(flatten)]
    other: BTreeMap<String, serde_json::Value>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum Matrix {
    Flat(Vec<f32>),
    Nested(Vec<Vec<f32>>),
}

/// A parsed camera path.
#[derive(Clone, Debug)]
pub struct CameraPath {
    pub cameras: Vec<Camera>,
    pub fps: Option<f64>,
    pub seconds: Option<f64>,
    /// Keys neither cnerf nor nerfstudio's known set uses (`camera_path[3].foo` style), for a warning.
    pub unknown_keys: Vec<String>,
}

/// Parse a camera path file. `size` overrides `render_width` x `render_height` (the vertical field of
/// view is kept).
pub fn load_camera_path(path: &Path, size: Option<(usize, usize)>) -> Result<CameraPath, CameraPathError> {
    let p = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|err| CameraPathError::Read { path: p.clone(), err })?;
    parse_camera_path(&bytes, size).map_err(|e| match e {
        ParseFail::Json(err) => CameraPathError::Parse { path: p.clone(), err },
        ParseFail::Content(what) => CameraPathError::Content { path: p.clone(), what },
    })
}

enum ParseFail {
    Json(serde_json::Error),
    Content(String),
}

fn parse_camera_path(bytes: &[u8], size: Option<(usize, usize)>) -> Result<CameraPath, ParseFail> {
    let f: PathFile = serde_json::from_slice(bytes).map_err(ParseFail::Json)?;
    if let Some(t) = &f.camera_type {
        if t != "perspective" {
            return Err(ParseFail::Content(format!("camera_type `{t}` is not supported (only `perspective`)")));
        }
    }
    let (w, h) = size.unwrap_or((f.render_width, f.render_height));
    if w == 0 || h == 0 || w > 16384 || h > 16384 {
        return Err(ParseFail::Content(format!("image size {w}x{h} must be 1..=16384 per side")));
    }
    if f.camera_path.is_empty() {
        return Err(ParseFail::Content("camera_path is empty".into()));
    }
    let mut unknown: Vec<String> = f.other.keys().filter(|k| !KNOWN_IGNORED.contains(&k.as_str())).cloned().collect();
    let mut cameras = Vec::with_capacity(f.camera_path.len());
    for (i, c) in f.camera_path.iter().enumerate() {
        let at = |what: String| ParseFail::Content(format!("camera_path[{i}]: {what}"));
        unknown.extend(c.other.keys().filter(|k| !KNOWN_IGNORED.contains(&k.as_str())).map(|k| format!("camera_path[{i}].{k}")));
        let m = matrix_row_major(&c.camera_to_world).map_err(at)?;
        if !(c.fov.is_finite() && c.fov > 0.0 && c.fov < 180.0) {
            return Err(at(format!("fov {} must be in (0, 180) degrees", c.fov)));
        }
        cameras.push(Camera { intrinsics: intrinsics_from_fov_y(w, h, c.fov.to_radians()), world_from_camera: m });
    }
    Ok(CameraPath { cameras, fps: f.fps, seconds: f.seconds, unknown_keys: unknown })
}

/// Row-major 4x4 (flat 16 or nested) -> `Mat4`, checked finite with a `0 0 0 1` bottom row.
fn matrix_row_major(m: &Matrix) -> Result<Mat4, String> {
    let flat: Vec<f32> = match m {
        Matrix::Flat(v) => v.clone(),
        Matrix::Nested(rows) => {
            if rows.len() != 4 || rows.iter().any(|r| r.len() != 4) {
                return Err("camera_to_world must be 4 rows of 4 numbers".into());
            }
            rows.concat()
        }
    };
    if flat.len() != 16 {
        return Err(format!("camera_to_world has {} numbers, expected 16", flat.len()));
    }
    if flat.iter().any(|v| !v.is_finite()) {
        return Err("camera_to_world has a non-finite value".into());
    }
    let arr: [f32; 16] = std::array::from_fn(|k| flat[k]);
    let bottom = [arr[12], arr[13], arr[14], arr[15]];
    if (bottom[0].abs() + bottom[1].abs() + bottom[2].abs() + (bottom[3] - 1.0).abs()) > 1e-4 {
        return Err(format!("camera_to_world bottom row is {bottom:?}, expected [0, 0, 0, 1]"));
    }
    // glam is column-major: the transpose of the row-major reading.
    let m = Mat4::from_cols_array(&arr).transpose();
    if !(glam::Mat3::from_mat4(m).determinant().abs() > 1e-6) {
        return Err("camera_to_world has a singular rotation part".into());
    }
    Ok(m)
}

/// Square-pixel intrinsics from a vertical field of view (radians), centred principal point.
pub fn intrinsics_from_fov_y(width: usize, height: usize, fov_y: f32) -> Intrinsics {
    let f = 0.5 * height as f32 / (0.5 * fov_y).tan();
    Intrinsics { width, height, fx: f, fy: f, cx: 0.5 * width as f32, cy: 0.5 * height as f32 }
}

/// Which world axis is up for an orbit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum UpAxis {
    /// +Z (Blender / NeRF-synthetic).
    Z,
    /// +Y.
    Y,
}

impl UpAxis {
    pub fn vector(self) -> Vec3 {
        match self {
            UpAxis::Z => Vec3::Z,
            UpAxis::Y => Vec3::Y,
        }
    }
}

/// An orbit around a scene box.
#[derive(Clone, Copy, Debug)]
pub struct Orbit {
    pub views: usize,
    pub width: usize,
    pub height: usize,
    /// Horizontal field of view, radians.
    pub fov_x: f32,
    /// Elevation above the plane normal to `up`, degrees.
    pub elevation_deg: f32,
    pub up: UpAxis,
}

impl Default for Orbit {
    fn default() -> Self {
        // 0.6911112 rad: the NeRF-synthetic camera_angle_x.
        Self { views: 8, width: 200, height: 200, fov_x: 0.691_111_2, elevation_deg: 20.0, up: UpAxis::Z }
    }
}

impl Orbit {
    /// Distance from the box centre at which the box's bounding sphere (radius = half-diagonal)
    /// fits the narrower field of view with a 10% margin: `1.1 r / sin(fov / 2)`.
    pub fn radius(&self, scene_box: Aabb) -> f32 {
        let k = Intrinsics::from_fov_x(self.width, self.height, self.fov_x);
        let fov_y = 2.0 * (0.5 * self.height as f32 / k.fy).atan();
        let half_fov = 0.5 * self.fov_x.min(fov_y);
        1.1 * 0.5 * scene_box.size().length() / half_fov.sin()
    }

    /// `views` cameras evenly spaced in azimuth (starting on the first horizontal axis), all
    /// looking at the box centre.
    pub fn cameras(&self, scene_box: Aabb) -> Vec<Camera> {
        let k = Intrinsics::from_fov_x(self.width, self.height, self.fov_x);
        let c = scene_box.centre();
        let r = self.radius(scene_box);
        let el = self.elevation_deg.to_radians();
        let up = self.up.vector();
        // (a, b): the horizontal plane's axes, right-handed with up: a x b = up.
        let (a, b) = match self.up {
            UpAxis::Z => (Vec3::X, Vec3::Y),
            UpAxis::Y => (Vec3::Z, Vec3::X),
        };
        (0..self.views)
            .map(|i| {
                let az = std::f32::consts::TAU * i as f32 / self.views.max(1) as f32;
                let dir = el.cos() * (az.cos() * a + az.sin() * b) + el.sin() * up;
                Camera::look_at(k, c + r * dir, c, up)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PATH_JSON: &str = r#"{
        "keyframes": [], "camera_type": "perspective", "render_height": 40, "render_width": 60,
        "fps": 24, "seconds": 2, "smoothness_value": 0.5, "is_cycle": false, "crop": null,
        "camera_path": [
            {"camera_to_world": [1, 0, 0, 0.5,  0, 0, -1, -4,  0, 1, 0, 0.25,  0, 0, 0, 1], "fov": 50, "aspect": 1.5},
            {"camera_to_world": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 3], [0, 0, 0, 1]], "fov": 30, "aspect": 1.5}
        ]
    }"#;

    #[test]
    fn camera_path_matrices_round_trip() {
        let p = parse_camera_path(PATH_JSON.as_bytes(), None).ok().expect("parses");
        assert!(p.unknown_keys.is_empty(), "{:?}", p.unknown_keys);
        assert_eq!(p.cameras.len(), 2);
        let c = &p.cameras[0];
        // row-major reading: row r, column k of the file is m.col(k)[r]
        let rows = [[1.0, 0.0, 0.0, 0.5], [0.0, 0.0, -1.0, -4.0], [0.0, 1.0, 0.0, 0.25], [0.0, 0.0, 0.0, 1.0]];
        for (r, row) in rows.iter().enumerate() {
            for (k, v) in row.iter().enumerate() {
                assert_eq!(c.world_from_camera.col(k)[r], *v, "row {r} col {k}");
            }
        }
        assert_eq!(c.centre(), Vec3::new(0.5, -4.0, 0.25));
        // the camera looks down its -Z = world +Y here: a point ahead lands at the image centre
        let (u, v, d) = c.project(Vec3::new(0.5, 0.0, 0.25));
        assert!((u - 30.0).abs() < 1e-4 && (v - 20.0).abs() < 1e-4 && (d - 4.0).abs() < 1e-5);
        // vertical fov 50 degrees over 40 rows
        let k = c.intrinsics;
        assert_eq!((k.width, k.height), (60, 40));
        assert!((k.fy - 20.0 / 25f32.to_radians().tan()).abs() < 1e-3 && k.fx == k.fy);
        assert_eq!(p.cameras[1].centre(), Vec3::new(0.0, 0.0, 3.0));
        // size override keeps the vertical fov
        let q = parse_camera_path(PATH_JSON.as_bytes(), Some((10, 20))).ok().expect("parses");
        assert!((q.cameras[1].intrinsics.fy - 10.0 / 15f32.to_radians().tan()).abs() < 1e-3);
    }

    #[test]
    fn camera_path_errors_and_unknown_keys() {
        let bad = PATH_JSON.replace("0, 0, 0, 1], \"fov\": 50", "0, 0, 0, 2], \"fov\": 50");
        assert!(matches!(parse_camera_path(bad.as_bytes(), None), Err(ParseFail::Content(s)) if s.contains("camera_path[0]") && s.contains("bottom row")));
        let fish = PATH_JSON.replace("\"perspective\"", "\"fisheye\"");
        assert!(matches!(parse_camera_path(fish.as_bytes(), None), Err(ParseFail::Content(s)) if s.contains("fisheye")));
        let extra = PATH_JSON.replace("\"fps\": 24", "\"fps\": 24, \"fancy\": 1");
        let p = parse_camera_path(extra.as_bytes(), None).ok().expect("parses");
        assert_eq!(p.unknown_keys, vec!["fancy".to_string()]);
        assert!(matches!(parse_camera_path(b"{\"camera_path\": []}", None), Err(ParseFail::Json(_))));
    }

    #[test]
    fn orbit_cameras_look_at_the_centre() {
        let b = Aabb::new(Vec3::new(-1.0, -0.5, 0.0), Vec3::new(1.0, 1.5, 1.0));
        for up in [UpAxis::Z, UpAxis::Y] {
            let o = Orbit { views: 5, up, ..Default::default() };
            let cams = o.cameras(b);
            assert_eq!(cams.len(), 5);
            let r = o.radius(b);
            for c in &cams {
                let (u, v, d) = c.project(b.centre());
                assert!((u - 100.0).abs() < 1e-3 && (v - 100.0).abs() < 1e-3, "{u},{v}");
                assert!((d - r).abs() < 1e-4 * r);
                // elevation 20 degrees above the plane normal to up
                let e = (c.centre() - b.centre()).normalize().dot(up.vector()).asin().to_degrees();
                assert!((e - 20.0).abs() < 1e-3, "{e}");
                // every box corner is in front and inside the image
                for k in 0..8 {
                    let p = Vec3::new([b.min.x, b.max.x][k & 1], [b.min.y, b.max.y][(k >> 1) & 1], [b.min.z, b.max.z][k >> 2]);
                    let (u, v, d) = c.project(p);
                    assert!(d > 0.0 && (0.0..200.0).contains(&u) && (0.0..200.0).contains(&v), "corner {p} -> {u},{v}");
                }
            }
        }
    }
}
