//! `cnerf import colmap MODEL_DIR --images DIR --out DATASET`: a COLMAP model, text or binary (`cameras.txt`,
//! `images.txt`, `points3D.txt`) and its images into a `transforms.json` dataset that `train` reads.

use anyhow::Context;
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct ImportArgs {
    #[command(subcommand)]
    pub format: ImportFormat,
}

#[derive(Subcommand, Debug)]
pub enum ImportFormat {
    /// A COLMAP model folder (e.g. `sparse/0`): text (`cameras.txt`, ...) or binary (`cameras.bin`, ...).
    Colmap(ColmapArgs),
}

#[derive(Args, Debug)]
pub struct ColmapArgs {
    /// The folder with cameras, images and points3D (.txt, or .bin when there is no cameras.txt).
    pub model: PathBuf,
    /// The folder the image names of images.txt are relative to.
    #[arg(long)]
    pub images: PathBuf,
    /// Output dataset folder (transforms.json, images/).
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(a: &ImportArgs) -> anyhow::Result<()> {
    match &a.format {
        ImportFormat::Colmap(c) => {
            let (n, norm) = crate::dataset::colmap::import(&c.model, &c.images, &c.out).with_context(|| format!("importing COLMAP model {}", c.model.display()))?;
            println!(
                "{n} frames -> {}; p_dataset = {:.6} (p_colmap - ({:.4}, {:.4}, {:.4})); inner box [{:.3}, {:.3}, {:.3}] .. [{:.3}, {:.3}, {:.3}] (2nd-98th percentile of the points)",
                c.out.join("transforms.json").display(),
                norm.scale,
                norm.centre.x,
                norm.centre.y,
                norm.centre.z,
                norm.aabb[0][0],
                norm.aabb[0][1],
                norm.aabb[0][2],
                norm.aabb[1][0],
                norm.aabb[1][1],
                norm.aabb[1][2]
            );
            Ok(())
        }
    }
}
