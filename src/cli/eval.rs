//! `cnerf eval`: render every view of a dataset split and score it (PSNR on the whole image and on
//! the object pixels, SSIM; display values, the ground truth and the render blended onto the
//! dataset background by the same `--blend`), print a table and write a JSON report.

use super::render::{load_split, scene_dataset, split_name};
use super::train::DataArgs;
use crate::dataset::Split;
use crate::math::blend::AlphaBlend;
use crate::metrics::{score_view, Scoring};
use crate::render::load::load_render_set;
use crate::render::{check_spp, RenderOptions};
use anyhow::{bail, Context};
use clap::Args;
use serde::Serialize;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A run directory, or volume files (then --renderer and --out are required).
    #[arg(required = true)]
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
    pub data_args: DataArgs,
}

#[derive(Serialize)]
struct EvalView {
    scene: String,
    view: String,
    psnr: f64,
    /// PSNR over the pixels whose ground-truth alpha is above 0 (null when there are none).
    psnr_object: Option<f64>,
    ssim: f64,
}

#[derive(Serialize)]
struct EvalReport {
    split: &'static str,
    /// How straight alpha was blended onto the background (`Srgb`: the field's convention).
    blend: AlphaBlend,
    /// Display background the views were scored on.
    background: [f32; 3],
    spp: usize,
    renderer_file: String,
    views: Vec<EvalView>,
    mean_psnr: f64,
    /// Mean over the views that have object pixels.
    mean_psnr_object: Option<f64>,
    mean_ssim: f64,
}

pub fn run(a: &EvalArgs) -> anyhow::Result<()> {
    let set = load_render_set(&a.inputs, a.renderer.as_deref())?;
    let out = match (&a.out, &set.run_dir) {
        (Some(p), _) => p.clone(),
        (None, Some(d)) => d.join(format!("eval_{}.json", split_name(a.split))),
        (None, None) => bail!("--out FILE.json is required when evaluating volume files"),
    };
    check_spp(a.spp).map_err(anyhow::Error::msg)?;
    let blend = a.data_args.blend.unwrap_or_default();
    let opts = RenderOptions { spp: a.spp, ..RenderOptions::default() };
    let mut views = vec![];
    let mut background = [1.0; 3];
    println!("{:<16} {:<16} {:>9} {:>10} {:>7}", "scene", "view", "PSNR", "object", "SSIM");
    for scene in &set.scenes {
        let ds_path = scene_dataset(&set, scene, a.data.as_deref())?;
        let ds = load_split(&ds_path, a.split, &a.data_args)?;
        background = ds.background;
        let scoring = Scoring { blend, background: ds.background };
        for frame in ds.split(a.split) {
            let (s, _) = score_view(frame, &set.weights, &scene.volume.view(), &scene.occupancy, &opts, scoring, true);
            let ssim = s.ssim.unwrap_or(f64::NAN);
            let obj = s.psnr_object.map(|p| format!("{p:6.2} dB")).unwrap_or_else(|| "-".into());
            println!("{:<16} {:<16} {:>6.2} dB {:>10} {:>7.4}", scene.name, s.view, s.psnr, obj, ssim);
            views.push(EvalView { scene: scene.name.clone(), view: s.view, psnr: s.psnr, psnr_object: s.psnr_object, ssim });
        }
    }
    let n = views.len().max(1) as f64;
    let mean_psnr = views.iter().map(|v| v.psnr).sum::<f64>() / n;
    let objects: Vec<f64> = views.iter().filter_map(|v| v.psnr_object).collect();
    let mean_psnr_object = (!objects.is_empty()).then(|| objects.iter().sum::<f64>() / objects.len() as f64);
    let mean_ssim = views.iter().map(|v| v.ssim).sum::<f64>() / n;
    let obj = mean_psnr_object.map(|p| format!("{p:.2} dB")).unwrap_or_else(|| "-".into());
    println!("PSNR {mean_psnr:.2} dB  object {obj}  SSIM {mean_ssim:.4}  ({} views, {} blend, {} spp)", views.len(), blend.name(), a.spp);
    let report = EvalReport { split: split_name(a.split), blend, background, spp: a.spp, renderer_file: set.renderer_file.display().to_string(), views, mean_psnr, mean_psnr_object, mean_ssim };
    let json = serde_json::to_string_pretty(&report)?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    crate::io::atomic_write(&out, json.as_bytes()).with_context(|| format!("writing {}", out.display()))?;
    println!("report {}", out.display());
    Ok(())
}
