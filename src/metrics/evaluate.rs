//! Render dataset views and score them against the ground truth.
//!
//! Both images are blended onto the same display background by the same [`AlphaBlend`] (the
//! field's sRGB-space blend by default) and compared on display values clamped to [0, 1]. Besides
//! the whole image, the object pixels (ground-truth alpha > 0) are scored alone: a white background
//! flatters whole-image figures.

use super::{psnr_from_mse, ssim};
use crate::dataset::Frame;
use crate::math::blend::AlphaBlend;
use crate::render::{render_image, RenderOptions, RenderOutputs};
use crate::renderer::mlp::Weights;
use crate::volume::{GridView, Occupancy};
use serde::Serialize;

/// How views are scored: the blend and the display background.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scoring {
    pub blend: AlphaBlend,
    /// Display (sRGB-encoded) background; white for Blender data.
    pub background: [f32; 3],
}

#[derive(Clone, Debug, Serialize)]
pub struct ViewScore {
    pub view: String,
    /// Whole image.
    pub psnr: f64,
    /// Pixels whose ground-truth alpha is above 0 (`None` when there are none).
    pub psnr_object: Option<f64>,
    /// Pixels an edit changed (given a mask; `None` without one, or when it is empty).
    pub psnr_changed: Option<f64>,
    /// Fraction of the image the mask marks changed.
    pub changed_fraction: Option<f64>,
    pub ssim: Option<f64>,
}

/// Display difference above which a pixel counts as changed by an edit (one 8-bit level).
pub const CHANGED_THRESHOLD: f32 = 1.0 / 255.0;

/// Pixels of an edit's ground truth `after` that differ from the unedited ground truth `before`
/// (same camera) by more than [`CHANGED_THRESHOLD`] in any channel, both blended by `scoring`.
pub fn changed_mask(after: &crate::io::RgbaImage, before: &crate::io::RgbaImage, scoring: Scoring) -> Vec<bool> {
    let (a, b) = (after.display(scoring.blend, scoring.background), before.display(scoring.blend, scoring.background));
    a.iter().zip(&b).map(|(x, y)| (0..3).any(|k| (x[k] - y[k]).abs() > CHANGED_THRESHOLD)).collect()
}

/// Summed squared error (over channels) and the pixel count, on pixels where `mask` holds.
pub fn masked_sse(a: &[[f32; 3]], b: &[[f32; 3]], mask: impl Fn(usize) -> bool) -> (f64, usize) {
    assert_eq!(a.len(), b.len());
    let mut sse = 0.0;
    let mut n = 0;
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        if mask(i) {
            sse += (0..3).map(|k| ((x[k].clamp(0.0, 1.0) - y[k].clamp(0.0, 1.0)) as f64).powi(2)).sum::<f64>();
            n += 1;
        }
    }
    (sse, n)
}

/// PSNR over the pixels where `mask` holds (`None` when it holds nowhere).
pub fn psnr_masked(a: &[[f32; 3]], b: &[[f32; 3]], mask: impl Fn(usize) -> bool) -> Option<f64> {
    let (sse, n) = masked_sse(a, b, mask);
    (n > 0).then(|| psnr_from_mse(sse / (3 * n) as f64))
}

/// Score a render against a frame's ground truth (and on the pixels of `changed`, when given).
pub fn score_render_changed(frame: &Frame, out: &RenderOutputs, scoring: Scoring, with_ssim: bool, changed: Option<&[bool]>) -> ViewScore {
    let mut s = score_render(frame, out, scoring, with_ssim);
    if let Some(m) = changed {
        let pred = out.display(scoring.blend, scoring.background);
        let gt = frame.image.display(scoring.blend, scoring.background);
        s.psnr_changed = psnr_masked(&pred, &gt, |i| m[i]);
        s.changed_fraction = Some(m.iter().filter(|&&c| c).count() as f64 / m.len().max(1) as f64);
    }
    s
}

/// Score a render against a frame's ground truth.
pub fn score_render(frame: &Frame, out: &RenderOutputs, scoring: Scoring, with_ssim: bool) -> ViewScore {
    let pred = out.display(scoring.blend, scoring.background);
    let gt = frame.image.display(scoring.blend, scoring.background);
    let k = frame.camera.intrinsics;
    let alpha = &frame.image.pixels;
    ViewScore {
        view: frame.file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
        psnr: psnr_masked(&pred, &gt, |_| true).unwrap_or(f64::NAN),
        psnr_object: psnr_masked(&pred, &gt, |i| alpha[i][3] > 0.0),
        psnr_changed: None,
        changed_fraction: None,
        ssim: with_ssim.then(|| ssim(&pred, &gt, k.width, k.height)),
    }
}

/// The held-out view's own colour correction, as the literature scores appearance-corrected
/// models (e.g. NeRF-W's protocol): the affine map in linear light ([`crate::math::colour`]) from
/// the render to the ground truth is fitted by least squares on the **left half** of the image
/// (columns `x < W/2`), and the **right half** is scored with and without it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct ColourFitScore {
    /// Right half, as rendered.
    pub psnr_right: f64,
    /// Right half, after the correction fitted on the left half.
    pub psnr_right_fitted: f64,
}

/// Ridge (per pixel) pulling the left-half fit towards the identity: keeps a flat left half
/// (one colour) from giving a wild map.
pub const COLOUR_FIT_RIDGE: f64 = 1e-4;

/// Score a render's right half with the correction fitted on its left half.
pub fn score_colour_fit(frame: &Frame, out: &RenderOutputs, scoring: Scoring) -> ColourFitScore {
    use crate::math::colour::{correct_display, fit_affine};
    use crate::math::srgb::srgb_to_linear;
    let pred = out.display(scoring.blend, scoring.background);
    let gt = frame.image.display(scoring.blend, scoring.background);
    let w = frame.camera.intrinsics.width;
    let left = |i: usize| i % w < w / 2;
    let lin = |c: &[f32; 3]| c.map(|v| srgb_to_linear(v.clamp(0.0, 1.0)));
    let (from, to): (Vec<[f32; 3]>, Vec<[f32; 3]>) = pred.iter().zip(&gt).enumerate().filter(|(i, _)| left(*i)).map(|(_, (p, g))| (lin(p), lin(g))).unzip();
    let c = fit_affine(&from, &to, COLOUR_FIT_RIDGE);
    let fitted: Vec<[f32; 3]> = pred.iter().map(|p| correct_display(&c, p.map(|v| v.clamp(0.0, 1.0)))).collect();
    ColourFitScore { psnr_right: psnr_masked(&pred, &gt, |i| !left(i)).unwrap_or(f64::NAN), psnr_right_fitted: psnr_masked(&fitted, &gt, |i| !left(i)).unwrap_or(f64::NAN) }
}

/// Render `frame` (`spp` stratified rays per pixel, box filtered) and score it.
#[allow(clippy::too_many_arguments)]
pub fn score_view(frame: &Frame, weights: &Weights<f32>, volume: &GridView<'_, f32>, occ: &Occupancy, opts: &RenderOptions, scoring: Scoring, with_ssim: bool) -> (ViewScore, RenderOutputs) {
    let out = render_image(&frame.camera, weights, volume, occ, opts);
    (score_render(frame, &out, scoring, with_ssim), out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::{Camera, Intrinsics};
    use crate::io::RgbaImage;
    use crate::math::srgb::linear_to_srgb;

    /// A hand-made 2 x 2 image: one opaque, two half-transparent, one empty pixel; a prediction
    /// that equals it except in its half-transparent pixels' colour.
    #[test]
    fn two_by_two_image_scores_differ_by_blend_as_computed_by_hand() {
        let gt = RgbaImage { width: 2, height: 2, pixels: vec![[0.5, 0.2, 0.1, 1.0], [0.2, 0.2, 0.2, 0.5], [0.8, 0.4, 0.0, 0.5], [0.0, 0.0, 0.0, 0.0]] };
        let frame = Frame { camera: Camera { intrinsics: Intrinsics::from_fov_x(2, 2, 0.7), world_from_camera: glam::Mat4::IDENTITY }, image: gt.clone(), file: "r_0.png".into(), alpha_channel: true };
        // the prediction: straight colour 0.1 where the truth has 0.2 and 0.8 -> 0.6, same alpha
        let straight = [[0.5f32, 0.2, 0.1], [0.1, 0.1, 0.1], [0.6, 0.4, 0.0], [0.0, 0.0, 0.0]];
        let alpha = [1.0f32, 0.5, 0.5, 0.0];
        let out = RenderOutputs {
            width: 2,
            height: 2,
            premultiplied: straight.iter().zip(&alpha).map(|(c, a)| c.map(|v| v * a)).collect(),
            opacity: alpha.to_vec(),
            z: vec![f32::INFINITY; 4],
            samples: 0,
        };
        let enc = linear_to_srgb;
        // by hand, on white: sRGB blend: enc(c) a + (1 - a); linear blend: enc(c a + (1 - a))
        let se_srgb = 3.0 * (0.5 * (enc(0.2) - enc(0.1))).powi(2) + (0.5 * (enc(0.8) - enc(0.6))).powi(2);
        let se_lin = 3.0 * (enc(0.6) - enc(0.55)).powi(2) + (enc(0.9) - enc(0.8)).powi(2);
        for (blend, se) in [(AlphaBlend::Srgb, se_srgb), (AlphaBlend::Linear, se_lin)] {
            let s = score_render(&frame, &out, Scoring { blend, background: [1.0; 3] }, false);
            let whole = -10.0 * (se as f64 / 12.0).log10();
            let object = -10.0 * (se as f64 / 9.0).log10();
            assert!((s.psnr - whole).abs() < 1e-3, "{blend:?}: {} vs {whole}", s.psnr);
            assert!((s.psnr_object.unwrap() - object).abs() < 1e-3, "{blend:?}: {:?} vs {object}", s.psnr_object);
        }
        let (a, b) = (score_render(&frame, &out, Scoring { blend: AlphaBlend::Srgb, background: [1.0; 3] }, false), score_render(&frame, &out, Scoring { blend: AlphaBlend::Linear, background: [1.0; 3] }, false));
        assert!((a.psnr - b.psnr).abs() > 1.0, "the two blends must give different scores here: {} vs {}", a.psnr, b.psnr);
    }

    #[test]
    fn left_half_colour_fit_undoes_an_exposure_change_on_the_right_half() {
        use crate::math::srgb::{linear_to_srgb, srgb_to_linear};
        let (w, h) = (16usize, 8usize);
        // display values up to 0.72, so that 1.4x exposure does not clip
        let truth: Vec<[f32; 4]> = (0..w * h).map(|i| [((i * 7) % 13) as f32 / 18.0 + 0.02, ((i * 3) % 11) as f32 / 15.0 + 0.02, ((i * 5) % 7) as f32 / 9.0 + 0.02, 1.0]).collect();
        // the photo: the scene at 1.4x exposure with a warmer white balance (linear light)
        let photo: Vec<[f32; 4]> = truth.iter().map(|p| [linear_to_srgb(1.4 * 1.05 * srgb_to_linear(p[0])), linear_to_srgb(1.4 * srgb_to_linear(p[1])), linear_to_srgb(1.4 * 0.9 * srgb_to_linear(p[2])), 1.0]).collect();
        let frame = Frame { camera: Camera { intrinsics: Intrinsics::from_fov_x(w, h, 0.7), world_from_camera: glam::Mat4::IDENTITY }, image: RgbaImage { width: w, height: h, pixels: photo }, file: "r_0.png".into(), alpha_channel: false };
        let out = RenderOutputs { width: w, height: h, premultiplied: truth.iter().map(|p| [p[0], p[1], p[2]]).collect(), opacity: vec![1.0; w * h], z: vec![1.0; w * h], samples: 0 };
        let s = score_colour_fit(&frame, &out, Scoring { blend: AlphaBlend::Srgb, background: [1.0; 3] });
        assert!(s.psnr_right < 30.0, "uncorrected: {}", s.psnr_right);
        assert!(s.psnr_right_fitted > 45.0, "fitted: {} (uncorrected {})", s.psnr_right_fitted, s.psnr_right);
    }
}
