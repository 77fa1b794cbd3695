//! The edit-script AST, as users write it in RON. Relative paths resolve against the script's
//! directory.
//!
//! ```ron
//! Edit(
//!     renderer: "../out/demo/shared/renderer.safetensors",
//!     inputs: {
//!         "table": File("../out/demo/shared/volumes/tabletop.safetensors"),
//!         "toy": File("../out/demo/shared/volumes/toy.safetensors"),
//!     },
//!     operations: [
//!         Insert(from: "toy", region: Box(min: (-0.4, -0.4, -0.4), max: (0.4, 0.4, 0.4)), into: "table",
//!                transform: (translate: (0.3, 0.0, -0.1), scale: 0.6)),
//!     ],
//!     outputs: [(volume: "table", file: "../out/edit/table_with_toy.safetensors")],
//!     renders: [(volumes: ["table"], out: "../out/edit/renders", views: Orbit(views: 8))],
//! )
//! ```

use super::apply::Blend;
use super::region::Region;
use super::transform::Transform;
use crate::deform::Deformation;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Default for `occupied_density` (per world unit).
pub const DEFAULT_OCCUPIED_DENSITY: f32 = 1.0;

fn default_occupied() -> f32 {
    DEFAULT_OCCUPIED_DENSITY
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename = "Edit", deny_unknown_fields)]
pub struct EditScript {
    /// The renderer every input volume was trained (or fitted) with.
    pub renderer: PathBuf,
    /// Named volumes the operations work on.
    pub inputs: BTreeMap<String, Input>,
    /// Density above which a feature counts as occupied, for `Over` (per world unit).
    #[serde(default = "default_occupied")]
    pub occupied_density: f32,
    pub operations: Vec<Operation>,
    /// Volume files to write.
    #[serde(default)]
    pub outputs: Vec<Output>,
    /// Renders of the edited volumes.
    #[serde(default)]
    pub renders: Vec<RenderRequest>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Input {
    /// A volume file.
    File(PathBuf),
    /// A new volume filled with the renderer's empty feature.
    Empty { resolution: usize, min: [f32; 3], max: [f32; 3] },
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Operation {
    /// Take `region` of volume `from` and place it into volume `into` under `transform`.
    Insert {
        from: String,
        region: Region,
        into: String,
        #[serde(default)]
        transform: Transform,
        #[serde(default)]
        blend: Blend,
    },
    /// Duplicate `region` within `volume`, once per transform.
    Copy {
        volume: String,
        region: Region,
        to: Vec<Transform>,
        #[serde(default)]
        blend: Blend,
    },
    /// Copy `region` under `transform`, clearing the source first.
    Move {
        volume: String,
        region: Region,
        transform: Transform,
        #[serde(default)]
        blend: Blend,
    },
    /// Reshape `region` of `volume` in place: clear it, then paste what it held deformed by
    /// `deformation` (pivots default to the centre of the region's bounds) with `blend`.
    Deform {
        volume: String,
        region: Region,
        deformation: Deformation,
        #[serde(default)]
        blend: Blend,
    },
    /// Clear `region` (set it to the empty feature).
    Remove { volume: String, region: Region },
    /// Clear everything outside `region`.
    Crop { volume: String, region: Region },
}

impl Operation {
    pub fn kind(&self) -> &'static str {
        match self {
            Operation::Insert { .. } => "Insert",
            Operation::Copy { .. } => "Copy",
            Operation::Move { .. } => "Move",
            Operation::Deform { .. } => "Deform",
            Operation::Remove { .. } => "Remove",
            Operation::Crop { .. } => "Crop",
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Output {
    pub volume: String,
    pub file: PathBuf,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RenderRequest {
    /// Volumes rendered together (composited along every ray by depth).
    pub volumes: Vec<String>,
    /// Output directory: `<view>.png` and `<view>.exr` (RGBA + Z).
    pub out: PathBuf,
    pub views: Views,
    /// PNG background (`White`, `Black` or `Transparent`); EXR always holds straight RGBA.
    #[serde(default)]
    pub background: PngBackground,
    /// How the PNG blends straight alpha onto the background: `Srgb` (the field's convention,
    /// default) or `Linear`.
    #[serde(default)]
    pub blend: crate::math::blend::AlphaBlend,
    /// Rays per pixel, a square number (stratified, box filtered); `cnerf edit --spp` overrides it.
    #[serde(default = "one")]
    pub spp: usize,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum PngBackground {
    #[default]
    White,
    Black,
    Transparent,
}

impl PngBackground {
    pub fn colour(self) -> Option<[f32; 3]> {
        match self {
            PngBackground::White => Some([1.0; 3]),
            PngBackground::Black => Some([0.0; 3]),
            PngBackground::Transparent => None,
        }
    }
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum SplitName {
    Train,
    Val,
    #[default]
    Test,
}

fn default_views() -> usize {
    8
}
fn default_size() -> usize {
    200
}
/// A box orbit's elevation when a script gives none (degrees).
pub const DEFAULT_ORBIT_ELEVATION: f32 = 20.0;
fn one() -> usize {
    1
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum Views {
    /// `views` cameras on an orbit (up +Z) around the union of the rendered boxes. When a rendered
    /// volume comes from a run directory (`RUN/volumes/<scene>.safetensors`), the orbit follows its
    /// training cameras instead (their median distance, over their azimuth arc), so it shows what
    /// the photographs saw. `elevation` (degrees), when given, applies to either orbit; left out,
    /// it is the training cameras' median elevation, or [`DEFAULT_ORBIT_ELEVATION`] round the box.
    Orbit {
        #[serde(default = "default_views")]
        views: usize,
        #[serde(default = "default_size")]
        width: usize,
        #[serde(default = "default_size")]
        height: usize,
        #[serde(default)]
        elevation: Option<f32>,
    },
    /// The cameras of a dataset split (e.g. a ground-truth composite's test views).
    Dataset {
        path: PathBuf,
        #[serde(default)]
        split: SplitName,
        #[serde(default = "one")]
        downscale: usize,
    },
}
