use anyhow::Context;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// A scene file (`Scene(...)`) or a composite file (`Composite(...)`), RON.
    pub file: PathBuf,
    /// Output dataset directory (created if missing; files in it are overwritten).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long)]
    pub width: Option<usize>,
    #[arg(long)]
    pub height: Option<usize>,
    #[arg(long)]
    pub train: Option<usize>,
    #[arg(long)]
    pub val: Option<usize>,
    #[arg(long)]
    pub test: Option<usize>,
    /// Samples per pixel, a perfect square (k x k stratified).
    #[arg(long)]
    pub spp: Option<u32>,
    #[arg(long)]
    pub seed: Option<u64>,
    /// Also write the true poses as a COLMAP text model (OUT/colmap/sparse/0), with sparse points
    /// on the surfaces the train views see: a fixture for `cnerf import colmap`.
    #[arg(long)]
    pub colmap: bool,
}

pub fn run(a: &SynthArgs) -> anyhow::Result<()> {
    let scene = crate::scene::load_scene(&a.file)?;
    let mut rig = scene.rig;
    rig.width = a.width.unwrap_or(rig.width);
    rig.height = a.height.unwrap_or(rig.height);
    rig.train = a.train.unwrap_or(rig.train);
    rig.val = a.val.unwrap_or(rig.val);
    rig.test = a.test.unwrap_or(rig.test);
    rig.spp = a.spp.unwrap_or(rig.spp);
    rig.seed = a.seed.unwrap_or(rig.seed);
    rig.validate()?;
    let s = crate::scene::synth::synthesize_with(&scene, &rig, &a.out, a.colmap).with_context(|| format!("synthesizing {} into {}", a.file.display(), a.out.display()))?;
    println!(
        "{}: {} train / {} val / {} test frames at {}x{}, {} spp, {} objects -> {} in {:.2} s",
        s.scene,
        s.frames[0],
        s.frames[1],
        s.frames[2],
        s.width,
        s.height,
        rig.spp,
        scene.objects.len(),
        a.out.display(),
        s.seconds
    );
    Ok(())
}
