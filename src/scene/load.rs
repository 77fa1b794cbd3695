//! Loading: read a scene or composite file, validate it, and flatten it into world-space objects.

use super::desc::{self, Lighting, Material, Object, RigDesc, SceneFile, Shape};
use super::sdf::{shape_bounding_radius, world_aabb, Similarity};
use super::deformed::DeformedFrame;
use super::SceneError;
use crate::deform::{jacobian_problem, sample_jacobian, Deformation, Map};
use glam::{Mat3, Vec3};
use std::path::{Path, PathBuf};

/// Largest camera radius / target coordinate a rig may use (cameras stay well inside f32 range).
pub const MAX_COORD: f32 = 1e6;

/// Composites may include composites, at most this deep (guards against include cycles).
pub const MAX_COMPOSITE_DEPTH: usize = 8;

/// A primitive placed in the world, with its inverse transform and bounding sphere cached.
#[derive(Clone, Debug, PartialEq)]
pub struct PlacedObject {
    pub name: String,
    pub shape: Shape,
    pub material: Material,
    pub world_from_object: Similarity,
    /// `R^T`, so `p_object = object_from_world_rot * (p_world - t) / s`.
    pub object_from_world_rot: Mat3,
    /// World-space bounding sphere: centre `bound_centre` (`t` unless deformed), radius
    /// `s * r_object` (of the deformed box's corners when deformed).
    pub bound_radius: f32,
    pub bound_centre: Vec3,
    /// The object's deformation, if it has one ([`super::deformed`]).
    pub deform: Option<Box<DeformedFrame>>,
}

impl PlacedObject {
    pub fn new(name: String, shape: Shape, material: Material, world_from_object: Similarity) -> Self {
        let object_from_world_rot = Mat3::from_quat(world_from_object.rotation).transpose();
        let bound_radius = shape_bounding_radius(&shape) * world_from_object.scale;
        Self { name, shape, material, world_from_object, object_from_world_rot, bound_radius, bound_centre: world_from_object.translate, deform: None }
    }

    /// The object deformed by `frame` (its bounding sphere: about the deformed box).
    pub fn deformed(mut self, frame: DeformedFrame) -> Self {
        let (lo, hi) = frame.world_box;
        self.bound_centre = 0.5 * (lo + hi);
        self.bound_radius = 0.5 * (hi - lo).length();
        self.deform = Some(Box::new(frame));
        self
    }

    /// World point to object space: `R^T (p - t) / s`, or through the deformation's backward map
    /// (a point without preimage maps to itself through the placement alone).
    #[inline]
    pub fn to_object(&self, p_in_world: Vec3) -> Vec3 {
        if let Some(f) = &self.deform {
            if let Some(q) = f.to_object(p_in_world) {
                return q;
            }
        }
        self.object_from_world_rot * (p_in_world - self.world_from_object.translate) / self.world_from_object.scale
    }

    /// World-space AABB of the object (deformed if it is).
    pub fn world_aabb(&self) -> (Vec3, Vec3) {
        match &self.deform {
            Some(f) => f.world_box,
            None => world_aabb(&self.shape, &self.world_from_object),
        }
    }
}

/// A flattened, validated scene: what the renderer and the dataset writer consume.
#[derive(Clone, Debug, PartialEq)]
pub struct LoadedScene {
    pub name: String,
    pub bounds: desc::Bounds,
    pub light: Lighting,
    pub rig: RigDesc,
    pub objects: Vec<PlacedObject>,
    /// Seen where rays hit nothing (then images are opaque).
    pub environment: Option<desc::Environment>,
    /// Infinite plane outside `bounds`' bookkeeping: `bounds` still bounds the objects only.
    pub ground: Option<desc::Ground>,
}

/// Read and flatten a scene or composite file.
pub fn load_scene(path: &Path) -> Result<LoadedScene, SceneError> {
    load_at_depth(path, 0)
}

/// Flatten parsed text as if read from `path` (used for files and for in-memory tests).
pub fn load_scene_str(text: &str, path: &Path) -> Result<LoadedScene, SceneError> {
    let file = path.display().to_string();
    let parsed = desc::parse_scene_file(text, &file)?;
    flatten(parsed, path, 0)
}

fn load_at_depth(path: &Path, depth: usize) -> Result<LoadedScene, SceneError> {
    let file = path.display().to_string();
    if depth > MAX_COMPOSITE_DEPTH {
        return Err(SceneError::Invalid { file, what: format!("composites nested deeper than {MAX_COMPOSITE_DEPTH} (an include cycle?)") });
    }
    let text = std::fs::read_to_string(path).map_err(|source| SceneError::Io { file: file.clone(), source })?;
    let parsed = desc::parse_scene_file(&text, &file)?;
    flatten(parsed, path, depth)
}

fn flatten(parsed: SceneFile, path: &Path, depth: usize) -> Result<LoadedScene, SceneError> {
    let file = path.display().to_string();
    let loaded = match parsed {
        SceneFile::Scene(s) => {
            let mut objects = Vec::with_capacity(s.objects.len());
            for (k, o) in s.objects.iter().enumerate() {
                validate_object(o, &file, k)?;
                let name = o.name.clone().unwrap_or_else(|| format!("object {k}"));
                let placed = PlacedObject::new(name, o.shape, o.material, Similarity::from_placement(&o.placement));
                objects.push(match &o.deform {
                    None => placed,
                    Some(d) => {
                        let mut frame = deformed_frame(d, &placed, &file, k)?;
                        frame.carried_shading = o.deform_shading == desc::DeformShading::Carried;
                        placed.deformed(frame)
                    }
                });
            }
            LoadedScene { name: s.name, bounds: s.bounds, light: s.light, rig: s.dataset, objects, environment: s.environment, ground: s.ground }
        }
        SceneFile::Composite(c) => {
            let first = c.scenes.first().ok_or_else(|| SceneError::Invalid { file: file.clone(), what: "composite lists no scenes".into() })?;
            let base = path.parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."));
            let mut objects = Vec::new();
            let mut first_loaded = None;
            for (k, placed) in c.scenes.iter().enumerate() {
                validate_placement(&placed.placement, &file, &format!("scene {k} ({})", placed.file))?;
                let inner = load_at_depth(&base.join(&placed.file), depth + 1)?;
                let world_from_scene = Similarity::from_placement(&placed.placement);
                for o in &inner.objects {
                    let name = format!("{}/{}", inner.name, o.name);
                    let placed = PlacedObject::new(name, o.shape, o.material, world_from_scene.compose(&o.world_from_object));
                    objects.push(match &o.deform {
                        None => placed,
                        Some(f) => placed.deformed(f.placed(&world_from_scene)),
                    });
                }
                if first_loaded.is_none() {
                    first_loaded = Some(inner);
                }
            }
            let f = first_loaded.ok_or_else(|| SceneError::Invalid { file: file.clone(), what: format!("cannot load {}", first.file) })?;
            LoadedScene {
                name: c.name,
                bounds: c.bounds.unwrap_or(f.bounds),
                light: c.light.unwrap_or(f.light),
                rig: c.dataset.unwrap_or(f.rig),
                objects,
                environment: c.environment.or(f.environment),
                ground: c.ground.or(f.ground),
            }
        }
    };
    validate_scene(&loaded, &file)?;
    Ok(loaded)
}

/// Check and compile object `k`'s deformation: its numbers, a lattice's boundary at rest, and the
/// Jacobian sampled over the placed object's box (64 samples along its longest side) neither
/// folding nor degenerate.
fn deformed_frame(d: &Deformation, o: &PlacedObject, file: &str, k: usize) -> Result<DeformedFrame, SceneError> {
    let who = format!("object {k} ({}).deform", o.name);
    let mut problems = vec![];
    d.problems(&who, &mut problems);
    if !problems.is_empty() {
        return Err(invalid(file, problems.join("; ")));
    }
    let map = Map::compile(d, o.world_from_object.translate);
    if map.lattices().iter().any(|l| l.boundary_moved) {
        return Err(invalid(file, format!("{who}: a lattice in a scene keeps its boundary control points at rest (the map is the identity outside its box)")));
    }
    let (lo, hi) = world_aabb(&o.shape, &o.world_from_object);
    let b = crate::dataset::Aabb::new(lo, hi);
    if let Some(s) = sample_jacobian(&map, b, b.size().max_element() / 64.0, &|_| true) {
        if let Some(p) = jacobian_problem(&s) {
            return Err(invalid(file, format!("{who}: {p}")));
        }
    }
    Ok(DeformedFrame::new(map, &o.shape, o.world_from_object))
}

fn invalid(file: &str, what: String) -> SceneError {
    SceneError::Invalid { file: file.to_string(), what }
}

fn validate_placement(p: &desc::Placement, file: &str, who: &str) -> Result<(), SceneError> {
    if !(p.scale.is_finite() && p.scale > 0.0) {
        return Err(invalid(file, format!("{who}: scale must be finite and > 0, got {}", p.scale)));
    }
    if let Some(r) = p.rotate {
        if !Vec3::from(r.axis).is_finite() || Vec3::from(r.axis).length() <= 1e-6 || !r.degrees.is_finite() {
            return Err(invalid(file, format!("{who}: rotation axis must be non-zero and degrees finite")));
        }
    }
    if !Vec3::from(p.translate).is_finite() {
        return Err(invalid(file, format!("{who}: translate must be finite")));
    }
    Ok(())
}

fn validate_object(o: &Object, file: &str, k: usize) -> Result<(), SceneError> {
    let who = match &o.name {
        Some(n) => format!("object {k} ({n})"),
        None => format!("object {k}"),
    };
    validate_placement(&o.placement, file, &who)?;
    let pos = |x: f32| x.is_finite() && x > 0.0;
    let ok = match o.shape {
        Shape::Sphere { radius } => pos(radius),
        Shape::Box { half_extents } => half_extents.iter().all(|&h| pos(h)),
        Shape::RoundedBox { half_extents, radius } => {
            half_extents.iter().all(|&h| pos(h)) && pos(radius) && half_extents.iter().all(|&h| radius <= h)
        }
        Shape::Torus { major, minor } => pos(major) && pos(minor) && minor < major,
        Shape::Cylinder { radius, half_height } => pos(radius) && pos(half_height),
    };
    if !ok {
        return Err(invalid(file, format!("{who}: bad dimensions {:?} (all > 0; rounded-box radius <= half extents; torus minor < major)", o.shape)));
    }
    validate_material(&o.material, file, &who)
}

fn validate_material(m: &Material, file: &str, who: &str) -> Result<(), SceneError> {
    let pos = |x: f32| x.is_finite() && x > 0.0;
    let tex_ok = match m.albedo {
        desc::Texture::Solid(..) => true,
        desc::Texture::Checker { scale, .. } | desc::Texture::Stripes { scale, .. } => pos(scale),
    };
    if !tex_ok {
        return Err(invalid(file, format!("{who}: texture scale must be > 0")));
    }
    let colours: Vec<[f32; 3]> = match m.albedo {
        desc::Texture::Solid(r, g, b) => vec![[r, g, b]],
        desc::Texture::Checker { a, b, .. } | desc::Texture::Stripes { a, b, .. } => vec![a, b],
    };
    if !colours.iter().flatten().all(|c| c.is_finite() && *c >= 0.0) {
        return Err(invalid(file, format!("{who}: albedo colours must be finite and >= 0, got {:?}", m.albedo)));
    }
    if let Some(s) = m.specular {
        if !(s.strength >= 0.0 && s.exponent >= 1.0 && s.strength.is_finite() && s.exponent.is_finite()) {
            return Err(invalid(file, format!("{who}: specular needs strength >= 0 and exponent >= 1")));
        }
    }
    Ok(())
}

fn validate_scene(s: &LoadedScene, file: &str) -> Result<(), SceneError> {
    let (bmin, bmax) = (Vec3::from(s.bounds.min), Vec3::from(s.bounds.max));
    if !(bmin.cmplt(bmax).all()) {
        return Err(invalid(file, format!("bounds min {bmin} must be below max {bmax}")));
    }
    if s.objects.is_empty() {
        return Err(invalid(file, "scene has no objects".into()));
    }
    for o in &s.objects {
        let (lo, hi) = o.world_aabb();
        if lo.cmplt(bmin).any() || hi.cmpgt(bmax).any() {
            return Err(SceneError::OutsideBounds { file: file.to_string(), object: o.name.clone(), min: lo.to_array(), max: hi.to_array() });
        }
    }
    let l = &s.light;
    if !Vec3::from(l.to_light).is_finite() || !(Vec3::from(l.to_light).length() > 1e-6) {
        return Err(invalid(file, "light.to_light must be finite and non-zero".into()));
    }
    let radiance_ok = l.color.iter().chain(&l.ambient).chain([&l.intensity]).all(|c| c.is_finite() && *c >= 0.0);
    if !radiance_ok || !(Vec3::from(l.color) * l.intensity).is_finite() {
        return Err(invalid(file, "light: color, intensity and ambient must be finite and >= 0".into()));
    }
    if !(bmin.is_finite() && bmax.is_finite() && (bmax - bmin).is_finite()) {
        return Err(invalid(file, format!("bounds must be finite, got {bmin}..{bmax}")));
    }
    let r = &s.rig;
    if !(r.radius > 0.0 && r.radius <= MAX_COORD && r.camera_angle_x > 0.0 && r.camera_angle_x < std::f32::consts::PI) {
        return Err(invalid(file, format!("dataset: radius must be in (0, {MAX_COORD:e}], and 0 < camera_angle_x < pi")));
    }
    if !r.target.iter().all(|c| c.abs() <= MAX_COORD) {
        return Err(invalid(file, format!("dataset: target coordinates must be within ±{MAX_COORD:e}")));
    }
    validate_surroundings(s, file)
}

/// Environment, ground and the rig's exposure / pose-noise options.
fn validate_surroundings(s: &LoadedScene, file: &str) -> Result<(), SceneError> {
    let colour = |c: &[f32; 3]| c.iter().all(|v| v.is_finite() && *v >= 0.0);
    if let Some(e) = &s.environment {
        let desc::Sky::Gradient { horizon, zenith, nadir } = e.sky;
        if !(colour(&horizon) && colour(&zenith) && nadir.as_ref().is_none_or(colour)) {
            return Err(invalid(file, "environment.sky: colours must be finite and >= 0".into()));
        }
        let cell = |x: f32| x.is_finite() && x > 0.0;
        let ok = match e.shell {
            None => true,
            Some(desc::Shell::Checker { azimuth_deg, elevation_deg, factor }) => cell(azimuth_deg) && cell(elevation_deg) && factor.is_finite() && factor >= 0.0,
            Some(desc::Shell::Stripes { azimuth_deg, factor }) => cell(azimuth_deg) && factor.is_finite() && factor >= 0.0,
        };
        if !ok {
            return Err(invalid(file, "environment.shell: cell sizes must be > 0 and factor finite and >= 0".into()));
        }
    }
    if let Some(g) = &s.ground {
        if !(g.height.is_finite() && g.height.abs() <= MAX_COORD) {
            return Err(invalid(file, format!("ground: height must be finite and within ±{MAX_COORD:e}")));
        }
        validate_material(&g.material, file, "ground")?;
    }
    s.rig.validate_noise().map_err(|what| invalid(file, what))
}
