//! What the viewer renders and how: a [`ViewScene`] (one volume, or several placed volumes
//! composited by depth) rendered in bands of rows, so that a render a newer request superseded
//! stops at the next band ([`Cancel`]).
//!
//! A band is the frame's camera with the principal point moved up by the band's first row, so
//! its pixels are the frame's pixels: one plain volume renders exactly as `cnerf render` does
//! (the backend's scene path), several as an instance file does (`render::multi`, on the CPU).

use crate::backend::wgpu::render::GpuScene;
use crate::backend::Backend;
use crate::camera::{Camera, Intrinsics};
use crate::dataset::Aabb;
use crate::io::RgbaImage;
use crate::math::blend::AlphaBlend;
use crate::math::srgb::srgb_to_linear;
use crate::render::multi::{render_image_multi, world_box, PlacedVolume};
use crate::render::{RenderOptions, RenderOutputs};
use crate::renderer::mlp::Weights;
use crate::renderer::Renderer;
use crate::volume::{Occupancy, Similarity, Volume};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Rows per band of a refined frame.
pub const BAND_ROWS: usize = 50;

/// One volume of a view, placed in the world.
#[derive(Clone, Debug)]
pub struct Part {
    pub volume: Volume,
    pub occupancy: Occupancy,
    pub world_from_volume: Similarity,
}

/// Everything one view renders.
pub struct ViewScene {
    pub parts: Vec<Part>,
    /// The volume uploaded for wgpu (one plain part only).
    gpu: Option<(Arc<crate::backend::wgpu::GpuContext>, Box<GpuScene>)>,
}

/// Why a frame did not come.
#[derive(Debug)]
pub enum FrameError {
    /// A newer request superseded this one.
    Cancelled,
    Backend(String),
}

/// Cancels a render once a newer sequence number has been seen.
pub struct Cancel<'a> {
    pub latest: &'a AtomicU64,
    pub seq: u64,
}

impl Cancel<'_> {
    pub fn superseded(&self) -> bool {
        self.latest.load(Ordering::SeqCst) > self.seq
    }
}

impl ViewScene {
    /// A view of `parts`, uploaded to the device when `backend` is wgpu and there is one plain part
    /// (several placed parts composite on the CPU).
    pub fn new(parts: Vec<Part>, renderer: &Renderer, backend: &Backend) -> Result<Self, String> {
        let mut gpu = None;
        if let (Backend::Wgpu(ctx), [one]) = (backend, parts.as_slice()) {
            if one.world_from_volume.is_identity() {
                let scene = GpuScene::upload(ctx, renderer, &one.volume.view().to_dense(), &one.occupancy).map_err(|e| e.to_string())?;
                gpu = Some((ctx.clone(), Box::new(scene)));
            }
        }
        Ok(Self { parts, gpu })
    }

    /// The world box of every part.
    pub fn world_box(&self) -> Aabb {
        world_box(&self.placed())
    }

    fn placed(&self) -> Vec<PlacedVolume<'_>> {
        self.parts.iter().map(|p| PlacedVolume { volume: p.volume.view(), occupancy: &p.occupancy, world_from_volume: p.world_from_volume }).collect()
    }

    /// Render `camera` whole.
    pub fn render(&self, camera: &Camera, weights: &Weights<f32>, opts: &RenderOptions) -> Result<RenderOutputs, FrameError> {
        if let Some((ctx, scene)) = &self.gpu {
            return crate::backend::wgpu::render::render_image(ctx, scene, camera, opts).map_err(|e| FrameError::Backend(e.to_string()));
        }
        match self.parts.as_slice() {
            [one] if one.world_from_volume.is_identity() => Ok(crate::render::render_image(camera, weights, &one.volume.view(), &one.occupancy, opts)),
            _ => Ok(render_image_multi(camera, weights, &self.placed(), opts)),
        }
    }

    /// Render `camera` in bands of [`BAND_ROWS`] rows, checking `cancel` before each.
    pub fn render_cancellable(&self, camera: &Camera, weights: &Weights<f32>, opts: &RenderOptions, cancel: &Cancel) -> Result<RenderOutputs, FrameError> {
        let k = camera.intrinsics;
        let mut parts = vec![];
        let mut y0 = 0;
        while y0 < k.height {
            if cancel.superseded() {
                return Err(FrameError::Cancelled);
            }
            let rows = BAND_ROWS.min(k.height - y0);
            let band = band_camera(camera, y0, rows);
            let out = self.render(&band, weights, opts)?;
            parts.push((out.premultiplied, out.opacity, out.z, out.samples));
            y0 += rows;
        }
        Ok(RenderOutputs::from_chunks(k.width, k.height, parts))
    }
}

/// The camera of rows `y0 .. y0 + rows` of `camera`'s image.
pub fn band_camera(camera: &Camera, y0: usize, rows: usize) -> Camera {
    let k = camera.intrinsics;
    Camera { intrinsics: Intrinsics { height: rows, cy: k.cy - y0 as f32, ..k }, ..*camera }
}

/// The camera of the single pixel `(i, j)` of `camera`'s image.
pub fn pixel_camera(camera: &Camera, i: usize, j: usize) -> Camera {
    let k = camera.intrinsics;
    Camera { intrinsics: Intrinsics { width: 1, height: 1, cx: k.cx - i as f32, cy: k.cy - j as f32, ..k }, ..*camera }
}

/// The PNG bytes `cnerf render` writes for `out` on a white background (sRGB blend).
pub fn png_on_white(out: &RenderOutputs) -> Vec<u8> {
    let img = RgbaImage {
        width: out.width,
        height: out.height,
        pixels: out.display(AlphaBlend::Srgb, [1.0; 3]).into_iter().map(|c| [srgb_to_linear(c[0]), srgb_to_linear(c[1]), srgb_to_linear(c[2]), 1.0]).collect(),
    };
    let bytes = crate::io::png_io::encode_srgb8(&img);
    let mut buf = Vec::new();
    use image::ImageEncoder;
    image::codecs::png::PngEncoder::new(&mut buf).write_image(&bytes, img.width as u32, img.height as u32, image::ExtendedColorType::Rgba8).expect("PNG encoding of an in-memory image");
    buf
}

/// The world point under pixel `(i, j)`: along the pixel-centre ray at the rendered depth (marched
/// at `step_per_voxel`, as the frames are), or `None` where the opacity stays below the depth floor.
pub fn pick(scene: &ViewScene, camera: &Camera, i: usize, j: usize, weights: &Weights<f32>, step_per_voxel: f32) -> Result<Option<(glam::Vec3, f32)>, FrameError> {
    let cam = pixel_camera(camera, i, j);
    let out = scene.render(&cam, weights, &RenderOptions { step_per_voxel, ..RenderOptions::default() })?;
    let z = out.z[0];
    if !z.is_finite() {
        return Ok(None);
    }
    let ray = camera.pixel_ray(i, j);
    Ok(Some((ray.origin + ray.dir * (z / ray.z_per_t), out.opacity[0])))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bands_and_pixels_are_the_frames_rays() {
        let cam = Camera::look_at(Intrinsics::from_fov_x(40, 30, 0.8), glam::Vec3::new(0.3, -3.0, 1.0), glam::Vec3::ZERO, glam::Vec3::Z);
        let band = band_camera(&cam, 10, 5);
        let px = pixel_camera(&cam, 7, 12);
        for (a, b) in [(band.pixel_ray(3, 2), cam.pixel_ray(3, 12)), (px.pixel_ray(0, 0), cam.pixel_ray(7, 12))] {
            assert!((a.dir - b.dir).length() < 1e-6 && (a.origin - b.origin).length() < 1e-6);
        }
    }
}
