//! The dataset writer: renders every split of a rig and writes a NeRF-synthetic dataset.
//!
//! Layout under `out/`: `transforms_{train,val,test}.json` (`camera_angle_x`, frames with
//! `file_path = "./{split}/r_{i}"` and a camera-to-world OpenGL `transform_matrix`, row-major),
//! `{split}/r_{i}.png` (8-bit sRGB RGBA, alpha 0 where every sample missed), `test/r_{i}_depth.exr`
//! (linear RGBA + Z camera z-depth, `+inf` on misses) and `scene_info.json`.
//!
//! With an environment the PNGs are opaque 8-bit sRGB RGB (no alpha channel) and `scene_info.json`
//! says `"opaque": true, "background": "environment"`. With the rig's `exposure`, each image's
//! linear radiance is multiplied by its colour factors ([`super::capture`]) before encoding, and
//! `scene_info.json` records them per split and view; with `pose_noise`, `transforms_train.json`
//! holds perturbed poses and `scene_info.json` the true ones (`pose_noise.true_transform_matrix`,
//! every split). The COLMAP model, when asked for, holds the true poses.

use super::capture::{self, ColourFactors};
use super::desc::{Environment, Ground};
use super::load::LoadedScene;
use super::rig::Split;
use super::trace::{RenderedFrame, Tracer};
use super::desc::RigDesc;
use super::SceneError;
use crate::camera::Camera;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// One frame entry of a transforms file.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameJson {
    pub file_path: String,
    pub transform_matrix: [[f32; 4]; 4],
}

/// A `transforms_{split}.json` file.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TransformsJson {
    pub camera_angle_x: f32,
    pub frames: Vec<FrameJson>,
}

/// `scene_info.json`: what a loader needs beyond the transforms.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SceneInfo {
    pub scene: String,
    pub renderer: String,
    pub aabb: [[f32; 3]; 2],
    pub world_up: String,
    pub width: usize,
    pub height: usize,
    pub spp: u32,
    pub seed: u64,
    pub camera_radius: f32,
    pub background: String,
    pub objects: Vec<String>,
    /// Present (true) only with an environment: PNGs are RGB without alpha.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub opaque: bool,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub environment: Option<Environment>,
    /// The infinite ground plane (outside `aabb`, which bounds the objects only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ground: Option<Ground>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exposure: Option<ExposureInfo>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub pose_noise: Option<PoseNoiseInfo>,
}

/// One value per view of every split.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PerSplit<T> {
    pub train: Vec<T>,
    pub val: Vec<T>,
    pub test: Vec<T>,
}

impl<T> Default for PerSplit<T> {
    fn default() -> Self {
        Self { train: Vec::new(), val: Vec::new(), test: Vec::new() }
    }
}

impl<T> PerSplit<T> {
    fn get_mut(&mut self, s: Split) -> &mut Vec<T> {
        match s {
            Split::Train => &mut self.train,
            Split::Val => &mut self.val,
            Split::Test => &mut self.test,
        }
    }
}

/// The true colour factors of every image (linear light: `png_linear = clamp(render * factors)`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ExposureInfo {
    pub gain_stops: f32,
    pub white_balance: f32,
    pub per_image: PerSplit<ColourFactors>,
}

/// The true poses (camera-to-world rows) behind the noisy recorded train poses.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PoseNoiseInfo {
    pub rotation_deg: f32,
    pub translation: f32,
    pub applies_to: Vec<String>,
    pub true_transform_matrix: PerSplit<[[f32; 4]; 4]>,
}

/// What a synthesis run produced.
#[derive(Clone, Debug, PartialEq)]
pub struct SynthSummary {
    pub scene: String,
    pub frames: [usize; 3],
    pub width: usize,
    pub height: usize,
    pub seconds: f64,
}

/// Rows of `world_from_camera` (glam stores columns).
pub fn matrix_rows(c: &Camera) -> [[f32; 4]; 4] {
    let m = c.world_from_camera;
    [m.row(0).to_array(), m.row(1).to_array(), m.row(2).to_array(), m.row(3).to_array()]
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<(), SceneError> {
    let mut bytes = serde_json::to_vec_pretty(value).map_err(|e| SceneError::Write { path: path.display().to_string(), message: e.to_string() })?;
    bytes.push(b'\n');
    crate::io::atomic_write(path, &bytes).map_err(|e| SceneError::Write { path: path.display().to_string(), message: e.to_string() })
}

/// Render and write the whole dataset for `scene` with camera rig `rig` (which overrides the scene's).
pub fn synthesize(scene: &LoadedScene, rig: &RigDesc, out: &Path) -> Result<SynthSummary, SceneError> {
    synthesize_with(scene, rig, out, false)
}

/// Sparse points per train view written to the COLMAP model (surface points from the exact depth).
const COLMAP_POINTS_PER_VIEW: usize = 64;

/// [`synthesize`], and with `colmap` also the true poses as a COLMAP text model in
/// `out/colmap/sparse/0/` (one PINHOLE camera, images named `train/r_0.png` …, sparse points on the
/// surfaces the train views see), so that `cnerf import colmap` can be tested against the truth.
pub fn synthesize_with(scene: &LoadedScene, rig: &RigDesc, out: &Path, colmap: bool) -> Result<SynthSummary, SceneError> {
    rig.validate()?;
    let k = rig.samples_per_axis()?;
    let start = Instant::now();
    let tracer = Tracer::new(scene);
    let mkdir = |p: &Path| std::fs::create_dir_all(p).map_err(|e| SceneError::Write { path: p.display().to_string(), message: e.to_string() });
    mkdir(out)?;
    let mut frames = [0usize; 3];
    let mut model = crate::dataset::colmap::ColmapModel::default();
    let opaque = scene.environment.is_some();
    let mut factors_all = PerSplit::default();
    let mut true_poses = PerSplit::default();
    for (s, split) in Split::ALL.iter().enumerate() {
        let dir = out.join(split.name());
        mkdir(&dir)?;
        let cams = rig.cameras(*split);
        let factors = capture::colour_factors(rig, *split);
        let recorded = capture::recorded_poses(rig, *split, &cams);
        let mut entries = Vec::with_capacity(cams.len());
        for (i, cam) in cams.iter().enumerate() {
            let RenderedFrame { mut rgba, depth } = tracer.render(cam, k);
            if let Some(f) = &factors {
                capture::apply_factors(&mut rgba, f[i].factors);
            }
            let png = dir.join(format!("r_{i}.png"));
            if opaque {
                crate::io::png_io::write_png_opaque(&png, &rgba)?;
            } else {
                crate::io::write_png(&png, &rgba)?;
            }
            if colmap {
                let m = cam.world_from_camera.as_dmat4();
                let id = model.images.len() as u32 + 1;
                model.images.push(crate::dataset::colmap::ColmapImage::from_world_from_camera_gl(id, 1, format!("{}/r_{i}.png", split.name()), &m));
                if *split == Split::Train {
                    let hits: Vec<usize> = (0..depth.len()).filter(|&p| depth[p].is_finite()).collect();
                    let step = (hits.len() / COLMAP_POINTS_PER_VIEW).max(1);
                    for &p in hits.iter().step_by(step) {
                        let ray = cam.pixel_ray(p % rig.width, p / rig.width);
                        let q = ray.origin.as_dvec3() + ray.dir.as_dvec3() * (depth[p] as f64 / ray.z_per_t as f64);
                        model.points.push(q.to_array());
                    }
                }
            }
            if *split == Split::Test {
                crate::io::write_exr(&dir.join(format!("r_{i}_depth.exr")), &rgba, Some(&depth))?;
            }
            entries.push(FrameJson { file_path: format!("./{}/r_{i}", split.name()), transform_matrix: matrix_rows(&recorded[i]) });
            true_poses.get_mut(*split).push(matrix_rows(cam));
        }
        if let Some(f) = factors {
            *factors_all.get_mut(*split) = f;
        }
        frames[s] = entries.len();
        write_json(&out.join(format!("transforms_{}.json", split.name())), &TransformsJson { camera_angle_x: rig.camera_angle_x, frames: entries })?;
    }
    let info = SceneInfo {
        scene: scene.name.clone(),
        renderer: "cnerf sdf".into(),
        aabb: [scene.bounds.min, scene.bounds.max],
        world_up: rig.world_up().label().into(),
        width: rig.width,
        height: rig.height,
        spp: rig.spp,
        seed: rig.seed,
        camera_radius: rig.radius,
        background: if opaque { "environment" } else { "transparent" }.into(),
        objects: scene.objects.iter().map(|o| o.name.clone()).collect(),
        opaque,
        environment: scene.environment,
        ground: scene.ground,
        exposure: rig.exposure.map(|x| ExposureInfo { gain_stops: x.gain_stops, white_balance: x.white_balance, per_image: factors_all }),
        pose_noise: rig.pose_noise.map(|n| PoseNoiseInfo {
            rotation_deg: n.rotation_deg,
            translation: n.translation,
            applies_to: vec!["train".into()],
            true_transform_matrix: true_poses,
        }),
    };
    write_json(&out.join("scene_info.json"), &info)?;
    if colmap {
        let k0 = rig.cameras(Split::Train).first().map(|c| c.intrinsics);
        if let Some(k0) = k0 {
            model.cameras.insert(1, crate::dataset::colmap::PinholeCamera { width: k0.width, height: k0.height, fx: k0.fx as f64, fy: k0.fy as f64, cx: k0.cx as f64, cy: k0.cy as f64 });
        }
        let dir = out.join("colmap/sparse/0");
        crate::dataset::colmap::write_model(&dir, &model).map_err(|e| SceneError::Write { path: dir.display().to_string(), message: e.to_string() })?;
    }
    Ok(SynthSummary { scene: scene.name.clone(), frames, width: rig.width, height: rig.height, seconds: start.elapsed().as_secs_f64() })
}
