//! Rendering: marching ([`march`]), compositing ([`composite`]), the shared per-chunk pipeline
//! ([`pipeline`]) and whole images ([`image`]).

pub mod analytic;
pub mod camera_path;
pub mod composite;
pub mod image;
pub mod load;
pub mod march;
pub mod pipeline;

pub use image::{render_image, RenderOptions, RenderOutputs};
