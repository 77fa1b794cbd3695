//! Render dataset views and score them against the ground truth.

use super::{encode, psnr, ssim};
use crate::dataset::Frame;
use crate::render::{render_image, RenderOptions, RenderOutputs};
use crate::renderer::mlp::Weights;
use crate::volume::{GridView, Occupancy};
use serde::Serialize;

#[derive(Clone, Debug, Serialize)]
pub struct ViewScore {
    pub view: String,
    pub psnr: f64,
    pub ssim: Option<f64>,
}

/// Render `frame` and compare with its image composited on `bg` (both encoded to sRGB).
pub fn score_view(frame: &Frame, weights: &Weights<f32>, volume: &GridView<'_, f32>, occ: &Occupancy, opts: &RenderOptions, bg: [f32; 3], with_ssim: bool) -> (ViewScore, RenderOutputs) {
    let out = render_image(&frame.camera, weights, volume, occ, opts);
    let pred = encode(&out.on_background(bg));
    let gt = encode(&frame.image.composited_on(bg));
    let k = frame.camera.intrinsics;
    let s = ViewScore {
        view: frame.file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
        psnr: psnr(&pred, &gt),
        ssim: with_ssim.then(|| ssim(&pred, &gt, k.width, k.height)),
    };
    (s, out)
}
