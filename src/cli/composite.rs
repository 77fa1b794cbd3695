//! `cnerf composite A.exr B.exr … --out OUT.exr [--png OUT.png]`: merge rendered layers (RGBA + Z)
//! by depth, per pixel.

use crate::io::{read_exr, write_exr, write_png, RgbaImage};
use crate::render::layers::merge_by_depth;
use anyhow::Context;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct CompositeArgs {
    /// EXR layers with RGBA and Z (as `cnerf render` writes them), any order.
    #[arg(required = true, num_args = 2..)]
    pub layers: Vec<PathBuf>,
    /// Merged EXR (straight RGBA + Z).
    #[arg(long)]
    pub out: PathBuf,
    /// Also write an 8-bit sRGB PNG on a white background.
    #[arg(long)]
    pub png: Option<PathBuf>,
}

pub fn run(a: &CompositeArgs) -> anyhow::Result<()> {
    let layers = a.layers.iter().map(|p| read_exr(p).with_context(|| format!("reading layer {}", p.display()))).collect::<Result<Vec<_>, _>>()?;
    let (rgba, z) = merge_by_depth(&layers).with_context(|| format!("merging {}", a.layers.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")))?;
    crate::io::create_dir_all_for(&a.out)?;
    write_exr(&a.out, &rgba, Some(&z))?;
    println!("wrote {} ({}x{}, {} layers)", a.out.display(), rgba.width, rgba.height, layers.len());
    if let Some(p) = &a.png {
        let on_white = RgbaImage { width: rgba.width, height: rgba.height, pixels: rgba.composited_on([1.0; 3]).into_iter().map(|c| [c[0], c[1], c[2], 1.0]).collect() };
        crate::io::create_dir_all_for(p)?;
        write_png(p, &on_white)?;
        println!("wrote {}", p.display());
    }
    Ok(())
}
