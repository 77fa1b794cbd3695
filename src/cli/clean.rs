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

/// Most verification rounds: each empties the groups found unneeded, traces the training rays
/// through the result, and brings back the groups whose rays got worse than the tolerance.
const VERIFY_ROUNDS: usize = 3;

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
    let psnr = |sse: f64, rays: u64| -10.0 * (sse / (3.0 * rays.max(1) as f64)).log10();
    let t0 = std::time::Instant::now();
    let res = scene.volume.view().res;
    let empty = crate::renderer::empty::empty_feature(&set.renderer).feature;
    let emptied = |v: &mut Volume, keep: &[bool]| match v {
        Volume::Sparse(s) => s.empty_unseen(keep, &empty),
        Volume::Dense(d) => crate::volume::coverage::empty_unseen_dense(&mut d.data, d.res, keep, &empty),
    };
    println!(
        "{}: groups of {}^3 vertices, tolerance {:.2e} per unit weight{}, training rays of {} views every {} px",
        scene.volume_file.display(),
        opts.group,
        opts.tolerance,
        if opts.shell_only { " (shell only)" } else { "" },
        ds.train.len(),
        opts.stride
    );
    let (mut first_psnr, mut total_changed) = (None, 0);
    for pass in 1..=a.passes.max(1) {
        let mut map = assess(&scene.volume.view(), &set.weights, &scene.occupancy, &ds.train, &opts);
        first_psnr.get_or_insert(psnr(map.sse, map.rays));
        let predicted = crate::render::needed::predicted_error(&scene.volume.view(), &set.weights, &scene.occupancy, &ds.train, &opts, &map.drop);
        // verify on the emptied volume: a group whose rays got worse than the tolerance comes back
        let mut rounds = vec![];
        for _ in 0..VERIFY_ROUNDS {
            let mut cleaned = scene.volume.clone();
            emptied(&mut cleaned, &map.keep_mask(res));
            let occ = crate::render::load::render_occupancy(&cleaned.view(), &set.weights);
            let (per_group, _, e1, rays) = crate::render::needed::verify(&scene.volume.view(), &scene.occupancy, &cleaned.view(), &occ, &set.weights, &ds.train, &opts, &map.drop);
            let mut back = 0;
            for (d, (w, loss)) in map.drop.iter_mut().zip(&per_group) {
                if *d && *loss > opts.tolerance as f64 * w {
                    *d = false;
                    back += 1;
                }
            }
            rounds.push(format!("{:.2} dB, {back} back", psnr(e1, rays)));
            if back == 0 {
                break;
            }
        }
        let (weighted, unneeded) = map.counts();
        let changed = emptied(&mut scene.volume, &map.keep_mask(res));
        total_changed += changed;
        // what emptying exposed (the inside of an opaque floater) is assessed in the next pass
        scene.occupancy = crate::render::load::render_occupancy(&scene.volume.view(), &set.weights);
        println!(
            "  pass {pass}: {unneeded} of {weighted} groups that training rays reach are unneeded ({} restore passes; predicted {:.2} dB; verified: {}); {changed} vertices emptied",
            map.restore_passes,
            psnr(predicted.1, predicted.0),
            rounds.join("; ")
        );
        if changed == 0 {
            break;
        }
    }
    let after = crate::render::needed::training_error(&scene.volume.view(), &set.weights, &scene.occupancy, &ds.train, &opts);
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
        first_psnr.unwrap_or(f64::NAN),
        psnr(after.1, after.0),
        a.out.display(),
        to,
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}
