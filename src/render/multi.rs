//! Rendering several volumes at once, each placed in the world by a [`Similarity`], composited
//! along every ray **by sample depth** (not as image layers): each volume is marched in its own
//! frame, the samples of all volumes are merged in order of `t`, and the merged list is composited
//! with the stable formulas of `math::composite` (early termination at `T_MIN`).
//!
//! A volume placed with scale `s` is marched with its own step (`step_per_voxel` of its voxels);
//! a world segment of length `delta` covers `delta / s` of the volume's own units, so its optical
//! depth is `sigma delta / s` (the volume's density is per unit of its own length). Colour reads the
//! view direction in the volume's frame, so a rotated object keeps its view-dependent look.

use super::composite::{composite_colors, scan_step};
use super::image::{pixels_from_rays, ChunkPixels, RenderOptions, RenderOutputs};
use super::march::{Marcher, SamplePoint};
use crate::camera::{Camera, Ray};
use crate::dataset::Aabb;
use crate::math::sh::sh_encode;
use crate::renderer::mlp::Weights;
use crate::renderer::{MlpBatch, FEATURES};
use crate::volume::{GridView, Occupancy, Similarity};
use rayon::prelude::*;

/// A volume with its occupancy grid and where it sits in the world.
#[derive(Clone, Copy, Debug)]
pub struct PlacedVolume<'a> {
    pub volume: GridView<'a, f32>,
    pub occupancy: &'a Occupancy,
    pub world_from_volume: Similarity,
}

impl PlacedVolume<'_> {
    /// World AABB of the placed volume's box.
    pub fn world_box(&self) -> Aabb {
        self.world_from_volume.apply_box(self.volume.scene_box)
    }
}

/// Union of the world boxes of `placed`.
pub fn world_box(placed: &[PlacedVolume]) -> Aabb {
    placed.iter().map(|p| p.world_box()).reduce(|a, b| a.union(&b)).unwrap_or(Aabb::cube(1.0))
}

const RAYS_PER_CHUNK: usize = 128;

/// One merged sample: distance along the world ray, and the step in the volume's own units
/// (`delta / s`), which its optical depth is measured in.
#[derive(Clone, Copy)]
struct Merged {
    t: f32,
    delta_local: f32,
}

/// Render one camera view of several placed volumes.
pub fn render_image_multi(camera: &Camera, weights: &Weights<f32>, placed: &[PlacedVolume], opts: &RenderOptions) -> RenderOutputs {
    if let [one] = placed {
        if one.world_from_volume.is_identity() {
            // the single-volume path marches in segments and stops at termination
            return super::image::render_image(camera, weights, &one.volume, one.occupancy, opts);
        }
    }
    let k = camera.intrinsics;
    let marchers: Vec<Marcher> = placed
        .iter()
        .map(|p| opts.marcher(&p.volume, p.occupancy, p.world_from_volume.scale))
        .collect();
    let nv = placed.len();
    let spp = opts.spp.max(1);
    let n = k.width * k.height;
    let per_chunk = (RAYS_PER_CHUNK / spp).max(1);
    let chunks: Vec<(usize, usize)> = (0..n).step_by(per_chunk).map(|a| (a, (a + per_chunk).min(n))).collect();
    let parts: Vec<ChunkPixels> = chunks
        .par_iter()
        .map(|&(a, b)| {
            let mut m = MlpBatch::<f32>::default();
            let mut meta: Vec<Merged> = Vec::new();
            let mut ray_start = vec![0usize];
            let mut pts: Vec<SamplePoint> = Vec::new();
            // per sample: its view frame (`None`: the identity), and per (ray, volume): the local direction
            let mut frame_of: Vec<Option<[f32; 4]>> = Vec::new();
            let mut local_dir: Vec<glam::Vec3> = Vec::new();
            let rays: Vec<Ray> = (a..b).flat_map(|px| super::image::pixel_rays(camera, px % k.width, px / k.width, spp)).collect();
            let nr = rays.len();
            let mut z_per_t = Vec::with_capacity(nr);
            for (r, &ray) in rays.iter().enumerate() {
                z_per_t.push(ray.z_per_t);
                for (v, (p, mar)) in placed.iter().zip(&marchers).enumerate() {
                    let s = p.world_from_volume;
                    let local = Ray { origin: s.apply_inverse(ray.origin), dir: s.apply_inverse_vector(ray.dir), z_per_t: ray.z_per_t };
                    pts.clear();
                    mar.march(&local, 0.5, &mut pts);
                    let vol = p.volume;
                    for q in &pts {
                        let c = vol.corners(q.p_grid);
                        m.feat.push(vol.gather_corners::<FEATURES>(&c));
                        frame_of.push(vol.frame_at(&c));
                    }
                    m.ray_of.extend(std::iter::repeat_n((r * nv + v) as u32, pts.len()));
                    meta.extend(pts.iter().map(|q| Merged { t: q.t, delta_local: q.delta / s.scale }));
                    // colour reads the direction in the volume's frame
                    m.sh.push(sh_encode(local.dir.normalize().to_array()));
                    local_dir.push(local.dir.normalize());
                }
                ray_start.push(meta.len());
            }
            m.density_forward(weights);
            // composite order and termination from the densities; colour only for live samples
            let mut order: Vec<usize> = Vec::new();
            let mut live_idx: Vec<usize> = Vec::new();
            let mut live_w: Vec<f32> = Vec::new();
            let mut live_start = vec![0usize];
            let mut tau_sums = Vec::with_capacity(nr);
            for r in 0..nr {
                order.clear();
                order.extend(ray_start[r]..ray_start[r + 1]);
                order.sort_by(|&i, &j| meta[i].t.total_cmp(&meta[j].t));
                let mut tau_sum = 0.0f32;
                for &i in &order {
                    let Some((_, w, tau)) = scan_step(tau_sum, m.sigma[i], meta[i].delta_local) else { break };
                    tau_sum += tau;
                    live_idx.push(i);
                    live_w.push(w);
                }
                live_start.push(live_idx.len());
                tau_sums.push(tau_sum);
            }
            let mut c = MlpBatch::<f32>::default();
            c.g.extend(live_idx.iter().map(|&i| m.g[i]));
            c.ray_of.extend(live_idx.iter().map(|&i| m.ray_of[i]));
            c.ray_bias.extend(m.sh.iter().map(|s| weights.ray_bias(s)));
            // a live sample whose view frame turns gets its own colour bias row
            for (k, &i) in live_idx.iter().enumerate() {
                if let Some(q) = frame_of[i] {
                    let d = crate::math::frame::rotate_by_frame(q, local_dir[m.ray_of[i] as usize]);
                    c.ray_of[k] = c.ray_bias.len() as u32;
                    c.ray_bias.push(weights.ray_bias(&sh_encode(d.to_array())));
                }
            }
            c.color_forward(weights);
            let (mut rgb, mut op, mut depth) = (Vec::with_capacity(nr), Vec::with_capacity(nr), Vec::with_capacity(nr));
            let mut ts = Vec::new();
            for r in 0..nr {
                let (s0, s1) = (live_start[r], live_start[r + 1]);
                ts.clear();
                ts.extend(live_idx[s0..s1].iter().map(|&i| meta[i].t));
                let o = composite_colors(&live_w[s0..s1], &c.rgb[s0..s1], &ts, tau_sums[r], [0.0; 3]);
                rgb.push(o.rgb);
                op.push(o.opacity);
                depth.push(o.depth);
            }
            let (c, o, z) = pixels_from_rays(rgb, op, &depth, &z_per_t, spp);
            (c, o, z, live_idx.len())
        })
        .collect();
    RenderOutputs::from_chunks(k.width, k.height, parts)
}
