//! `cnerf edit SCRIPT.ron`: plan (all problems reported together, nothing written on failure), apply,
//! write the output volumes and renders.

use crate::backend::{Backend, BackendChoice};
use crate::edit::{execute, plan_file};
use clap::Args;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Args, Debug)]
pub struct EditArgs {
    /// The edit script (RON); relative paths in it resolve against its directory.
    pub script: PathBuf,
    /// Only parse and validate the script (loads the inputs, writes nothing).
    #[arg(long)]
    pub check: bool,
    /// Backend for the renders: cpu, wgpu or auto (renders of several volumes together are
    /// composited on the CPU).
    #[arg(long, value_enum, default_value_t = BackendChoice::Cpu)]
    pub backend: BackendChoice,
    /// Rays per pixel for every render of the script (a square number; overrides each render's `spp`).
    #[arg(long)]
    pub spp: Option<usize>,
}

pub fn run(a: &EditArgs) -> anyhow::Result<()> {
    let t0 = Instant::now();
    if let Some(n) = a.spp {
        crate::render::check_spp(n).map_err(anyhow::Error::msg)?;
    }
    let mut plan = plan_file(&a.script)?;
    if let Some(n) = a.spp {
        plan.script.renders.iter_mut().for_each(|r| r.spp = n);
    }
    println!(
        "{}: {} inputs, {} operations, {} outputs, {} renders; empty feature density {:.2e}",
        a.script.display(),
        plan.volumes.len(),
        plan.script.operations.len(),
        plan.script.outputs.len(),
        plan.script.renders.len(),
        plan.empty.density
    );
    if a.check {
        println!("plan OK ({:.2} s)", t0.elapsed().as_secs_f64());
        return Ok(());
    }
    let backend = Backend::select(a.backend)?;
    if backend.is_gpu() {
        println!("backend {}", backend.describe());
    }
    for (i, r) in plan.script.renders.iter().enumerate() {
        if matches!(r.views, crate::edit::script::Views::Orbit { .. }) {
            if let Some(cams) = crate::edit::run::training_cameras(&plan, r) {
                println!("renders[{i}]: the orbit follows the {} training cameras of its run (distance, elevation, azimuth arc)", cams.len());
            }
        }
    }
    let report = execute(&plan, &backend)?;
    for (i, op) in report.operations.iter().enumerate() {
        let kept = if op.instances > 0 { format!("  ({} kept as instance{})", op.instances, if op.instances > 1 { "s" } else { "" }) } else { String::new() };
        let newton = if op.newton.solves > 0 {
            format!("  Newton: {} solves, {:.2} iterations mean, {} max, last step <= {:.1e} world units", op.newton.solves, op.newton.mean_iterations(), op.newton.max_iterations, op.newton.max_last_step)
        } else {
            String::new()
        };
        println!("operations[{i}] {:7} {:9} vertices in {:.3} s{kept}{newton}", op.kind, op.vertices, op.seconds);
    }
    for o in &report.outputs {
        println!("wrote {}", o.display());
    }
    for (dir, frames, ms) in &report.renders {
        println!("rendered {frames} views -> {} ({ms:.1} ms/frame)", dir.display());
    }
    println!("done in {:.2} s", t0.elapsed().as_secs_f64());
    Ok(())
}
