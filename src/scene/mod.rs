//! Procedural ground-truth scenes (RON files in `scenes/`) and their exact reference renderer.
//!
//! - [`desc`]: the RON types (`Scene(...)` or `Composite(...)` at top level) and parsing with file:line:col errors.
//! - [`sdf`]: exact primitive SDFs in object space and similarity placements (scale, rotate, translate).
//! - [`load`]: reading, validating, and flattening composites into world-space objects.
//! - [`shade`]: object-space textures and ambient + Lambert + Blinn-Phong shading (linear colour).
//! - [`env`]: the environment (sky gradient, far-shell texture) and the infinite ground plane.
//! - [`trace`]: sphere tracing, `k x k` supersampling, straight alpha and camera z-depth.
//! - [`rig`]: seeded camera placements per split.
//! - [`capture`]: seeded per-image colour factors and recorded-pose noise.
//! - [`synth`]: the NeRF-synthetic dataset writer behind `cnerf synth`.

pub mod capture;
pub mod deformed;
pub mod desc;
pub mod env;
pub mod load;
pub mod rig;
pub mod sdf;
pub mod shade;
pub mod synth;
pub mod trace;

pub use desc::{parse_scene_file, RigDesc, SceneFile};
pub use load::{load_scene, load_scene_str, LoadedScene, PlacedObject};
pub use rig::Split;
pub use synth::{synthesize, SynthSummary};
pub use trace::{render_view, RenderedFrame, Tracer};

/// Everything that can go wrong loading, rendering or writing a scene.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    #[error("{file}: cannot read: {source}")]
    Io { file: String, source: std::io::Error },
    #[error("{file}:{line}:{col}: {message}")]
    Parse { file: String, line: usize, col: usize, message: String },
    #[error("{file}: {what}")]
    Invalid { file: String, what: String },
    #[error("{file}: {object} extends to {min:?}..{max:?}, outside the scene bounds")]
    OutsideBounds { file: String, object: String, min: [f32; 3], max: [f32; 3] },
    #[error("camera rig: {0}")]
    Rig(String),
    #[error("{path}: cannot write: {message}")]
    Write { path: String, message: String },
    #[error(transparent)]
    Png(#[from] crate::io::png_io::PngError),
    #[error(transparent)]
    Exr(#[from] crate::io::exr_io::ExrError),
}

#[cfg(test)]
mod opaque_tests;
