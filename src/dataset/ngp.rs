//! instant-ngp / nerfstudio dialect: one `transforms.json` with intrinsics (`fl_x, fl_y, cx, cy, w, h`
//! or `camera_angle_x/y`) at the top level or per frame, `file_path` with extension, `aabb_scale`.
//! Without split information every `holdout_every`-th frame (0, N, 2N, ...) is a test frame.
//!
//! Scene box: an explicit `"aabb": [[min],[max]]` (top level or in scene_info.json) wins; otherwise
//! the cube `[-aabb_scale, aabb_scale]^3` around the origin (`aabb_scale` defaults to 1).

use super::{load_image, parse_poses, resolve_image, scene_info_box, Aabb, Dataset, DatasetError, Dialect, Frame, LoadOptions, Split};
use crate::camera::{Camera, Intrinsics};
use glam::Vec3;
use rayon::prelude::*;
use serde::Deserialize;
use std::path::Path;

/// Intrinsics fields that may appear at the top level or per frame. Flattened into both; unknown
/// fields are still refused by the `deny_unknown_fields` of the structs that flatten it.
#[derive(Deserialize, Default, Clone)]
struct Lens {
    fl_x: Option<f64>,
    fl_y: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
    w: Option<f64>,
    h: Option<f64>,
    camera_angle_x: Option<f64>,
    camera_angle_y: Option<f64>,
    k1: Option<f64>,
    k2: Option<f64>,
    k3: Option<f64>,
    k4: Option<f64>,
    p1: Option<f64>,
    p2: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TransformsFile {
    #[serde(flatten)]
    lens: Lens,
    #[serde(default)]
    aabb_scale: Option<f64>,
    #[serde(default)]
    aabb: Option<[[f64; 3]; 2]>,
    frames: Vec<FrameJson>,
    // Known fields of the dialect that cnerf does not use.
    #[serde(default)]
    #[allow(dead_code)]
    camera_model: Option<String>,
    #[serde(default)]
    #[allow(dead_code)]
    scale: Option<f64>,
    #[serde(default)]
    #[allow(dead_code)]
    offset: Option<Vec<f64>>,
    #[serde(default)]
    #[allow(dead_code)]
    applied_transform: Option<serde_json::Value>,
    #[serde(default)]
    #[allow(dead_code)]
    ply_file_path: Option<String>,
    #[serde(default)]
    train_filenames: Option<Vec<String>>,
    #[serde(default)]
    test_filenames: Option<Vec<String>>,
    #[serde(default)]
    #[allow(dead_code)]
    val_filenames: Option<Vec<String>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FrameJson {
    file_path: String,
    transform_matrix: Vec<Vec<f64>>,
    #[serde(flatten)]
    lens: Lens,
    #[serde(default)]
    #[allow(dead_code)]
    sharpness: Option<f64>,
    #[serde(default)]
    #[allow(dead_code)]
    colmap_im_id: Option<i64>,
    #[serde(default)]
    #[allow(dead_code)]
    mask_path: Option<String>,
    #[serde(default)]
    #[allow(dead_code)]
    depth_file_path: Option<String>,
}

impl Lens {
    /// Per-frame values override the top level.
    fn overlay(&self, f: &Lens) -> Lens {
        Lens {
            fl_x: f.fl_x.or(self.fl_x),
            fl_y: f.fl_y.or(self.fl_y),
            cx: f.cx.or(self.cx),
            cy: f.cy.or(self.cy),
            w: f.w.or(self.w),
            h: f.h.or(self.h),
            camera_angle_x: f.camera_angle_x.or(self.camera_angle_x),
            camera_angle_y: f.camera_angle_y.or(self.camera_angle_y),
            k1: f.k1.or(self.k1),
            k2: f.k2.or(self.k2),
            k3: f.k3.or(self.k3),
            k4: f.k4.or(self.k4),
            p1: f.p1.or(self.p1),
            p2: f.p2.or(self.p2),
        }
    }

    /// Intrinsics for an image of `(w, h)` pixels on disk.
    fn intrinsics(&self, path: &Path, frame: usize, img_w: usize, img_h: usize) -> Result<Intrinsics, DatasetError> {
        let field = |n: &str| format!("frames[{frame}].{n}");
        let bad = |n: &str, e: &str| DatasetError::Field { path: path.display().to_string(), field: field(n), expected: e.into() };
        for (n, v) in [("k1", self.k1), ("k2", self.k2), ("k3", self.k3), ("k4", self.k4), ("p1", self.p1), ("p2", self.p2)] {
            if let Some(v) = v {
                if v != 0.0 {
                    return Err(DatasetError::Distortion { path: path.display().to_string(), field: field(n), value: v });
                }
            }
        }
        let (w, h) = (self.w.map(|v| v as usize).unwrap_or(img_w), self.h.map(|v| v as usize).unwrap_or(img_h));
        if (w, h) != (img_w, img_h) {
            return Err(DatasetError::SizeMismatch { path: path.display().to_string(), actual_w: img_w, actual_h: img_h, expected_w: w, expected_h: h });
        }
        let fx = match (self.fl_x, self.camera_angle_x) {
            (Some(f), _) => f,
            (None, Some(a)) => 0.5 * w as f64 / (0.5 * a).tan(),
            (None, None) => return Err(bad("fl_x", "fl_x or camera_angle_x")),
        };
        let fy = match (self.fl_y, self.camera_angle_y) {
            (Some(f), _) => f,
            (None, Some(a)) => 0.5 * h as f64 / (0.5 * a).tan(),
            (None, None) => fx,
        };
        if !(fx.is_finite() && fx > 0.0) {
            return Err(bad("fl_x", "a positive focal length in pixels"));
        }
        if !(fy.is_finite() && fy > 0.0) {
            return Err(bad("fl_y", "a positive focal length in pixels"));
        }
        let cx = self.cx.unwrap_or(0.5 * w as f64);
        let cy = self.cy.unwrap_or(0.5 * h as f64);
        if !(cx.is_finite() && cy.is_finite()) {
            return Err(bad("cx", "finite principal point"));
        }
        let k = Intrinsics { width: w, height: h, fx: fx as f32, fy: fy as f32, cx: cx as f32, cy: cy as f32 };
        if !([k.fx, k.fy, k.cx, k.cy].iter().all(|v| v.is_finite()) && k.fx >= 1e-3 && k.fy >= 1e-3) {
            return Err(bad("fl_x", "focal lengths of at least 0.001 pixel and a principal point within the f32 range"));
        }
        Ok(k)
    }
}

pub fn load(path: &Path, dir: &Path, opts: &LoadOptions) -> Result<Dataset, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::Io { path: path.display().to_string(), err: e })?;
    let tf: TransformsFile = serde_json::from_str(&text).map_err(|e| DatasetError::Json { path: path.display().to_string(), err: e })?;
    let top: Lens = tf.lens.clone();
    if tf.frames.is_empty() {
        return Err(DatasetError::EmptySplit { path: path.display().to_string(), split: "frames" });
    }
    let scene_box = match (tf.aabb, scene_info_box(dir)?) {
        (Some([lo, hi]), _) => {
            let b = Aabb::new(Vec3::new(lo[0] as f32, lo[1] as f32, lo[2] as f32), Vec3::new(hi[0] as f32, hi[1] as f32, hi[2] as f32));
            if !(b.min.is_finite() && b.max.is_finite() && b.size().is_finite() && b.min.cmplt(b.max).all()) {
                return Err(DatasetError::Field { path: path.display().to_string(), field: "aabb".into(), expected: "[[min],[max]] with min < max, within the f32 range".into() });
            }
            b
        }
        (None, Some(b)) => b,
        (None, None) => {
            let s = tf.aabb_scale.unwrap_or(1.0);
            if !(s.is_finite() && s > 0.0 && (s as f32).is_finite() && s as f32 > 0.0 && (2.0 * s as f32).is_finite()) {
                return Err(DatasetError::Field { path: path.display().to_string(), field: "aabb_scale".into(), expected: "a positive number".into() });
            }
            Aabb::cube(s as f32)
        }
    };
    let poses = parse_poses(tf.frames.iter().map(|f| &f.transform_matrix), path)?;
    let split_of = |i: usize, file: &str| -> Split {
        let name = Path::new(file).file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let listed = |l: &Option<Vec<String>>| l.as_ref().is_some_and(|v| v.iter().any(|x| x == file || x.ends_with(&name)));
        if tf.test_filenames.is_some() || tf.train_filenames.is_some() {
            if listed(&tf.test_filenames) {
                Split::Test
            } else if listed(&tf.train_filenames) {
                Split::Train
            } else {
                Split::Val
            }
        } else if opts.holdout_every > 0 && i.is_multiple_of(opts.holdout_every) {
            Split::Test
        } else {
            Split::Train
        }
    };
    let frames: Vec<(Split, Frame)> = tf
        .frames
        .par_iter()
        .zip(poses)
        .enumerate()
        .filter(|(i, (f, _))| opts.splits.contains(&split_of(*i, &f.file_path)))
        .map(|(i, (f, pose))| {
            let file = resolve_image(dir, &f.file_path, false);
            let lens = top.overlay(&f.lens);
            let ((w, h), image, alpha_channel) = load_image(&file, opts.downscale)?;
            let k = lens.intrinsics(path, i, w, h)?.downscaled(opts.downscale.max(1));
            Ok((split_of(i, &f.file_path), Frame { camera: Camera { intrinsics: k, world_from_camera: pose }, image, file, alpha_channel }))
        })
        .collect::<Result<_, DatasetError>>()?;
    let mut ds = Dataset {
        root: dir.to_path_buf(),
        name: dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        dialect: Dialect::InstantNgp,
        train: vec![],
        val: vec![],
        test: vec![],
        scene_box,
        background: opts.background,
        has_alpha: false,
    };
    for (s, f) in frames {
        match s {
            Split::Train => ds.train.push(f),
            Split::Val => ds.val.push(f),
            Split::Test => ds.test.push(f),
        }
    }
    Ok(ds)
}
