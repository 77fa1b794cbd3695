//! `cnerf clean RUN | VOLUME --renderer R [--data DATASET] --out FILE`: empty what the training
//! photos do not need ([`crate::render::needed::clean`]): the groups of `g³` vertices whose
//! emptying changes no training ray's colour by more than the tolerance, alone or with the other
//! candidates emptied, verified on the emptied volume. Floaters that the photos leave ambiguous
//! go; surfaces they show stay.

use super::render::{load_split, scene_dataset};
use super::train::DataArgs;
use crate::dataset::Split;
use crate::render::load::load_render_set;
use crate::render::needed::{clean, rays_psnr, training_error, NeedOptions};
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
    /// Trace every N-th pixel of each training view along each axis (default: the largest stride
    /// that still traces at least a million rays, every pixel when the views hold fewer).
    #[arg(long)]
    pub stride: Option<usize>,
    /// Vertices per axis of a group decided together (1: each vertex on its own).
    #[arg(long, default_value_t = 2)]
    pub group: usize,
    /// Passes: each assesses the volume as the last left it (what emptying exposed, such as the
    /// inside of an opaque floater, is decided in the next); stops early when one empties nothing.
    #[arg(long, default_value_t = 3)]
    pub passes: usize,
    /// Only a contracted volume's shell is cleaned (the inner box is kept as it is).
    #[arg(long)]
    pub shell_only: bool,
    #[command(flatten)]
    pub data_args: DataArgs,
}

/// Rays the default stride keeps at least.
const AUTO_STRIDE_RAYS: usize = 1_000_000;

/// The largest stride `s` with `pixels / s² >= AUTO_STRIDE_RAYS` (1 for fewer pixels).
fn auto_stride(pixels: usize) -> usize {
    ((pixels as f64 / AUTO_STRIDE_RAYS as f64).sqrt().floor() as usize).max(1)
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
        stride: a.stride.unwrap_or_else(|| auto_stride(ds.train.iter().map(|f| f.camera.intrinsics.width * f.camera.intrinsics.height).sum())).max(1),
        group: a.group.max(1),
        shell_only: a.shell_only,
        blend: a.data_args.blend.unwrap_or(defaults.blend),
        bg: ds.background,
        ..defaults
    };
    anyhow::ensure!(opts.tolerance.is_finite() && opts.tolerance >= 0.0, "--tolerance must be a number >= 0");
    let t0 = std::time::Instant::now();
    println!(
        "{}: groups of {}^3 vertices, tolerance {:.2e} per unit weight{}, training rays of {} views every {} px",
        scene.volume_file.display(),
        opts.group,
        opts.tolerance,
        if opts.shell_only { " (shell only)" } else { "" },
        ds.train.len(),
        opts.stride
    );
    let empty = crate::renderer::empty::empty_feature(&set.renderer).feature;
    let passes = clean(&mut scene.volume, &mut scene.occupancy, &set.weights, &empty, &ds.train, &opts, a.passes);
    for (k, p) in passes.iter().enumerate() {
        let verified: Vec<String> = p.verified.iter().map(|(psnr, back)| format!("{psnr:.2} dB, {back} back")).collect();
        println!(
            "  pass {}: {} of {} groups that training rays reach are unneeded ({} restore passes; predicted {:.2} dB; verified: {}); {} vertices emptied",
            k + 1,
            p.unneeded,
            p.weighted,
            p.restore_passes,
            p.psnr_predicted,
            verified.join("; "),
            p.vertices_emptied
        );
    }
    let total_changed: usize = passes.iter().map(|p| p.vertices_emptied).sum();
    let after = training_error(&scene.volume.view(), &set.weights, &scene.occupancy, &ds.train, &opts, None);
    let meta = crate::volume::VolumeMeta { renderer_id: set.renderer.id.clone() };
    crate::io::create_dir_all_for(&a.out)?;
    let w = &set.weights;
    let to = match &scene.volume {
        Volume::Sparse(s) => crate::render::prune::save_volume_auto(&a.out, s, &meta, &set.renderer, w),
        Volume::Dense(d) => crate::render::prune::save_dense_volume_auto(&a.out, d, &meta, &set.renderer, w),
    }
    .with_context(|| format!("writing {}", a.out.display()))?;
    println!(
        "  training rays: PSNR {:.2} dB -> {:.2} dB; {total_changed} vertices emptied -> {} ({:?}) in {:.1} s",
        passes.first().map_or(f64::NAN, |p| p.psnr_before),
        rays_psnr(after.1, after.0),
        a.out.display(),
        to,
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
