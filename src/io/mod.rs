//! File I/O shared by every part: atomic writes, PNG and EXR images.

pub mod atomic;
pub mod exr_io;
pub mod png_io;
pub mod tensors;

pub use atomic::{atomic_write, create_dir_all_for};
pub use exr_io::{read_exr, write_exr, ExrLayers};
pub use png_io::{read_png, write_png};

/// A linear-light RGBA image with straight (not premultiplied) alpha, row-major, row 0 at the top.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbaImage {
    pub width: usize,
    pub height: usize,
    /// `width * height` pixels, index `y * width + x`.
    pub pixels: Vec<[f32; 4]>,
}

impl RgbaImage {
    pub fn new(width: usize, height: usize) -> Self {
        Self { width, height, pixels: vec![[0.0; 4]; width * height] }
    }

    /// Display values on a display background, blended by `blend` ([`crate::math::blend`]): what a
    /// score compares.
    pub fn display(&self, blend: crate::math::blend::AlphaBlend, bg: [f32; 3]) -> Vec<[f32; 3]> {
        self.pixels.iter().map(|p| crate::math::blend::blend_straight(blend, [p[0], p[1], p[2]], p[3], bg)).collect()
    }

    /// Composite on a linear background colour: `rgb * a + bg * (1 - a)`, alpha becomes 1.
    pub fn composited_on(&self, bg: [f32; 3]) -> Vec<[f32; 3]> {
        self.pixels
            .iter()
            .map(|p| {
                let a = p[3];
                [p[0] * a + bg[0] * (1.0 - a), p[1] * a + bg[1] * (1.0 - a), p[2] * a + bg[2] * (1.0 - a)]
            })
            .collect()
    }
}
