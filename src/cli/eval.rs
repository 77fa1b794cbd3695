//! `cnerf eval`: render every view of a dataset split and score it (PSNR on the whole image and on
//! the object pixels, SSIM; display values, the ground truth and the render blended onto the
//! dataset background by the same `--blend`), print a table and write a JSON report.

use super::render::{load_split, scene_dataset};
use super::train::DataArgs;
use crate::dataset::Split;
use crate::math::blend::AlphaBlend;
use crate::metrics::{changed_mask, score_render_changed, Scoring};
use crate::render::load::load_render_set;
use crate::render::{check_spp, RenderOptions, RenderOutputs};
use anyhow::{bail, Context};
use clap::Args;
use serde::Serialize;
use crate::dataset::Frame;
use crate::render::load::LoadedScene;
use crate::renderer::mlp::Weights;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A run directory, or volume / instance files (then --renderer and --out are required).
    #[arg(required_unless_present = "images")]
    pub inputs: Vec<PathBuf>,
    /// Renderer file (default: the run's).
    #[arg(long)]
    pub renderer: Option<PathBuf>,
    /// Dataset to score against (default: the one in the run's summary.json).
    #[arg(long)]
    pub data: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = Split::Test)]
    pub split: Split,
    /// JSON report (default: DIR/eval_<split>.json).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Rays per pixel, a square number (1, 4, 9, ...): stratified over the pixel, box filtered.
    #[arg(long, default_value_t = 1)]
    pub spp: usize,
    #[command(flatten)]
    pub march: super::render::MarchArgs,
    /// Score renders already on disk instead of rendering: DIR/<view>.exr (straight linear RGBA,
    /// as `cnerf render` writes them, `--together` included) against --data.
    #[arg(long, requires = "data", conflicts_with_all = ["inputs", "renderer"])]
    pub images: Option<PathBuf>,
    /// The unedited scene's ground truth (same cameras): also score the pixels the edit changed,
    /// those where the two ground truths differ by more than one 8-bit level.
    #[arg(long)]
    pub changed_against: Option<PathBuf>,
    /// Score appearance-corrected runs: `left-half` fits each view's colour correction (affine in
    /// linear light) on its left half and scores its right half, with and without the fit.
    #[arg(long, value_enum, default_value_t = ColourFit::None)]
    pub colour_fit: ColourFit,
    #[command(flatten)]
    pub data_args: DataArgs,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize)]
pub enum ColourFit {
    None,
    LeftHalf,
}

#[derive(Serialize)]
struct EvalView {
    scene: String,
    view: String,
    psnr: f64,
    /// PSNR over the pixels whose ground-truth alpha is above 0 (null when there are none).
    psnr_object: Option<f64>,
    /// PSNR over the pixels the edit changed (with --changed-against).
    psnr_changed: Option<f64>,
    changed_fraction: Option<f64>,
    ssim: f64,
    /// With --colour-fit left-half: the right half as rendered, and after the left-half fit.
    psnr_right: Option<f64>,
    psnr_right_fitted: Option<f64>,
}

#[derive(Serialize)]
struct EvalReport {
    split: &'static str,
    /// How straight alpha was blended onto the background (`Srgb`: the field's convention).
    blend: AlphaBlend,
    /// Display background the views were scored on.
    background: [f32; 3],
    spp: usize,
    /// Marching step of the renders, in voxels of the volume.
    step_per_voxel: f32,
    /// The renderer, or the directory of pre-rendered images (--images).
    renderer_file: String,
    views: Vec<EvalView>,
    mean_psnr: f64,
    /// Mean over the views that have object pixels.
    mean_psnr_object: Option<f64>,
    /// Mean over the views with changed pixels (with --changed-against).
    mean_psnr_changed: Option<f64>,
    mean_ssim: f64,
    colour_fit: ColourFit,
    mean_psnr_right: Option<f64>,
    mean_psnr_right_fitted: Option<f64>,
}

fn mean_of(v: impl Iterator<Item = Option<f64>>) -> Option<f64> {
    let xs: Vec<f64> = v.flatten().collect();
    (!xs.is_empty()).then(|| xs.iter().sum::<f64>() / xs.len() as f64)
}

fn db(p: Option<f64>) -> String {
    p.map(|p| format!("{p:.2} dB")).unwrap_or_else(|| "-".into())
}

/// A view rendered earlier: `DIR/<view>.exr` as straight linear RGBA, made premultiplied.
fn read_render(dir: &std::path::Path, view: &str) -> anyhow::Result<RenderOutputs> {
    let p = dir.join(format!("{view}.exr"));
    let l = crate::io::read_exr(&p).with_context(|| format!("reading the render of view {view}"))?;
    let px = &l.rgba.pixels;
    Ok(RenderOutputs {
        width: l.rgba.width,
        height: l.rgba.height,
        premultiplied: px.iter().map(|q| [q[0] * q[3], q[1] * q[3], q[2] * q[3]]).collect(),
        opacity: px.iter().map(|q| q[3]).collect(),
        z: l.depth.unwrap_or_else(|| vec![f32::INFINITY; px.len()]),
        samples: 0,
    })
}

/// Where the scored views come from.
enum Source<'a> {
    /// Rendered from a scene here.
    Render { scene: &'a LoadedScene, weights: &'a Weights<f32> },
    /// Read from `DIR/<view>.exr`.
    Images(&'a Path),
}

impl Source<'_> {
    fn view(&self, frame: &Frame, view: &str, opts: &RenderOptions) -> anyhow::Result<RenderOutputs> {
        match self {
            Source::Render { scene, weights } => Ok(scene.render_cpu(&frame.camera, weights, opts)),
            Source::Images(dir) => read_render(dir, view),
        }
    }
}

pub fn run(a: &EvalArgs) -> anyhow::Result<()> {
    check_spp(a.spp).map_err(anyhow::Error::msg)?;
    let step_per_voxel = a.march.step_per_voxel()?;
    let set = match &a.images {
        Some(_) => None,
        None => Some(load_render_set(&a.inputs, a.renderer.as_deref())?),
    };
    // (scene name, dataset, source); the report's default directory; what rendered the views
    let (jobs, default_dir, renderer_file) = match (&set, &a.images) {
        (Some(set), _) => {
            let jobs = set.scenes.iter().map(|scene| Ok((scene.name.clone(), scene_dataset(set, scene, a.data.as_deref())?, Source::Render { scene, weights: &set.weights }))).collect::<anyhow::Result<Vec<_>>>()?;
            (jobs, set.run_dir.clone(), set.renderer_file.display().to_string())
        }
        (None, Some(dir)) => {
            let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            (vec![(name, a.data.clone().expect("clap: --images requires --data"), Source::Images(dir))], Some(dir.clone()), dir.display().to_string())
        }
        (None, None) => unreachable!("clap: inputs are required without --images"),
    };
    let out = match (&a.out, default_dir) {
        (Some(p), _) => p.clone(),
        (None, Some(d)) => d.join(format!("eval_{}.json", a.split.name())),
        (None, None) => bail!("--out FILE.json is required when evaluating volume files"),
    };
    let blend = a.data_args.blend.unwrap_or_default();
    let opts = RenderOptions { spp: a.spp, step_per_voxel, ..RenderOptions::default() };
    let before = match &a.changed_against {
        Some(p) => Some(load_split(p, a.split, &a.data_args).with_context(|| "--changed-against")?),
        None => None,
    };
    let mut views = vec![];
    let mut background = [1.0; 3];
    println!("{:<16} {:<16} {:>9} {:>10} {:>10} {:>7}", "scene", "view", "PSNR", "object", "changed", "SSIM");
    for (name, ds_path, source) in jobs {
        let ds = load_split(&ds_path, a.split, &a.data_args)?;
        background = ds.background;
        let scoring = Scoring { blend, background: ds.background };
        let frames = ds.split(a.split);
        if let Some(b) = &before {
            let bf = b.split(a.split);
            anyhow::ensure!(bf.len() == frames.len(), "--changed-against {}: {} {} views, but {} has {}", b.root.display(), bf.len(), a.split.name(), ds_path.display(), frames.len());
        }
        for (i, frame) in frames.iter().enumerate() {
            let view = frame.file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            let rendered = source.view(frame, &view, &opts)?;
            anyhow::ensure!(
                (rendered.width, rendered.height) == (frame.image.width, frame.image.height),
                "view {view}: the render is {}x{} but the ground truth is {}x{}",
                rendered.width,
                rendered.height,
                frame.image.width,
                frame.image.height
            );
            let mask = match &before {
                Some(b) => {
                    let bf = &b.split(a.split)[i];
                    anyhow::ensure!((bf.image.width, bf.image.height) == (frame.image.width, frame.image.height), "--changed-against: view {view} has another size in the unedited ground truth");
                    Some(changed_mask(&frame.image, &bf.image, scoring))
                }
                None => None,
            };
            let s = score_render_changed(frame, &rendered, scoring, true, mask.as_deref());
            let ssim = s.ssim.unwrap_or(f64::NAN);
            let fit = (a.colour_fit == ColourFit::LeftHalf).then(|| crate::metrics::score_colour_fit(frame, &rendered, scoring));
            let fit_text = fit.map(|f| format!("  right half {:.2} dB, fitted {:.2} dB", f.psnr_right, f.psnr_right_fitted)).unwrap_or_default();
            println!("{:<16} {:<16} {:>6.2} dB {:>10} {:>10} {:>7.4}{fit_text}", name, s.view, s.psnr, db(s.psnr_object), db(s.psnr_changed), ssim);
            views.push(EvalView { scene: name.clone(), view: s.view, psnr: s.psnr, psnr_object: s.psnr_object, psnr_changed: s.psnr_changed, changed_fraction: s.changed_fraction, ssim, psnr_right: fit.map(|f| f.psnr_right), psnr_right_fitted: fit.map(|f| f.psnr_right_fitted) });
        }
    }
    let n = views.len().max(1) as f64;
    let mean_psnr = views.iter().map(|v| v.psnr).sum::<f64>() / n;
    let mean_psnr_object = mean_of(views.iter().map(|v| v.psnr_object));
    let mean_psnr_changed = mean_of(views.iter().map(|v| v.psnr_changed));
    let mean_ssim = views.iter().map(|v| v.ssim).sum::<f64>() / n;
    let changed = if a.changed_against.is_some() {
        let frac = mean_of(views.iter().map(|v| v.changed_fraction)).unwrap_or(0.0);
        format!("  changed {} ({:.1} % of pixels)", db(mean_psnr_changed), 100.0 * frac)
    } else {
        String::new()
    };
    let mean_psnr_right = mean_of(views.iter().map(|v| v.psnr_right));
    let mean_psnr_right_fitted = mean_of(views.iter().map(|v| v.psnr_right_fitted));
    let fit_text = match (mean_psnr_right, mean_psnr_right_fitted) {
        (Some(r), Some(f)) => format!("  right half {r:.2} dB, with the left-half colour fit {f:.2} dB"),
        _ => String::new(),
    };
    println!("PSNR {mean_psnr:.2} dB  object {}{changed}  SSIM {mean_ssim:.4}{fit_text}  ({} views, {} blend, {} spp, step {} voxel)", db(mean_psnr_object), views.len(), blend.name(), a.spp, step_per_voxel);
    let report = EvalReport { split: a.split.name(), blend, background, spp: a.spp, step_per_voxel, renderer_file, views, mean_psnr, mean_psnr_object, mean_psnr_changed, mean_ssim, colour_fit: a.colour_fit, mean_psnr_right, mean_psnr_right_fitted };
    let json = serde_json::to_string_pretty(&report)?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    crate::io::atomic_write(&out, json.as_bytes()).with_context(|| format!("writing {}", out.display()))?;
    println!("report {}", out.display());
    Ok(())
}
