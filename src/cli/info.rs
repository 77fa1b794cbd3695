use anyhow::Context;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct InfoArgs {
    /// A dataset directory (or transforms JSON file), an image (.png / .exr), or a volume file
    /// (.safetensors).
    #[arg(required_unless_present = "backends")]
    pub path: Option<PathBuf>,
    /// List the compute backends: the CPU and every wgpu adapter found (and what `--backend auto` picks).
    #[arg(long)]
    pub backends: bool,
}

fn print_backends() {
    use crate::backend::{cpu, wgpu};
    println!("{}", cpu::describe());
    let adapters = wgpu::list_adapters();
    if adapters.is_empty() {
        println!("wgpu: no adapter found (Vulkan / Metal / DX12); `--backend wgpu` fails, `auto` uses the CPU");
    }
    for a in &adapters {
        println!("wgpu: {a}{}", if a.software { " [software: used by --backend wgpu when nothing else exists, never by auto]" } else { "" });
    }
    let auto = if adapters.iter().any(|a| !a.software) { "wgpu (hardware adapter)" } else { "cpu" };
    println!("--backend auto -> {auto}");
}

/// A volume file: its grid, storage, box, space, renderer and view frames.
fn print_volume(path: &std::path::Path) -> anyhow::Result<()> {
    use crate::volume::{is_hash_grid_file, load_volume_any, VolumeStorage};
    if is_hash_grid_file(path) {
        println!("{}: a hash-grid scene (bake it into a feature volume with `cnerf convert --to volume`)", path.display());
        return Ok(());
    }
    let (v, meta) = load_volume_any(path)?;
    let view = v.view();
    let storage = match v.storage() {
        VolumeStorage::Sparse { kept } => format!("sparse, {:.1} % of the bricks stored", 100.0 * kept),
        _ => "dense".to_string(),
    };
    println!("{}: feature volume {}^3 x {} channels, {storage}, {:.1} MB", path.display(), view.res, view.channels, v.bytes() as f64 / 1e6);
    let b = view.scene_box;
    println!("  box [{:.3}, {:.3}, {:.3}] .. [{:.3}, {:.3}, {:.3}], space {:?}", b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z, view.space);
    println!("  renderer id {}", meta.renderer_id);
    match view.frames {
        None => println!("  view frames: none (as trained)"),
        Some(f) => {
            let turned = f.iter().filter(|q| !crate::math::frame::is_identity_frame(**q)).count();
            println!("  view frames: {turned} of {} stored vertices turned (an edit rotated or deformed content)", f.len());
        }
    }
    Ok(())
}

pub fn run(a: &InfoArgs) -> anyhow::Result<()> {
    if a.backends {
        print_backends();
    }
    let Some(path) = &a.path else { return Ok(()) };
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    match ext.as_str() {
        "png" => {
            let img = crate::io::read_png(path)?;
            let opaque = img.pixels.iter().filter(|p| p[3] >= 1.0).count();
            println!("{}: PNG {}x{}, {} of {} pixels opaque", path.display(), img.width, img.height, opaque, img.pixels.len());
        }
        "exr" => {
            let l = crate::io::read_exr(path).with_context(|| format!("reading {}", path.display()))?;
            let z = match &l.depth {
                Some(z) => {
                    let finite: Vec<f32> = z.iter().copied().filter(|v| v.is_finite()).collect();
                    let lo = finite.iter().copied().fold(f32::INFINITY, f32::min);
                    let hi = finite.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    format!(", Z in [{lo:.4}, {hi:.4}] on {} pixels", finite.len())
                }
                None => String::new(),
            };
            println!("{}: EXR {}x{} channels RGBA{}{z}", path.display(), l.rgba.width, l.rgba.height, if l.depth.is_some() { "Z" } else { "" });
        }
        "safetensors" => print_volume(path)?,
        _ => {
            let ds = crate::dataset::load(path, &Default::default())?;
            println!("dataset {} ({:?}) at {}", ds.name, ds.dialect, ds.root.display());
            println!("  frames: train {}, val {}, test {}", ds.train.len(), ds.val.len(), ds.test.len());
            let k = ds.train[0].camera.intrinsics;
            println!("  resolution {}x{}, fx {:.3}, fy {:.3}, cx {:.2}, cy {:.2} (fov x {:.2} deg)", k.width, k.height, k.fx, k.fy, k.cx, k.cy, k.fov_x().to_degrees());
            let b = ds.scene_box;
            println!("  scene box [{:.3}, {:.3}, {:.3}] .. [{:.3}, {:.3}, {:.3}]", b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z);
            let d: Vec<f32> = ds.train.iter().map(|f| (f.camera.centre() - b.centre()).length()).collect();
            let (lo, hi) = d.iter().fold((f32::INFINITY, 0.0f32), |(l, h), &v| (l.min(v), h.max(v)));
            println!("  camera distance to box centre {lo:.3} .. {hi:.3}");
            println!("  alpha: {}", if ds.has_alpha { "yes (composited on the background for evaluation)" } else { "no" });
        }
    }
    Ok(())
}
