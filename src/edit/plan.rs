//! Parsing and validation: script text -> [`Plan`]. Every problem a script has (unknown volume,
//! renderer mismatch, feature-size mismatch, region outside a volume, placement beyond the
//! destination box, degenerate transform, …) is collected and reported together, before any work
//! and before anything is written.

use crate::renderer::empty::{empty_feature, EmptyFeature, EMPTY_DENSITY_MAX};
use super::script::{EditScript, Input, Operation, Views};
use super::transform::Transform;
use crate::deform::{jacobian_problem, sample_jacobian, Deformation, Map};
use super::Region;
use crate::dataset::Aabb;
use crate::renderer::mlp::Weights;
use crate::renderer::{load_renderer, Renderer, FEATURES};
use crate::volume::{load_volume, DenseVolume};
use glam::Vec3;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum EditError {
    #[error("{path}: cannot read: {err}")]
    Read { path: String, err: std::io::Error },
    #[error("{path}:{line}:{col}: {msg}")]
    Parse { path: String, line: usize, col: usize, msg: String },
    #[error("{path}: {} problem{} found before any work (nothing was written):\n  - {}", problems.len(), if problems.len() == 1 { "" } else { "s" }, problems.join("\n  - "))]
    Plan { path: String, problems: Vec<String> },
    #[error("{path}: {what}")]
    Output { path: String, what: String },
}

/// Largest resolution of an `Empty` input (memory: `R^3 * F * 4` bytes, 8.6 GB at 512).
pub const EMPTY_RESOLUTION_MAX: usize = 512;

/// A validated script with its inputs loaded.
#[derive(Clone, Debug)]
pub struct Plan {
    pub script_path: PathBuf,
    /// The script with every path resolved against the script's directory.
    pub script: EditScript,
    pub renderer: Renderer,
    pub weights: Weights<f32>,
    pub empty: EmptyFeature,
    /// Input volumes by name, as loaded (or created empty).
    pub volumes: BTreeMap<String, DenseVolume>,
}

/// Parse script text (`path` only names the file in errors).
pub fn parse_script(text: &str, path: &Path) -> Result<EditScript, EditError> {
    ron_options()
        .from_str(text).map_err(|e| EditError::Parse { path: path.display().to_string(), line: e.position.line, col: e.position.col, msg: e.code.to_string() })
}

/// RON as edit scripts are read: optional fields take their value without `Some(..)`.
pub fn ron_options() -> ron::Options {
    ron::Options::default().with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
}

fn resolve(base: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

/// Resolve every path of the script against `base`.
fn resolved(mut s: EditScript, base: &Path) -> EditScript {
    s.renderer = resolve(base, &s.renderer);
    for input in s.inputs.values_mut() {
        if let Input::File(p) = input {
            *p = resolve(base, p);
        }
    }
    for o in &mut s.outputs {
        o.file = resolve(base, &o.file);
    }
    for r in &mut s.renders {
        r.out = resolve(base, &r.out);
        if let Views::Dataset { path, .. } = &mut r.views {
            *path = resolve(base, path);
        }
    }
    s
}

/// Read, parse and validate a script file.
pub fn plan_file(path: &Path) -> Result<Plan, EditError> {
    let text = std::fs::read_to_string(path).map_err(|err| EditError::Read { path: path.display().to_string(), err })?;
    let script = parse_script(&text, path)?;
    let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
    plan(script, &base, path)
}

fn fmt_box(b: Aabb) -> String {
    format!("({:.3}, {:.3}, {:.3}) – ({:.3}, {:.3}, {:.3})", b.min.x, b.min.y, b.min.z, b.max.x, b.max.y, b.max.z)
}

/// The pivot a transform uses when it names none: the centre of the region's bounds in the source.
pub fn default_pivot(region: &Region, src_box: Aabb) -> Vec3 {
    region.bounds(src_box).map(|b| b.centre()).unwrap_or(src_box.centre())
}

/// The box edits act in: the volume's box, or the inner box of a contracted (unbounded) volume;
/// `All` and `Density` regions of a contracted volume mean its inner box.
pub fn edit_box(v: &DenseVolume) -> Aabb {
    v.space.inner_box(v.scene_box)
}

/// `region` with its implicit leaves (`All`, `Density`) limited to `b`.
fn within(region: &Region, b: Aabb) -> Region {
    let bx = || Region::Box { min: b.min.to_array(), max: b.max.to_array() };
    match region {
        Region::All => bx(),
        Region::Density { .. } => Region::Intersection(vec![bx(), region.clone()]),
        Region::Union(rs) => Region::Union(rs.iter().map(|r| within(r, b)).collect()),
        Region::Intersection(rs) => Region::Intersection(rs.iter().map(|r| within(r, b)).collect()),
        Region::Difference(a, c) => Region::Difference(Box::new(within(a, b)), Box::new(within(c, b))),
        other => other.clone(),
    }
}

/// A region drawn explicitly (box, oriented box, sphere, or algebra of them) that reaches out of a
/// contracted volume's inner box into its shell: where it reaches, or `None`.
fn reaches_into_shell(region: &Region, v: &DenseVolume) -> Option<Aabb> {
    if v.space == crate::volume::VolumeSpace::Box {
        return None;
    }
    let inner = edit_box(v);
    let b = within(region, inner).bounds(v.scene_box)?;
    let tol = Vec3::splat(0.5 * v.voxel_size());
    (!(b.min.cmpge(inner.min - tol).all() && b.max.cmple(inner.max + tol).all())).then_some(b)
}

/// Checks of one placement of `region` from `src` into `dst`.
fn check_placement(at: &str, region: &Region, t: &Transform, src: Option<&DenseVolume>, dst: Option<&DenseVolume>, dst_name: &str, problems: &mut Vec<String>) {
    if let Some(p) = t.problem() {
        problems.push(format!("{at}: degenerate transform: {p}"));
        return;
    }
    let deform_at = format!("{at}.deform");
    if let Some(d) = &t.deform {
        let before = problems.len();
        d.problems(&deform_at, problems);
        if problems.len() > before {
            return;
        }
    }
    let (Some(src), Some(dst)) = (src, dst) else { return };
    let Some(b) = region.bounds(edit_box(src)) else { return };
    let sim = t.similarity(b.centre());
    let placed = match &t.deform {
        None => sim.apply_box(b),
        Some(d) => match check_deformation(&deform_at, d, region, b, src, problems) {
            Some(image) => sim.apply_box(image),
            None => return,
        },
    };
    let tol = Vec3::splat(0.5 * dst.voxel_size());
    let dst_box = edit_box(dst);
    if !(placed.min.cmpge(dst_box.min - tol).all() && placed.max.cmple(dst_box.max + tol).all()) {
        let what = if dst.space == crate::volume::VolumeSpace::Box { "the box" } else { "the inner box (edits stay out of the contracted shell)" };
        let deform_at = t.deform.as_ref().map(|d| format!("{deform_at} ({})", d.kind()));
        let (at, placed_what) = match &deform_at {
            Some(a) => (a.as_str(), "the deformed, placed region"),
            None => (at, "the placed region"),
        };
        problems.push(format!(
            "{at}: {placed_what} spans {}, beyond {what} of `{dst_name}` {} (cnerf does not grow boxes: shrink the region, change the placement, or start from a larger Empty volume)",
            fmt_box(placed),
            fmt_box(dst_box)
        ));
    }
}

/// Jacobian checks of deformation `d` of `region` (bounds `b`) of `src`, sampled at the source's
/// voxel spacing: folding, degenerate, a lattice that tears. Returns the bounds of the deformed
/// samples, or `None` after pushing a problem.
fn check_deformation(at: &str, d: &Deformation, region: &Region, b: Aabb, src: &DenseVolume, problems: &mut Vec<String>) -> Option<Aabb> {
    let at = &format!("{at} ({})", d.kind());
    let map = Map::compile(d, b.centre());
    // the first lattice the region meets (a top-level one, or the first of a chain) acts on the region itself
    let first = match d {
        Deformation::Lattice { min, max, .. } => Some((min, max)),
        Deformation::Chain(list) => match list.first() {
            Some(Deformation::Lattice { min, max, .. }) => Some((min, max)),
            _ => None,
        },
        _ => None,
    };
    if let (Some((min, max)), Some(l)) = (first, map.lattices().first()) {
        let inside = b.min.cmpge(Vec3::from(*min)).all() && b.max.cmple(Vec3::from(*max)).all();
        if l.boundary_moved && !inside {
            problems.push(format!(
                "{at}: the region spans {}, reaching out of the lattice box {} while control points on the lattice's boundary move: the map would tear at the box's faces (keep the boundary points at rest, or the region inside the box)",
                fmt_box(b),
                fmt_box(Aabb::new(Vec3::from(*min), Vec3::from(*max)))
            ));
            return None;
        }
    }
    let needs_density = region.needs_density();
    let keep = move |p: Vec3| needs_density || region.contains(p, 0.0);
    let Some(s) = sample_jacobian(&map, b, src.voxel_size(), &keep) else { return Some(b) };
    if let Some(p) = jacobian_problem(&s) {
        problems.push(format!("{at}: {p}"));
        return None;
    }
    Some(s.image)
}

/// Validate a parsed script (paths relative to `base`), loading its renderer and volumes.
pub fn plan(script: EditScript, base: &Path, script_path: &Path) -> Result<Plan, EditError> {
    let script = resolved(script, base);
    let mut problems: Vec<String> = vec![];
    let renderer = match load_renderer(&script.renderer) {
        Ok(r) => Some(r),
        Err(e) => {
            problems.push(format!("renderer: {e}"));
            None
        }
    };
    let empty = renderer.as_ref().map(empty_feature);
    if let Some(e) = &empty {
        if e.density > EMPTY_DENSITY_MAX {
            problems.push(format!("renderer {}: its empty feature keeps density {:.3e} > {EMPTY_DENSITY_MAX:e}: this renderer cannot clear space", script.renderer.display(), e.density));
        }
    }
    if !(script.occupied_density.is_finite() && script.occupied_density > 0.0) {
        problems.push(format!("occupied_density: expected a positive finite density, got {}", script.occupied_density));
    }
    if script.inputs.is_empty() {
        problems.push("inputs: the script names no volumes".into());
    }
    let mut volumes: BTreeMap<String, DenseVolume> = BTreeMap::new();
    let mut input_files: BTreeMap<PathBuf, String> = BTreeMap::new();
    for (name, input) in &script.inputs {
        let at = format!("inputs.{name}");
        match input {
            Input::File(p) => {
                input_files.insert(p.clone(), name.clone());
                if !p.exists() {
                    problems.push(format!("{at}: {} not found", p.display()));
                    continue;
                }
                let loaded = if crate::volume::instance_file::is_instance_file(p) {
                    // an instance file is baked into its first volume
                    match (&renderer, &empty) {
                        (Some(r), Some(e)) => {
                            let w = Weights::new(r);
                            let ctx = super::apply::EditContext { weights: &w, empty: e.feature, occupied_density: script.occupied_density };
                            super::instances::bake_instance_file(p, &ctx).map(|(v, id)| (v, crate::volume::VolumeMeta { renderer_id: id }))
                        }
                        _ => Err("needs the renderer to bake it".to_string()),
                    }
                } else {
                    load_volume(p).map_err(|e| e.to_string())
                };
                match loaded {
                    Err(e) => problems.push(format!("{at}: {e}")),
                    Ok((v, meta)) => {
                        if let Some(r) = &renderer {
                            if meta.renderer_id != r.id {
                                problems.push(format!("{at}: renderer mismatch: {} was trained for renderer id {}, but {} has id {}", p.display(), meta.renderer_id, script.renderer.display(), r.id));
                            }
                        }
                        if v.channels != FEATURES {
                            problems.push(format!("{at}: feature-size mismatch: {} has {} channels per vertex, the renderer reads {FEATURES}", p.display(), v.channels));
                        }
                        volumes.insert(name.clone(), v);
                    }
                }
            }
            Input::Empty { resolution, min, max } => {
                let (lo, hi) = (Vec3::from(*min), Vec3::from(*max));
                if !(2..=EMPTY_RESOLUTION_MAX).contains(resolution) {
                    problems.push(format!("{at}: resolution {resolution} out of range 2..={EMPTY_RESOLUTION_MAX} (a {EMPTY_RESOLUTION_MAX}^3 volume of {FEATURES} features takes {:.1} GB)", (EMPTY_RESOLUTION_MAX.pow(3) * FEATURES * 4) as f64 / 1e9));
                } else if !(lo.is_finite() && hi.is_finite() && lo.cmplt(hi).all()) {
                    problems.push(format!("{at}: Empty needs finite min < max on every axis"));
                } else {
                    let e = empty.map(|e| e.feature).unwrap_or([0.0; FEATURES]);
                    let mut v = DenseVolume::filled(*resolution, FEATURES, Aabb::new(lo, hi), 0.0);
                    for f in v.data.chunks_exact_mut(FEATURES) {
                        f.copy_from_slice(&e);
                    }
                    volumes.insert(name.clone(), v);
                }
            }
        }
    }
    let known = |at: &str, name: &str, problems: &mut Vec<String>| -> bool {
        let ok = script.inputs.contains_key(name);
        if !ok {
            let names: Vec<&str> = script.inputs.keys().map(String::as_str).collect();
            problems.push(format!("{at}: unknown volume `{name}` (inputs: {})", names.join(", ")));
        }
        ok
    };
    let empty_density = empty.map(|e| e.density).unwrap_or(0.0);
    for (i, op) in script.operations.iter().enumerate() {
        let at = format!("operations[{i}] ({})", op.kind());
        let (vol_name, region) = match op {
            Operation::Insert { from, region, .. } => (from, region),
            Operation::Copy { volume, region, .. } | Operation::Move { volume, region, .. } | Operation::Deform { volume, region, .. } | Operation::Remove { volume, region } | Operation::Crop { volume, region } => (volume, region),
        };
        let src_known = known(&at, vol_name, &mut problems);
        let src = volumes.get(vol_name.as_str());
        let before = problems.len();
        region.problems(&format!("{at}.region"), &mut problems);
        let region_ok = problems.len() == before;
        if let Some(th) = region.min_density_threshold() {
            if th <= empty_density {
                problems.push(format!("{at}.region: Density(above: {th}) is not above the empty feature's density {empty_density:.3e}"));
            }
        }
        if let (Some(s), true) = (src, region_ok) {
            if region.bounds(edit_box(s)).is_none() {
                problems.push(format!("{at}.region: lies outside the box of `{vol_name}` {}", fmt_box(edit_box(s))));
            } else if let Some(b) = reaches_into_shell(region, s) {
                problems.push(format!("{at}.region: spans {}, reaching out of the inner box {} of the unbounded volume `{vol_name}` into its contracted shell; edits act on the inner box only", fmt_box(b), fmt_box(edit_box(s))));
            }
        }
        match op {
            Operation::Insert { into, transform, .. } => {
                if known(&at, into, &mut problems) && src_known {
                    check_placement(&format!("{at}.transform"), region, transform, src, volumes.get(into.as_str()), into, &mut problems);
                }
            }
            Operation::Copy { to, .. } => {
                if to.is_empty() {
                    problems.push(format!("{at}.to: no transforms: list at least one placement"));
                }
                for (k, t) in to.iter().enumerate() {
                    check_placement(&format!("{at}.to[{k}]"), region, t, src, src, vol_name, &mut problems);
                }
            }
            Operation::Move { transform, .. } => check_placement(&format!("{at}.transform"), region, transform, src, src, vol_name, &mut problems),
            Operation::Deform { deformation, .. } => {
                let before = problems.len();
                let at = format!("{at}.deformation");
                deformation.problems(&at, &mut problems);
                if let (Some(s), true, true) = (src, problems.len() == before, region_ok) {
                    if let Some(b) = region.bounds(edit_box(s)) {
                        if let Some(image) = check_deformation(&at, deformation, region, b, s, &mut problems) {
                            let tol = Vec3::splat(0.5 * s.voxel_size());
                            let eb = edit_box(s);
                            if !(image.min.cmpge(eb.min - tol).all() && image.max.cmple(eb.max + tol).all()) {
                                problems.push(format!("{at} ({}): the deformed region spans {}, beyond the box of `{vol_name}` {} (cnerf does not grow boxes: shrink the region or the deformation)", deformation.kind(), fmt_box(image), fmt_box(eb)));
                            }
                        }
                    }
                }
            }
            Operation::Remove { .. } | Operation::Crop { .. } => {}
        }
    }
    let mut seen_files = BTreeSet::new();
    for (i, o) in script.outputs.iter().enumerate() {
        let at = format!("outputs[{i}]");
        known(&at, &o.volume, &mut problems);
        if !seen_files.insert(o.file.clone()) {
            problems.push(format!("{at}: {} is written twice", o.file.display()));
        }
        if o.file.is_dir() {
            problems.push(format!("{at}: {} is a directory", o.file.display()));
        }
        if let Some(n) = input_files.get(&o.file) {
            if n != &o.volume {
                problems.push(format!("{at}: writing `{}` over the file of input `{n}` ({}); name that input as the volume, or write elsewhere", o.volume, o.file.display()));
            }
        }
    }
    if script.outputs.is_empty() && script.renders.is_empty() {
        problems.push("outputs / renders: the script writes nothing: add an output volume file or a render".into());
    }
    for (i, r) in script.renders.iter().enumerate() {
        let at = format!("renders[{i}]");
        if r.volumes.is_empty() {
            problems.push(format!("{at}.volumes: list at least one volume"));
        }
        for v in &r.volumes {
            known(&format!("{at}.volumes"), v, &mut problems);
        }
        if let Err(e) = crate::render::check_spp(r.spp) {
            problems.push(format!("{at}.spp: {}", e.trim_start_matches("--spp: ")));
        }
        match &r.views {
            Views::Orbit { views, width, height, elevation } => {
                if *views == 0 || *width == 0 || *height == 0 || *width > 8192 || *height > 8192 {
                    problems.push(format!("{at}.views: Orbit needs views, width and height in 1..=8192"));
                }
                if elevation.is_some_and(|e| !(e.is_finite() && e.abs() < 90.0)) {
                    problems.push(format!("{at}.views: elevation must be strictly between -90 and 90 degrees"));
                }
            }
            Views::Dataset { path, downscale, .. } => {
                if !path.is_dir() {
                    problems.push(format!("{at}.views: dataset {} not found", path.display()));
                }
                if *downscale == 0 {
                    problems.push(format!("{at}.views: downscale must be at least 1"));
                }
            }
        }
    }
    if !problems.is_empty() {
        return Err(EditError::Plan { path: script_path.display().to_string(), problems });
    }
    let renderer = renderer.expect("no problems means the renderer loaded");
    let weights = Weights::new(&renderer);
    Ok(Plan { script_path: script_path.to_path_buf(), script, weights, renderer, empty: empty.expect("renderer loaded"), volumes })
}

#[cfg(test)]
mod shell_tests {
    use super::*;
    use crate::volume::VolumeSpace;

    /// A contracted volume: inner box [-1, 1]^3, shell 1 (the grid spans [-2, 2]^3).
    fn unbounded() -> DenseVolume {
        let mut v = DenseVolume::filled(9, crate::renderer::FEATURES, Aabb::cube(2.0), 0.0);
        v.space = VolumeSpace::Contracted { shell: 1.0 };
        v
    }

    #[test]
    fn regions_and_placements_stay_in_the_inner_box_of_an_unbounded_volume() {
        let v = unbounded();
        assert_eq!(edit_box(&v), Aabb::cube(1.0));
        let inside = Region::Box { min: [-0.5; 3], max: [0.5; 3] };
        let reaching = Region::Box { min: [-0.5; 3], max: [1.5, 0.5, 0.5] };
        assert!(reaches_into_shell(&inside, &v).is_none());
        assert!(reaches_into_shell(&Region::All, &v).is_none(), "All means the inner box");
        assert!(reaches_into_shell(&reaching, &v).is_some());
        // a bounded volume of the same grid box takes the reaching region
        let bounded = DenseVolume { space: VolumeSpace::Box, ..v.clone() };
        assert!(reaches_into_shell(&reaching, &bounded).is_none());
        // a placement that moves an inside region into the shell is refused, naming the inner box
        let mut problems = vec![];
        let t = Transform { translate: [0.9, 0.0, 0.0], ..Default::default() };
        check_placement("operations[0] (Insert).transform", &inside, &t, Some(&v), Some(&v), "garden", &mut problems);
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert!(problems[0].contains("inner box") && problems[0].contains("(-1.000, -1.000, -1.000)"), "{}", problems[0]);
        problems.clear();
        check_placement("operations[0] (Insert).transform", &inside, &Transform { translate: [0.4, 0.0, 0.0], ..Default::default() }, Some(&v), Some(&v), "garden", &mut problems);
        assert!(problems.is_empty(), "{problems:?}");
    }

    #[test]
    fn remove_and_crop_keep_the_shell() {
        let r: crate::renderer::Renderer<f32> = crate::renderer::Renderer::init(Default::default(), 3);
        let w = crate::renderer::mlp::Weights::new(&r);
        let ctx = super::super::apply::EditContext { weights: &w, empty: [7.0; crate::renderer::FEATURES], occupied_density: 1.0 };
        for inside in [true, false] {
            let mut v = unbounded();
            let n = super::super::apply::clear(&mut v, &Region::All, inside, &ctx);
            let mut expect = 0;
            for z in 0..9 {
                for y in 0..9 {
                    for x in 0..9 {
                        let p = super::super::apply::vertex_position(&v, x, y, z);
                        let cleared = v.data[crate::volume::vertex_index(9, crate::renderer::FEATURES, x, y, z, 0)] == 7.0;
                        let in_inner = p.abs().max_element() <= 1.0 + 1e-6;
                        assert_eq!(cleared, in_inner && inside, "vertex {p} (inside = {inside})");
                        expect += cleared as usize;
                    }
                }
            }
            assert_eq!(n, expect);
        }
    }
}
