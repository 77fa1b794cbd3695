//! Datasets: NeRF-synthetic (`transforms_{train,val,test}.json`) and instant-ngp / nerfstudio
//! (`transforms.json`) loaded into one format-neutral [`Dataset`].

pub mod colmap;
mod error;
mod ngp;
mod synthetic;

pub use error::DatasetError;

use crate::camera::Camera;
use crate::io::RgbaImage;
use glam::Vec3;
use std::path::{Path, PathBuf};

/// Axis-aligned box in world space.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Aabb {
    pub min: Vec3,
    pub max: Vec3,
}

impl Aabb {
    pub fn new(min: Vec3, max: Vec3) -> Self {
        Self { min, max }
    }
    pub fn cube(half: f32) -> Self {
        Self { min: Vec3::splat(-half), max: Vec3::splat(half) }
    }
    pub fn size(&self) -> Vec3 {
        self.max - self.min
    }
    pub fn centre(&self) -> Vec3 {
        0.5 * (self.min + self.max)
    }
    pub fn contains(&self, p: Vec3) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }
    /// The smallest box holding both.
    pub fn union(&self, other: &Aabb) -> Aabb {
        Aabb::new(self.min.min(other.min), self.max.max(other.max))
    }
    /// Corner `k` (bit 0: x at max, bit 1: y, bit 2: z).
    pub fn corner(&self, k: usize) -> Vec3 {
        Vec3::select(glam::BVec3::new(k & 1 != 0, k & 2 != 0, k & 4 != 0), self.max, self.min)
    }
}

/// One posed image.
#[derive(Clone, Debug)]
pub struct Frame {
    pub camera: Camera,
    /// Linear RGBA, straight alpha; `camera.intrinsics` has the same size.
    pub image: RgbaImage,
    pub file: PathBuf,
    /// Whether the file has an alpha channel (a masked image; without one, every pixel is content).
    pub alpha_channel: bool,
}

/// Which split of a dataset.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
pub enum Split {
    Train,
    Val,
    Test,
}

/// Which on-disk dialect a dataset was read from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Dialect {
    NerfSynthetic,
    InstantNgp,
}

/// A format-neutral dataset.
#[derive(Clone, Debug)]
pub struct Dataset {
    pub root: PathBuf,
    pub name: String,
    pub dialect: Dialect,
    pub train: Vec<Frame>,
    pub val: Vec<Frame>,
    pub test: Vec<Frame>,
    /// The region the scene lives in (volumes cover exactly this box).
    pub scene_box: Aabb,
    /// Display (sRGB-encoded) background that images with alpha are blended onto for evaluation
    /// (white and black are the same in either encoding).
    pub background: [f32; 3],
    /// Whether any image has alpha below 1 (then random-background training applies).
    pub has_alpha: bool,
}

impl Split {
    /// `train` / `val` / `test`.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

impl Dataset {
    pub fn split(&self, s: Split) -> &[Frame] {
        match s {
            Split::Train => &self.train,
            Split::Val => &self.val,
            Split::Test => &self.test,
        }
    }
}

/// How to load a dataset.
#[derive(Clone, Debug)]
pub struct LoadOptions {
    /// Integer downscale factor (area filter); 1 keeps full size.
    pub downscale: usize,
    /// Background for evaluation (linear RGB); Blender-style data uses white.
    pub background: [f32; 3],
    /// instant-ngp without split files: every `holdout_every`-th frame goes to test.
    pub holdout_every: usize,
    /// Override of the scene box.
    pub scene_box: Option<Aabb>,
    /// Load only these splits' images (others are left empty), to save time.
    pub splits: Vec<Split>,
}

impl Default for LoadOptions {
    fn default() -> Self {
        Self { downscale: 1, background: [1.0; 3], holdout_every: 8, scene_box: None, splits: vec![Split::Train, Split::Val, Split::Test] }
    }
}

/// The cameras of a dataset's training split (only that split's images are read).
pub fn train_cameras(path: &Path) -> Result<Vec<crate::camera::Camera>, DatasetError> {
    let opts = LoadOptions { splits: vec![Split::Train], ..Default::default() };
    Ok(load(path, &opts)?.train.iter().map(|f| f.camera).collect())
}

/// Load a dataset from a directory (or a `transforms*.json` inside one), detecting the dialect.
pub fn load(path: &Path, opts: &LoadOptions) -> Result<Dataset, DatasetError> {
    let (dir, single) = if path.is_dir() {
        (path.to_path_buf(), None)
    } else if path.is_file() {
        (path.parent().unwrap_or(Path::new(".")).to_path_buf(), Some(path.to_path_buf()))
    } else {
        return Err(DatasetError::NotFound { path: path.display().to_string() });
    };
    let synthetic = ["train", "val", "test"].iter().any(|s| dir.join(format!("transforms_{s}.json")).is_file());
    let mut ds = match single {
        Some(f) if f.file_name().is_some_and(|n| n == "transforms.json") => ngp::load(&f, &dir, opts)?,
        Some(f) if f.file_name().is_some_and(|n| n.to_string_lossy().starts_with("transforms_")) => synthetic::load(&dir, opts)?,
        Some(f) => return Err(DatasetError::UnknownLayout { path: f.display().to_string() }),
        None if synthetic => synthetic::load(&dir, opts)?,
        None if dir.join("transforms.json").is_file() => ngp::load(&dir.join("transforms.json"), &dir, opts)?,
        None => return Err(DatasetError::UnknownLayout { path: dir.display().to_string() }),
    };
    if let Some(b) = opts.scene_box {
        ds.scene_box = b;
    }
    // a split the caller asked for must be there (ground truth of an edit often has only test views)
    for &s in &opts.splits {
        if ds.split(s).is_empty() && (s == Split::Train || opts.splits.len() == 1) {
            let name = s.name();
            let file = match ds.dialect {
                Dialect::NerfSynthetic => format!("transforms_{name}.json"),
                Dialect::InstantNgp => "frames held out for it in transforms.json".into(),
            };
            return Err(DatasetError::MissingSplit { path: dir.display().to_string(), split: name, file });
        }
    }
    // masked images (with alpha) and opaque photographs (without) do not mix: the two train differently
    let all = || ds.train.iter().chain(&ds.val).chain(&ds.test);
    if let (Some(a), Some(b)) = (all().find(|f| f.alpha_channel), all().find(|f| !f.alpha_channel)) {
        return Err(DatasetError::MixedAlpha { path: dir.display().to_string(), with: a.file.display().to_string(), without: b.file.display().to_string() });
    }
    ds.has_alpha = ds.train.iter().chain(&ds.test).any(|f| f.image.pixels.iter().any(|p| p[3] < 1.0));
    Ok(ds)
}

/// Read the optional `scene_info.json` box (`"aabb": [[min], [max]]`) beside a dataset.
pub(crate) fn scene_info_box(dir: &Path) -> Result<Option<Aabb>, DatasetError> {
    let p = dir.join("scene_info.json");
    let Ok(text) = std::fs::read_to_string(&p) else { return Ok(None) };
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| DatasetError::Json { path: p.display().to_string(), err: e })?;
    let Some(a) = v.get("aabb") else { return Ok(None) };
    let parsed: Result<[[f32; 3]; 2], _> = serde_json::from_value(a.clone());
    match parsed {
        Ok([lo, hi]) if lo.iter().zip(&hi).all(|(l, h)| l.is_finite() && h.is_finite() && l < h && (h - l).is_finite()) => {
            Ok(Some(Aabb::new(Vec3::from(lo), Vec3::from(hi))))
        }
        _ => Err(DatasetError::Field { path: p.display().to_string(), field: "aabb".into(), expected: "[[min x,y,z],[max x,y,z]] with min < max".into() }),
    }
}

/// Validate a 4x4 camera-to-world matrix given as rows: finite, last row (0,0,0,1), invertible rotation.
pub(crate) fn parse_pose(rows: &[Vec<f64>], path: &Path, field: &str) -> Result<glam::Mat4, DatasetError> {
    let bad = |expected: &str| DatasetError::Field { path: path.display().to_string(), field: field.to_string(), expected: expected.to_string() };
    if rows.len() != 4 || rows.iter().any(|r| r.len() != 4) {
        return Err(bad("a 4x4 matrix (4 rows of 4 numbers)"));
    }
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err(bad("finite numbers"));
    }
    let m = glam::Mat4::from_cols_array_2d(&[
        [rows[0][0] as f32, rows[1][0] as f32, rows[2][0] as f32, rows[3][0] as f32],
        [rows[0][1] as f32, rows[1][1] as f32, rows[2][1] as f32, rows[3][1] as f32],
        [rows[0][2] as f32, rows[1][2] as f32, rows[2][2] as f32, rows[3][2] as f32],
        [rows[0][3] as f32, rows[1][3] as f32, rows[2][3] as f32, rows[3][3] as f32],
    ]);
    if !m.is_finite() {
        return Err(bad("numbers within the f32 range"));
    }
    let det = glam::Mat3::from_mat4(m).determinant();
    if !(det.abs() > 1e-6) {
        return Err(bad("an invertible camera-to-world matrix (rotation determinant is 0)"));
    }
    Ok(m)
}

/// Validate every frame's `transform_matrix` (errors name `frames[i].transform_matrix`).
pub(crate) fn parse_poses<'a>(matrices: impl Iterator<Item = &'a Vec<Vec<f64>>>, path: &Path) -> Result<Vec<glam::Mat4>, DatasetError> {
    matrices.enumerate().map(|(i, m)| parse_pose(m, path, &format!("frames[{i}].transform_matrix"))).collect()
}

/// Load and check one image, then downscale it; also returns the size on disk `(w, h)` and whether
/// the file has an alpha channel.
pub(crate) fn load_image(path: &Path, downscale: usize) -> Result<((usize, usize), RgbaImage, bool), DatasetError> {
    if !path.is_file() {
        return Err(DatasetError::MissingImage { path: path.display().to_string() });
    }
    let (img, alpha_channel) = match path.extension().and_then(|e| e.to_str()).map(|e| e.to_ascii_lowercase()).as_deref() {
        // cnerf's EXRs always carry A
        Some("exr") => (crate::io::read_exr(path).map_err(|e| DatasetError::Image { path: path.display().to_string(), reason: e.to_string() })?.rgba, true),
        _ => crate::io::png_io::read_png_alpha(path).map_err(|e| DatasetError::Image { path: path.display().to_string(), reason: e.to_string() })?,
    };
    if img.pixels.iter().flatten().any(|v| !v.is_finite()) {
        return Err(DatasetError::NonFinitePixels { path: path.display().to_string() });
    }
    if img.width == 0 || img.height == 0 || downscale.max(1) > img.width.min(img.height) {
        return Err(DatasetError::TooSmall { path: path.display().to_string(), width: img.width, height: img.height, downscale });
    }
    Ok(((img.width, img.height), downscale_area(&img, downscale), alpha_channel))
}

/// Area-filter downscale by an integer factor; colour is averaged premultiplied by alpha.
pub fn downscale_area(img: &RgbaImage, f: usize) -> RgbaImage {
    if f <= 1 {
        return img.clone();
    }
    let (w, h) = (img.width / f, img.height / f);
    let mut out = RgbaImage::new(w, h);
    let n = (f * f) as f32;
    for y in 0..h {
        for x in 0..w {
            let mut acc = [0.0f32; 4];
            for dy in 0..f {
                for dx in 0..f {
                    let p = img.pixels[(y * f + dy) * img.width + x * f + dx];
                    for c in 0..3 {
                        acc[c] += p[c] * p[3];
                    }
                    acc[3] += p[3];
                }
            }
            let a = acc[3] / n;
            let px = &mut out.pixels[y * w + x];
            for c in 0..3 {
                px[c] = if acc[3] > 0.0 { acc[c] / acc[3] } else { 0.0 };
            }
            px[3] = a;
        }
    }
    out
}

/// Resolve `file_path` relative to the dataset directory; `add_png` appends `.png` when it has no
/// extension (the NeRF-synthetic convention).
pub(crate) fn resolve_image(dir: &Path, file_path: &str, add_png: bool) -> PathBuf {
    let p = dir.join(file_path);
    if add_png && p.extension().is_none() {
        let mut s = p.into_os_string();
        s.push(".png");
        PathBuf::from(s)
    } else {
        p
    }
}

#[cfg(test)]
mod tests;
