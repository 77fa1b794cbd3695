//! `cnerf clean RUN | VOLUME --renderer R [--data DATASET] --out FILE`: empty what the training
//! photos do not need ([`crate::render::needed`]): the groups of `4³` vertices whose emptying
//! changes no training ray's colour by more than the tolerance, alone or with the other candidates
//! emptied. Floaters that the photos leave ambiguous go; surfaces they show stay.

use super::render::{load_split, scene_dataset};
use super::train::DataArgs;
use crate::dataset::Split;
use crate::render::load::load_render_set;
use crate::render::needed::{assess, NeedOptions};
use crate::volume::Volume;
use anyhow::{bail, Context};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct CleanArgs {
    /// A run directory, or a volume file (then --renderer is required).
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    #[arg(long)]
    pub renderer: Option<PathBuf>,
    /// The dataset whose training views decide (default: the run's).
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// The cleaned volume file to write (never the input).
    #[arg(long)]
    pub out: PathBuf,
    /// Largest rise of the rays' squared error (sRGB, summed over channels) per unit of weight a
    /// group may cause and still be emptied (default 3 (2/255)^2: two 8-bit levels per channel).
    #[arg(long)]
    pub tolerance: Option<f32>,
    /// Trace every N-th pixel of each training view along each axis.
    #[arg(long, default_value_t = 2)]
    pub stride: usize,
    /// Vertices per axis of a group decided together (1: each vertex on its own).
    #[arg(long, default_value_t = 4)]
    pub group: usize,
    /// Only a contracted volume's shell is cleaned (the inner box is kept as it is).
    #[arg(long)]
    pub shell_only: bool,
    #[command(flatten)]
    pub data_args: DataArgs,
}

pub fn run(a: &CleanArgs) -> anyhow::Result<()> {
    if a.inputs.iter().any(|i| i == &a.out) {
        bail!("--out {} is the input: write elsewhere, then rename", a.out.display());
    }
    let mut set = load_render_set(&a.inputs, a.renderer.as_deref())?;
    if set.scenes.len() != 1 {
        bail!("clean works on one scene at a time; {} were given", set.scenes.len());
    }
    let ds_path = scene_dataset(&set, &set.scenes[0], a.data.as_deref())?;
    let scene = &mut set.scenes[0];
    if scene.hash.is_some() || !scene.instances.is_empty() || !scene.placement.is_identity() {
        bail!("{}: clean reads one feature volume (bake a hash grid or an instance file with `cnerf convert` first)", scene.volume_file.display());
    }
    let ds = load_split(&ds_path, Split::Train, &a.data_args)?;
    let defaults = NeedOptions::default();
    let opts = NeedOptions {
        tolerance: a.tolerance.unwrap_or(defaults.tolerance),
        stride: a.stride.max(1),
        group: a.group.max(1),
        shell_only: a.shell_only,
        blend: a.data_args.blend.unwrap_or(defaults.blend),
        bg: ds.background,
        ..defaults
    };
    anyhow::ensure!(opts.tolerance.is_finite() && opts.tolerance >= 0.0, "--tolerance must be a number >= 0");
    let t0 = std::time::Instant::now();
    let map = assess(&scene.volume.view(), &set.weights, &scene.occupancy, &ds.train, &opts);
    let (weighted, unneeded) = map.counts();
    let predicted = crate::render::needed::predicted_error(&scene.volume.view(), &set.weights, &scene.occupancy, &ds.train, &opts, &map.drop);
    let res = scene.volume.view().res;
    let keep = map.keep_mask(res);
    let empty = crate::renderer::empty::empty_feature(&set.renderer).feature;
    let changed = match &mut scene.volume {
        Volume::Sparse(s) => s.empty_unseen(&keep, &empty),
        Volume::Dense(d) => crate::volume::coverage::empty_unseen_dense(&mut d.data, d.res, &keep, &empty),
    };
    // the training rays again, through the cleaned volume: what emptying cost them
    scene.occupancy = crate::render::load::render_occupancy(&scene.volume.view(), &set.weights);
    let after = crate::render::needed::training_error(&scene.volume.view(), &set.weights, &scene.occupancy, &ds.train, &opts);
    let psnr = |sse: f64, rays: u64| -10.0 * (sse / (3.0 * rays.max(1) as f64)).log10();
    let meta = crate::volume::VolumeMeta { renderer_id: set.renderer.id.clone() };
    crate::io::create_dir_all_for(&a.out)?;
    let w = &set.weights;
    let to = match &scene.volume {
        Volume::Sparse(s) => crate::render::prune::save_volume_auto(&a.out, s, &meta, &set.renderer, w),
        Volume::Dense(d) => crate::render::prune::save_dense_volume_auto(&a.out, d, &meta, &set.renderer, w),
    }
    .with_context(|| format!("writing {}", a.out.display()))?;
    println!(
        "{}: {} of {} groups of {}^3 vertices that training rays reach are unneeded (tolerance {:.2e} per unit weight{}, {} restore passes); {} vertices emptied\n  training rays ({} of {} views, every {} px): PSNR {:.2} dB -> {:.2} dB (predicted {:.2} dB)\n  -> {} ({:?}) in {:.1} s",
        scene.volume_file.display(),
        unneeded,
        weighted,
        opts.group,
        opts.tolerance,
        if opts.shell_only { ", shell only" } else { "" },
        map.restore_passes,
        changed,
        map.rays,
        ds.train.len(),
        opts.stride,
        psnr(map.sse, map.rays),
        psnr(after.1, after.0),
        psnr(predicted.1, predicted.0),
        a.out.display(),
        to,
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
