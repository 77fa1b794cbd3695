use anyhow::Context;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct InfoArgs {
    /// A dataset directory (or transforms JSON file), or an image (.png / .exr).
    pub path: PathBuf,
}

pub fn run(a: &InfoArgs) -> anyhow::Result<()> {
    let ext = a.path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    match ext.as_str() {
        "png" => {
            let img = crate::io::read_png(&a.path)?;
            println!("{}: PNG {}x{}", a.path.display(), img.width, img.height);
            Ok(())
        }
        "exr" => {
            let l = crate::io::read_exr(&a.path).with_context(|| format!("reading {}", a.path.display()))?;
            println!("{}: EXR {}x{} channels RGBA{}", a.path.display(), l.rgba.width, l.rgba.height, if l.depth.is_some() { "+Z" } else { "" });
            Ok(())
        }
        _ => anyhow::bail!("{}: not a dataset or image (dataset support arrives with src/dataset)", a.path.display()),
    }
}
