//! Resolve what a user points at — a run directory written by `cnerf train` / `cnerf fit`, or volume
//! files plus a renderer file — into a renderable [`RenderSet`]: one renderer and its volumes, each
//! checked to belong to that renderer, each with an occupancy grid rebuilt from its density.
//!
//! A run directory is read through its `summary.json`: `renderer_file` (this run's renderer, or the
//! frozen one a `fit` run was fitted against), `scenes[].name`, `scenes[].volume_file`,
//! `scenes[].dataset`. Volumes are taken from `DIR/volumes/<name>.safetensors` (so a run directory can
//! be moved), falling back to the recorded `volume_file`.

use crate::renderer::mlp::Weights;
use crate::renderer::{load_renderer, Renderer};
use crate::render::occupancy::{occupancy_cells, occupancy_density_threshold};
use crate::render::multi::PlacedVolume;
use crate::volume::instance_file::{is_instance_file, read_instance_file, InstanceFileError};
use crate::volume::{load_volume_any, GridView, Occupancy, Similarity, Volume, VolumeFileError};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// Occupancy cells per axis at most, when rebuilding occupancy for rendering.
pub const RENDER_OCCUPANCY_CELLS_MAX: usize = 128;
/// A cell is occupied where one step of half a voxel reaches this alpha.
pub const RENDER_OCCUPANCY_ALPHA: f32 = 0.005;
/// Jittered density samples per cell.
pub const RENDER_OCCUPANCY_PASSES: usize = 4;

#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("{path}: not found")]
    NotFound { path: String },
    #[error("{path}: cannot read: {err}")]
    Read { path: String, err: std::io::Error },
    #[error("{path}: not a valid run summary: {err}")]
    Summary { path: String, err: serde_json::Error },
    #[error("{path}: the run lists no scenes")]
    NoScenes { path: String },
    #[error("no renderer given for the volume files ({volumes}): name the renderer file they were trained with")]
    NoRenderer { volumes: String },
    #[error("give either one run directory or volume files, not both ({paths})")]
    Mixed { paths: String },
    #[error("nothing to render: no run directory or volume file given")]
    Nothing,
    #[error("renderer mismatch: volume {volume} was trained for renderer id {volume_renderer_id}, but renderer {renderer} has id {renderer_id}")]
    RendererMismatch { volume: String, volume_renderer_id: String, renderer: String, renderer_id: String },
    #[error("{path}: volume has {channels} channels per vertex; the renderer reads {}", crate::renderer::FEATURES)]
    Channels { path: String, channels: usize },
    #[error("loading renderer: {0}")]
    Renderer(VolumeFileError),
    #[error("loading volume: {0}")]
    Volume(VolumeFileError),
    #[error(transparent)]
    Instances(#[from] InstanceFileError),
}

/// A further volume of a scene read from an instance file, placed in the scene's world.
#[derive(Clone, Debug)]
pub struct PlacedPart {
    pub volume: Volume,
    pub occupancy: Occupancy,
    pub world_from_volume: Similarity,
    pub volume_file: PathBuf,
}

/// One scene ready to render.
#[derive(Clone, Debug)]
pub struct LoadedScene {
    pub name: String,
    /// As stored: a sparse file stays sparse in memory.
    pub volume: Volume,
    /// Rebuilt from the volume's density ([`render_occupancy`]).
    pub occupancy: Occupancy,
    /// Where `volume` sits in the scene's world (the identity unless it came from an instance file).
    pub placement: Similarity,
    /// The instance file's further volumes (empty for a plain volume).
    pub instances: Vec<PlacedPart>,
    /// The dataset the volume was trained on, when known and present.
    pub dataset: Option<PathBuf>,
    /// The file the volume came from (the instance file, for one).
    pub volume_file: PathBuf,
    /// A hash-grid scene's table; `volume` then holds only its march geometry (no bricks).
    pub hash: Option<crate::volume::hash::HashGrid>,
}

impl LoadedScene {
    /// One volume at the identity: renders through the single-volume path (and on any backend).
    pub fn is_plain(&self) -> bool {
        self.hash.is_none() && self.instances.is_empty() && self.placement.is_identity()
    }

    /// Every volume of the scene with its placement, each composed after `world_from_scene`.
    pub fn placed(&self, world_from_scene: &Similarity) -> Vec<PlacedVolume<'_>> {
        std::iter::once(PlacedVolume { volume: self.volume.view(), occupancy: &self.occupancy, world_from_volume: world_from_scene.compose(&self.placement) })
            .chain(self.instances.iter().map(|p| PlacedVolume { volume: p.volume.view(), occupancy: &p.occupancy, world_from_volume: world_from_scene.compose(&p.world_from_volume) }))
            .collect()
    }

    /// The world box of all the scene's volumes.
    pub fn world_box(&self) -> crate::dataset::Aabb {
        crate::render::multi::world_box(&self.placed(&Similarity::IDENTITY))
    }

    /// Render one view: the single-volume path for a plain scene, else the instances composited
    /// by depth ([`crate::render::multi::render_image_multi`], on the CPU).
    pub fn render_cpu(&self, camera: &crate::camera::Camera, weights: &Weights<f32>, opts: &crate::render::RenderOptions) -> crate::render::RenderOutputs {
        if let Some(h) = &self.hash {
            let v = self.volume.view();
            return crate::render::image::render_field(camera, weights, &v, &h.view(v.res), &self.occupancy, opts);
        }
        if self.is_plain() {
            crate::render::render_image(camera, weights, &self.volume.view(), &self.occupancy, opts)
        } else {
            crate::render::multi::render_image_multi(camera, weights, &self.placed(&Similarity::IDENTITY), opts)
        }
    }
}

/// A renderer and the volumes that belong to it.
#[derive(Clone, Debug)]
pub struct RenderSet {
    pub renderer: Renderer,
    pub renderer_file: PathBuf,
    /// `Weights::new(&renderer)`, unpacked once.
    pub weights: Weights<f32>,
    pub scenes: Vec<LoadedScene>,
    /// The run directory, when the set came from one.
    pub run_dir: Option<PathBuf>,
}

/// Does a path look like a run directory written by `train`?
pub fn is_run_dir(p: &Path) -> bool {
    p.join("volumes").is_dir()
}

/// The parts of `summary.json` this module reads.
#[derive(Deserialize)]
struct RunSummary {
    renderer_file: String,
    #[serde(default)]
    frozen_renderer: bool,
    scenes: Vec<RunScene>,
}

#[derive(Deserialize)]
struct RunScene {
    name: String,
    dataset: String,
    volume_file: String,
}

/// The density a cell must reach to be occupied in a render's occupancy: alpha
/// [`RENDER_OCCUPANCY_ALPHA`] over half a voxel of size `voxel`, whatever step the render marches.
pub fn render_occupancy_threshold(voxel: f32) -> f32 {
    occupancy_density_threshold(RENDER_OCCUPANCY_ALPHA, voxel)
}

/// Occupancy for rendering, rebuilt from the density: every cell starts occupied, then
/// [`RENDER_OCCUPANCY_PASSES`] jittered density samples per cell (no decay, seed 0) against the
/// threshold of alpha [`RENDER_OCCUPANCY_ALPHA`] over half a voxel.
pub fn render_occupancy(volume: &GridView<'_, f32>, weights: &Weights<f32>) -> Occupancy {
    render_occupancy_of(volume, volume, weights)
}

/// [`render_occupancy`] of any encoding `field` (a hash grid), marched on the geometry `volume`.
pub fn render_occupancy_of<E: crate::volume::FeatureField<f32>>(volume: &GridView<'_, f32>, field: &E, weights: &Weights<f32>) -> Occupancy {
    let mut occ = Occupancy::full(occupancy_cells(volume.res, RENDER_OCCUPANCY_CELLS_MAX), volume.scene_box);
    let threshold = render_occupancy_threshold(volume.voxel_size());
    crate::render::occupancy::refresh_field_strided(&mut occ, volume, field, weights, 0.0, threshold, RENDER_OCCUPANCY_PASSES, 1, 0, 0);
    occ
}

/// The dataset a volume file of a run directory (`RUN/volumes/<scene>.safetensors`) was trained
/// on, as `RUN/summary.json` names it, when that dataset is present.
pub fn dataset_of_run_volume(path: &Path) -> Option<PathBuf> {
    let dir = path.parent().filter(|d| d.file_name().is_some_and(|n| n == "volumes"))?.parent()?;
    let stem = path.file_stem()?.to_string_lossy().into_owned();
    let summary = read_summary(dir).ok()?;
    let ds = PathBuf::from(&summary.scenes.into_iter().find(|s| s.name == stem)?.dataset);
    ds.exists().then_some(ds)
}

fn read_summary(dir: &Path) -> Result<RunSummary, LoadError> {
    let p = dir.join("summary.json");
    let s = p.display().to_string();
    let bytes = std::fs::read(&p).map_err(|err| if err.kind() == std::io::ErrorKind::NotFound { LoadError::NotFound { path: s.clone() } } else { LoadError::Read { path: s.clone(), err } })?;
    serde_json::from_slice(&bytes).map_err(|err| LoadError::Summary { path: s, err })
}

fn existing(p: &Path) -> Result<(), LoadError> {
    if p.exists() {
        Ok(())
    } else {
        Err(LoadError::NotFound { path: p.display().to_string() })
    }
}

fn load_checked_renderer(path: &Path) -> Result<Renderer, LoadError> {
    existing(path)?;
    load_renderer(path).map_err(LoadError::Renderer)
}

fn load_scene(name: String, path: &Path, dataset: Option<PathBuf>, renderer: &Renderer, renderer_file: &Path, weights: &Weights<f32>) -> Result<LoadedScene, LoadError> {
    if is_instance_file(path) {
        return load_instances(name, path, renderer, renderer_file, weights);
    }
    if crate::volume::is_hash_grid_file(path) {
        return load_hash(name, path, dataset, renderer, renderer_file, weights);
    }
    let (volume, occupancy) = load_one(path, renderer, renderer_file, weights)?;
    Ok(LoadedScene { name, volume, occupancy, placement: Similarity::IDENTITY, instances: vec![], dataset, volume_file: path.to_path_buf(), hash: None })
}

/// A hash-grid scene: the table, a march geometry at the resolution it was trained to, and the
/// render occupancy from its density.
fn load_hash(name: String, path: &Path, dataset: Option<PathBuf>, renderer: &Renderer, renderer_file: &Path, weights: &Weights<f32>) -> Result<LoadedScene, LoadError> {
    let (grid, meta, march_res) = crate::volume::load_hash_grid(path, crate::renderer::FEATURES).map_err(LoadError::Volume)?;
    if meta.renderer_id != renderer.id {
        return Err(LoadError::RendererMismatch { volume: path.display().to_string(), volume_renderer_id: meta.renderer_id, renderer: renderer_file.display().to_string(), renderer_id: renderer.id.clone() });
    }
    let empty = crate::renderer::empty::empty_feature(renderer).feature;
    let geometry = crate::volume::SparseVolume::empty(march_res, crate::renderer::FEATURES, grid.scene_box, grid.space, &empty);
    let occupancy = render_occupancy_of(&geometry.view(), &grid.view(march_res), weights);
    Ok(LoadedScene { name, volume: Volume::Sparse(geometry), occupancy, placement: Similarity::IDENTITY, instances: vec![], dataset, volume_file: path.to_path_buf(), hash: Some(grid) })
}

/// A scene from an instance file: its first volume and placement, the others as [`PlacedPart`]s.
fn load_instances(name: String, path: &Path, renderer: &Renderer, renderer_file: &Path, weights: &Weights<f32>) -> Result<LoadedScene, LoadError> {
    existing(path)?;
    let (id, entries) = read_instance_file(path)?;
    if id != renderer.id {
        return Err(LoadError::RendererMismatch { volume: path.display().to_string(), volume_renderer_id: id, renderer: renderer_file.display().to_string(), renderer_id: renderer.id.clone() });
    }
    let mut parts = entries
        .iter()
        .map(|(vf, sim)| load_one(vf, renderer, renderer_file, weights).map(|(volume, occupancy)| PlacedPart { volume, occupancy, world_from_volume: *sim, volume_file: vf.clone() }))
        .collect::<Result<Vec<_>, _>>()?;
    let first = parts.remove(0);
    Ok(LoadedScene { name, volume: first.volume, occupancy: first.occupancy, placement: first.world_from_volume, instances: parts, dataset: None, volume_file: path.to_path_buf(), hash: None })
}

/// One volume file, checked against the renderer, with its render occupancy.
fn load_one(path: &Path, renderer: &Renderer, renderer_file: &Path, weights: &Weights<f32>) -> Result<(Volume, Occupancy), LoadError> {
    existing(path)?;
    let (volume, meta) = load_volume_any(path).map_err(LoadError::Volume)?;
    if volume.channels() != crate::renderer::FEATURES {
        return Err(LoadError::Channels { path: path.display().to_string(), channels: volume.channels() });
    }
    if meta.renderer_id != renderer.id {
        return Err(LoadError::RendererMismatch {
            volume: path.display().to_string(),
            volume_renderer_id: meta.renderer_id,
            renderer: renderer_file.display().to_string(),
            renderer_id: renderer.id.clone(),
        });
    }
    let occupancy = render_occupancy(&volume.view(), weights);
    Ok((volume, occupancy))
}

/// Load a run directory. `renderer_override` replaces the renderer the summary names.
pub fn load_run_dir(dir: &Path, renderer_override: Option<&Path>) -> Result<RenderSet, LoadError> {
    let summary = read_summary(dir)?;
    if summary.scenes.is_empty() {
        return Err(LoadError::NoScenes { path: dir.join("summary.json").display().to_string() });
    }
    let renderer_file = match renderer_override {
        Some(p) => p.to_path_buf(),
        // This run's own renderer lives in the directory; a frozen one is where the summary says.
        None if !summary.frozen_renderer => dir.join("renderer.safetensors"),
        None => PathBuf::from(&summary.renderer_file),
    };
    let renderer = load_checked_renderer(&renderer_file)?;
    let weights = Weights::new(&renderer);
    let mut scenes = Vec::with_capacity(summary.scenes.len());
    for sc in summary.scenes {
        let in_dir = dir.join("volumes").join(format!("{}.safetensors", sc.name));
        let vf = if in_dir.is_file() { in_dir } else { PathBuf::from(&sc.volume_file) };
        let ds = PathBuf::from(&sc.dataset);
        let dataset = ds.exists().then_some(ds);
        scenes.push(load_scene(sc.name, &vf, dataset, &renderer, &renderer_file, &weights)?);
    }
    Ok(RenderSet { renderer, renderer_file, weights, scenes, run_dir: Some(dir.to_path_buf()) })
}

/// Load volume files against one renderer file. Scene names are the file stems.
pub fn load_volumes(volumes: &[PathBuf], renderer_file: &Path) -> Result<RenderSet, LoadError> {
    if volumes.is_empty() {
        return Err(LoadError::Nothing);
    }
    let renderer = load_checked_renderer(renderer_file)?;
    let weights = Weights::new(&renderer);
    let mut names: Vec<String> = vec![];
    let mut scenes = Vec::with_capacity(volumes.len());
    for v in volumes {
        let base = v.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into());
        let mut name = base.clone();
        let mut k = 2;
        while names.contains(&name) {
            name = format!("{base}_{k}");
            k += 1;
        }
        names.push(name.clone());
        scenes.push(load_scene(name, v, None, &renderer, renderer_file, &weights)?);
    }
    Ok(RenderSet { renderer, renderer_file: renderer_file.to_path_buf(), weights, scenes, run_dir: None })
}

/// One run directory (with an optional renderer override), or volume files with a renderer.
pub fn load_render_set(inputs: &[PathBuf], renderer: Option<&Path>) -> Result<RenderSet, LoadError> {
    let joined = || inputs.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ");
    match inputs {
        [] => Err(LoadError::Nothing),
        [dir] if dir.is_dir() => {
            if is_run_dir(dir) || dir.join("summary.json").is_file() {
                load_run_dir(dir, renderer)
            } else {
                Err(LoadError::NotFound { path: dir.join("summary.json").display().to_string() })
            }
        }
        _ => {
            if inputs.iter().any(|p| p.is_dir()) {
                return Err(LoadError::Mixed { paths: joined() });
            }
            for p in inputs {
                existing(p)?;
            }
            let r = renderer.ok_or_else(|| LoadError::NoRenderer { volumes: joined() })?;
            load_volumes(inputs, r)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Aabb;
    use crate::renderer::{save_renderer, RendererSpec, FEATURES};
    use crate::volume::{save_volume, DenseVolume, VolumeMeta};

    #[test]
    fn volumes_with_renderer_and_mismatch() {
        let d = tempfile::tempdir().unwrap();
        let r: Renderer = Renderer::init(RendererSpec { view_dependent: false }, 3);
        let rf = d.path().join("r.safetensors");
        save_renderer(&rf, &r).unwrap();
        let v = DenseVolume::random(4, FEATURES, Aabb::cube(1.0), 0.1, 1);
        let good = d.path().join("good.safetensors");
        save_volume(&good, &v, &VolumeMeta { renderer_id: r.id.clone() }).unwrap();
        let set = load_render_set(std::slice::from_ref(&good), Some(&rf)).unwrap();
        assert_eq!(set.scenes.len(), 1);
        assert_eq!(set.scenes[0].name, "good");
        assert_eq!(set.scenes[0].occupancy.cells, 3);

        let bad = d.path().join("bad.safetensors");
        save_volume(&bad, &v, &VolumeMeta { renderer_id: "0000000000000000".into() }).unwrap();
        let e = load_render_set(std::slice::from_ref(&bad), Some(&rf)).unwrap_err().to_string();
        assert!(e.contains("renderer mismatch") && e.contains("bad.safetensors") && e.contains("r.safetensors") && e.contains(&r.id), "{e}");

        let e = load_render_set(std::slice::from_ref(&good), None).unwrap_err().to_string();
        assert!(e.contains("no renderer"), "{e}");
        let missing = d.path().join("missing.safetensors");
        let e = load_render_set(std::slice::from_ref(&missing), Some(&rf)).unwrap_err().to_string();
        assert!(e.contains("missing.safetensors") && e.contains("not found"), "{e}");
    }
}
