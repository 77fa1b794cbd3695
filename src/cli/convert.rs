//! `cnerf convert VOLUME --renderer R --out FILE [--storage auto|dense|sparse]`: rewrite a volume
//! file dense or sparse (only the bricks near density; the rest the renderer's empty feature).
//! `cnerf convert HASH.safetensors --renderer R --to volume --resolution N --out FILE`: bake a
//! hash-grid scene into a feature volume the same renderer renders (the hash features sampled at
//! the vertices of the bricks under its occupancy), so every edit works on it.

use crate::render::prune::{prune, save_dense_volume_auto};
use crate::renderer::load_renderer;
use crate::renderer::mlp::Weights;
use crate::volume::{load_volume_with_format, save_sparse_volume, save_volume, VolumeStorage};
use anyhow::{bail, Context};
use clap::Args;
use std::path::PathBuf;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Storage {
    /// Sparse where that keeps at most half the bricks (what train, fit and edit write).
    Auto,
    Dense,
    Sparse,
}

#[derive(Args, Debug)]
pub struct ConvertArgs {
    /// The volume file (dense or sparse).
    pub volume: PathBuf,
    /// The renderer the volume was trained with (its density decides the bricks kept).
    #[arg(long)]
    pub renderer: PathBuf,
    /// Output file (may not be the input).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, value_enum, default_value_t = Storage::Auto)]
    pub storage: Storage,
    /// What to write: `volume` (a feature volume; a hash grid is baked into one).
    #[arg(long, value_enum, default_value_t = ConvertTo::Volume)]
    pub to: ConvertTo,
    /// Vertices per axis of the volume a hash grid is baked into.
    #[arg(long, default_value_t = 128)]
    pub resolution: usize,
    /// After baking a hash grid, fit the volume for this many seconds (CPU) against the frozen
    /// renderer to the hash scene's own renders from the training cameras; the fit's log and PSNR
    /// curve go to `<out>.refine/`.
    #[arg(long)]
    pub refine: Option<f64>,
    /// The dataset whose training cameras the refining renders from, and whose held-out views score
    /// it (default: the one a run's summary.json names for `RUN/volumes/<scene>.safetensors`).
    #[arg(long)]
    pub cameras: Option<PathBuf>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ConvertTo {
    Volume,
}

/// A hash grid baked into a sparse volume at `res`: occupancy from its density (as renders rebuild
/// it), the bricks under occupied cells dilated by one, each stored vertex the hash features at
/// its point; the other bricks read the renderer's empty feature.
pub fn bake_hash(g: &crate::volume::hash::HashGrid, res: usize, r: &crate::renderer::Renderer, w: &Weights<f32>) -> crate::volume::SparseVolume {
    use crate::renderer::FEATURES;
    let empty = crate::renderer::empty::empty_feature(r).feature;
    let geometry = crate::volume::SparseVolume::empty(res, FEATURES, g.scene_box, g.space, &empty);
    // the hash read at this grid's units (a view's resolution only scales its input)
    let field = g.view(res);
    let occ = crate::render::load::render_occupancy_of(&geometry.view(), &field, w);
    let keep = crate::volume::dilate_bricks(&crate::train::scene::bricks_under_occupied_cells(&occ, res), res.div_ceil(crate::volume::BRICK), 1);
    crate::volume::SparseVolume::sampled_from::<FEATURES, _>(res, g.scene_box, g.space, &keep, &empty, &field, res)
}

fn run_bake(a: &ConvertArgs, r: &crate::renderer::Renderer, w: &Weights<f32>) -> anyhow::Result<()> {
    if !(2..=1024).contains(&a.resolution) {
        bail!("--resolution {}: expected 2..=1024 vertices per axis", a.resolution);
    }
    let (g, meta, _) = crate::volume::load_hash_grid(&a.volume, crate::renderer::FEATURES)?;
    if meta.renderer_id != r.id {
        bail!("renderer mismatch: {} was trained for renderer id {}, {} has id {}", a.volume.display(), meta.renderer_id, a.renderer.display(), r.id);
    }
    let t0 = std::time::Instant::now();
    let v = bake_hash(&g, a.resolution, r, w);
    crate::io::create_dir_all_for(&a.out)?;
    if let Some(seconds) = a.refine {
        return refine(a, seconds, v, t0);
    }
    let to = crate::render::prune::save_volume_auto(&a.out, &v, &meta, r, w)?;
    println!(
        "{} (hash grid, {} levels, {:.1} MB) -> {} ({:?}, {:.1} MB): baked at {}^3 in {:.1} s, {:.1}% of the bricks",
        a.volume.display(),
        g.spec.levels,
        g.bytes() as f64 / 1e6,
        a.out.display(),
        to,
        std::fs::metadata(&a.out).map(|m| m.len()).unwrap_or(0) as f64 / 1e6,
        a.resolution,
        t0.elapsed().as_secs_f64(),
        v.kept_fraction() * 100.0
    );
    Ok(())
}

/// `--refine`: fit the baked volume to the hash scene's renders, then write the fitted volume to
/// `--out` (through a temporary file) and keep the fit's run directory beside it.
fn refine(a: &ConvertArgs, seconds: f64, baked: crate::volume::SparseVolume, t0: std::time::Instant) -> anyhow::Result<()> {
    use std::io::IsTerminal;
    let bake_seconds = t0.elapsed().as_secs_f64();
    anyhow::ensure!(seconds > 0.0 && seconds.is_finite(), "--refine {seconds}: expected a positive number of seconds");
    let cameras = match &a.cameras {
        Some(c) => c.clone(),
        None => crate::render::load::dataset_of_run_volume(&a.volume).ok_or_else(|| {
            anyhow::anyhow!("--refine: {} is not a run's volume with its dataset present: name the training cameras with --cameras DATASET", a.volume.display())
        })?,
    };
    let dataset = crate::dataset::load(&cameras, &crate::dataset::LoadOptions::default()).with_context(|| format!("--cameras {}", cameras.display()))?;
    let views = dataset.train.len();
    let set = crate::render::load::load_volumes(std::slice::from_ref(&a.volume), &a.renderer)?;
    let run_dir = PathBuf::from(format!("{}.refine", a.out.display()));
    let scene = &set.scenes[0];
    let s = crate::train::refine::refine_baked(crate::train::refine::RefineJob {
        source: scene,
        renderer: set.renderer.clone(),
        renderer_file: set.renderer_file.canonicalize().unwrap_or(set.renderer_file.clone()),
        baked,
        dataset,
        seconds,
        out: run_dir.clone(),
        progress: std::io::stderr().is_terminal(),
    })?;
    let fitted = run_dir.join("volumes").join(format!("{}.safetensors", scene.name));
    let bytes = std::fs::read(&fitted).with_context(|| format!("reading the refined volume {}", fitted.display()))?;
    crate::io::atomic_write(&a.out, &bytes).with_context(|| format!("writing {}", a.out.display()))?;
    println!(
        "{} (hash grid) -> {}: baked at {}^3 in {:.1} s, refined for {:.1} s ({} steps) against the hash scene's renders of {} training views: test PSNR {:.2} dB; the fit's log in {}",
        a.volume.display(),
        a.out.display(),
        a.resolution,
        bake_seconds,
        s.train_seconds,
        s.steps,
        views,
        s.scenes.first().map(|x| x.final_test_psnr).unwrap_or(f64::NAN),
        run_dir.display()
    );
    Ok(())
}

pub fn run(a: &ConvertArgs) -> anyhow::Result<()> {
    if a.out == a.volume {
        bail!("--out {} is the input: write elsewhere, then rename", a.out.display());
    }
    let r = load_renderer(&a.renderer).with_context(|| format!("loading renderer {}", a.renderer.display()))?;
    let w = Weights::new(&r);
    if crate::volume::is_hash_grid_file(&a.volume) {
        return run_bake(a, &r, &w);
    }
    let (v, meta, from) = if crate::volume::instance_file::is_instance_file(&a.volume) {
        // an instance file is baked into its first volume's grid
        let empty = crate::renderer::empty::empty_feature(&r).feature;
        let ctx = crate::edit::apply::EditContext { weights: &w, empty, occupied_density: crate::edit::script::DEFAULT_OCCUPIED_DENSITY };
        let (v, id) = crate::edit::instances::bake_instance_file(&a.volume, &ctx).map_err(anyhow::Error::msg)?;
        (v, crate::volume::VolumeMeta { renderer_id: id }, VolumeStorage::Dense)
    } else {
        load_volume_with_format(&a.volume)?
    };
    if meta.renderer_id != r.id {
        bail!("renderer mismatch: {} was trained for renderer id {}, {} has id {}", a.volume.display(), meta.renderer_id, a.renderer.display(), r.id);
    }
    crate::io::create_dir_all_for(&a.out)?;
    let to = match a.storage {
        Storage::Auto => save_dense_volume_auto(&a.out, &v, &meta, &r, &w)?,
        Storage::Dense => {
            save_volume(&a.out, &v, &meta)?;
            VolumeStorage::Dense
        }
        Storage::Sparse => {
            let s = prune(&v, &r, &w);
            save_sparse_volume(&a.out, &s, &meta)?;
            VolumeStorage::Sparse { kept: s.kept_fraction() }
        }
    };
    let size = |p: &PathBuf| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
    println!(
        "{} ({:?}, {:.1} MB) -> {} ({:?}, {:.1} MB); {}^3 x {} features, dense in memory {:.1} MB",
        a.volume.display(),
        from,
        size(&a.volume) as f64 / 1e6,
        a.out.display(),
        to,
        size(&a.out) as f64 / 1e6,
        v.res,
        v.channels,
        v.bytes() as f64 / 1e6
    );
    Ok(())
}
