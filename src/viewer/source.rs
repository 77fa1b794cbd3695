//! What the viewer shows: a run's (or volume files') scene, or the result of an edit script,
//! re-planned and re-run in memory whenever the script file changes on disk.
//!
//! A script is shown as the volumes of its first render request (else its first output, else its
//! first input), after the operations (placements kept as instances over their destinations, as
//! `cnerf edit` renders them) and before them (the inputs as loaded). A script that fails to
//! parse or plan keeps the last good view; its errors are listed with `file:line:col`
//! ([`crate::edit::locate`]).

use super::frame::{Part, ViewScene};
use super::overlay::{plan_wires, Wire};
use crate::backend::Backend;
use crate::camera::Camera;
use crate::edit::apply::EditContext;
use crate::edit::instances::EditedVolumes;
use crate::edit::locate::locate;
use crate::edit::run::apply_operations_instanced;
use crate::edit::{plan_file, EditError};
use crate::render::camera_path::UpAxis;
use crate::render::camera_range::CameraRange;
use crate::render::load::{load_render_set, render_occupancy};
use crate::renderer::mlp::Weights;
use crate::renderer::Renderer;
use crate::volume::{Similarity, Volume};
use std::path::{Path, PathBuf};
use std::sync::{Arc, RwLock};
use std::time::{Duration, SystemTime};

/// How often the script file is checked for changes.
pub const POLL: Duration = Duration::from_millis(200);

/// One good state of the view.
pub struct Loaded {
    pub renderer: Renderer,
    pub weights: Weights<f32>,
    pub after: ViewScene,
    /// The unedited inputs (scripts only).
    pub before: Option<ViewScene>,
    pub wires: Vec<Wire>,
    /// The training cameras' range, when the dataset is known.
    pub range: Option<CameraRange>,
    /// The first training camera, when known.
    pub start: Option<Camera>,
    /// What is shown, in words.
    pub title: String,
}

/// The shared state: the last good view and the current errors, with a version that changes
/// whenever either does.
#[derive(Default)]
pub struct ViewState {
    pub version: u64,
    pub good: Option<Arc<Loaded>>,
    pub errors: Vec<String>,
}

/// The cameras of a dataset's training split (images loaded at the smallest size that keeps them).
pub fn training_cameras(dataset: &Path) -> Result<Vec<Camera>, String> {
    crate::dataset::train_cameras(dataset).map_err(|e| format!("{}: {e}", dataset.display()))
}

/// A run directory or volume files (with a renderer): the scene named `scene`, or the first.
pub fn load_run(inputs: &[PathBuf], renderer: Option<&Path>, scene: Option<&str>, backend: &Backend) -> Result<Loaded, String> {
    let set = load_render_set(inputs, renderer).map_err(|e| e.to_string())?;
    let sc = match scene {
        Some(n) => set.scenes.iter().find(|s| s.name == n).ok_or_else(|| format!("--scene {n}: no such scene (scenes: {})", set.scenes.iter().map(|s| s.name.as_str()).collect::<Vec<_>>().join(", ")))?,
        None => &set.scenes[0],
    };
    if sc.hash.is_some() {
        return Err(format!("{}: a hash-grid scene; bake it into a volume for the viewer (`cnerf convert {} --renderer R --to volume --resolution 256 --out V.safetensors`)", sc.volume_file.display(), sc.volume_file.display()));
    }
    let mut parts = vec![Part { volume: sc.volume.clone(), occupancy: sc.occupancy.clone(), world_from_volume: sc.placement }];
    parts.extend(sc.instances.iter().map(|p| Part { volume: p.volume.clone(), occupancy: p.occupancy.clone(), world_from_volume: p.world_from_volume }));
    let after = ViewScene::new(parts, &set.renderer, backend)?;
    let (range, start) = match &sc.dataset {
        Some(ds) => {
            let cams = training_cameras(ds)?;
            (CameraRange::of(&cams, after.world_box().centre(), UpAxis::Z), cams.first().copied())
        }
        None => (None, None),
    };
    let title = format!("{} ({})", sc.name, sc.volume_file.display());
    Ok(Loaded { renderer: set.renderer, weights: set.weights, after, before: None, wires: vec![], range, start, title })
}

/// Every problem of a failed plan, each as `file:line:col: message` where the text locates it.
pub fn script_errors(path: &Path, err: &EditError) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    match err {
        EditError::Plan { path: p, problems } => problems
            .iter()
            .map(|m| match locate(&text, m) {
                Some((line, col)) => format!("{p}:{line}:{col}: {m}"),
                None => format!("{p}: {m}"),
            })
            .collect(),
        other => vec![other.to_string()],
    }
}

/// Plan and run an edit script in memory ([module docs](self)).
pub fn load_script(path: &Path, backend: &Backend) -> Result<Loaded, Vec<String>> {
    let plan = plan_file(path).map_err(|e| script_errors(path, &e))?;
    let mut state = EditedVolumes::new(plan.volumes.clone());
    // a lattice whose inversion does not converge is an error of the script (nothing is shown)
    apply_operations_instanced(&plan, &mut state).map_err(|e| vec![format!("{}: {e}", path.display())])?;
    let ctx = EditContext { weights: &plan.weights, empty: plan.empty.feature, occupied_density: plan.script.occupied_density };
    let names: Vec<String> = match (plan.script.renders.first(), plan.script.outputs.first()) {
        (Some(r), _) => r.volumes.clone(),
        (None, Some(o)) => vec![o.volume.clone()],
        (None, None) => plan.volumes.keys().take(1).cloned().collect(),
    };
    let part = |v: crate::volume::DenseVolume, sim: Similarity| {
        let occupancy = render_occupancy(&v.view(), &plan.weights);
        Part { volume: Volume::Dense(v), occupancy, world_from_volume: sim }
    };
    let mut after = vec![];
    let mut before = vec![];
    for n in &names {
        after.push(part(state.volumes[n].clone(), Similarity::IDENTITY));
        for i in state.instances_of(n) {
            after.push(part(i.cropped(&ctx), i.placement));
        }
        before.push(part(plan.volumes[n].clone(), Similarity::IDENTITY));
    }
    let err = |e: String| vec![format!("{}: {e}", path.display())];
    let after = ViewScene::new(after, &plan.renderer, backend).map_err(err)?;
    let before = ViewScene::new(before, &plan.renderer, backend).map_err(err)?;
    let wires = plan_wires(&plan);
    let title = format!("{} ({})", path.display(), names.join(" + "));
    Ok(Loaded { renderer: plan.renderer, weights: plan.weights, after, before: Some(before), wires, range: None, start: None, title })
}

/// The file's modification time and length (a change of either means re-plan).
fn stamp(path: &Path) -> Option<(SystemTime, u64)> {
    let m = std::fs::metadata(path).ok()?;
    Some((m.modified().ok()?, m.len()))
}

/// Load `path` now, then again whenever it changes, until the process ends (a background thread).
pub fn watch_script(path: PathBuf, backend: Backend, state: Arc<RwLock<ViewState>>) {
    let apply = |state: &RwLock<ViewState>, r: Result<Loaded, Vec<String>>| {
        let mut s = state.write().expect("state lock");
        s.version += 1;
        match r {
            Ok(l) => {
                s.good = Some(Arc::new(l));
                s.errors.clear();
            }
            Err(e) => s.errors = e,
        }
    };
    let mut last = stamp(&path);
    apply(&state, load_script(&path, &backend));
    std::thread::spawn(move || loop {
        std::thread::sleep(POLL);
        let now = stamp(&path);
        if now != last {
            last = now;
            // let a writer finish
            std::thread::sleep(Duration::from_millis(50));
            last = stamp(&path).or(last);
            let r = load_script(&path, &backend);
            match &r {
                Ok(_) => eprintln!("{}: re-planned", path.display()),
                Err(e) => eprintln!("{}: {} error(s); keeping the last good view", path.display(), e.len()),
            }
            apply(&state, r);
        }
    });
}
