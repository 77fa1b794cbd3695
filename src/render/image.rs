//! Whole-image rendering: rays through pixel centres, chunks of rows in parallel.

use super::march::Marcher;
use super::pipeline::ChunkWork;
use crate::camera::Camera;
use crate::io::exr_io::ExrError;
use crate::io::png_io::PngError;
use crate::io::{write_exr, write_png, RgbaImage};
use crate::math::blend::{blend_premultiplied, AlphaBlend};
use crate::math::srgb::srgb_to_linear;
use crate::renderer::mlp::Weights;
use crate::volume::FeatureField;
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

/// The marching step renders take by default, in voxels of the volume: the training default
/// (`TrainConfig::step_per_voxel`), so a render marches as the volume was trained.
pub const DEFAULT_STEP_PER_VOXEL: f32 = 1.0;

/// Why a marching step is refused: it must be a finite number in `[0.05, 8]` voxels.
pub fn check_step_per_voxel(s: f32) -> Result<f32, String> {
    if s.is_finite() && (0.05..=8.0).contains(&s) {
        Ok(s)
    } else {
        Err(format!("--step-per-voxel: expected a number of voxels in [0.05, 8], got {s}"))
    }
}

#[derive(Clone, Copy, Debug)]
pub struct RenderOptions {
    /// Marching step in voxels of the volume.
    pub step_per_voxel: f32,
    pub max_samples_per_ray: usize,
    /// Rays per pixel, a square `k²`: the pixel is cut into `k x k` strata, one ray through each
    /// stratum's centre, and the rays' premultiplied colours, opacities and depths are averaged
    /// (a box filter, the datasets' filter). 1: one ray through the pixel centre.
    pub spp: usize,
    /// Contracted volumes: end each ray with the sky sample (the default); off renders only what
    /// lies at a finite distance.
    pub sky: bool,
    /// Contracted volumes: leave out shell samples beyond this normalised radius (infinite: none).
    pub within: f32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self { step_per_voxel: DEFAULT_STEP_PER_VOXEL, max_samples_per_ray: 4096, spp: 1, sky: true, within: f32::INFINITY }
    }
}

impl RenderOptions {
    /// The marcher these options render `volume` with, in its space; `step_scale` multiplies the
    /// step (a volume placed at another scale keeps its voxel-relative step in world units).
    pub fn marcher<'a>(&self, volume: &GridView<'_, f32>, occupancy: &'a Occupancy, step_scale: f32) -> Marcher<'a> {
        let m = Marcher::new(volume.scene_box, volume.res, self.step_per_voxel * step_scale, occupancy, self.max_samples_per_ray).in_space(volume.space);
        Marcher { sky: self.sky, within: self.within, ..m }
    }
}

/// Why a rays-per-pixel count is refused.
pub fn check_spp(spp: usize) -> Result<usize, String> {
    let k = spp.isqrt();
    if spp == 0 || k * k != spp || spp > 256 {
        return Err(format!("--spp: expected a square number of rays per pixel in 1..=256 (1, 4, 9, 16, ...), got {spp}"));
    }
    Ok(k)
}

/// The `spp` rays of pixel `(i, j)`: stratum centres of a `k x k` grid (`k² = spp`); for one
/// ray, exactly [`Camera::pixel_ray`].
pub fn pixel_rays(camera: &Camera, i: usize, j: usize, spp: usize) -> impl Iterator<Item = crate::camera::Ray> + '_ {
    let k = spp.isqrt().max(1);
    (0..k * k).map(move |s| {
        if k == 1 {
            camera.pixel_ray(i, j)
        } else {
            let (a, b) = (s % k, s / k);
            camera.ray_at(i as f32 + (a as f32 + 0.5) / k as f32, j as f32 + (b as f32 + 0.5) / k as f32)
        }
    })
}

/// Per-ray results (premultiplied colour, opacity, unnormalised depth `sum w t`, camera z per unit
/// `t`) of `spp` consecutive rays per pixel, as pixels: colour, opacity and camera z-depth (`+inf`
/// below [`DEPTH_OPACITY_FLOOR`]). One ray per pixel is passed through (`z = depth / opacity *
/// z_per_t`); more are averaged by [`box_filter`]. Every backend's image render ends here.
pub fn pixels_from_rays(rgb: Vec<[f32; 3]>, opacity: Vec<f32>, depth: &[f32], z_per_t: &[f32], spp: usize) -> (Vec<[f32; 3]>, Vec<f32>, Vec<f32>) {
    if spp <= 1 {
        let z = opacity.iter().zip(depth).zip(z_per_t).map(|((&a, &d), &zt)| if a >= DEPTH_OPACITY_FLOOR { d / a * zt } else { f32::INFINITY }).collect();
        return (rgb, opacity, z);
    }
    let dz: Vec<f32> = depth.iter().zip(z_per_t).map(|(d, zt)| d * zt).collect();
    box_filter(&rgb, &opacity, &dz, spp)
}

/// Box filter of `spp` consecutive rays per pixel: mean premultiplied colour and opacity, and the
/// camera z of the mean of `sum w t * z_per_t` over the mean opacity (`+inf` below
/// [`DEPTH_OPACITY_FLOOR`]). Inputs per ray: premultiplied colour, opacity, `sum w t * z_per_t`.
fn box_filter(rgb: &[[f32; 3]], opacity: &[f32], depth_z: &[f32], spp: usize) -> (Vec<[f32; 3]>, Vec<f32>, Vec<f32>) {
    let n = rgb.len() / spp;
    let (mut c, mut o, mut z) = (Vec::with_capacity(n), Vec::with_capacity(n), Vec::with_capacity(n));
    let inv = 1.0 / spp as f32;
    for p in 0..n {
        let r = p * spp..(p + 1) * spp;
        let mut acc = [0.0f32; 3];
        for q in &rgb[r.clone()] {
            for k in 0..3 {
                acc[k] += q[k];
            }
        }
        let a: f32 = opacity[r.clone()].iter().sum::<f32>() * inv;
        let d: f32 = depth_z[r].iter().sum::<f32>() * inv;
        c.push(acc.map(|v| v * inv));
        o.push(a);
        z.push(if a >= DEPTH_OPACITY_FLOOR { d / a } else { f32::INFINITY });
    }
    (c, o, z)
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

    /// Write `<name>.png` (8-bit sRGB on the display background `bg`, blended by `blend`, or
    /// straight alpha when `None`) and `<name>.exr` (linear straight RGBA + `Z`) into `dir`.
    pub fn write_view(&self, dir: &std::path::Path, name: &str, bg: Option<[f32; 3]>, blend: AlphaBlend) -> Result<(), ViewWriteError> {
        let rgba = self.rgba();
        let png = match bg {
            None => rgba.clone(),
            // the PNG writer encodes linear values: decode the display values (exact round trip)
            Some(bg) => RgbaImage { width: self.width, height: self.height, pixels: self.display(blend, bg).into_iter().map(|c| [srgb_to_linear(c[0]), srgb_to_linear(c[1]), srgb_to_linear(c[2]), 1.0]).collect() },
        };
        write_png(&dir.join(format!("{name}.png")), &png)?;
        write_exr(&dir.join(format!("{name}.exr")), &rgba, Some(&self.z))?;
        Ok(())
    }

    /// Display values on the display background `bg`, blended by `blend` ([`crate::math::blend`]).
    pub fn display(&self, blend: AlphaBlend, bg: [f32; 3]) -> Vec<[f32; 3]> {
        self.premultiplied.iter().zip(&self.opacity).map(|(c, &a)| blend_premultiplied(blend, *c, 1.0 - a, a, bg)).collect()
    }
}

/// Render one camera view of `volume` (`opts.spp` rays per pixel).
pub fn render_image(camera: &Camera, weights: &Weights<f32>, volume: &GridView<'_, f32>, occupancy: &Occupancy, opts: &RenderOptions) -> RenderOutputs {
    render_with(camera, weights, volume, volume, occupancy, opts, |f| WORK.with_borrow_mut(f))
}

/// Render one camera view of any encoding `field` (a hash grid), marched on the grid geometry
/// `volume` (resolution, box, space).
pub fn render_field<E: FeatureField<f32>>(camera: &Camera, weights: &Weights<f32>, volume: &GridView<'_, f32>, field: &E, occupancy: &Occupancy, opts: &RenderOptions) -> RenderOutputs {
    render_with(camera, weights, volume, field, occupancy, opts, |f| f(&mut ChunkWork::default()))
}

/// The render, with `with_work` lending each chunk its buffers.
fn render_with<E: FeatureField<f32>>(
    camera: &Camera,
    weights: &Weights<f32>,
    volume: &GridView<'_, f32>,
    field: &E,
    occupancy: &Occupancy,
    opts: &RenderOptions,
    with_work: impl Fn(&mut dyn FnMut(&mut ChunkWork<f32, E::Lookup>) -> ChunkPixels) -> ChunkPixels + Sync,
) -> RenderOutputs {
    let k = camera.intrinsics;
    let spp = opts.spp.max(1);
    let marcher = opts.marcher(volume, occupancy, 1.0);
    let n = k.width * k.height;
    let per_chunk = (RAYS_PER_CHUNK / spp).max(1);
    let chunks: Vec<(usize, usize)> = (0..n).step_by(per_chunk).map(|a| (a, (a + per_chunk).min(n))).collect();
    let parts: Vec<ChunkPixels> = chunks
        .par_iter()
        .map(|&(a, b)| {
            with_work(&mut |work| {
                work.clear();
                let mut z_per_t = Vec::with_capacity((b - a) * spp);
                for px in a..b {
                    for ray in pixel_rays(camera, px % k.width, px / k.width, spp) {
                        work.push_ray(ray, 0.5, [0.0; 3]);
                        z_per_t.push(ray.z_per_t);
                    }
                }
                work.forward(weights, field, &marcher);
                let rgb = work.outputs.iter().map(|o| o.rgb).collect();
                let op = work.outputs.iter().map(|o| o.opacity).collect();
                let depth: Vec<f32> = work.outputs.iter().map(|o| o.depth).collect();
                let (c, o, z) = pixels_from_rays(rgb, op, &depth, &z_per_t, spp);
                (c, o, z, work.live_count())
            })
        })
        .collect();
    RenderOutputs::from_chunks(k.width, k.height, parts)
}

#[cfg(test)]
mod spp_tests {
    use super::*;
    use crate::camera::Intrinsics;

    #[test]
    fn pixel_rays_pass_through_stratum_centres() {
        let cam = Camera::look_at(Intrinsics::from_fov_x(8, 6, 0.9), glam::Vec3::new(0.0, -3.0, 0.5), glam::Vec3::ZERO, glam::Vec3::Z);
        assert_eq!(pixel_rays(&cam, 3, 2, 1).next().unwrap().dir, cam.pixel_ray(3, 2).dir);
        let rays: Vec<_> = pixel_rays(&cam, 3, 2, 9).collect();
        assert_eq!(rays.len(), 9);
        for (s, r) in rays.iter().enumerate() {
            let (u, v, _) = cam.project(r.origin + 2.0 * r.dir);
            let (a, b) = ((s % 3) as f32, (s / 3) as f32);
            assert!((u - (3.0 + (a + 0.5) / 3.0)).abs() < 1e-3 && (v - (2.0 + (b + 0.5) / 3.0)).abs() < 1e-3, "stratum {s}: ({u}, {v})");
        }
        assert!(check_spp(4).is_ok() && check_spp(3).is_err() && check_spp(0).is_err());
    }

    #[test]
    fn box_filter_averages_premultiplied_colour_and_weights_depth_by_opacity() {
        // two pixels of 2 rays: one half covered (depth 3 where covered), one empty
        let rgb = [[0.8, 0.4, 0.2], [0.0; 3], [0.0; 3], [0.0; 3]];
        let op = [1.0, 0.0, 0.0, 0.0];
        let dz = [3.0, 0.0, 0.0, 0.0];
        let (c, o, z) = box_filter(&rgb, &op, &dz, 2);
        assert_eq!(c, vec![[0.4, 0.2, 0.1], [0.0; 3]]);
        assert_eq!(o, vec![0.5, 0.0]);
        assert_eq!(z[0], 3.0, "depth of the covered part, not halved");
        assert!(z[1].is_infinite());
    }
}
