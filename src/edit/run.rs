//! Executing a [`Plan`]: operations in order on in-memory copies of the inputs, then the outputs
//! (each volume file written atomically, sparse where that keeps at most half the bricks), then the renders. Inputs are never written unless the
//! script names them as outputs.

use super::apply::{clear, paste, paste_deformed, Blend, DeformedPlacement, EditContext, PasteFailure};
use super::transform::Transform;
use crate::deform::{Map, NewtonStats};
use super::instances::{EditedVolumes, Instance};
use std::sync::Arc;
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
use crate::volume::instance_file::{instance_volume_path, is_instance_file, write_instance_file, InstanceEntry, InstanceFile};
use crate::volume::{DenseVolume, Similarity, VolumeMeta};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// What one operation did.
#[derive(Clone, Debug, PartialEq)]
pub struct OpReport {
    pub kind: &'static str,
    /// Destination vertices written (pasted or cleared; for a placement kept as an instance, the
    /// vertices a `Replace` cleared beneath it).
    pub vertices: usize,
    /// Placements the operation kept as instances.
    pub instances: usize,
    /// Newton statistics of its lattice inversions (zero without lattices).
    pub newton: NewtonStats,
    /// Wall-clock seconds the operation took (baking included).
    pub seconds: f64,
}

impl OpReport {
    fn new(op: &Operation, vertices: usize, instances: usize, newton: NewtonStats) -> Self {
        Self { kind: op.kind(), vertices, instances, newton, seconds: 0.0 }
    }
}

#[derive(Clone, Debug, Default)]
pub struct EditReport {
    pub operations: Vec<OpReport>,
    pub outputs: Vec<PathBuf>,
    /// Per render request: directory, frames, mean ms per frame.
    pub renders: Vec<(PathBuf, usize, f64)>,
}

/// The context every operation needs.
fn edit_context(plan: &Plan) -> EditContext<'_> {
    EditContext { weights: &plan.weights, empty: plan.empty.feature, occupied_density: plan.script.occupied_density }
}

/// The deformed placement of `t` for `region` of `src`, if `t` deforms.
fn deformed(t: &Transform, region: &super::Region, src: &DenseVolume) -> Option<DeformedPlacement> {
    let pivot = default_pivot(region, src.scene_box);
    t.deform.as_ref().map(|d| DeformedPlacement::new(Map::compile(d, pivot), t.similarity(pivot), src))
}

/// Paste `region` of `src` deformed into `dst`, adding to `total`.
fn paste_deformed_into(dst: &mut DenseVolume, src: &DenseVolume, region: &super::Region, p: &DeformedPlacement, blend: Blend, ctx: &EditContext, total: &mut NewtonStats) -> Result<usize, PasteFailure> {
    let r = paste_deformed(dst, src, region, p, blend, ctx)?;
    total.merge(&r.newton);
    Ok(r.vertices)
}

/// Apply one operation, keeping its similarity placements as instances ([`super::instances`]);
/// deformed placements are resampled into the destination at once (after baking it).
pub fn apply_op_instanced(op: &Operation, state: &mut EditedVolumes, ctx: &EditContext) -> Result<OpReport, PasteFailure> {
    let mut newton = NewtonStats::default();
    Ok(match op {
        Operation::Insert { from, region, into, transform, blend } => {
            state.bake(from, ctx);
            let src = Arc::new(state.volumes[from].clone());
            if let Some(p) = deformed(transform, region, &src) {
                state.bake(into, ctx);
                let n = paste_deformed_into(state.volumes.get_mut(into).expect("planned"), &src, region, &p, *blend, ctx, &mut newton)?;
                return Ok(OpReport::new(op, n, 0, newton));
            }
            if *blend == Blend::Replace {
                state.bake(into, ctx);
            }
            let sim = transform.similarity(default_pivot(region, src.scene_box));
            OpReport::new(op, state.place(into, src, region, sim, *blend, ctx), 1, newton)
        }
        Operation::Copy { volume, region, to, blend } => {
            // instances over the volume that the copy carries as instances of their own source
            // (clipped to the copied region), so they are resampled once, not twice
            let carried: Vec<Instance> = if to.iter().all(|t| t.deform.is_none()) && state.copy_can_carry(volume, region, *blend) { state.instances_of(volume).to_vec() } else { Vec::new() };
            if carried.is_empty() {
                state.bake(volume, ctx);
            }
            let snapshot = Arc::new(state.volumes[volume].clone());
            let pivot = default_pivot(region, snapshot.scene_box);
            let (mut vertices, mut kept) = (0, 0);
            for t in to {
                if let Some(p) = deformed(t, region, &snapshot) {
                    state.bake(volume, ctx);
                    vertices += paste_deformed_into(state.volumes.get_mut(volume).expect("planned"), &snapshot, region, &p, *blend, ctx, &mut newton)?;
                } else {
                    let sim = t.similarity(pivot);
                    vertices += state.place(volume, snapshot.clone(), region, sim, *blend, ctx);
                    kept += 1;
                    for i in &carried {
                        let clip = super::Region::Placed { region: Box::new(region.clone()), placement: i.placement };
                        vertices += state.place(volume, i.source.clone(), &super::Region::Intersection(vec![i.region.clone(), clip]), sim.compose(&i.placement), i.blend, ctx);
                        kept += 1;
                    }
                }
            }
            OpReport::new(op, vertices, kept, newton)
        }
        Operation::Move { volume, region, transform, blend } => {
            state.bake(volume, ctx);
            let snapshot = Arc::new(state.volumes[volume].clone());
            let cleared = clear(state.volumes.get_mut(volume).expect("planned"), region, true, ctx);
            if let Some(p) = deformed(transform, region, &snapshot) {
                let n = paste_deformed_into(state.volumes.get_mut(volume).expect("planned"), &snapshot, region, &p, *blend, ctx, &mut newton)?;
                return Ok(OpReport::new(op, cleared + n, 0, newton));
            }
            let sim = transform.similarity(default_pivot(region, snapshot.scene_box));
            OpReport::new(op, cleared + state.place(volume, snapshot, region, sim, *blend, ctx), 1, newton)
        }
        Operation::Deform { volume, region, deformation, blend } => {
            state.bake(volume, ctx);
            let n = deform_in_place(state.volumes.get_mut(volume).expect("planned"), region, deformation, *blend, ctx, &mut newton)?;
            OpReport::new(op, n, 0, newton)
        }
        Operation::Remove { volume, region } => {
            state.bake(volume, ctx);
            OpReport::new(op, clear(state.volumes.get_mut(volume).expect("planned"), region, true, ctx), 0, newton)
        }
        Operation::Crop { volume, region } => {
            state.bake(volume, ctx);
            OpReport::new(op, clear(state.volumes.get_mut(volume).expect("planned"), region, false, ctx), 0, newton)
        }
    })
}

/// `Deform`: clear the region of `v`, then paste what it held deformed (like a `Move`).
fn deform_in_place(v: &mut DenseVolume, region: &super::Region, d: &crate::deform::Deformation, blend: Blend, ctx: &EditContext, newton: &mut NewtonStats) -> Result<usize, PasteFailure> {
    let snapshot = v.clone();
    let t = Transform { deform: Some(d.clone()), ..Transform::default() };
    let p = deformed(&t, region, &snapshot).expect("a deformation");
    let cleared = clear(v, region, true, ctx);
    match paste_deformed_into(v, &snapshot, region, &p, blend, ctx, newton) {
        Ok(n) => Ok(cleared + n),
        Err(e) => {
            *v = snapshot;
            Err(e)
        }
    }
}

/// Apply one operation, every placement resampled into its destination's grid at once.
pub fn apply_op_direct(op: &Operation, volumes: &mut BTreeMap<String, DenseVolume>, ctx: &EditContext) -> Result<OpReport, PasteFailure> {
    let mut newton = NewtonStats::default();
    let place = |dst: &mut DenseVolume, src: &DenseVolume, region: &super::Region, t: &Transform, blend: Blend, newton: &mut NewtonStats| -> Result<usize, PasteFailure> {
        match deformed(t, region, src) {
            Some(p) => paste_deformed_into(dst, src, region, &p, blend, ctx, newton),
            None => Ok(paste(dst, src, region, &t.similarity(default_pivot(region, src.scene_box)), blend, ctx)),
        }
    };
    let vertices = match op {
        Operation::Insert { from, region, into, transform, blend } => {
            let src = volumes[from].clone();
            place(volumes.get_mut(into).expect("planned"), &src, region, transform, *blend, &mut newton)?
        }
        Operation::Copy { volume, region, to, blend } => {
            let v = volumes.get_mut(volume).expect("planned");
            let snapshot = v.clone();
            let mut n = 0;
            for t in to {
                n += place(v, &snapshot, region, t, *blend, &mut newton)?;
            }
            n
        }
        Operation::Move { volume, region, transform, blend } => {
            let v = volumes.get_mut(volume).expect("planned");
            let snapshot = v.clone();
            clear(v, region, true, ctx);
            place(v, &snapshot, region, transform, *blend, &mut newton)?
        }
        Operation::Deform { volume, region, deformation, blend } => deform_in_place(volumes.get_mut(volume).expect("planned"), region, deformation, *blend, ctx, &mut newton)?,
        Operation::Remove { volume, region } => clear(volumes.get_mut(volume).expect("planned"), region, true, ctx),
        Operation::Crop { volume, region } => clear(volumes.get_mut(volume).expect("planned"), region, false, ctx),
    };
    Ok(OpReport::new(op, vertices, 0, newton))
}

/// An operation's failure as an edit error naming it.
fn op_error(plan: &Plan, i: usize, op: &Operation, e: PasteFailure) -> EditError {
    EditError::Output { path: plan.script_path.display().to_string(), what: format!("operations[{i}] ({}): {e}", op.kind()) }
}

/// Apply the operations of a plan, keeping placements as instances ([`super::instances`]).
pub fn apply_operations_instanced(plan: &Plan, state: &mut EditedVolumes) -> Result<Vec<OpReport>, EditError> {
    let ctx = edit_context(plan);
    plan.script
        .operations
        .iter()
        .enumerate()
        .map(|(i, op)| {
            let t0 = Instant::now();
            let mut r = apply_op_instanced(op, state, &ctx).map_err(|e| op_error(plan, i, op, e))?;
            r.seconds = t0.elapsed().as_secs_f64();
            Ok(r)
        })
        .collect()
}

/// Apply the operations of a plan to its volumes (in memory), every placement resampled into its
/// destination's grid.
pub fn apply_operations(plan: &Plan, volumes: &mut BTreeMap<String, DenseVolume>) -> Result<Vec<OpReport>, EditError> {
    let ctx = edit_context(plan);
    plan.script.operations.iter().enumerate().map(|(i, op)| apply_op_direct(op, volumes, &ctx).map_err(|e| op_error(plan, i, op, e))).collect()
}

fn output_error(path: &Path, what: impl std::fmt::Display) -> EditError {
    EditError::Output { path: path.display().to_string(), what: what.to_string() }
}

/// The training cameras of the first rendered volume that comes from a run directory
/// (`RUN/volumes/<scene>.safetensors`, the scene's dataset named in `RUN/summary.json`), if any.
pub fn training_cameras(plan: &Plan, r: &RenderRequest) -> Option<Vec<Camera>> {
    r.volumes.iter().find_map(|name| {
        let Some(crate::edit::script::Input::File(path)) = plan.script.inputs.get(name) else { return None };
        let ds = crate::render::load::dataset_of_run_volume(path)?;
        let cams = crate::dataset::train_cameras(&ds).ok()?;
        (!cams.is_empty()).then_some(cams)
    })
}

/// Cameras of a render request; an orbit follows the training cameras' range (distance, elevation
/// and azimuth arc, [`crate::render::camera_range`]) about the centre of `world` (the union of the
/// rendered boxes) when a rendered volume comes from a run directory, else circles `world`.
fn cameras(plan: &Plan, r: &RenderRequest, world: Aabb) -> Result<Vec<(String, Camera)>, EditError> {
    Ok(match &r.views {
        Views::Orbit { views, width, height, elevation } => {
            let o = Orbit { views: *views, width: *width, height: *height, elevation_deg: elevation.unwrap_or(crate::edit::script::DEFAULT_ORBIT_ELEVATION), ..Orbit::default() };
            let range = training_cameras(plan, r).and_then(|cams| crate::render::camera_range::CameraRange::of(&cams, world.centre(), o.up));
            // (with training cameras, their median elevation unless the script gives one)
            let cams = match &range {
                Some(range) => range.orbit_cameras(&o, *elevation),
                None => o.cameras(world),
            };
            cams.into_iter().enumerate().map(|(i, c)| (format!("orbit_{i:03}"), c)).collect()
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
            cameras(plan, r, world)
        })
        .collect()
}

/// Render the volumes of `r` together (edits work in world space), each with the instances kept
/// over it. One plain volume renders on `backend`; anything else is composited by depth on the CPU.
pub fn render_request(r: &RenderRequest, cams: &[(String, Camera)], state: &EditedVolumes, plan: &Plan, backend: &Backend) -> Result<(usize, f64), EditError> {
    let ctx = edit_context(plan);
    // (volume, placement): the named volumes, then their instances' own grids
    let mut parts: Vec<(std::borrow::Cow<'_, DenseVolume>, Similarity)> = vec![];
    for n in &r.volumes {
        parts.push((std::borrow::Cow::Borrowed(&state.volumes[n]), Similarity::IDENTITY));
        for i in state.instances_of(n) {
            parts.push((std::borrow::Cow::Owned(i.cropped(&ctx)), i.placement));
        }
    }
    let occ: Vec<_> = parts.iter().map(|(v, _)| render_occupancy(&v.view(), &plan.weights)).collect();
    let placed: Vec<PlacedVolume> = parts.iter().zip(&occ).map(|((v, s), o)| PlacedVolume { volume: v.view(), occupancy: o, world_from_volume: *s }).collect();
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

/// Write output `name` to `file`: baked into one volume (`.safetensors`), or as an instance file
/// (`.ron`: the volume as `<stem>.0.safetensors`, each instance's own grid as `<stem>.<i>…`).
fn write_output(file: &Path, name: &str, state: &EditedVolumes, plan: &Plan) -> Result<(), EditError> {
    let ctx = edit_context(plan);
    let meta = VolumeMeta { renderer_id: plan.renderer.id.clone() };
    crate::io::create_dir_all_for(file).map_err(|e| output_error(file, e))?;
    let save = |path: &Path, v: &DenseVolume| save_dense_volume_auto(path, v, &meta, &plan.renderer, &plan.weights).map(|_| ()).map_err(|e| output_error(path, e));
    if !is_instance_file(file) {
        return save(file, &state.baked(name, &ctx));
    }
    let mut entries = vec![];
    let base = instance_volume_path(file, 0);
    save(&base, &state.volumes[name])?;
    entries.push(InstanceEntry::new(base.file_name().expect("file name").into(), &Similarity::IDENTITY));
    for (k, i) in state.instances_of(name).iter().enumerate() {
        let p = instance_volume_path(file, k + 1);
        save(&p, &i.cropped(&ctx))?;
        entries.push(InstanceEntry::new(p.file_name().expect("file name").into(), &i.placement));
    }
    write_instance_file(file, &InstanceFile { renderer_id: plan.renderer.id.clone(), instances: entries }).map_err(|e| output_error(file, e))
}

/// Run a plan: operations, then the renders' cameras, then outputs, then renders (on `backend`).
pub fn execute(plan: &Plan, backend: &Backend) -> Result<EditReport, EditError> {
    let mut state = EditedVolumes::new(plan.volumes.clone());
    let mut report = EditReport { operations: apply_operations_instanced(plan, &mut state)?, ..Default::default() };
    for v in state.volumes.values() {
        if !v.is_finite() {
            return Err(EditError::Output { path: plan.script_path.display().to_string(), what: "an edited volume holds non-finite values; nothing was written".into() });
        }
    }
    let cams = all_cameras(plan, &state.volumes)?;
    for o in &plan.script.outputs {
        write_output(&o.file, &o.volume, &state, plan)?;
        report.outputs.push(o.file.clone());
    }
    for (r, c) in plan.script.renders.iter().zip(&cams) {
        let (frames, ms) = render_request(r, c, &state, plan, backend)?;
        report.renders.push((r.out.clone(), frames, ms));
    }
    Ok(report)
}
