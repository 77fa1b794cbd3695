//! `cnerf train` and `cnerf fit`.

use crate::dataset::{load, Aabb, LoadOptions};
use crate::renderer::load_renderer;
use crate::train::trainer::scene_names;
use crate::backend::{Backend, BackendChoice};
use crate::train::trainer::train_on;
use crate::train::{Budget, RendererSource, TrainConfig, TrainJob};
use anyhow::Context;
use clap::Args;
use glam::Vec3;
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct DataArgs {
    /// Downscale images by this integer factor (area filter).
    #[arg(long, default_value_t = 1)]
    pub downscale: usize,
    /// Override the scene box: minx,miny,minz,maxx,maxy,maxz (negative values allowed: -4,-4,-1,4,4,4).
    #[arg(long, allow_hyphen_values = true)]
    pub scene_box: Option<String>,
    /// Evaluation background: white (Blender protocol) or black.
    #[arg(long, value_enum, default_value_t = Background::White)]
    pub background: Background,
    /// How straight alpha is blended onto the background for training targets and scores:
    /// srgb (on the stored values, as NeRF, nerfstudio and nerfacc score; the default) or linear
    /// (in linear light). For train / fit it overrides the config's `blend`.
    #[arg(long, value_enum)]
    pub blend: Option<crate::math::blend::AlphaBlend>,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum Background {
    White,
    Black,
}

impl DataArgs {
    pub fn options(&self) -> anyhow::Result<LoadOptions> {
        let scene_box = match &self.scene_box {
            Some(text) => {
                let v: Vec<f32> = text.split(',').map(|x| x.trim().parse::<f32>()).collect::<Result<_, _>>().map_err(|_| anyhow::anyhow!("--scene-box {text}: expected six numbers minx,miny,minz,maxx,maxy,maxz"))?;
                anyhow::ensure!(v.len() == 6 && v.iter().all(|x| x.is_finite()), "--scene-box {text}: expected six finite numbers minx,miny,minz,maxx,maxy,maxz");
                let b = Aabb::new(Vec3::new(v[0], v[1], v[2]), Vec3::new(v[3], v[4], v[5]));
                anyhow::ensure!(b.min.cmplt(b.max).all(), "--scene-box: min must be below max on every axis");
                Some(b)
            }
            None => None,
        };
        anyhow::ensure!(self.downscale >= 1, "--downscale must be at least 1");
        Ok(LoadOptions {
            downscale: self.downscale,
            background: match self.background {
                Background::White => [1.0; 3],
                Background::Black => [0.0; 3],
            },
            scene_box,
            ..Default::default()
        })
    }
}

#[derive(Args, Debug)]
pub struct BudgetArgs {
    /// Wall-clock training budget in seconds (evaluation excluded). Default: 60 unless --steps.
    #[arg(long, conflicts_with = "steps")]
    pub seconds: Option<f64>,
    /// Step budget.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Training config (RON); defaults documented in the README.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seed (overrides the config's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Resume from OUT/checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// What each volume spans: auto (a contracted shell beyond the box for opaque images, the box
    /// alone for images with alpha), box, or contract[:K] (shell thickness K half box sizes,
    /// default 1, as mip-NeRF 360). Overrides the config's `space`.
    #[arg(long)]
    pub space: Option<String>,
    /// Learn a colour correction per training image (an affine map in linear light, regularised
    /// towards the identity), for photos whose exposure and white balance vary. Score such a run
    /// with `cnerf eval --colour-fit left-half`.
    #[arg(long)]
    pub colour_correction: bool,
    /// How each scene is encoded: volume (a feature volume, coarse to fine, sparse bricks) or hash
    /// (a multiresolution hash grid, Instant-NGP; the config's `Hash(..)` spec, or the default one:
    /// 8 levels × 2 features, 2^16 entries per level, resolutions 16 to 512). Overrides the config's
    /// `encoding` kind.
    #[arg(long, value_enum)]
    pub encoding: Option<EncodingArg>,
    /// Compute backend: cpu (reference), wgpu (GPU, or a software adapter), auto (a hardware GPU if any, else cpu).
    #[arg(long, value_enum, default_value_t = BackendChoice::Cpu)]
    pub backend: BackendChoice,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum EncodingArg {
    Volume,
    Hash,
    /// NeRF's positional-encoding MLP (a baseline: not editable, not fitted).
    Nerf,
}

impl BudgetArgs {
    fn resolve(&self) -> anyhow::Result<(TrainConfig, Budget)> {
        let mut cfg = match &self.config {
            Some(p) => TrainConfig::load(p)?,
            None => TrainConfig::default(),
        };
        if let Some(s) = self.seed {
            cfg.seed = s;
        }
        if self.colour_correction && cfg.colour_correction.is_none() {
            cfg.colour_correction = Some(Default::default());
        }
        match (self.encoding, cfg.encoding) {
            (Some(EncodingArg::Volume), _) => cfg.encoding = crate::train::config::EncodingChoice::Volume,
            (Some(EncodingArg::Hash), c) if c.hash_spec().is_none() => cfg.encoding = crate::train::config::EncodingChoice::default_hash(cfg.stages.iter().map(|s| s.resolution).max()),
            (Some(EncodingArg::Nerf), c) if c.nerf_spec().is_none() => cfg.encoding = crate::train::config::EncodingChoice::default_nerf(),
            _ => {}
        }
        if cfg.encoding != crate::train::config::EncodingChoice::Volume {
            // the TV term is a feature-volume regulariser
            cfg.tv_weight = 0.0;
        }
        if let Some(s) = &self.space {
            cfg.space = crate::train::config::SpaceChoice::parse(s).map_err(|e| anyhow::anyhow!("--space {e}"))?;
        }
        let budget = match (self.seconds, self.steps) {
            (Some(s), _) => {
                anyhow::ensure!(s > 0.0 && s.is_finite(), "--seconds must be positive");
                Budget::Seconds(s)
            }
            (None, Some(n)) => Budget::Steps(n),
            (None, None) => Budget::Seconds(60.0),
        };
        Ok((cfg, budget))
    }
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// One or more datasets; several share one renderer (one volume each).
    #[arg(required = true)]
    pub datasets: Vec<PathBuf>,
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub budget: BudgetArgs,
    #[command(flatten)]
    pub data: DataArgs,
}

#[derive(Args, Debug)]
pub struct FitArgs {
    /// The frozen renderer (opened read-only).
    #[arg(long)]
    pub renderer: PathBuf,
    pub dataset: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub budget: BudgetArgs,
    #[command(flatten)]
    pub data: DataArgs,
}

fn load_scenes(paths: &[PathBuf], data: &DataArgs) -> anyhow::Result<Vec<(String, crate::dataset::Dataset)>> {
    let opts = data.options()?;
    let names = scene_names(paths);
    paths.iter().zip(names).map(|(p, n)| Ok((n, load(p, &opts)?))).collect()
}

fn report(s: &crate::train::TrainSummary, out: &std::path::Path) {
    println!(
        "trained {} steps in {:.1} s (+{:.1} s evaluation): {:.2} M samples/s, {} rays",
        s.steps,
        s.train_seconds,
        s.eval_seconds,
        s.samples_per_second / 1e6,
        s.rays
    );
    for sc in &s.scenes {
        let storage = match sc.storage {
            crate::volume::VolumeStorage::Dense => "dense".to_string(),
            crate::volume::VolumeStorage::Sparse { kept } => format!("sparse, {:.1}% of bricks", kept * 100.0),
            crate::volume::VolumeStorage::Hash { bytes } => format!("hash grid, {:.1} MB", bytes as f64 / 1e6),
            crate::volume::VolumeStorage::Mlp { params } => format!("NeRF MLP, {params} parameters"),
        };
        println!("  {:<16} {:>4}^3  test PSNR {:6.2} dB  occupied {:4.1}%  ({storage}) -> {}", sc.name, sc.resolution, sc.final_test_psnr, sc.occupied_fraction * 100.0, sc.volume_file);
        println!("  {:<16} trained on {:.1}% of the bricks: {:.1} MB of features, optimiser state and gradient slots", "", sc.trained_bricks_kept * 100.0, sc.training_bytes as f64 / 1e6);
    }
    println!("log {}, plot {}", out.join("log.csv").display(), out.join("psnr_vs_time.png").display());
}

/// Resolve `--backend` (and say which one runs when it is a GPU).
fn backend(choice: BackendChoice) -> anyhow::Result<Backend> {
    let b = Backend::select(choice)?;
    if b.is_gpu() {
        println!("backend {}", b.describe());
    }
    Ok(b)
}

pub fn run_train(a: &TrainArgs) -> anyhow::Result<()> {
    let (mut config, budget) = a.budget.resolve()?;
    config.blend = a.data.blend.unwrap_or(config.blend);
    let backend = backend(a.budget.backend)?;
    let scenes = load_scenes(&a.datasets, &a.data)?;
    let s = train_on(TrainJob { scenes, config, budget, renderer: RendererSource::New, out: a.out.clone(), resume: a.budget.resume, progress: std::io::stderr().is_terminal(), init_volumes: vec![] }, &backend)?;
    report(&s, &a.out);
    Ok(())
}

pub fn run_fit(a: &FitArgs) -> anyhow::Result<()> {
    let (mut config, budget) = a.budget.resolve()?;
    config.blend = a.data.blend.unwrap_or(config.blend);
    let backend = backend(a.budget.backend)?;
    let renderer = load_renderer(&a.renderer).with_context(|| "loading the frozen renderer")?;
    config.view_dependent = renderer.spec.view_dependent;
    let scenes = load_scenes(std::slice::from_ref(&a.dataset), &a.data)?;
    let s = train_on(TrainJob { scenes, config, budget, renderer: RendererSource::Frozen(renderer, a.renderer.canonicalize().unwrap_or(a.renderer.clone())), out: a.out.clone(), resume: a.budget.resume, progress: std::io::stderr().is_terminal(), init_volumes: vec![] }, &backend)?;
    report(&s, &a.out);
    Ok(())
}
