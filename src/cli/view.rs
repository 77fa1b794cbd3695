//! `cnerf view RUN | VOLUME… --renderer R | EDIT.ron`: serve the live viewer page ([`crate::viewer`]).

use crate::backend::{Backend, BackendChoice};
use crate::viewer::{load_run, serve, watch_script, App, FrameConfig, ViewState};
use anyhow::bail;
use clap::Args;
use std::path::PathBuf;
use std::sync::atomic::AtomicU64;
use std::sync::{Arc, RwLock};

#[derive(Args, Debug)]
pub struct ViewArgs {
    /// A run directory, volume files (with --renderer), or one edit script (.ron with `Edit(`),
    /// re-planned whenever it changes on disk.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Renderer file for volume files (default: the run's).
    #[arg(long)]
    pub renderer: Option<PathBuf>,
    /// Which scene of a run with several (default: the first).
    #[arg(long)]
    pub scene: Option<String>,
    /// Port (0: any free port; the address is printed).
    #[arg(long, default_value_t = 8765)]
    pub port: u16,
    /// Address to listen on. Only 127.0.0.1 by default: another address lets other machines see
    /// your scenes and load your CPU.
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// Frame width and height in pixels.
    #[arg(long, default_value_t = 400)]
    pub width: usize,
    #[arg(long, default_value_t = 400)]
    pub height: usize,
    /// Rays per pixel of the refined frame (a square: 1, 4, 9, ...).
    #[arg(long, default_value_t = 1)]
    pub spp: usize,
    #[command(flatten)]
    pub march: super::render::MarchArgs,
    /// The coarse frame (while the camera moves) divides each side by this, at one ray per pixel.
    #[arg(long, default_value_t = 4)]
    pub coarse: usize,
    /// cpu (default) or wgpu (one plain volume renders on the device; placed volumes on the CPU).
    #[arg(long, value_enum, default_value_t = BackendChoice::Cpu)]
    pub backend: BackendChoice,
}

/// Whether `path` is an edit script (a .ron file whose first item is `Edit(`), not an instance file.
fn is_script(path: &std::path::Path) -> bool {
    if path.extension().and_then(|e| e.to_str()) != Some("ron") {
        return false;
    }
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let code: String = text.lines().map(|l| l.split("//").next().unwrap_or("")).collect::<Vec<_>>().join("\n");
    code.trim_start().starts_with("Edit")
}

pub fn run(a: &ViewArgs) -> anyhow::Result<()> {
    crate::render::check_spp(a.spp).map_err(anyhow::Error::msg)?;
    let step_per_voxel = a.march.step_per_voxel()?;
    for (flag, v) in [("--width", a.width), ("--height", a.height), ("--coarse", a.coarse)] {
        if v == 0 || v > 4096 {
            bail!("{flag} must be in 1..=4096, got {v}");
        }
    }
    if a.host != "127.0.0.1" && a.host != "localhost" && a.host != "::1" {
        eprintln!("warning: listening on {} — anyone who can reach this address can see the scene and make this machine render", a.host);
    }
    let backend = Backend::select(a.backend)?;
    let state = Arc::new(RwLock::new(ViewState::default()));
    match a.inputs.as_slice() {
        [one] if is_script(one) => {
            if a.renderer.is_some() || a.scene.is_some() {
                bail!("--renderer and --scene are for runs and volume files; an edit script names its renderer and volumes");
            }
            watch_script(one.clone(), backend.clone(), state.clone());
        }
        inputs => {
            let loaded = load_run(inputs, a.renderer.as_deref(), a.scene.as_deref(), &backend).map_err(anyhow::Error::msg)?;
            let mut s = state.write().expect("state lock");
            s.version = 1;
            s.good = Some(Arc::new(loaded));
        }
    }
    let frames = FrameConfig { width: a.width, height: a.height, spp: a.spp, coarse: a.coarse, step_per_voxel, backend: backend.describe() };
    let app = Arc::new(App { state, frames, latest: AtomicU64::new(0) });
    let host = if a.host.contains(':') { format!("[{}]", a.host) } else { a.host.clone() };
    serve(&format!("{host}:{}", a.port), app, |bound| println!("cnerf view: serving http://{bound}/ (Ctrl-C stops)")).map_err(anyhow::Error::msg)
}
