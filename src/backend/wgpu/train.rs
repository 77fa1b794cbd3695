//! Training on wgpu: the renderer's parameters and Adam moments, and every scene's volume, Adam
//! moments, gradient and touched marks live on the device for the whole run. One step:
//!
//! 1. `march_count` (per ray: march, gather, density, transmittance scan -> live samples) and
//!    `scan_offsets` (exclusive prefix sum); the host reads the total back to size the sample
//!    buffers (the one synchronisation inside a step, besides the per-ray losses at its end);
//! 2. `march_fill` (the samples), `mlp_forward` (activations), `composite_loss` (per ray: forward
//!    scan, sRGB loss and its gradient, reverse scan -> dsigma, drgb), `mlp_backward` (layer deltas,
//!    dfeat), `weight_grad_partial` + `weight_grad_reduce` (renderer gradient: per-workgroup partial
//!    sums over tiles of samples, then a fixed-order reduction), `scatter_add` (volume gradient and
//!    touched vertices);
//! 3. `adam` on the touched vertex rows of the volume and densely on the renderer.
//!
//! Rays are drawn on the host with the CPU step's generator (`train::step::draw_rays`), so both
//! backends train on the same rays; only the rays and their targets go up each step.

use super::context::{groups, GpuContext, GpuError};
use super::layout::{act, GpuParams, GpuRay};
use super::render::{march_params, render_image_refs, GpuOccupancy, SceneRefs};
use super::shaders::{Kernel, CUT_COUNT, REDUCE_WG, WG};
use crate::camera::Camera;
use crate::dataset::Aabb;
use crate::render::{RenderOptions, RenderOutputs};
use crate::renderer::{Renderer, FEATURES};
use crate::math::blend::AlphaBlend;
use crate::math::adam::AdamParams;
use crate::math::colour::COLOUR_PARAMS;
use crate::volume::{DenseVolume, Occupancy, VolumeSpace};
use std::sync::Arc;

/// Samples per workgroup tile of the weight-gradient partial sums.
pub const GRAD_TILE: u32 = 256;

/// The renderer on the device.
pub struct GpuRendererState {
    pub params: wgpu::Buffer,
    pub m: wgpu::Buffer,
    pub v: wgpu::Buffer,
    pub grad: wgpu::Buffer,
    pub n: usize,
    pub view_dependent: bool,
    /// Stand-in for the touched marks the dense Adam does not read.
    dummy: wgpu::Buffer,
}

/// One scene's volume and optimiser state on the device.
pub struct GpuTrainScene {
    pub res: usize,
    pub scene_box: Aabb,
    pub space: VolumeSpace,
    pub volume: wgpu::Buffer,
    pub m: wgpu::Buffer,
    pub v: wgpu::Buffer,
    pub grad: wgpu::Buffer,
    pub touched: wgpu::Buffer,
    pub occupancy: GpuOccupancy,
}

/// Per-step buffers, grown on demand.
#[derive(Default)]
struct Scratch {
    cap_rays: usize,
    cap_samples: usize,
    cap_tiles: usize,
    rays: Option<wgpu::Buffer>,
    targets: Option<wgpu::Buffer>,
    counts: Option<wgpu::Buffer>,
    offsets: Option<wgpu::Buffer>,
    ray_out: Option<wgpu::Buffer>,
    samples: Option<wgpu::Buffer>,
    /// Per sample: segment length and shell flag (`march_fill` -> `composite_loss`).
    seg: Option<wgpu::Buffer>,
    act: Option<wgpu::Buffer>,
    sig_rgb: Option<wgpu::Buffer>,
    grads: Option<wgpu::Buffer>,
    dfeat: Option<wgpu::Buffer>,
    partial: Option<wgpu::Buffer>,
}

/// What a forward + backward pass produced (gradients stay on the device).
#[derive(Clone, Debug)]
pub struct PassOutputs {
    /// Live samples (through the whole MLP forward and backward).
    pub samples: usize,
    /// Per ray: `(rgb, opacity)` then `(loss, squared error / 3, sum w t, T_n)`.
    pub ray_out: Vec<[f32; 4]>,
    /// Per ray, when the pass applied colour corrections: the gradient of the loss (before the
    /// `1 / rays` scaling) with respect to its image's correction.
    pub colour_grad: Vec<[f32; COLOUR_PARAMS]>,
}

/// Parameters and their two Adam moments, read back: `(values, m, v)`.
pub type WithMoments = (Vec<f32>, Vec<f32>, Vec<f32>);

/// The device side of a training run.
pub struct GpuTrainer {
    pub ctx: Arc<GpuContext>,
    pub renderer: GpuRendererState,
    pub scenes: Vec<GpuTrainScene>,
    scratch: Scratch,
    /// Rays per pass (lowered when a batch's samples do not fit one binding).
    pub chunk_rays: usize,
    /// A contracted scene's shell penalty `shell_opacity` (`TrainConfig`), applied per ray as the
    /// CPU step does; bounded scenes have no shell samples.
    pub shell_opacity: f32,
    /// The distortion loss's weight `distortion` (`TrainConfig`; 0: off), applied per ray as the CPU
    /// step does.
    pub distortion: f32,
    /// The opacity term's weight `v` of `v (a - a_gt)^2` for the next step's scene
    /// (`TrainBackground::Expected`; 0: off), the ground-truth alpha in each target's `w`.
    pub opacity_weight: f32,
    /// The shell penalty's sky gate (`TrainConfig::shell_opacity_sky_power` and `_floor`).
    pub shell_sky_power: f32,
    pub shell_sky_floor: f32,
    /// The distortion loss takes the sky sample in (`TrainConfig::distortion_sky`).
    pub distortion_sky: bool,
}

fn zeroed(ctx: &GpuContext, label: &str, floats: usize) -> Result<wgpu::Buffer, GpuError> {
    ctx.buffer_zeroed(label, (floats * 4) as u64)
}

fn upload_f32(ctx: &GpuContext, label: &str, data: &[f32]) -> Result<wgpu::Buffer, GpuError> {
    let bytes = (data.len() * 4) as u64;
    if bytes > ctx.max_binding {
        return Err(GpuError::TooLarge { what: label.into(), bytes, limit: ctx.max_binding });
    }
    Ok(ctx.buffer_init(label, data))
}

impl GpuTrainScene {
    /// Upload a volume with its Adam moments (`m`, `v` empty = zeros) and occupancy.
    pub fn upload(ctx: &GpuContext, volume: &DenseVolume, m: &[f32], v: &[f32], occ: &Occupancy) -> Result<Self, GpuError> {
        let n = volume.data.len();
        let moment = |label: &str, x: &[f32]| if x.len() == n { upload_f32(ctx, label, x) } else { zeroed(ctx, label, n) };
        Ok(Self {
            res: volume.res,
            scene_box: volume.scene_box,
            space: volume.space,
            volume: upload_f32(ctx, "volume", &volume.data)?,
            m: moment("volume adam m", m)?,
            v: moment("volume adam v", v)?,
            grad: zeroed(ctx, "volume grad", n)?,
            touched: zeroed(ctx, "touched", volume.vertex_count())?,
            occupancy: GpuOccupancy::upload(ctx, occ),
        })
    }

    pub fn values(&self) -> usize {
        self.res * self.res * self.res * FEATURES
    }
}

impl GpuTrainer {
    /// Upload the renderer (with its Adam moments) and the scenes `(volume, m, v, occupancy)`.
    pub fn new(ctx: Arc<GpuContext>, renderer: &Renderer, renderer_m: &[f32], renderer_v: &[f32], scenes: &[(&DenseVolume, &[f32], &[f32], &Occupancy)]) -> Result<Self, GpuError> {
        let n = renderer.params.len();
        let r = GpuRendererState {
            params: ctx.buffer_init("renderer", &renderer.params),
            m: if renderer_m.len() == n { ctx.buffer_init("renderer adam m", renderer_m) } else { zeroed(&ctx, "renderer adam m", n)? },
            v: if renderer_v.len() == n { ctx.buffer_init("renderer adam v", renderer_v) } else { zeroed(&ctx, "renderer adam v", n)? },
            grad: zeroed(&ctx, "renderer grad", n)?,
            n,
            view_dependent: renderer.spec.view_dependent,
            dummy: zeroed(&ctx, "dummy", 4)?,
        };
        let scenes = scenes.iter().map(|(vol, m, v, occ)| GpuTrainScene::upload(&ctx, vol, m, v, occ)).collect::<Result<Vec<_>, _>>()?;
        Ok(Self { ctx, renderer: r, scenes, scratch: Scratch::default(), chunk_rays: usize::MAX, shell_opacity: 0.0, distortion: 0.0, opacity_weight: 0.0, shell_sky_power: 0.0, shell_sky_floor: 0.0, distortion_sky: false })
    }

    pub fn refs(&self, scene: usize) -> SceneRefs<'_> {
        let s = &self.scenes[scene];
        SceneRefs { res: s.res, scene_box: s.scene_box, space: s.space, view_dependent: self.renderer.view_dependent, weights: &self.renderer.params, volume: &s.volume, frames: None, occupancy: &s.occupancy }
    }

    fn ensure_rays(&mut self, n: usize) -> Result<(), GpuError> {
        if n <= self.scratch.cap_rays && self.scratch.rays.is_some() {
            return Ok(());
        }
        let ctx = &self.ctx;
        let cap = n.max(64).next_power_of_two();
        let s = &mut self.scratch;
        s.rays = Some(ctx.buffer_zeroed("rays", (cap * std::mem::size_of::<GpuRay>()) as u64)?);
        // a target and, with colour corrections, their 12 values: 4 vec4s per ray
        s.targets = Some(ctx.buffer_zeroed("targets", (cap * 64) as u64)?);
        s.counts = Some(ctx.buffer_zeroed("counts", (cap * 4) as u64)?);
        s.offsets = Some(ctx.buffer_zeroed("offsets", ((cap + 1) * 4) as u64)?);
        // 2 vec4s per ray, then 3 per ray for the colour-correction gradients
        s.ray_out = Some(ctx.buffer_zeroed("ray out", (cap * 80) as u64)?);
        s.cap_rays = cap;
        Ok(())
    }

    fn ensure_samples(&mut self, n: usize) -> Result<(), GpuError> {
        if n <= self.scratch.cap_samples && self.scratch.act.is_some() {
            return Ok(());
        }
        let ctx = &self.ctx;
        if ((n * act::STRIDE * 4) as u64) > ctx.max_binding {
            return Err(GpuError::TooLarge { what: format!("activations of {n} samples"), bytes: (n * act::STRIDE * 4) as u64, limit: ctx.max_binding });
        }
        let cap = n.max(256).next_power_of_two();
        let cap = if ((cap * act::STRIDE * 4) as u64) > ctx.max_binding { n.max(1) } else { cap };
        let s = &mut self.scratch;
        s.act = None; // free before allocating the replacement
        s.samples = Some(ctx.buffer_zeroed("samples", (cap * 16) as u64)?);
        s.seg = Some(ctx.buffer_zeroed("sample segments", (cap * 8) as u64)?);
        s.act = Some(ctx.buffer_zeroed("activations", (cap * act::STRIDE * 4) as u64)?);
        s.sig_rgb = Some(ctx.buffer_zeroed("sigma rgb", (cap * 16) as u64)?);
        s.grads = Some(ctx.buffer_zeroed("sample grads", (cap * 16) as u64)?);
        s.dfeat = Some(ctx.buffer_zeroed("dfeat", (cap * FEATURES * 4) as u64)?);
        s.cap_samples = cap;
        let tiles = cap.div_ceil(GRAD_TILE as usize);
        if tiles > s.cap_tiles || s.partial.is_none() {
            s.partial = Some(ctx.buffer_zeroed("grad partials", (tiles * self.renderer.n * 4) as u64)?);
            s.cap_tiles = tiles;
        }
        Ok(())
    }

    /// Forward and backward over `rays` (with `targets`, display values blended by `blend` onto
    /// the rays' backgrounds) on scene `scene`. Afterwards the renderer gradient (unless `frozen`)
    /// and the scene's volume gradient and touched marks hold this pass's gradients. `loss_kind`:
    /// 0 MSE, 1 Huber; the gradient is scaled by `1 / rays`.
    /// A batch whose samples do not fit the adapter's largest binding runs in chunks of rays (the
    /// renderer gradient accumulates over the chunks).
    #[allow(clippy::too_many_arguments)]
    pub fn forward_backward(&mut self, scene: usize, rays: &[GpuRay], targets: &[[f32; 4]], loss_kind: u32, blend: AlphaBlend, step_per_voxel: f32, max_samples: usize, frozen: bool) -> Result<PassOutputs, GpuError> {
        self.forward_backward_corrected(scene, rays, targets, None, loss_kind, blend, step_per_voxel, max_samples, frozen)
    }

    /// [`GpuTrainer::forward_backward`] with each ray's prediction passed through its image's colour
    /// correction `colour[r]` before the loss (`crate::math::colour::correct_display`); the
    /// outputs then hold each ray's correction gradient.
    #[allow(clippy::too_many_arguments)]
    pub fn forward_backward_corrected(&mut self, scene: usize, rays: &[GpuRay], targets: &[[f32; 4]], colour: Option<&[[f32; COLOUR_PARAMS]]>, loss_kind: u32, blend: AlphaBlend, step_per_voxel: f32, max_samples: usize, frozen: bool) -> Result<PassOutputs, GpuError> {
        let inv = 1.0 / rays.len().max(1) as f32;
        let mut out = PassOutputs { samples: 0, ray_out: Vec::with_capacity(2 * rays.len()), colour_grad: Vec::new() };
        let mut chunk = self.chunk_rays.max(1).min(rays.len().max(1));
        let mut at = 0;
        while at < rays.len() || (rays.is_empty() && at == 0) {
            let b = (at + chunk).min(rays.len());
            match self.pass(scene, &rays[at..b], &targets[at..b], colour.map(|c| &c[at..b]), loss_kind, blend, step_per_voxel, max_samples, frozen, inv, at > 0) {
                Ok(o) => {
                    out.samples += o.samples;
                    out.ray_out.extend(o.ray_out);
                    out.colour_grad.extend(o.colour_grad);
                    at = b;
                    if rays.is_empty() {
                        break;
                    }
                }
                Err(GpuError::TooLarge { .. }) if chunk > 1 => {
                    chunk = chunk.div_ceil(2);
                    self.chunk_rays = chunk;
                }
                Err(e) => return Err(e),
            }
        }
        Ok(out)
    }

    /// One forward + backward over a chunk (`inv_rays` scales the loss gradient; `accumulate` adds
    /// the renderer gradient to the previous chunks').
    #[allow(clippy::too_many_arguments)]
    fn pass(&mut self, scene: usize, rays: &[GpuRay], targets: &[[f32; 4]], colour: Option<&[[f32; COLOUR_PARAMS]]>, loss_kind: u32, blend: AlphaBlend, step_per_voxel: f32, max_samples: usize, frozen: bool, inv_rays: f32, accumulate: bool) -> Result<PassOutputs, GpuError> {
        let nr = rays.len();
        self.ensure_rays(nr)?;
        let ctx = self.ctx.clone();
        {
            let s = &self.scratch;
            ctx.write(s.rays.as_ref().expect("rays"), rays);
            match colour {
                None => ctx.write(s.targets.as_ref().expect("targets"), targets),
                Some(c) => {
                    // per ray: the target, then its image's 12 correction values
                    let packed: Vec<[f32; 4]> = targets.iter().zip(c).flat_map(|(t, k)| [*t, [k[0], k[1], k[2], k[3]], [k[4], k[5], k[6], k[7]], [k[8], k[9], k[10], k[11]]]).collect();
                    ctx.write(s.targets.as_ref().expect("targets"), &packed);
                }
            }
        }
        // the CPU step's marcher (`SceneState::marcher`): in the volume's space, sky sample on, no
        // radius cap
        let march = RenderOptions { step_per_voxel, max_samples_per_ray: max_samples, ..RenderOptions::default() };
        let mut p = march_params(self.refs(scene), &march);
        let sc = &self.scenes[scene];
        let occ = &sc.occupancy;
        p.n_rays = nr as u32;
        p.loss_kind = loss_kind;
        p.blend = match blend {
            AlphaBlend::Srgb => 0,
            AlphaBlend::Linear => 1,
        };
        p.inv_rays = inv_rays;
        p.accumulate = accumulate as u32;
        p.colour = colour.is_some() as u32;
        p.opacity_weight = self.opacity_weight;
        if p.contracted == 1 {
            p.shell_penalty = self.shell_opacity * inv_rays;
            p.shell_sky_power = self.shell_sky_power;
            p.shell_sky_floor = self.shell_sky_floor;
            p.dist_sky = self.distortion_sky as u32;
        }
        if self.distortion > 0.0 {
            // the CPU step's units (`render::pipeline::DistortionLoss`)
            let grid_span = (glam::Vec3::from_slice(&p.grid_per_world[..3]) * glam::Vec3::from_slice(&p.box_size[..3])).max_element();
            p.distortion = self.distortion * inv_rays;
            p.dist_s_per_grid = 1.0 / grid_span;
            p.dist_ds = step_per_voxel / grid_span;
        }
        // 1. counts and offsets
        let total = {
            let s = &self.scratch;
            let (rb, cb, ob) = (s.rays.as_ref().expect("rays"), s.counts.as_ref().expect("counts"), s.offsets.as_ref().expect("offsets"));
            let mut enc = ctx.encoder();
            let w = &self.renderer.params;
            ctx.dispatch(&mut enc, Kernel::MarchCount, &p, &[(1, w), (2, &sc.volume), (3, &occ.fine), (4, &occ.coarse), (5, rb), (6, cb)], groups(nr, WG));
            ctx.dispatch(&mut enc, Kernel::ScanOffsets, &p, &[(1, cb), (2, ob)], 1);
            ctx.submit(enc);
            ctx.read_at::<u32>(ob, nr, 1)?[0]
        };
        if total >= CUT_COUNT {
            return Err(GpuError::LoopCut("march_count".into()));
        }
        let ns = total as usize;
        self.ensure_samples(ns)?;
        let s = &self.scratch;
        let sc = &self.scenes[scene];
        let occ = &sc.occupancy;
        let (rb, tb, ob, ro) = (s.rays.as_ref().expect("rays"), s.targets.as_ref().expect("targets"), s.offsets.as_ref().expect("offsets"), s.ray_out.as_ref().expect("ray out"));
        let seg = s.seg.as_ref().expect("segments");
        let (sb, ab, sg, gb, df, pb) = (
            s.samples.as_ref().expect("samples"),
            s.act.as_ref().expect("act"),
            s.sig_rgb.as_ref().expect("sig rgb"),
            s.grads.as_ref().expect("grads"),
            s.dfeat.as_ref().expect("dfeat"),
            s.partial.as_ref().expect("partial"),
        );
        let w = &self.renderer.params;
        p.n_items = total;
        let mut enc = ctx.encoder();
        ctx.dispatch(&mut enc, Kernel::MarchFill, &p, &[(1, w), (2, &sc.volume), (3, &occ.fine), (4, &occ.coarse), (5, rb), (6, ob), (7, sb), (8, seg)], groups(nr, WG));
        ctx.dispatch(&mut enc, Kernel::MlpForward, &p, &[(1, w), (2, &sc.volume), (3, rb), (4, ob), (5, sb), (6, ab), (7, sg)], groups(ns, WG));
        ctx.dispatch(&mut enc, Kernel::CompositeLoss, &p, &[(1, rb), (2, tb), (3, ob), (4, sb), (5, sg), (6, gb), (7, ro), (8, seg)], groups(nr, WG));
        ctx.dispatch(&mut enc, Kernel::MlpBackward, &p, &[(1, w), (2, sg), (3, gb), (4, ab), (5, df)], groups(ns, WG));
        if !frozen {
            let mut q = p;
            q.tile = GRAD_TILE;
            q.n_tiles = total.div_ceil(GRAD_TILE);
            ctx.dispatch(&mut enc, Kernel::WeightGradPartial, &q, &[(1, ab), (2, pb)], q.n_tiles);
            ctx.dispatch(&mut enc, Kernel::WeightGradReduce, &q, &[(1, pb), (2, &self.renderer.grad)], groups(self.renderer.n, REDUCE_WG));
        }
        ctx.dispatch(&mut enc, ctx.scatter_kernel(), &p, &[(1, sb), (2, df), (3, &sc.grad), (4, &sc.touched)], groups(ns, WG));
        ctx.submit(enc);
        let mut ray_out = ctx.read::<[f32; 4]>(ro, if colour.is_some() { 5 * nr } else { 2 * nr })?;
        let colour_grad = ray_out.split_off(2 * nr).chunks_exact(3).map(|g| std::array::from_fn(|i| g[i / 4][i % 4])).collect();
        Ok(PassOutputs { samples: ns, ray_out, colour_grad })
    }

    fn adam_params(lr: f32, step: u64) -> GpuParams {
        let hp = AdamParams::default();
        let t = step.max(1) as i32;
        GpuParams { lr_c1: lr / (1.0 - hp.beta1.powi(t)), c2: 1.0 / (1.0 - hp.beta2.powi(t)), beta1: hp.beta1, beta2: hp.beta2, eps: hp.eps, ..Default::default() }
    }

    /// Sparse Adam on the touched vertex rows of a scene's volume (`step` counts this update);
    /// clears the gradient and the marks of those rows.
    pub fn adam_volume(&self, scene: usize, lr: f32, step: u64) {
        let sc = &self.scenes[scene];
        let mut p = Self::adam_params(lr, step);
        p.n_items = (sc.res * sc.res * sc.res) as u32;
        p.row_width = FEATURES as u32;
        p.sparse = 1;
        let mut enc = self.ctx.encoder();
        self.ctx.dispatch(&mut enc, Kernel::Adam, &p, &[(1, &sc.volume), (2, &sc.m), (3, &sc.v), (4, &sc.grad), (5, &sc.touched)], groups(p.n_items as usize, WG));
        self.ctx.submit(enc);
    }

    /// Dense Adam on the renderer (`step` counts this update).
    pub fn adam_renderer(&self, lr: f32, step: u64) {
        let r = &self.renderer;
        let mut p = Self::adam_params(lr, step);
        p.n_items = r.n as u32;
        p.row_width = 1;
        p.sparse = 0;
        let mut enc = self.ctx.encoder();
        self.ctx.dispatch(&mut enc, Kernel::Adam, &p, &[(1, &r.params), (2, &r.m), (3, &r.v), (4, &r.grad), (5, &r.dummy)], groups(r.n, WG));
        self.ctx.submit(enc);
    }

    /// Resample `src` (a `res`^3 x FEATURES grid) to `new_res` on the device.
    fn resample(&self, src: &wgpu::Buffer, res: usize, new_res: usize) -> Result<wgpu::Buffer, GpuError> {
        let dst = zeroed(&self.ctx, "resampled", new_res * new_res * new_res * FEATURES)?;
        let p = GpuParams { res: res as u32, new_res: new_res as u32, upsample_scale: ((res - 1) as f64 / (new_res - 1) as f64) as f32, ..Default::default() };
        let mut enc = self.ctx.encoder();
        self.ctx.dispatch(&mut enc, Kernel::Upsample, &p, &[(1, src), (2, &dst)], groups(new_res * new_res * new_res, WG));
        self.ctx.submit(enc);
        Ok(dst)
    }

    /// Coarse-to-fine: resample a scene's volume (and, with `carry`, its Adam moments; else they
    /// restart at zero) to `new_res`; the occupancy becomes `occ`.
    pub fn upsample(&mut self, scene: usize, new_res: usize, carry: bool, occ: &Occupancy) -> Result<(), GpuError> {
        let old = self.scenes[scene].res;
        let n = new_res * new_res * new_res * FEATURES;
        let volume = self.resample(&self.scenes[scene].volume, old, new_res)?;
        let (m, v) = if carry {
            (self.resample(&self.scenes[scene].m, old, new_res)?, self.resample(&self.scenes[scene].v, old, new_res)?)
        } else {
            (zeroed(&self.ctx, "volume adam m", n)?, zeroed(&self.ctx, "volume adam v", n)?)
        };
        let s = &mut self.scenes[scene];
        s.volume = volume;
        s.m = m;
        s.v = v;
        s.grad = zeroed(&self.ctx, "volume grad", n)?;
        s.touched = zeroed(&self.ctx, "touched", new_res * new_res * new_res)?;
        s.res = new_res;
        s.occupancy = GpuOccupancy::upload(&self.ctx, occ);
        Ok(())
    }

    /// Replace a scene's occupancy.
    pub fn set_occupancy(&mut self, scene: usize, occ: &Occupancy) {
        self.scenes[scene].occupancy = GpuOccupancy::upload(&self.ctx, occ);
    }

    /// Density at grid-unit points of a scene's volume.
    pub fn density_at(&self, scene: usize, points: &[[f32; 3]]) -> Result<Vec<f32>, GpuError> {
        if points.is_empty() {
            return Ok(vec![]);
        }
        let sc = &self.scenes[scene];
        let pts: Vec<[f32; 4]> = points.iter().map(|p| [p[0], p[1], p[2], 0.0]).collect();
        let pb = self.ctx.buffer_init("points", &pts);
        let out = zeroed(&self.ctx, "sigma", points.len())?;
        let p = GpuParams { res: sc.res as u32, n_items: points.len() as u32, view_dependent: self.renderer.view_dependent as u32, ..Default::default() };
        let mut enc = self.ctx.encoder();
        self.ctx.dispatch(&mut enc, Kernel::DensityAtPoints, &p, &[(1, &self.renderer.params), (2, &sc.volume), (3, &pb), (4, &out)], groups(points.len(), WG));
        self.ctx.submit(enc);
        self.ctx.read(&out, points.len())
    }

    /// Render a view of a scene being trained.
    pub fn render(&self, scene: usize, camera: &Camera, opts: &RenderOptions) -> Result<RenderOutputs, GpuError> {
        render_image_refs(&self.ctx, self.refs(scene), camera, opts)
    }

    /// The renderer's parameters and Adam moments, read back.
    pub fn read_renderer(&self) -> Result<WithMoments, GpuError> {
        let r = &self.renderer;
        Ok((self.ctx.read(&r.params, r.n)?, self.ctx.read(&r.m, r.n)?, self.ctx.read(&r.v, r.n)?))
    }

    /// The renderer gradient of the last pass.
    pub fn read_renderer_grad(&self) -> Result<Vec<f32>, GpuError> {
        self.ctx.read(&self.renderer.grad, self.renderer.n)
    }

    /// A scene's volume and Adam moments, read back.
    pub fn read_scene(&self, scene: usize) -> Result<WithMoments, GpuError> {
        let s = &self.scenes[scene];
        let n = s.values();
        Ok((self.ctx.read(&s.volume, n)?, self.ctx.read(&s.m, n)?, self.ctx.read(&s.v, n)?))
    }

    /// A scene's volume gradient and touched marks (before Adam consumes them).
    pub fn read_scene_grad(&self, scene: usize) -> Result<(Vec<f32>, Vec<u32>), GpuError> {
        let s = &self.scenes[scene];
        Ok((self.ctx.read(&s.grad, s.values())?, self.ctx.read(&s.touched, s.res * s.res * s.res)?))
    }

    /// Replace a scene's volume values (tests, edits).
    pub fn write_volume(&self, scene: usize, data: &[f32]) {
        self.ctx.write(&self.scenes[scene].volume, data);
    }
}
