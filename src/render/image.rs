//! Whole-image rendering: rays through pixel centres, chunks of rows in parallel.

use super::march::Marcher;
use super::pipeline::ChunkWork;
use crate::camera::Camera;
use crate::io::exr_io::ExrError;
use crate::io::png_io::PngError;
use crate::io::{write_exr, write_png, RgbaImage};
use crate::renderer::mlp::Weights;
use crate::volume::{GridView, Occupancy};
use rayon::prelude::*;

/// Rays per parallel work item: small enough that a chunk's activations stay in cache.
const RAYS_PER_CHUNK: usize = 256;

thread_local! {
    /// Per-thread buffers reused across chunks and frames (no per-frame allocation).
    static WORK: std::cell::RefCell<ChunkWork<f32>> = std::cell::RefCell::new(ChunkWork::default());
}

/// Opacity below which a pixel has no depth (`z = +inf`).
pub const DEPTH_OPACITY_FLOOR: f32 = 1e-2;

#[derive(Clone, Copy, Debug)]
pub struct RenderOptions {
    /// Marching step in voxels of the volume.
    pub step_per_voxel: f32,
    pub max_samples_per_ray: usize,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self { step_per_voxel: 0.5, max_samples_per_ray: 4096 }
    }
}

/// What a render produces, per pixel (row-major, row 0 at the top).
/// Why a rendered view could not be written (the errors name the file).
#[derive(Debug, thiserror::Error)]
pub enum ViewWriteError {
    #[error(transparent)]
    Png(#[from] PngError),
    #[error(transparent)]
    Exr(#[from] ExrError),
}

#[derive(Clone, Debug)]
pub struct RenderOutputs {
    pub width: usize,
    pub height: usize,
    /// Colour composited on black, i.e. premultiplied by opacity (linear).
    pub premultiplied: Vec<[f32; 3]>,
    /// `1 - T_n`.
    pub opacity: Vec<f32>,
    /// Camera z-depth of the expected ray distance, `(sum w t / opacity) * z_per_t`; `+inf` where
    /// opacity is below [`DEPTH_OPACITY_FLOOR`].
    pub z: Vec<f32>,
    /// Samples evaluated by the colour head (live samples).
    pub samples: usize,
}

/// One chunk's pixels: premultiplied colour, opacity, z, live samples.
pub type ChunkPixels = (Vec<[f32; 3]>, Vec<f32>, Vec<f32>, usize);

impl RenderOutputs {
    /// Concatenate chunks of consecutive pixels (row-major order).
    pub fn from_chunks(width: usize, height: usize, parts: Vec<ChunkPixels>) -> Self {
        let mut out = RenderOutputs { width, height, premultiplied: vec![], opacity: vec![], z: vec![], samples: 0 };
        for (rgb, op, z, s) in parts {
            out.premultiplied.extend(rgb);
            out.opacity.extend(op);
            out.z.extend(z);
            out.samples += s;
        }
        out
    }

    /// Straight-alpha RGBA (for PNG / EXR outputs that compositing tools read).
    pub fn rgba(&self) -> RgbaImage {
        let pixels = self
            .premultiplied
            .iter()
            .zip(&self.opacity)
            .map(|(c, &a)| if a > 1e-6 { [c[0] / a, c[1] / a, c[2] / a, a] } else { [0.0, 0.0, 0.0, a] })
            .map(|p| [p[0].min(1.0), p[1].min(1.0), p[2].min(1.0), p[3]])
            .collect();
        RgbaImage { width: self.width, height: self.height, pixels }
    }

    /// Write `<name>.png` (8-bit sRGB on `bg`, or straight alpha when `None`) and `<name>.exr`
    /// (linear straight RGBA + `Z`) into `dir`.
    pub fn write_view(&self, dir: &std::path::Path, name: &str, bg: Option<[f32; 3]>) -> Result<(), ViewWriteError> {
        let rgba = self.rgba();
        let png = match bg {
            None => rgba.clone(),
            Some(bg) => RgbaImage { width: self.width, height: self.height, pixels: self.on_background(bg).into_iter().map(|c| [c[0], c[1], c[2], 1.0]).collect() },
        };
        write_png(&dir.join(format!("{name}.png")), &png)?;
        write_exr(&dir.join(format!("{name}.exr")), &rgba, Some(&self.z))?;
        Ok(())
    }

    /// Colour composited on `bg` (linear): `premultiplied + (1 - opacity) bg`.
    pub fn on_background(&self, bg: [f32; 3]) -> Vec<[f32; 3]> {
        self.premultiplied.iter().zip(&self.opacity).map(|(c, &a)| std::array::from_fn(|k| c[k] + (1.0 - a) * bg[k])).collect()
    }
}

/// Render one camera view of `volume`.
pub fn render_image(camera: &Camera, weights: &Weights<f32>, volume: &GridView<'_, f32>, occupancy: &Occupancy, opts: &RenderOptions) -> RenderOutputs {
    let k = camera.intrinsics;
    let marcher = Marcher::new(volume.scene_box, volume.res, opts.step_per_voxel, occupancy, opts.max_samples_per_ray);
    let n = k.width * k.height;
    let chunks: Vec<(usize, usize)> = (0..n).step_by(RAYS_PER_CHUNK).map(|a| (a, (a + RAYS_PER_CHUNK).min(n))).collect();
    let parts: Vec<ChunkPixels> = chunks
        .par_iter()
        .map(|&(a, b)| {
            WORK.with_borrow_mut(|work| {
            work.clear();
            let mut z_per_t = Vec::with_capacity(b - a);
            {
                for px in a..b {
                    let (i, j) = (px % k.width, px / k.width);
                    let ray = camera.pixel_ray(i, j);
                    work.push_ray(ray, 0.5, [0.0; 3]);
                    z_per_t.push(ray.z_per_t);
                }
            }
            work.forward(weights, volume, &marcher);
            let rgb = work.outputs.iter().map(|o| o.rgb).collect();
            let op = work.outputs.iter().map(|o| o.opacity).collect();
            let z = work
                .outputs
                .iter()
                .zip(&z_per_t)
                .map(|(o, zt)| if o.opacity >= DEPTH_OPACITY_FLOOR { o.depth / o.opacity * zt } else { f32::INFINITY })
                .collect();
            (rgb, op, z, work.live_count())
            })
        })
        .collect();
    RenderOutputs::from_chunks(k.width, k.height, parts)
}
