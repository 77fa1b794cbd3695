//! `cnerf render`: render a run's volumes (or volume files) from dataset views, an orbit or a
//! nerfstudio camera path into `OUT/<scene>/<view>.png` (8-bit sRGB) and `.exr` (linear RGBA, Z).

use super::train::{Background as DataBackground, DataArgs};
use crate::backend::{Backend, BackendChoice};
use crate::camera::{Camera, Intrinsics};
use crate::dataset::{load, LoadOptions, Split};
use crate::render::camera_path::{load_camera_path, Orbit, UpAxis};
use crate::render::camera_range::orbit_cameras;
use crate::render::load::{load_render_set, LoadedScene, RenderSet};
use crate::edit::Transform;
use crate::render::multi::{render_image_multi, world_box, PlacedVolume};
use crate::math::blend::AlphaBlend;
use crate::render::{check_spp, RenderOptions};
use crate::volume::Similarity;
use anyhow::{bail, Context};
use clap::Args;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// `--step-per-voxel`, shared by `render`, `eval` and `view`.
#[derive(clap::Args, Debug, Clone, Copy)]
pub struct MarchArgs {
    /// Marching step in voxels of the volume (default: the training default, so renders march as
    /// the volume was trained). Larger steps render faster: the README's "Marching step" section
    /// (under Performance) has the measured cost in PSNR.
    #[arg(long = "step-per-voxel", default_value_t = crate::render::DEFAULT_STEP_PER_VOXEL)]
    step_per_voxel: f32,
}

impl MarchArgs {
    /// The step, checked ([`crate::render::check_step_per_voxel`]).
    pub fn step_per_voxel(&self) -> anyhow::Result<f32> {
        crate::render::check_step_per_voxel(self.step_per_voxel).map_err(anyhow::Error::msg)
    }
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    /// A run directory (from `cnerf train` / `cnerf fit`), or one or more volume files (then
    /// --renderer is required).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Output directory: OUT/<scene>/<view>.png and .exr.
    #[arg(long)]
    pub out: PathBuf,
    /// Renderer file (default: the run's).
    #[arg(long)]
    pub renderer: Option<PathBuf>,
    /// Render the views of this dataset split (the default, with `test`).
    #[arg(long, value_enum, conflicts_with_all = ["orbit", "camera_path"])]
    pub split: Option<Split>,
    /// Dataset for --split (default: the one in the run's summary.json).
    #[arg(long, conflicts_with_all = ["orbit", "camera_path"])]
    pub data: Option<PathBuf>,
    /// Render N views on an orbit around the scene box.
    #[arg(long, conflicts_with = "camera_path")]
    pub orbit: Option<usize>,
    /// Render a nerfstudio camera_path.json.
    #[arg(long)]
    pub camera_path: Option<PathBuf>,
    /// Image width (orbit default 200; dataset and camera-path views are rescaled).
    #[arg(long)]
    pub width: Option<usize>,
    /// Image height (orbit default 200; dataset and camera-path views are rescaled).
    #[arg(long)]
    pub height: Option<usize>,
    /// PNG background; `none` writes straight RGBA with alpha.
    #[arg(long, value_enum, default_value_t = OutBackground::White)]
    pub background: OutBackground,
    /// How the PNG blends straight alpha onto --background: srgb (on the encoded values, the
    /// field's convention) or linear (in linear light). EXR always holds straight linear RGBA.
    #[arg(long, value_enum, default_value_t = AlphaBlend::Srgb)]
    pub blend: AlphaBlend,
    /// Rays per pixel, a square number (1, 4, 9, ...): stratified over the pixel, box filtered.
    #[arg(long, default_value_t = 1)]
    pub spp: usize,
    #[command(flatten)]
    pub march: MarchArgs,
    /// What an orbit circles: `train` follows the training cameras' range when the scene's dataset
    /// is known (their median distance and elevation, over their azimuth arc), else the box;
    /// `box` always circles the scene box (fitted to the view, at --elevation).
    #[arg(long, value_enum, default_value_t = OrbitRange::Train)]
    pub orbit_range: OrbitRange,
    /// Orbit up axis.
    #[arg(long, value_enum, default_value_t = UpAxis::Z)]
    pub up: UpAxis,
    /// Orbit elevation in degrees (default: the training cameras' median when the orbit follows
    /// them, else 20).
    #[arg(long, allow_negative_numbers = true)]
    pub elevation: Option<f32>,
    /// Downscale dataset views by this integer factor.
    #[arg(long, default_value_t = 1)]
    pub downscale: usize,
    /// Compute backend: cpu (reference), wgpu (GPU, or a software adapter), auto (a hardware GPU if any, else cpu).
    /// (--together renders on the CPU.)
    #[arg(long, value_enum, default_value_t = BackendChoice::Cpu)]
    pub backend: BackendChoice,
    /// Render all given volumes together into OUT/together/, composited along every ray by
    /// sample depth (dataset views come from the first scene's dataset or --data).
    #[arg(long)]
    pub together: bool,
    /// With --together: where each volume sits in the world, in input order, as an edit-language
    /// transform in RON, e.g. "(translate: (0.3, 0.0, 0.0), rotate: (axis: (0, 0, 1), degrees: 30), scale: 0.6)"
    /// (scale, then rotate about the pivot — default the volume's box centre — then translate).
    /// Volumes without one stay where they are.
    #[arg(long, requires = "together")]
    pub place: Vec<String>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OrbitRange {
    Train,
    Box,
}

/// The range of the training cameras of `scene`'s dataset about its box centre, if known.
pub(super) fn training_range(scene: &LoadedScene, up: UpAxis) -> anyhow::Result<Option<crate::render::camera_range::CameraRange>> {
    let Some(ds) = &scene.dataset else { return Ok(None) };
    let data = DataArgs { downscale: 1, scene_box: None, background: DataBackground::White, blend: None };
    let ds = load_split(ds, Split::Train, &data)?;
    let cams: Vec<Camera> = ds.split(Split::Train).iter().map(|f| f.camera).collect();
    Ok(crate::render::camera_range::CameraRange::of(&cams, scene.world_box().centre(), up))
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum OutBackground {
    White,
    Black,
    None,
}

impl OutBackground {
    fn colour(self) -> Option<[f32; 3]> {
        match self {
            OutBackground::White => Some([1.0; 3]),
            OutBackground::Black => Some([0.0; 3]),
            OutBackground::None => None,
        }
    }
}

/// Where the views come from, resolved before any rendering.
enum Views {
    Split { split: Split, data: Option<PathBuf> },
    Orbit(Orbit),
    Path(Vec<Camera>),
}

/// The dataset a scene's split views come from: `--data` (only with one scene) or the run's record.
pub(super) fn scene_dataset(set: &RenderSet, scene: &LoadedScene, data: Option<&Path>) -> anyhow::Result<PathBuf> {
    match data {
        Some(d) if set.scenes.len() == 1 => Ok(d.to_path_buf()),
        Some(_) => bail!("--data names one dataset but there are {} scenes; leave it out to use each scene's own dataset", set.scenes.len()),
        None => scene.dataset.clone().with_context(|| {
            format!("scene `{}`: no dataset known (none recorded in a run's summary.json, or it no longer exists): pass --data DATASET", scene.name)
        }),
    }
}

/// Load the frames of one split of a dataset (only that split's images).
pub(super) fn load_split(path: &Path, split: Split, data: &DataArgs) -> anyhow::Result<crate::dataset::Dataset> {
    let opts = LoadOptions { splits: vec![split], ..data.options()? };
    let ds = load(path, &opts).with_context(|| format!("loading dataset {}", path.display()))?;
    if ds.split(split).is_empty() {
        bail!("dataset {}: the {} split has no views", path.display(), split.name());
    }
    Ok(ds)
}

/// Rescale intrinsics to `size`, keeping the field of view (one side given: keep the aspect).
fn resized(k: Intrinsics, width: Option<usize>, height: Option<usize>) -> Intrinsics {
    let (w, h) = match (width, height) {
        (None, None) => return k,
        (Some(w), Some(h)) => (w, h),
        (Some(w), None) => (w, ((k.height * w) as f32 / k.width as f32).round().max(1.0) as usize),
        (None, Some(h)) => (((k.width * h) as f32 / k.height as f32).round().max(1.0) as usize, h),
    };
    let (sx, sy) = (w as f32 / k.width as f32, h as f32 / k.height as f32);
    Intrinsics { width: w, height: h, fx: k.fx * sx, fy: k.fy * sy, cx: k.cx * sx, cy: k.cy * sy }
}

pub fn run(a: &RenderArgs) -> anyhow::Result<()> {
    for (flag, v) in [("--width", a.width), ("--height", a.height), ("--orbit", a.orbit)] {
        if v == Some(0) {
            bail!("{flag} must be at least 1");
        }
    }
    anyhow::ensure!(a.downscale >= 1, "--downscale must be at least 1");
    if let Some(e) = a.elevation {
        anyhow::ensure!(e.is_finite() && e.abs() < 90.0, "--elevation must be strictly between -90 and 90 degrees");
    }
    // resolve the views before loading anything heavy
    let views = if let Some(p) = &a.camera_path {
        let size = match (a.width, a.height) {
            (Some(w), Some(h)) => Some((w, h)),
            (None, None) => None,
            _ => bail!("--camera-path: give both --width and --height, or neither"),
        };
        let path = load_camera_path(p, size)?;
        if !path.unknown_keys.is_empty() {
            eprintln!("warning: {}: ignoring unknown keys {}", p.display(), path.unknown_keys.join(", "));
        }
        Views::Path(path.cameras)
    } else if let Some(n) = a.orbit {
        let d = Orbit::default();
        Views::Orbit(Orbit { views: n, width: a.width.unwrap_or(d.width), height: a.height.unwrap_or(d.height), elevation_deg: a.elevation.unwrap_or(d.elevation_deg), up: a.up, ..d })
    } else {
        Views::Split { split: a.split.unwrap_or(Split::Test), data: a.data.clone() }
    };
    let backend = Backend::select(a.backend)?;
    if backend.is_gpu() {
        println!("backend {}", backend.describe());
    }
    check_spp(a.spp).map_err(anyhow::Error::msg)?;
    let step_per_voxel = a.march.step_per_voxel()?;
    let set = load_render_set(&a.inputs, a.renderer.as_deref())?;
    let data_args = DataArgs { downscale: a.downscale, scene_box: None, background: DataBackground::White, blend: None };
    let opts = RenderOptions { spp: a.spp, step_per_voxel, ..RenderOptions::default() };
    if a.together {
        if backend.is_gpu() {
            eprintln!("note: --together composites several volumes on the CPU (not on wgpu yet)");
        }
        return render_together(a, &set, &views, &data_args, &opts);
    }
    if !a.place.is_empty() {
        bail!("--place needs --together");
    }
    let (mut total_ms, mut frames) = (0.0f64, 0usize);
    for scene in &set.scenes {
        let cams: Vec<(String, Camera)> = match &views {
            Views::Split { split, data } => {
                let ds_path = scene_dataset(&set, scene, data.as_deref())?;
                let ds = load_split(&ds_path, *split, &data_args)?;
                split_cameras(&ds, *split, a)
            }
            Views::Orbit(o) => {
                let range = match a.orbit_range {
                    OrbitRange::Train => training_range(scene, a.up)?,
                    OrbitRange::Box => None,
                };
                if let Some(r) = &range {
                    println!(
                        "{}: orbit follows the {} training cameras: distance {:.2}, elevation {:.1} deg{}, azimuth {:.0}..{:.0} deg (--orbit-range box circles the box)",
                        scene.name,
                        r.cameras,
                        r.distance[1],
                        a.elevation.unwrap_or(r.elevation_deg[1]),
                        if a.elevation.is_some() { " (--elevation)" } else { " (their median)" },
                        r.azimuth_deg[0],
                        r.azimuth_deg[1]
                    );
                }
                orbit_cameras(o, scene.world_box(), range.as_ref(), a.elevation).into_iter().enumerate().map(|(i, c)| (format!("orbit_{i:03}"), c)).collect()
            }
            Views::Path(cams) => cams.iter().enumerate().map(|(i, c)| (format!("frame_{i:05}"), *c)).collect(),
        };
        let dir = a.out.join(&scene.name);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        // an instance file's volumes are composited by depth on the CPU
        let renderer = match scene.is_plain() {
            true => Some(backend.scene(&set.renderer, &set.weights, scene.volume.view(), &scene.occupancy).with_context(|| format!("scene `{}`", scene.name))?),
            false => {
                if backend.is_gpu() {
                    let what = if scene.hash.is_some() { "is a hash-grid scene: rendered on the CPU (not on wgpu yet)" } else { "holds several placed volumes: composited on the CPU" };
                    eprintln!("note: {} {what}", scene.volume_file.display());
                }
                None
            }
        };
        for (view, cam) in &cams {
            let t0 = Instant::now();
            let out = match &renderer {
                Some(r) => r.render(cam, &opts).with_context(|| format!("rendering {}/{view}", scene.name))?,
                None => scene.render_cpu(cam, &set.weights, &opts),
            };
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            out.write_view(&dir, view, a.background.colour(), a.blend)?;
            println!("{}/{view}  {}x{}  {ms:8.1} ms  {} samples", scene.name, out.width, out.height, out.samples);
            total_ms += ms;
            frames += 1;
        }
    }
    if frames > 0 {
        println!("mean {:.1} ms/frame over {frames} frames -> {}", total_ms / frames as f64, a.out.display());
    }
    Ok(())
}

/// The named cameras of a dataset split, resized to `--width` / `--height`.
fn split_cameras(ds: &crate::dataset::Dataset, split: Split, a: &RenderArgs) -> Vec<(String, Camera)> {
    ds.split(split)
        .iter()
        .enumerate()
        .map(|(i, f)| {
            let name = f.file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| format!("{}_{i:03}", split.name()));
            (name, Camera { intrinsics: resized(f.camera.intrinsics, a.width, a.height), ..f.camera })
        })
        .collect()
}

/// Parse the `--place` transforms (one per volume, identity where missing).
fn placements(a: &RenderArgs, set: &RenderSet) -> anyhow::Result<Vec<Similarity>> {
    if a.place.len() > set.scenes.len() {
        bail!("--place given {} times for {} volumes", a.place.len(), set.scenes.len());
    }
    set.scenes
        .iter()
        .enumerate()
        .map(|(i, sc)| {
            let Some(text) = a.place.get(i) else { return Ok(Similarity::IDENTITY) };
            let t: Transform = crate::edit::plan::ron_options().from_str(text).map_err(|e| anyhow::anyhow!("--place #{} `{text}`: column {}: {}", i + 1, e.position.col, e.code))?;
            if let Some(p) = t.problem() {
                bail!("--place #{} `{text}`: degenerate transform: {p}", i + 1);
            }
            if t.deform.is_some() {
                bail!("--place #{} `{text}`: `deform` is not a placement --together can render (volumes are placed by similarities); deform with `cnerf edit` first", i + 1);
            }
            Ok(t.similarity(sc.world_box().centre()))
        })
        .collect()
}

fn render_together(a: &RenderArgs, set: &RenderSet, views: &Views, data_args: &DataArgs, opts: &RenderOptions) -> anyhow::Result<()> {
    let sims = placements(a, set)?;
    let placed: Vec<PlacedVolume> = set.scenes.iter().zip(&sims).flat_map(|(sc, s)| sc.placed(s)).collect();
    let cams: Vec<(String, Camera)> = match views {
        Views::Split { split, data } => {
            let ds_path = match data {
                Some(d) => d.clone(),
                None => set.scenes[0].dataset.clone().with_context(|| format!("scene `{}`: no dataset known: pass --data DATASET", set.scenes[0].name))?,
            };
            let ds = load_split(&ds_path, *split, data_args)?;
            split_cameras(&ds, *split, a)
        }
        Views::Orbit(o) => o.cameras(world_box(&placed)).into_iter().enumerate().map(|(i, c)| (format!("orbit_{i:03}"), c)).collect(),
        Views::Path(cams) => cams.iter().enumerate().map(|(i, c)| (format!("frame_{i:05}"), *c)).collect(),
    };
    let dir = a.out.join("together");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut total_ms = 0.0;
    for (view, cam) in &cams {
        let t0 = Instant::now();
        let out = render_image_multi(cam, &set.weights, &placed, opts);
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        out.write_view(&dir, view, a.background.colour(), a.blend)?;
        println!("together/{view}  {}x{}  {ms:8.1} ms  {} samples", out.width, out.height, out.samples);
        total_ms += ms;
    }
    println!("mean {:.1} ms/frame over {} frames of {} volumes -> {}", total_ms / cams.len().max(1) as f64, cams.len(), placed.len(), dir.display());
    Ok(())
}
