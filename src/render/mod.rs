//! Rendering: marching ([`march`]), compositing ([`composite`]), the shared per-chunk pipeline
//! ([`pipeline`]) and whole images ([`image`]).

pub mod analytic;
pub mod camera_path;
pub mod camera_range;
pub mod composite;
pub mod image;
pub mod layers;
pub mod load;
pub mod multi;
pub mod needed;
pub mod occupancy;
pub mod march;
pub mod pipeline;
pub mod prune;

pub use image::{check_spp, check_step_per_voxel, DEFAULT_STEP_PER_VOXEL, render_image, RenderOptions, RenderOutputs};
