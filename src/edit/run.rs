//! Executing a [`Plan`]: operations in order on in-memory copies of the inputs, then the outputs
//! (each volume file written atomically, sparse where that keeps at most half the bricks), then the renders. Inputs are never written unless the
//! script names them as outputs.

use super::apply::{clear, paste, EditContext};
use super::plan::{default_pivot, EditError, Plan};
use super::script::{Operation, RenderRequest, SplitName, Views};
use crate::backend::Backend;
use crate::camera::Camera;
use crate::dataset::{load, Aabb, LoadOptions, Split};
use crate::render::camera_path::Orbit;
use crate::render::load::render_occupancy;
use crate::render::multi::{render_image_multi, PlacedVolume};
use crate::render::RenderOptions;
use crate::render::prune::save_dense_volume_auto;
use crate::volume::{DenseVolume, Similarity, VolumeMeta};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What one operation did.
#[derive(Clone, Debug, PartialEq)]
pub struct OpReport {
    pub kind: &'static str,
    /// Destination vertices written (pasted or cleared).
    pub vertices: usize,
}

#[derive(Clone, Debug, Default)]
pub struct EditReport {
    pub operations: Vec<OpReport>,
    pub outputs: Vec<PathBuf>,
    /// Per render request: directory, frames, mean ms per frame.
    pub renders: Vec<(PathBuf, usize, f64)>,
}

/// Apply the operations of a plan to its volumes (in memory).
pub fn apply_operations(plan: &Plan, volumes: &mut BTreeMap<String, DenseVolume>) -> Vec<OpReport> {
    let ctx = EditContext { weights: &plan.weights, empty: plan.empty.feature, occupied_density: plan.script.occupied_density };
    let mut reports = vec![];
    for op in &plan.script.operations {
        let vertices = match op {
            Operation::Insert { from, region, into, transform, blend } => {
                let src = volumes[from].clone();
                let sim = transform.similarity(default_pivot(region, src.scene_box));
                paste(volumes.get_mut(into).expect("planned"), &src, region, &sim, *blend, &ctx)
            }
            Operation::Copy { volume, region, to, blend } => {
                let v = volumes.get_mut(volume).expect("planned");
                let snapshot = v.clone();
                let pivot = default_pivot(region, snapshot.scene_box);
                to.iter().map(|t| paste(v, &snapshot, region, &t.similarity(pivot), *blend, &ctx)).sum()
            }
            Operation::Move { volume, region, transform, blend } => {
                let v = volumes.get_mut(volume).expect("planned");
                let snapshot = v.clone();
                let sim = transform.similarity(default_pivot(region, snapshot.scene_box));
                clear(v, region, true, &ctx);
                paste(v, &snapshot, region, &sim, *blend, &ctx)
            }
            Operation::Remove { volume, region } => clear(volumes.get_mut(volume).expect("planned"), region, true, &ctx),
            Operation::Crop { volume, region } => clear(volumes.get_mut(volume).expect("planned"), region, false, &ctx),
        };
        reports.push(OpReport { kind: op.kind(), vertices });
    }
    reports
}

fn output_error(path: &Path, what: impl std::fmt::Display) -> EditError {
    EditError::Output { path: path.display().to_string(), what: what.to_string() }
}

/// Cameras of a render request; an orbit circles `world` (the union of the rendered boxes).
fn cameras(r: &RenderRequest, world: Aabb) -> Result<Vec<(String, Camera)>, EditError> {
    Ok(match &r.views {
        Views::Orbit { views, width, height, elevation } => {
            let o = Orbit { views: *views, width: *width, height: *height, elevation_deg: *elevation, ..Orbit::default() };
            o.cameras(world).into_iter().enumerate().map(|(i, c)| (format!("orbit_{i:03}"), c)).collect()
        }
        Views::Dataset { path, split, downscale } => {
            let split = match split {
                SplitName::Train => Split::Train,
                SplitName::Val => Split::Val,
                SplitName::Test => Split::Test,
            };
            // only the cameras are needed; the loader reads the split's images too (small datasets)
            let opts = LoadOptions { splits: vec![split], downscale: *downscale, ..Default::default() };
            let ds = load(path, &opts).map_err(|e| output_error(path, e))?;
            ds.split(split)
                .iter()
                .enumerate()
                .map(|(i, f)| (f.file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| format!("view_{i:03}")), f.camera))
                .collect()
        }
    })
}

/// The cameras of every render request (resolved before anything is written, so a bad dataset
/// fails the script with nothing on disk).
fn all_cameras(plan: &Plan, volumes: &BTreeMap<String, DenseVolume>) -> Result<Vec<Vec<(String, Camera)>>, EditError> {
    plan.script
        .renders
        .iter()
        .map(|r| {
            let world = r.volumes.iter().map(|n| volumes[n].scene_box).reduce(|a, b| a.union(&b)).expect("planned: at least one volume");
            cameras(r, world)
        })
        .collect()
}

/// Render the volumes of `r` together (identity placements: edits work in world space). One volume
/// renders on `backend`; several are composited by depth on the CPU.
pub fn render_request(r: &RenderRequest, cams: &[(String, Camera)], volumes: &BTreeMap<String, DenseVolume>, plan: &Plan, backend: &Backend) -> Result<(usize, f64), EditError> {
    let occ: Vec<_> = r.volumes.iter().map(|n| render_occupancy(&volumes[n].view(), &plan.weights)).collect();
    let placed: Vec<PlacedVolume> = r.volumes.iter().zip(&occ).map(|(n, o)| PlacedVolume { volume: volumes[n].view(), occupancy: o, world_from_volume: Similarity::IDENTITY }).collect();
    std::fs::create_dir_all(&r.out).map_err(|e| output_error(&r.out, e))?;
    let opts = RenderOptions { spp: r.spp, ..RenderOptions::default() };
    let single = match placed.as_slice() {
        [one] => Some(backend.scene(&plan.renderer, &plan.weights, one.volume, one.occupancy).map_err(|e| output_error(&r.out, e))?),
        _ => None,
    };
    let mut ms = 0.0;
    for (name, cam) in cams {
        let t0 = Instant::now();
        let out = match &single {
            Some(sc) => sc.render(cam, &opts).map_err(|e| output_error(&r.out, e))?,
            None => render_image_multi(cam, &plan.weights, &placed, &opts),
        };
        ms += t0.elapsed().as_secs_f64() * 1e3;
        out.write_view(&r.out, name, r.background.colour(), r.blend).map_err(|e| output_error(&r.out, e))?;
    }
    Ok((cams.len(), ms / cams.len().max(1) as f64))
}

/// Run a plan: operations, then the renders' cameras, then outputs, then renders (on `backend`).
pub fn execute(plan: &Plan, backend: &Backend) -> Result<EditReport, EditError> {
    let mut volumes = plan.volumes.clone();
    let mut report = EditReport { operations: apply_operations(plan, &mut volumes), ..Default::default() };
    for v in volumes.values() {
        if !v.is_finite() {
            return Err(EditError::Output { path: plan.script_path.display().to_string(), what: "an edited volume holds non-finite values; nothing was written".into() });
        }
    }
    let cams = all_cameras(plan, &volumes)?;
    for o in &plan.script.outputs {
        crate::io::create_dir_all_for(&o.file).map_err(|e| output_error(&o.file, e))?;
        save_dense_volume_auto(&o.file, &volumes[&o.volume], &VolumeMeta { renderer_id: plan.renderer.id.clone() }, &plan.renderer, &plan.weights).map_err(|e| output_error(&o.file, e))?;
        report.outputs.push(o.file.clone());
    }
    for (r, c) in plan.script.renders.iter().zip(&cams) {
        let (frames, ms) = render_request(r, c, &volumes, plan, backend)?;
        report.renders.push((r.out.clone(), frames, ms));
    }
    Ok(report)
}
