//! Scene description types (what a user writes in RON) and their parsing.
//!
//! A file holds one top-level value, named explicitly: `Scene(...)` or `Composite(...)`
//! (see [`SceneFile`]). Every struct a user writes denies unknown fields. Colours are linear RGB.
//! Placement order is **scale, then rotate, then translate**: `p_world = t + R(axis, degrees) (s p_object)`.
//! World up is +Z by convention (the rig's `up` says otherwise). Omitted blocks take their defaults
//! (`bounds` `[-1,1]^3`, [`Lighting::default`], [`RigDesc::default`]); `Some(..)` may be left out.
//!
//! ```text
//! Scene(
//!     name: "demo",
//!     bounds: (min: (-1.0, -1.0, -1.0), max: (1.0, 1.0, 1.0)),
//!     light: (to_light: (0.4, 0.3, 1.0), color: (1.0, 1.0, 1.0), intensity: 1.0, ambient: (0.25, 0.25, 0.25), shadows: true),
//!     dataset: (placing: Hemisphere(up: Z), radius: 4.0, width: 100, height: 100, train: 60, val: 5, test: 10, spp: 4, seed: 0),
//!     objects: [
//!         (name: "ball", shape: Sphere(radius: 0.3),
//!          placement: (translate: (0.0, 0.0, 0.2), rotate: (axis: (0.0, 0.0, 1.0), degrees: 30.0), scale: 1.0),
//!          material: (albedo: Checker(a: (0.9, 0.9, 0.9), b: (0.1, 0.1, 0.1), scale: 0.05),
//!                     specular: (strength: 0.5, exponent: 40.0))),
//!     ],
//! )
//! Composite(
//!     name: "demo_twice",
//!     scenes: [(file: "demo.ron"), (file: "demo.ron", placement: (translate: (0.5, 0.0, 0.0), scale: 0.5))],
//! )
//! ```

use serde::{Deserialize, Serialize};

/// Top-level value of a scene file: `Scene(name: ..., objects: [...])` or `Composite(name: ..., scenes: [...])`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum SceneFile {
    Scene(Scene),
    Composite(Composite),
}

/// A scene: analytic SDF objects inside `bounds`, one directional light plus ambient, and a camera rig.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    pub name: String,
    /// The scene box, world space; every object must lie inside it. Default `[-1, 1]^3`.
    #[serde(default)]
    pub bounds: Bounds,
    #[serde(default)]
    pub light: Lighting,
    #[serde(default)]
    pub dataset: RigDesc,
    /// Radiance seen where rays hit nothing; with it the images are opaque RGB.
    #[serde(default)]
    pub environment: Option<Environment>,
    /// An infinite textured plane normal to the rig's world up (not part of `bounds`).
    #[serde(default)]
    pub ground: Option<Ground>,
    pub objects: Vec<Object>,
}

/// Several scene (or composite) files, each placed in this file's world; all their objects are unioned.
/// `light`, `dataset`, `bounds`, `environment` and `ground` default to those of the first listed scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Composite {
    pub name: String,
    #[serde(default)]
    pub bounds: Option<Bounds>,
    #[serde(default)]
    pub light: Option<Lighting>,
    #[serde(default)]
    pub dataset: Option<RigDesc>,
    #[serde(default)]
    pub environment: Option<Environment>,
    #[serde(default)]
    pub ground: Option<Ground>,
    pub scenes: Vec<PlacedScene>,
}

/// One included file, its path relative to the composite file, and where it goes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlacedScene {
    pub file: String,
    #[serde(default)]
    pub placement: Placement,
}

/// Axis-aligned box, world space.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bounds {
    pub min: [f32; 3],
    pub max: [f32; 3],
}

impl Default for Bounds {
    fn default() -> Self {
        Self { min: [-1.0; 3], max: [1.0; 3] }
    }
}

/// Similarity placement; applied as scale, then rotate, then translate.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Placement {
    pub translate: [f32; 3],
    pub rotate: Option<Rotation>,
    /// Uniform scale, `> 0`.
    pub scale: f32,
}

impl Default for Placement {
    fn default() -> Self {
        Self { translate: [0.0; 3], rotate: None, scale: 1.0 }
    }
}

/// Right-handed rotation by `degrees` about `axis` (need not be unit length, must be non-zero).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rotation {
    pub axis: [f32; 3],
    pub degrees: f32,
}

/// One object: a primitive, where it goes, what it looks like.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Object {
    #[serde(default)]
    pub name: Option<String>,
    pub shape: Shape,
    #[serde(default)]
    pub placement: Placement,
    pub material: Material,
    /// A deformation of the placed object, in the scene's world space (applied after the
    /// placement); its pivots default to the placement's `translate`. Rendered exactly: the SDF
    /// is evaluated at the backward-mapped point, the step divided by the backward map's Lipschitz
    /// bound ([`super::deformed`]). A lattice's boundary control points must stay at rest here.
    #[serde(default)]
    pub deform: Option<crate::deform::Deformation>,
    /// How a deformed object is shaded: `Relit` (default: the deformed surface's own normal, the
    /// physical ground truth) or `Carried` (the undeformed surface's normal at the preimage, as if
    /// the radiance moved with the material: what an edit of a feature volume, whose lighting is
    /// baked, can reproduce).
    #[serde(default)]
    pub deform_shading: DeformShading,
}

/// See [`Object::deform_shading`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum DeformShading {
    #[default]
    Relit,
    Carried,
}

/// Analytic SDF primitives, centred at the object-space origin. Torus and cylinder axes are object +Z.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Shape {
    Sphere { radius: f32 },
    /// Axis-aligned box `|p_i| <= half_extents_i`.
    Box { half_extents: [f32; 3] },
    /// Box with outer half extents `half_extents` whose edges are rounded with `radius <= min(half_extents)`.
    RoundedBox { half_extents: [f32; 3], radius: f32 },
    /// Ring of radius `major` in the object XY plane, tube radius `minor < major`.
    Torus { major: f32, minor: f32 },
    /// Capped cylinder along object Z: `sqrt(x^2 + y^2) <= radius`, `|z| <= half_height`.
    Cylinder { radius: f32, half_height: f32 },
}

/// Surface appearance: a (textured) albedo and an optional Blinn-Phong specular lobe.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Material {
    pub albedo: Texture,
    #[serde(default)]
    pub specular: Option<Specular>,
}

/// Albedo textures, evaluated at the object-space point (before the placement's scale).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Texture {
    /// Constant linear RGB.
    Solid(f32, f32, f32),
    /// `a` where `floor(x/scale) + floor(y/scale) + floor(z/scale)` is even, else `b`.
    Checker { a: [f32; 3], b: [f32; 3], scale: f32 },
    /// `a` where `floor(p[axis]/scale)` is even, else `b`.
    Stripes { a: [f32; 3], b: [f32; 3], scale: f32, axis: Axis },
}

/// Blinn-Phong: `strength * max(n.h, 0)^exponent * light`, only where `n.l > 0`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Specular {
    pub strength: f32,
    pub exponent: f32,
}

/// A coordinate axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Axis {
    X,
    Y,
    Z,
}

impl Axis {
    pub fn index(self) -> usize {
        match self {
            Axis::X => 0,
            Axis::Y => 1,
            Axis::Z => 2,
        }
    }
    pub fn unit(self) -> glam::Vec3 {
        match self {
            Axis::X => glam::Vec3::X,
            Axis::Y => glam::Vec3::Y,
            Axis::Z => glam::Vec3::Z,
        }
    }
    /// `"+X"`, `"+Y"` or `"+Z"`.
    pub fn label(self) -> &'static str {
        match self {
            Axis::X => "+X",
            Axis::Y => "+Y",
            Axis::Z => "+Z",
        }
    }
}

/// One directional light plus ambient. Radiance from the light is `color * intensity`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Lighting {
    /// World-space direction from the surface towards the light (normalised on load).
    pub to_light: [f32; 3],
    pub color: [f32; 3],
    pub intensity: f32,
    /// Ambient irradiance factor (linear RGB), added to the diffuse term before multiplying by albedo.
    pub ambient: [f32; 3],
    /// Hard shadows from the directional light.
    pub shadows: bool,
}

impl Default for Lighting {
    fn default() -> Self {
        Self { to_light: [0.4, 0.3, 1.0], color: [1.0; 3], intensity: 1.0, ambient: [0.25; 3], shadows: true }
    }
}

/// What rays that hit nothing see: a sky (linear RGB radiance, a function of direction only) and an
/// optional texture on it (the far shell). Directions are measured about the rig's world up `u`
/// with the frame `(e1, e2, u)` of [`Placing::Hemisphere`]: `s = d.u = sin(elevation)`,
/// `azimuth = atan2(d.e2, d.e1)`. Formulas in [`super::env`]. In RON write
/// `environment: Environment(sky: ..)` (implicit `Some`) or `Some(sky: ..)`: with the newtype
/// unwrapping scene files use, `Some(Environment(..))` is read as a field named `Environment`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Environment {
    pub sky: Sky,
    #[serde(default)]
    pub shell: Option<Shell>,
}

/// Sky radiance by elevation (linear RGB).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Sky {
    /// `(1 - s) horizon + s zenith` for `s = sin(elevation) >= 0`; below the horizon
    /// `(1 + s) horizon - s nadir`, `nadir` defaulting to `horizon`.
    Gradient {
        horizon: [f32; 3],
        zenith: [f32; 3],
        #[serde(default)]
        nadir: Option<[f32; 3]>,
    },
}

/// Texture on the sky (far content at infinite distance): the sky radiance is multiplied by
/// `factor` in the odd cells.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Shell {
    /// Cell `(floor(azimuth_deg' / azimuth_deg), floor(elevation_deg' / elevation_deg))`, odd when the sum is odd
    /// (`azimuth_deg'` in `[0, 360)`, `elevation_deg'` in `[-90, 90]`).
    Checker { azimuth_deg: f32, elevation_deg: f32, factor: f32 },
    /// Odd where `floor(azimuth_deg' / azimuth_deg)` is odd.
    Stripes { azimuth_deg: f32, factor: f32 },
}

/// The infinite plane `p.u = height` (u the rig's world up), lit and shadowed like the objects, with
/// normal `u`. Its albedo texture is evaluated at `(p.e1, p.e2, 0)`: the point's coordinates in the
/// plane, so a `Checker` is a 2-D checker of side `scale`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ground {
    pub height: f32,
    pub material: Material,
}

/// Per-image exposure and white balance (applied to every split): image `i`'s linear radiance is
/// multiplied per channel by `f_c = 2^u (1 + v_c)`, `u ~ U[-gain_stops, gain_stops]`,
/// `v_c ~ U[-white_balance, white_balance]`, before sRGB encoding and clamping to `[0, 1]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Exposure {
    pub gain_stops: f32,
    #[serde(default)]
    pub white_balance: f32,
}

/// Pose noise on the train split: images are rendered from the true pose, `transforms_train.json`
/// records a perturbed one: the rotation turned (in world space, about the camera centre) by an
/// angle uniform in `[0, rotation_deg]` about a uniformly random axis, the centre moved by a length
/// uniform in `[0, translation]` in a uniformly random direction.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseNoise {
    pub rotation_deg: f32,
    pub translation: f32,
}

/// Where cameras sit: uniform on a sphere, or on the upper hemisphere about `up`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Placing {
    Sphere,
    /// Elevation above the plane normal to `up` in `[min_elevation_deg, 90]`, azimuth in
    /// `[azimuth_deg.0, azimuth_deg.1]` (measured from the first axis after `up` cyclically: +X for +Z).
    Hemisphere {
        up: Axis,
        #[serde(default = "default_min_elevation")]
        min_elevation_deg: f32,
        #[serde(default = "default_azimuth")]
        azimuth_deg: (f32, f32),
    },
}

fn default_min_elevation() -> f32 {
    5.0
}
fn default_azimuth() -> (f32, f32) {
    (0.0, 360.0)
}

/// Camera rig for `cnerf synth`; CLI flags override fields. Cameras look at `target` with world up `up`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigDesc {
    pub placing: Placing,
    /// World up for look-at and for `scene_info.json` (hemisphere rigs use their own `up`).
    pub up: Axis,
    pub target: [f32; 3],
    pub radius: f32,
    /// Horizontal field of view in radians.
    pub camera_angle_x: f32,
    pub width: usize,
    pub height: usize,
    pub train: usize,
    pub val: usize,
    pub test: usize,
    /// Samples per pixel, a perfect square `k^2` (a `k x k` grid of stratum centres).
    pub spp: u32,
    pub seed: u64,
    /// Per-image colour factors (all splits), seeded; see [`Exposure`].
    pub exposure: Option<Exposure>,
    /// Recorded-pose noise (train split only), seeded; see [`PoseNoise`].
    pub pose_noise: Option<PoseNoise>,
}

impl Default for RigDesc {
    fn default() -> Self {
        Self {
            placing: Placing::Sphere,
            up: Axis::Z,
            target: [0.0; 3],
            radius: 4.0,
            camera_angle_x: 0.691_111_2,
            width: 100,
            height: 100,
            train: 60,
            val: 5,
            test: 10,
            spp: 4,
            seed: 0,
            exposure: None,
            pose_noise: None,
        }
    }
}

impl RigDesc {
    /// World up axis of this rig.
    pub fn world_up(&self) -> Axis {
        match self.placing {
            Placing::Hemisphere { up, .. } => up,
            Placing::Sphere => self.up,
        }
    }
}

/// Parse RON text; `file` names the source in errors (`file:line:column: message`).
pub fn parse_scene_file(text: &str, file: &str) -> Result<SceneFile, super::SceneError> {
    let opts = ron::Options::default()
        .with_default_extension(ron::extensions::Extensions::UNWRAP_VARIANT_NEWTYPES)
        .with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME);
    opts.from_str::<SceneFile>(text).map_err(|e| super::SceneError::Parse {
        file: file.to_string(),
        line: e.position.line,
        col: e.position.col,
        message: e.code.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn module_doc_example_parses() {
        let doc = include_str!("desc.rs");
        let start = doc.find("//! Scene(").expect("example");
        let end = doc.find("//! ```\n\nuse").expect("example end");
        let text: String = doc[start..end].lines().map(|l| l.trim_start_matches("//!")).collect::<Vec<_>>().join("\n");
        let split = text.find("Composite(").expect("composite");
        let scene = parse_scene_file(&text[..split], "doc").expect("scene example");
        let SceneFile::Scene(s) = scene else { panic!("not a scene") };
        assert_eq!(s.objects.len(), 1);
        assert!(matches!(s.dataset.placing, Placing::Hemisphere { up: Axis::Z, min_elevation_deg, .. } if min_elevation_deg == 5.0));
        let comp = parse_scene_file(&text[split..], "doc").expect("composite example");
        let SceneFile::Composite(c) = comp else { panic!("not a composite") };
        assert_eq!(c.scenes[1].placement.scale, 0.5);
        assert_eq!(c.light, None);
    }
}
