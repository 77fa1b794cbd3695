//! `cnerf convert VOLUME --renderer R --out FILE [--storage auto|dense|sparse]`: rewrite a volume
//! file dense or sparse (only the bricks near density; the rest the renderer's empty feature).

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
}

pub fn run(a: &ConvertArgs) -> anyhow::Result<()> {
    if a.out == a.volume {
        bail!("--out {} is the input: write elsewhere, then rename", a.out.display());
    }
    let r = load_renderer(&a.renderer).with_context(|| format!("loading renderer {}", a.renderer.display()))?;
    let w = Weights::new(&r);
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
