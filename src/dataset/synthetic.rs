//! NeRF-synthetic ("Blender") dialect: `transforms_{train,val,test}.json` with `camera_angle_x` and
//! `frames[] { file_path (no extension), transform_matrix, rotation? }`.

use super::{load_image, parse_poses, resolve_image, scene_info_box, Aabb, Dataset, DatasetError, Dialect, Frame, LoadOptions, Split};
use crate::camera::{Camera, Intrinsics};
use rayon::prelude::*;
use serde::Deserialize;
use std::path::Path;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct TransformsFile {
    camera_angle_x: f64,
    frames: Vec<FrameJson>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FrameJson {
    file_path: String,
    transform_matrix: Vec<Vec<f64>>,
    /// Blender's per-frame rotation; unused.
    #[serde(default)]
    #[allow(dead_code)]
    rotation: Option<f64>,
    /// Depth map beside the image (e.g. `.npy`); unused.
    #[serde(default)]
    #[allow(dead_code)]
    depth_file_path: Option<String>,
}

/// Box used when the dataset does not state one: the Blender scenes' `[-1.5, 1.5]^3`.
pub const DEFAULT_BOX_HALF: f32 = 1.5;

pub fn load(dir: &Path, opts: &LoadOptions) -> Result<Dataset, DatasetError> {
    let mut ds = Dataset {
        root: dir.to_path_buf(),
        name: dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
        dialect: Dialect::NerfSynthetic,
        train: vec![],
        val: vec![],
        test: vec![],
        scene_box: scene_info_box(dir)?.unwrap_or(Aabb::cube(DEFAULT_BOX_HALF)),
        background: opts.background,
        has_alpha: false,
    };
    for split in [Split::Train, Split::Val, Split::Test] {
        let name = split.name();
        let path = dir.join(format!("transforms_{name}.json"));
        if !opts.splits.contains(&split) || !path.is_file() {
            continue;
        }
        let frames = load_split(&path, dir, opts)?;
        if frames.is_empty() {
            return Err(DatasetError::EmptySplit { path: path.display().to_string(), split: name });
        }
        match split {
            Split::Train => ds.train = frames,
            Split::Val => ds.val = frames,
            Split::Test => ds.test = frames,
        }
    }
    Ok(ds)
}

fn load_split(path: &Path, dir: &Path, opts: &LoadOptions) -> Result<Vec<Frame>, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::Io { path: path.display().to_string(), err: e })?;
    let tf: TransformsFile = serde_json::from_str(&text).map_err(|e| DatasetError::Json { path: path.display().to_string(), err: e })?;
    // (checked in f32, as used: a tiny angle would round to 0 and give an infinite focal length)
    let a32 = tf.camera_angle_x as f32;
    if !(1e-6..std::f32::consts::PI).contains(&a32) {
        return Err(DatasetError::Field { path: path.display().to_string(), field: "camera_angle_x".into(), expected: "an angle in [1e-6, pi) radians".into() });
    }
    let poses = parse_poses(tf.frames.iter().map(|f| &f.transform_matrix), path)?;
    tf.frames
        .par_iter()
        .zip(poses)
        .map(|(f, pose)| {
            let file = resolve_image(dir, &f.file_path, true);
            let ((full_w, full_h), image, alpha_channel) = load_image(&file, opts.downscale)?;
            let k = Intrinsics::from_fov_x(full_w, full_h, tf.camera_angle_x as f32).downscaled(opts.downscale.max(1));
            Ok(Frame { camera: Camera { intrinsics: k, world_from_camera: pose }, image, file, alpha_channel })
        })
        .collect()
}
