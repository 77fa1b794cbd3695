//! `cnerf eval`: render every view of a dataset split and score it (PSNR, SSIM on sRGB values
//! composited on the dataset background), print a table and write a JSON report.

use super::render::{load_split, scene_dataset, split_name};
use super::train::DataArgs;
use crate::dataset::Split;
use crate::metrics::score_view;
use crate::render::load::load_render_set;
use crate::render::RenderOptions;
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
    #[command(flatten)]
    pub data_args: DataArgs,
}

#[derive(Serialize)]
struct EvalView {
    scene: String,
    view: String,
    psnr: f64,
    ssim: f64,
}

#[derive(Serialize)]
struct EvalReport {
    split: &'static str,
    renderer_file: String,
    views: Vec<EvalView>,
    mean_psnr: f64,
    mean_ssim: f64,
}

pub fn run(a: &EvalArgs) -> anyhow::Result<()> {
    let set = load_render_set(&a.inputs, a.renderer.as_deref())?;
    let out = match (&a.out, &set.run_dir) {
        (Some(p), _) => p.clone(),
        (None, Some(d)) => d.join(format!("eval_{}.json", split_name(a.split))),
        (None, None) => bail!("--out FILE.json is required when evaluating volume files"),
    };
    let opts = RenderOptions::default();
    let mut views = vec![];
    println!("{:<16} {:<16} {:>9} {:>7}", "scene", "view", "PSNR", "SSIM");
    for scene in &set.scenes {
        let ds_path = scene_dataset(&set, scene, a.data.as_deref())?;
        let ds = load_split(&ds_path, a.split, &a.data_args)?;
        for frame in ds.split(a.split) {
            let (s, _) = score_view(frame, &set.weights, &scene.volume.view(), &scene.occupancy, &opts, ds.background, true);
            let ssim = s.ssim.unwrap_or(f64::NAN);
            println!("{:<16} {:<16} {:>6.2} dB {:>7.4}", scene.name, s.view, s.psnr, ssim);
            views.push(EvalView { scene: scene.name.clone(), view: s.view, psnr: s.psnr, ssim });
        }
    }
    let n = views.len().max(1) as f64;
    let mean_psnr = views.iter().map(|v| v.psnr).sum::<f64>() / n;
    let mean_ssim = views.iter().map(|v| v.ssim).sum::<f64>() / n;
    println!("PSNR {mean_psnr:.2} dB  SSIM {mean_ssim:.4}  ({} views)", views.len());
    let report = EvalReport { split: split_name(a.split), renderer_file: set.renderer_file.display().to_string(), views, mean_psnr, mean_ssim };
    let json = serde_json::to_string_pretty(&report)?;
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    crate::io::atomic_write(&out, json.as_bytes()).with_context(|| format!("writing {}", out.display()))?;
    println!("report {}", out.display());
    Ok(())
}
