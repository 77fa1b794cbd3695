//! COLMAP's model (`cameras`, `images`, `points3D`), read from its text (`.txt`) or binary (`.bin`)
//! files, and written as text (and as binary, for tests).
//!
//! COLMAP stores **world-to-camera** poses in OpenCV axes (the camera looks down +Z, +Y down):
//! `x_cam = R(q) x_world + t` with `q = (qw, qx, qy, qz)`. cnerf's datasets are camera-to-world in
//! OpenGL axes (looks down −Z, +Y up), so `world_from_camera = [Rᵀ | −Rᵀ t] · diag(1, −1, −1, 1)`.
//!
//! [`import`] turns a model into an instant-ngp / nerfstudio `transforms.json` that `train` reads:
//! the scene is centred and scaled so the **inner box** — per axis the 2nd to 98th percentile of the
//! sparse points, robust to stray points — becomes a box whose longest side spans [−1, 1]; the
//! similarity applied is recorded as `applied_transform` (3×4, `p_dataset = s (p_colmap − c)`), the
//! box as `aabb`. Camera models: `SIMPLE_PINHOLE`, `PINHOLE`, and `SIMPLE_RADIAL`, `RADIAL`,
//! `OPENCV` when their distortion coefficients are all zero; distorted images are refused with an
//! error that names the model (undistort them first, e.g. `colmap image_undistorter`).

use glam::{DMat3, DMat4, DQuat, DVec3};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ColmapError {
    #[error("{path}: cannot read: {err}")]
    Read { path: String, err: std::io::Error },
    #[error("{path}:{line}: {msg}")]
    Line { path: String, line: usize, msg: String },
    #[error("{path}:{line}: camera {id}: model {model} with distortion ({params}) is not supported: undistort the images first (colmap image_undistorter), or use a PINHOLE model")]
    Distorted { path: String, line: usize, id: u32, model: String, params: String },
    #[error("{path}: {msg}")]
    Invalid { path: String, msg: String },
    #[error("{path}: cannot write: {err}")]
    Write { path: String, err: std::io::Error },
}

/// A pinhole camera: size and intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinholeCamera {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// One registered image: its world-to-camera pose (OpenCV axes) and camera.
#[derive(Clone, Debug, PartialEq)]
pub struct ColmapImage {
    pub id: u32,
    /// `(qw, qx, qy, qz)`.
    pub q: [f64; 4],
    pub t: [f64; 3],
    pub camera_id: u32,
    pub name: String,
}

impl ColmapImage {
    /// Camera-to-world in OpenGL axes.
    pub fn world_from_camera_gl(&self) -> DMat4 {
        let r = DMat3::from_quat(DQuat::from_xyzw(self.q[1], self.q[2], self.q[3], self.q[0]).normalize());
        let rt = r.transpose();
        let c = -(rt * DVec3::from(self.t));
        let flip = DMat3::from_diagonal(DVec3::new(1.0, -1.0, -1.0));
        let m = rt * flip;
        DMat4::from_cols(m.x_axis.extend(0.0), m.y_axis.extend(0.0), m.z_axis.extend(0.0), c.extend(1.0))
    }

    /// The COLMAP pose of an OpenGL camera-to-world matrix.
    pub fn from_world_from_camera_gl(id: u32, camera_id: u32, name: String, m: &DMat4) -> Self {
        let flip = DMat3::from_diagonal(DVec3::new(1.0, -1.0, -1.0));
        let rt = DMat3::from_mat4(*m) * flip;
        let r = rt.transpose();
        let c = m.w_axis.truncate();
        let t = -(r * c);
        let q = DQuat::from_mat3(&r).normalize();
        ColmapImage { id, q: [q.w, q.x, q.y, q.z], t: t.to_array(), camera_id, name }
    }
}

/// A whole model.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ColmapModel {
    pub cameras: BTreeMap<u32, PinholeCamera>,
    pub images: Vec<ColmapImage>,
    pub points: Vec<[f64; 3]>,
}

fn read(path: &Path) -> Result<String, ColmapError> {
    std::fs::read_to_string(path).map_err(|err| ColmapError::Read { path: path.display().to_string(), err })
}

/// Non-comment, non-empty lines with their 1-based numbers (images.txt's empty 2D-point lines are
/// kept: `keep_empty`).
fn lines(text: &str, keep_empty: bool) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())).filter(move |(_, l)| !l.starts_with('#') && (keep_empty || !l.is_empty()))
}

fn nums<T: std::str::FromStr>(fields: &[&str], path: &Path, line: usize, what: &str) -> Result<Vec<T>, ColmapError> {
    fields.iter().map(|f| f.parse::<T>().map_err(|_| ColmapError::Line { path: path.display().to_string(), line, msg: format!("{what}: `{f}` is not a number") })).collect()
}

fn parse_cameras(path: &Path) -> Result<BTreeMap<u32, PinholeCamera>, ColmapError> {
    let text = read(path)?;
    let mut out = BTreeMap::new();
    for (line, l) in lines(&text, false) {
        let f: Vec<&str> = l.split_whitespace().collect();
        let bad = |msg: String| ColmapError::Line { path: path.display().to_string(), line, msg };
        if f.len() < 4 {
            return Err(bad("expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS[]".into()));
        }
        let id: u32 = nums(&f[0..1], path, line, "CAMERA_ID")?[0];
        let wh: Vec<usize> = nums(&f[2..4], path, line, "WIDTH HEIGHT")?;
        let p: Vec<f64> = nums(&f[4..], path, line, "PARAMS")?;
        out.insert(id, pinhole(path, line, id, f[1], wh[0], wh[1], &p)?);
    }
    Ok(out)
}

/// The pinhole camera of a COLMAP camera `id` of `model` (its name) with `params`; `line` is the
/// text line, or the record number in a binary file.
fn pinhole(path: &Path, line: usize, id: u32, model: &str, width: usize, height: usize, p: &[f64]) -> Result<PinholeCamera, ColmapError> {
    let bad = |msg: String| ColmapError::Line { path: path.display().to_string(), line, msg };
    let wh = [width, height];
    {
        let need = |n: usize| if p.len() == n { Ok(()) } else { Err(bad(format!("model {model} takes {n} parameters, got {}", p.len()))) };
        let distorted = |k: &[f64]| {
            if k.iter().any(|v| *v != 0.0) {
                Err(ColmapError::Distorted { path: path.display().to_string(), line, id, model: model.into(), params: k.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(", ") })
            } else {
                Ok(())
            }
        };
        let (fx, fy, cx, cy) = match model {
            "SIMPLE_PINHOLE" => {
                need(3)?;
                (p[0], p[0], p[1], p[2])
            }
            "PINHOLE" => {
                need(4)?;
                (p[0], p[1], p[2], p[3])
            }
            "SIMPLE_RADIAL" => {
                need(4)?;
                distorted(&p[3..])?;
                (p[0], p[0], p[1], p[2])
            }
            "RADIAL" => {
                need(5)?;
                distorted(&p[3..])?;
                (p[0], p[0], p[1], p[2])
            }
            "OPENCV" => {
                need(8)?;
                distorted(&p[4..])?;
                (p[0], p[1], p[2], p[3])
            }
            other => return Err(bad(format!("camera model {other} is not supported (SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV)"))),
        };
        if !(fx > 0.0 && fy > 0.0 && fx.is_finite() && fy.is_finite() && cx.is_finite() && cy.is_finite() && wh[0] > 0 && wh[1] > 0) {
            return Err(bad("expected positive focal lengths, finite principal point and a non-empty image".into()));
        }
        Ok(PinholeCamera { width: wh[0], height: wh[1], fx, fy, cx, cy })
    }
}

/// COLMAP's camera model ids (`colmap/sensor/models.h`) and their parameter counts.
const MODELS: [(&str, usize); 11] = [("SIMPLE_PINHOLE", 3), ("PINHOLE", 4), ("SIMPLE_RADIAL", 4), ("RADIAL", 5), ("OPENCV", 8), ("OPENCV_FISHEYE", 8), ("FULL_OPENCV", 12), ("FOV", 5), ("SIMPLE_RADIAL_FISHEYE", 4), ("RADIAL_FISHEYE", 5), ("THIN_PRISM_FISHEYE", 12)];

/// A little-endian reader over a binary model file; errors name the file and the byte offset.
struct Bin<'a> {
    data: &'a [u8],
    pos: usize,
    path: &'a Path,
}

impl<'a> Bin<'a> {
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], ColmapError> {
        if self.data.len() - self.pos < n {
            return Err(ColmapError::Invalid { path: self.path.display().to_string(), msg: format!("truncated at byte {} reading {what}", self.pos) });
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }
    fn u64(&mut self, what: &str) -> Result<u64, ColmapError> {
        Ok(u64::from_le_bytes(self.take(8, what)?.try_into().expect("8 bytes")))
    }
    fn i32(&mut self, what: &str) -> Result<i32, ColmapError> {
        Ok(i32::from_le_bytes(self.take(4, what)?.try_into().expect("4 bytes")))
    }
    fn f64(&mut self, what: &str) -> Result<f64, ColmapError> {
        Ok(f64::from_le_bytes(self.take(8, what)?.try_into().expect("8 bytes")))
    }
    fn f64s<const N: usize>(&mut self, what: &str) -> Result<[f64; N], ColmapError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(what)?;
        }
        Ok(out)
    }
    /// A count that must fit in what is left of the file at `bytes_each` bytes per item.
    fn count(&mut self, what: &str, bytes_each: usize) -> Result<usize, ColmapError> {
        let n = self.u64(what)?;
        let left = (self.data.len() - self.pos) as u64;
        if n.saturating_mul(bytes_each as u64) > left {
            return Err(ColmapError::Invalid { path: self.path.display().to_string(), msg: format!("{what} {n} at byte {} exceeds the file", self.pos - 8) });
        }
        Ok(n as usize)
    }
    fn name(&mut self) -> Result<String, ColmapError> {
        let end = self.data[self.pos..].iter().position(|&b| b == 0).ok_or_else(|| ColmapError::Invalid { path: self.path.display().to_string(), msg: format!("unterminated image name at byte {}", self.pos) })?;
        let s = String::from_utf8_lossy(&self.data[self.pos..self.pos + end]).into_owned();
        self.pos += end + 1;
        Ok(s)
    }
}

fn read_bytes(path: &Path) -> Result<Vec<u8>, ColmapError> {
    std::fs::read(path).map_err(|err| ColmapError::Read { path: path.display().to_string(), err })
}

/// `cameras.bin`: `u64 n`, then per camera `i32 id, i32 model_id, u64 width, u64 height, f64 params[]`.
fn parse_cameras_bin(path: &Path) -> Result<BTreeMap<u32, PinholeCamera>, ColmapError> {
    let data = read_bytes(path)?;
    let mut b = Bin { data: &data, pos: 0, path };
    let n = b.count("camera count", 24)?;
    let mut out = BTreeMap::new();
    for rec in 0..n {
        let id = b.i32("CAMERA_ID")? as u32;
        let model_id = b.i32("MODEL_ID")?;
        let (name, np) = *MODELS.get(model_id as usize).ok_or_else(|| ColmapError::Invalid { path: path.display().to_string(), msg: format!("camera {id}: unknown model id {model_id}") })?;
        let (w, h) = (b.u64("WIDTH")? as usize, b.u64("HEIGHT")? as usize);
        let p: Vec<f64> = (0..np).map(|_| b.f64("PARAMS")).collect::<Result<_, _>>()?;
        out.insert(id, pinhole(path, rec + 1, id, name, w, h, &p)?);
    }
    Ok(out)
}

/// `images.bin`: `u64 n`, then per image `i32 id, f64 qw qx qy qz, f64 tx ty tz, i32 camera_id,
/// name\0, u64 points2D, (f64 x, f64 y, i64 point3D_id)[]`.
fn parse_images_bin(path: &Path) -> Result<Vec<ColmapImage>, ColmapError> {
    let data = read_bytes(path)?;
    let mut b = Bin { data: &data, pos: 0, path };
    let n = b.count("image count", 69)?;
    let mut out = Vec::with_capacity(n);
    for rec in 0..n {
        let id = b.i32("IMAGE_ID")? as u32;
        let q = b.f64s::<4>("QW QX QY QZ")?;
        let t = b.f64s::<3>("TX TY TZ")?;
        let camera_id = b.i32("CAMERA_ID")? as u32;
        let name = b.name()?;
        let pts = b.count("2D point count", 24)?;
        b.take(pts * 24, "2D points")?;
        let qn = (q.iter().map(|v| v * v).sum::<f64>()).sqrt();
        if !((qn - 1.0).abs() < 1e-3 && t.iter().all(|v| v.is_finite())) {
            return Err(ColmapError::Line { path: path.display().to_string(), line: rec + 1, msg: format!("image {id}: expected a unit quaternion and a finite translation") });
        }
        out.push(ColmapImage { id, q, t, camera_id, name });
    }
    Ok(out)
}

/// `points3D.bin`: `u64 n`, then per point `u64 id, f64 x y z, u8 r g b, f64 error, u64 track,
/// (i32 image_id, i32 point2D_idx)[]`.
fn parse_points_bin(path: &Path) -> Result<Vec<[f64; 3]>, ColmapError> {
    let data = read_bytes(path)?;
    let mut b = Bin { data: &data, pos: 0, path };
    let n = b.count("point count", 51)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        b.u64("POINT3D_ID")?;
        let p = b.f64s::<3>("X Y Z")?;
        b.take(3, "R G B")?;
        b.f64("ERROR")?;
        let track = b.count("track length", 8)?;
        b.take(track * 8, "track")?;
        out.push(p);
    }
    Ok(out)
}

/// Write a model as COLMAP binary files into `dir` (PINHOLE cameras, no 2D points, empty tracks):
/// the fixture for the binary reader.
pub fn write_model_binary(dir: &Path, model: &ColmapModel) -> Result<(), ColmapError> {
    std::fs::create_dir_all(dir).map_err(|err| ColmapError::Write { path: dir.display().to_string(), err })?;
    let w = |name: &str, bytes: Vec<u8>| crate::io::atomic_write(&dir.join(name), &bytes).map_err(|err| ColmapError::Write { path: dir.join(name).display().to_string(), err });
    let mut c = (model.cameras.len() as u64).to_le_bytes().to_vec();
    for (id, k) in &model.cameras {
        c.extend((*id as i32).to_le_bytes());
        c.extend(1i32.to_le_bytes());
        c.extend((k.width as u64).to_le_bytes());
        c.extend((k.height as u64).to_le_bytes());
        for v in [k.fx, k.fy, k.cx, k.cy] {
            c.extend(v.to_le_bytes());
        }
    }
    w("cameras.bin", c)?;
    let mut s = (model.images.len() as u64).to_le_bytes().to_vec();
    for im in &model.images {
        s.extend((im.id as i32).to_le_bytes());
        for v in im.q.iter().chain(&im.t) {
            s.extend(v.to_le_bytes());
        }
        s.extend((im.camera_id as i32).to_le_bytes());
        s.extend(im.name.as_bytes());
        s.push(0);
        s.extend(0u64.to_le_bytes());
    }
    w("images.bin", s)?;
    let mut p = (model.points.len() as u64).to_le_bytes().to_vec();
    for (i, q) in model.points.iter().enumerate() {
        p.extend((i as u64 + 1).to_le_bytes());
        for v in q {
            p.extend(v.to_le_bytes());
        }
        p.extend([128u8; 3]);
        p.extend(0f64.to_le_bytes());
        p.extend(0u64.to_le_bytes());
    }
    w("points3D.bin", p)
}

fn parse_images(path: &Path) -> Result<Vec<ColmapImage>, ColmapError> {
    let text = read(path)?;
    let mut out = vec![];
    let mut it = lines(&text, true);
    while let Some((line, l)) = it.next() {
        if l.is_empty() {
            continue;
        }
        let f: Vec<&str> = l.split_whitespace().collect();
        if f.len() < 10 {
            return Err(ColmapError::Line { path: path.display().to_string(), line, msg: "expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME".into() });
        }
        let id: u32 = nums(&f[0..1], path, line, "IMAGE_ID")?[0];
        let q: Vec<f64> = nums(&f[1..5], path, line, "QW QX QY QZ")?;
        let t: Vec<f64> = nums(&f[5..8], path, line, "TX TY TZ")?;
        let camera_id: u32 = nums(&f[8..9], path, line, "CAMERA_ID")?[0];
        let qn = (q.iter().map(|v| v * v).sum::<f64>()).sqrt();
        if !((qn - 1.0).abs() < 1e-3 && t.iter().all(|v| v.is_finite())) {
            return Err(ColmapError::Line { path: path.display().to_string(), line, msg: "expected a unit quaternion and a finite translation".into() });
        }
        out.push(ColmapImage { id, q: [q[0], q[1], q[2], q[3]], t: [t[0], t[1], t[2]], camera_id, name: f[9..].join(" ") });
        // the next line lists the image's 2D points (possibly empty)
        it.next();
    }
    Ok(out)
}

fn parse_points(path: &Path) -> Result<Vec<[f64; 3]>, ColmapError> {
    let text = read(path)?;
    let mut out = vec![];
    for (line, l) in lines(&text, false) {
        let f: Vec<&str> = l.split_whitespace().collect();
        if f.len() < 4 {
            return Err(ColmapError::Line { path: path.display().to_string(), line, msg: "expected POINT3D_ID X Y Z ...".into() });
        }
        let p: Vec<f64> = nums(&f[1..4], path, line, "X Y Z")?;
        out.push([p[0], p[1], p[2]]);
    }
    Ok(out)
}

/// Read `cameras`, `images` and `points3D` of `dir` (a `sparse/0` folder): the text files
/// (`.txt`) when `cameras.txt` is there, else the binary ones (`.bin`).
pub fn read_model(dir: &Path) -> Result<ColmapModel, ColmapError> {
    let (cameras, images, points) = if dir.join("cameras.txt").exists() || !dir.join("cameras.bin").exists() {
        (parse_cameras(&dir.join("cameras.txt"))?, parse_images(&dir.join("images.txt"))?, parse_points(&dir.join("points3D.txt"))?)
    } else {
        (parse_cameras_bin(&dir.join("cameras.bin"))?, parse_images_bin(&dir.join("images.bin"))?, parse_points_bin(&dir.join("points3D.bin"))?)
    };
    for im in &images {
        if !cameras.contains_key(&im.camera_id) {
            return Err(ColmapError::Invalid { path: dir.join("images.txt").display().to_string(), msg: format!("image {} ({}) names camera {}, which cameras.txt lacks", im.id, im.name, im.camera_id) });
        }
    }
    if images.is_empty() {
        return Err(ColmapError::Invalid { path: dir.join("images.txt").display().to_string(), msg: "no registered images".into() });
    }
    Ok(ColmapModel { cameras, images, points })
}

/// Write a model as COLMAP text files into `dir` (one `PINHOLE` camera per entry of `cameras`).
pub fn write_model(dir: &Path, model: &ColmapModel) -> Result<(), ColmapError> {
    std::fs::create_dir_all(dir).map_err(|err| ColmapError::Write { path: dir.display().to_string(), err })?;
    let w = |name: &str, text: String| crate::io::atomic_write(&dir.join(name), text.as_bytes()).map_err(|err| ColmapError::Write { path: dir.join(name).display().to_string(), err });
    let mut c = String::from("# Camera list with one line of data per camera:\n#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n");
    for (id, k) in &model.cameras {
        c += &format!("{id} PINHOLE {} {} {:.17} {:.17} {:.17} {:.17}\n", k.width, k.height, k.fx, k.fy, k.cx, k.cy);
    }
    w("cameras.txt", c)?;
    let mut s = String::from("# Image list with two lines of data per image:\n#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n#   POINTS2D[] as (X, Y, POINT3D_ID)\n");
    for im in &model.images {
        s += &format!("{} {:.17} {:.17} {:.17} {:.17} {:.17} {:.17} {:.17} {} {}\n\n", im.id, im.q[0], im.q[1], im.q[2], im.q[3], im.t[0], im.t[1], im.t[2], im.camera_id, im.name);
    }
    w("images.txt", s)?;
    let mut p = String::from("# 3D point list with one line of data per point:\n#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[]\n");
    for (i, q) in model.points.iter().enumerate() {
        p += &format!("{} {:.9} {:.9} {:.9} 128 128 128 0\n", i + 1, q[0], q[1], q[2]);
    }
    w("points3D.txt", p)
}

/// The similarity the import applies: `p_dataset = scale (p_colmap - centre)`, and the inner box in
/// dataset coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Normalisation {
    pub centre: DVec3,
    pub scale: f64,
    pub aabb: [[f64; 3]; 2],
}

/// Value at fraction `f` of the sorted `v` (nearest rank).
fn percentile(v: &mut [f64], f: f64) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[((v.len() - 1) as f64 * f).round() as usize]
}

/// Centre and scale from the sparse points (2nd to 98th percentile per axis; the box's longest side
/// becomes 2) — from the camera centres when there are fewer than 8 points.
pub fn normalisation(model: &ColmapModel) -> Normalisation {
    let pts: Vec<[f64; 3]> = if model.points.len() >= 8 { model.points.clone() } else { model.images.iter().map(|i| i.world_from_camera_gl().w_axis.truncate().to_array()).collect() };
    let mut lo = [0.0; 3];
    let mut hi = [0.0; 3];
    for k in 0..3 {
        let mut v: Vec<f64> = pts.iter().map(|p| p[k]).collect();
        lo[k] = percentile(&mut v, 0.02);
        hi[k] = percentile(&mut v, 0.98);
    }
    let (lo, hi) = (DVec3::from(lo), DVec3::from(hi));
    let centre = 0.5 * (lo + hi);
    let half = (0.5 * (hi - lo)).max_element().max(1e-9);
    let scale = 1.0 / half;
    let a = (lo - centre) * scale;
    let b = (hi - centre) * scale;
    Normalisation { centre, scale, aabb: [a.to_array(), b.to_array()] }
}

/// Import a model into `out`: `transforms.json` (per-frame intrinsics, OpenGL camera-to-world,
/// `applied_transform`, `aabb`), the images copied into `out/images/`. Returns the frame count and
/// the normalisation.
pub fn import(model_dir: &Path, images_dir: &Path, out: &Path) -> Result<(usize, Normalisation), ColmapError> {
    let model = read_model(model_dir)?;
    let n = normalisation(&model);
    let img_out = out.join("images");
    std::fs::create_dir_all(&img_out).map_err(|err| ColmapError::Write { path: img_out.display().to_string(), err })?;
    let mut frames = vec![];
    let mut images = model.images.clone();
    images.sort_by(|a, b| a.name.cmp(&b.name));
    for im in &images {
        let src = images_dir.join(&im.name);
        if !src.is_file() {
            return Err(ColmapError::Invalid { path: src.display().to_string(), msg: format!("image {} of images.txt is missing", im.name) });
        }
        let rel = PathBuf::from("images").join(&im.name);
        let dst = out.join(&rel);
        if let Some(d) = dst.parent() {
            std::fs::create_dir_all(d).map_err(|err| ColmapError::Write { path: d.display().to_string(), err })?;
        }
        std::fs::copy(&src, &dst).map_err(|err| ColmapError::Write { path: dst.display().to_string(), err })?;
        let k = model.cameras[&im.camera_id];
        let mut m = im.world_from_camera_gl();
        m.w_axis = ((m.w_axis.truncate() - n.centre) * n.scale).extend(1.0);
        let rows: Vec<[f64; 4]> = (0..4).map(|r| m.row(r).to_array()).collect();
        frames.push(serde_json::json!({
            "file_path": rel.to_string_lossy(),
            "transform_matrix": rows,
            "fl_x": k.fx, "fl_y": k.fy, "cx": k.cx, "cy": k.cy, "w": k.width, "h": k.height,
            "colmap_im_id": im.id,
        }));
    }
    let s = n.scale;
    let applied = [[s, 0.0, 0.0, -s * n.centre.x], [0.0, s, 0.0, -s * n.centre.y], [0.0, 0.0, s, -s * n.centre.z]];
    let doc = serde_json::json!({
        "camera_model": "OPENCV",
        "applied_transform": applied,
        "aabb": n.aabb,
        "frames": frames,
    });
    let path = out.join("transforms.json");
    let text = serde_json::to_string_pretty(&doc).expect("json");
    crate::io::atomic_write(&path, text.as_bytes()).map_err(|err| ColmapError::Write { path: path.display().to_string(), err })?;
    Ok((images.len(), n))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_conversion_round_trips_and_matches_the_conventions() {
        // a camera at (0, -4, 1) looking at the origin, +Z up (OpenGL: looks down -Z)
        let m = DMat4::look_at_rh(DVec3::new(0.0, -4.0, 1.0), DVec3::ZERO, DVec3::Z).inverse();
        let im = ColmapImage::from_world_from_camera_gl(1, 1, "a.png".into(), &m);
        let back = im.world_from_camera_gl();
        assert!(back.abs_diff_eq(m, 1e-12), "{back:?} vs {m:?}");
        // COLMAP: the origin is in front of the camera, +Z of the camera frame
        let r = DMat3::from_quat(DQuat::from_xyzw(im.q[1], im.q[2], im.q[3], im.q[0]));
        let p_cam = r * DVec3::ZERO + DVec3::from(im.t);
        assert!(p_cam.z > 4.0 && p_cam.x.abs() < 1e-9, "{p_cam:?}");
        // and a point above the origin (world +Z) is image-up: camera -Y in OpenCV axes
        let up = r * DVec3::new(0.0, 0.0, 0.5) + DVec3::from(im.t);
        assert!(up.y < p_cam.y, "{up:?}");
    }

    #[test]
    fn distorted_models_and_typos_are_named() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("cameras.txt");
        std::fs::write(&p, "# c\n1 SIMPLE_RADIAL 100 80 90 50 40 0.01\n").unwrap();
        let e = parse_cameras(&p).unwrap_err().to_string();
        assert!(e.contains("cameras.txt:2") && e.contains("SIMPLE_RADIAL") && e.contains("undistort"), "{e}");
        std::fs::write(&p, "1 SIMPLE_RADIAL 100 80 90 50 40 0\n2 OPENCV 100 80 90 91 50 40 0 0 0 0\n3 PINHOLE 100 80 90 9x 50 40\n").unwrap();
        let e = parse_cameras(&p).unwrap_err().to_string();
        assert!(e.contains("cameras.txt:3") && e.contains("9x"), "{e}");
        std::fs::write(&p, "1 FISHEYE 100 80 90 50 40 0\n").unwrap();
        assert!(parse_cameras(&p).unwrap_err().to_string().contains("FISHEYE"));
    }

    #[test]
    fn binary_models_read_like_text_ones() {
        let mut cameras = BTreeMap::new();
        cameras.insert(3, PinholeCamera { width: 64, height: 48, fx: 70.5, fy: 71.25, cx: 32.0, cy: 23.5 });
        let images = (0..4)
            .map(|i| {
                let eye = DVec3::new(3.0 * (i as f64).cos(), 3.0 * (i as f64).sin(), 1.0 + 0.1 * i as f64);
                ColmapImage::from_world_from_camera_gl(10 + i, 3, format!("img {i}.png"), &DMat4::look_at_rh(eye, DVec3::ZERO, DVec3::Z).inverse())
            })
            .collect();
        let model = ColmapModel { cameras, images, points: vec![[0.1, -0.2, 0.3], [1.5, 2.0, -0.25]] };
        let (dt, db) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        write_model(dt.path(), &model).unwrap();
        write_model_binary(db.path(), &model).unwrap();
        let (text, bin) = (read_model(dt.path()).unwrap(), read_model(db.path()).unwrap());
        assert_eq!(bin, model, "binary is exact");
        assert_eq!(bin.images.iter().map(|i| &i.name).collect::<Vec<_>>(), text.images.iter().map(|i| &i.name).collect::<Vec<_>>());
        for (a, b) in bin.images.iter().zip(&text.images) {
            assert!(a.world_from_camera_gl().abs_diff_eq(b.world_from_camera_gl(), 1e-12));
        }
        // a truncated file and an unknown model id are named
        let imgs = db.path().join("images.bin");
        let bytes = std::fs::read(&imgs).unwrap();
        std::fs::write(&imgs, &bytes[..bytes.len() - 5]).unwrap();
        let e = read_model(db.path()).unwrap_err().to_string();
        assert!(e.contains("images.bin") && (e.contains("truncated") || e.contains("exceeds") || e.contains("unterminated")), "{e}");
        let cams = db.path().join("cameras.bin");
        let mut c = std::fs::read(&cams).unwrap();
        c[12] = 42; // the first camera's model id
        std::fs::write(&cams, &c).unwrap();
        let e = read_model(db.path()).unwrap_err().to_string();
        assert!(e.contains("cameras.bin") && e.contains("model id 42"), "{e}");
    }
}
